#include "daemon/session.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/ptx.hpp"

namespace scanrig {

namespace fs = std::filesystem;

namespace {

constexpr uint32_t kLineRecord = 1;

template <class T>
void put(std::vector<uint8_t>& out, T v) {
  uint8_t b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));  // little-endian hosts (x86, ARM)
  out.insert(out.end(), b, b + sizeof(T));
}

template <class T>
bool get(std::span<const uint8_t>& in, T& v) {
  if (in.size() < sizeof(T)) return false;
  std::memcpy(&v, in.data(), sizeof(T));
  in = in.subspan(sizeof(T));
  return true;
}

const char* state_name(SessionState s) {
  return s == SessionState::kFinished ? "finished" : "scanning";
}

Result<SessionInfo> read_manifest(const std::string& dir) {
  const std::string path = dir + "/manifest.json";
  std::ifstream f(path);
  if (!f) return fail(ErrorCode::kIo, path + ": cannot open");
  const auto j = nlohmann::json::parse(f, nullptr, false);
  if (j.is_discarded() || !j.is_object())
    return fail(ErrorCode::kInvalidInput, path + ": not JSON");
  try {
    SessionInfo s;
    s.dir = dir;
    s.id = j.at("id").get<std::string>();
    const std::string st = j.at("state").get<std::string>();
    if (st != "scanning" && st != "finished")
      return fail(ErrorCode::kInvalidInput, path + ": state '" + st + "' unknown");
    s.state = st == "finished" ? SessionState::kFinished : SessionState::kScanning;
    s.points = j.at("points").get<int>();
    s.lines = j.at("lines").get<int>();
    for (const auto& p : j.at("photos"))
      s.photos.push_back(
          {p.at("index").get<int>(), p.at("pan_deg").get<double>(), p.at("time_s").get<double>(),
           p.value("planned_pan_deg", p.at("pan_deg").get<double>()), p.value("sequence", 0u)});
    return s;
  } catch (const nlohmann::json::exception& e) {
    return fail(ErrorCode::kInvalidInput, path + ": " + e.what());
  }
}

}  // namespace

std::vector<uint8_t> encode_scan_line(const ScanLine& l) {
  std::vector<uint8_t> out;
  put<uint32_t>(out, l.line);
  put<double>(out, l.frame_angle_deg);
  put<double>(out, l.timer_s);
  put<uint32_t>(out, uint32_t(l.range_m.size()));
  put<uint8_t>(out, uint8_t((l.amplitude.empty() ? 0 : 1) | (l.line_angle_deg.empty() ? 0 : 2)));
  for (float v : l.range_m) put(out, v);
  for (float v : l.amplitude) put(out, v);
  for (float v : l.line_angle_deg) put(out, v);
  return out;
}

Result<ScanLine> decode_scan_line(std::span<const uint8_t> in) {
  ScanLine l;
  uint32_t n = 0;
  uint8_t blocks = 0;
  if (!get(in, l.line) || !get(in, l.frame_angle_deg) || !get(in, l.timer_s) || !get(in, n) ||
      !get(in, blocks) || n > 100000 || (blocks & ~3))
    return fail(ErrorCode::kInvalidInput, "scan line record: bad header");
  const size_t want = size_t(n) * 4 * (1 + (blocks & 1) + (blocks >> 1 & 1));
  if (in.size() != want)
    return fail(ErrorCode::kInvalidInput, "scan line record " + std::to_string(l.line) + ": " +
                                              std::to_string(in.size()) +
                                              " bytes of points, expected " + std::to_string(want));
  auto take = [&](std::vector<float>& v) {
    v.resize(n);
    for (float& x : v) get(in, x);
  };
  take(l.range_m);
  if (blocks & 1) take(l.amplitude);
  if (blocks & 2) take(l.line_angle_deg);
  return l;
}

void fill_line_angles(std::vector<double>& az) {
  std::vector<size_t> known;
  for (size_t c = 0; c < az.size(); ++c)
    if (!std::isnan(az[c])) known.push_back(c);
  if (known.empty()) {
    std::fill(az.begin(), az.end(), 0.0);
    return;
  }
  // Unwrapped, so that a frame through +-180 degrees stays one sweep.
  for (size_t k = 1; k < known.size(); ++k)
    az[known[k]] = az[known[k - 1]] + std::remainder(az[known[k]] - az[known[k - 1]], 2 * M_PI);
  const double step = known.size() > 1 ? (az[known.back()] - az[known.front()]) /
                                             double(known.back() - known.front())
                                       : 0.0;
  size_t k = 0;
  for (size_t c = 0; c < az.size(); ++c) {
    if (!std::isnan(az[c])) continue;
    while (k + 1 < known.size() && known[k + 1] < c) ++k;
    if (c < known.front())
      az[c] = az[known.front()] - step * double(known.front() - c);
    else if (k + 1 < known.size())  // between two lines that came
      az[c] = az[known[k]] + (az[known[k + 1]] - az[known[k]]) * double(c - known[k]) /
                                 double(known[k + 1] - known[k]);
    else
      az[c] = az[known.back()] + step * double(c - known.back());
  }
}

Scan scan_from_lines(const std::map<uint32_t, ScanLine>& lines, int points, int columns) {
  Scan s = Scan::allocate(points, columns);
  // Angles for lines that never came (or not yet): in step with the others.
  std::vector<double> az(size_t(columns), NAN);
  std::vector<double> el(size_t(points), NAN);
  for (const auto& [c, l] : lines) {
    if (int(c) >= columns) continue;
    az[c] = -l.frame_angle_deg * M_PI / 180;  // clockwise frame angle -> counter-clockwise azimuth
    if (std::isnan(el[0]) && int(l.line_angle_deg.size()) == points)
      for (int r = 0; r < points; ++r) el[size_t(r)] = l.line_angle_deg[size_t(r)] * M_PI / 180;
  }
  fill_line_angles(az);
  for (int r = 0; r < points; ++r)
    if (std::isnan(el[size_t(r)])) el[size_t(r)] = 0;
  for (int c = 0; c < columns; ++c)
    for (int r = 0; r < points; ++r) {
      s.azimuth_rad(r, c) = float(az[size_t(c)]);
      s.elevation_rad(r, c) = float(el[size_t(r)]);
    }
  for (const auto& [c, l] : lines) {
    if (int(c) >= columns || int(l.range_m.size()) != points) continue;
    for (int r = 0; r < points; ++r) {
      const float range = l.range_m[size_t(r)];
      const double e = int(l.line_angle_deg.size()) == points
                           ? l.line_angle_deg[size_t(r)] * M_PI / 180
                           : el[size_t(r)];
      s.elevation_rad(r, int(c)) = float(e);
      if (!(range > 0)) continue;
      const double a = az[c];
      s.xyz_m(r, int(c)) =
          cv::Vec3f(float(range * std::cos(e) * std::cos(a)),
                    float(range * std::cos(e) * std::sin(a)), float(range * std::sin(e)));
      s.range_m(r, int(c)) = range;
      s.reflectance(r, int(c)) = l.amplitude.empty() ? 0.5f : l.amplitude[size_t(r)];
      s.valid(r, int(c)) = 1;
    }
  }
  return s;
}

Result<Session> Session::create(const std::string& root, const RigConfig& rig,
                                const RecordLogOptions& log, std::string id) {
  if (id.empty()) {
    const std::time_t t = std::time(nullptr);
    std::tm tm{};
    ::gmtime_r(&t, &tm);
    char buf[32];
    std::strftime(buf, sizeof buf, "%Y%m%dT%H%M%SZ", &tm);
    id = buf;
  }
  Session s;
  s.rig_ = rig;
  s.info_.id = id;
  s.info_.dir = root + "/" + id;
  s.info_.points = rig.scanner.rows;
  s.info_.lines = rig.scanner.columns;
  std::error_code ec;
  if (fs::exists(s.info_.dir, ec))
    return fail(ErrorCode::kIo, s.info_.dir + ": a session of that name exists");
  fs::create_directories(s.info_.dir + "/photos", ec);
  if (ec) return fail(ErrorCode::kIo, s.info_.dir + ": " + ec.message());
  if (auto r = replace_file(s.info_.dir + "/rig.toml", format_rig_config(rig)); !r)
    return std::unexpected(r.error());
  auto l = RecordLog::open(s.info_.dir + "/lines.log", log);
  if (!l) return std::unexpected(l.error());
  s.log_.emplace(std::move(*l));
  if (auto r = s.write_manifest(); !r) return std::unexpected(r.error());
  return s;
}

Result<Session> Session::open(const std::string& dir, const RecordLogOptions& log) {
  auto info = read_manifest(dir);
  if (!info) return std::unexpected(info.error());
  auto rig = load_rig_config(dir + "/rig.toml");
  if (!rig) return std::unexpected(rig.error());
  Session s;
  s.info_ = *info;
  s.rig_ = *rig;
  std::optional<Error> bad;
  auto got = read_records(dir + "/lines.log", [&](uint32_t type, std::span<const uint8_t> p) {
    if (type != kLineRecord) return;
    auto l = decode_scan_line(p);
    if (!l) {
      bad = l.error();
      return;
    }
    s.lines_[l->line] = std::move(*l);
  });
  if (!got) return std::unexpected(got.error());
  if (bad) return fail(ErrorCode::kInvalidInput, dir + "/lines.log: " + bad->message);
  if (s.info_.state == SessionState::kScanning) {
    auto l = RecordLog::open(dir + "/lines.log", log, &s.recovery_);
    if (!l) return std::unexpected(l.error());
    s.log_.emplace(std::move(*l));
  } else {
    s.recovery_ = *got;
  }
  s.info_.lines_stored = s.lines_.size();
  return s;
}

Result<void> Session::append_line(const ScanLine& line) {
  if (!log_) return fail(ErrorCode::kInvalidInput, info_.dir + ": the session is finished");
  if (int(line.range_m.size()) != info_.points || int(line.line) >= info_.lines)
    return fail(ErrorCode::kInvalidInput, info_.dir + ": line " + std::to_string(line.line) +
                                              " does not fit the session's frame");
  if (auto r = log_->append(kLineRecord, encode_scan_line(line)); !r) return r;
  lines_[line.line] = line;
  info_.lines_stored = lines_.size();
  return {};
}

std::string session_photo_path(const std::string& dir, int index) {
  char name[32];
  std::snprintf(name, sizeof name, "/photos/%02d.png", index);
  return dir + name;
}

Result<void> Session::write_photo(const std::string& dir, const SessionPhoto& p,
                                  const cv::Mat& bgr) {
  const std::string png_path = session_photo_path(dir, p.index);
  const std::string base = png_path.substr(0, png_path.size() - 4);  // without .png
  std::vector<uint8_t> png;
  if (bgr.empty() || !cv::imencode(".png", bgr, png))
    return fail(ErrorCode::kInvalidInput, base + ".png: cannot encode the photo");
  if (auto r = replace_file(base + ".png", std::string(png.begin(), png.end())); !r) return r;
  nlohmann::json meta = {{"pan_deg", p.pan_deg},
                         {"time_s", p.time_s},
                         {"planned_pan_deg", p.planned_pan_deg},
                         {"sequence", p.sequence}};
  return replace_file(base + ".json", meta.dump() + "\n");
}

Result<void> Session::record_photo(const SessionPhoto& p) {
  std::erase_if(info_.photos, [&](const SessionPhoto& q) { return q.index == p.index; });
  info_.photos.push_back(p);
  return write_manifest();
}

Result<void> Session::add_photo(const SessionPhoto& p, const cv::Mat& bgr) {
  if (auto r = write_photo(info_.dir, p, bgr); !r) return r;
  return record_photo(p);
}

Result<void> Session::sync_lines() {
  if (log_) return log_->sync();
  return {};
}

Result<void> Session::finish() {
  if (auto r = sync_lines(); !r) return r;
  const Scan scan = scan_from_lines(lines_, info_.points, info_.lines);
  if (auto r = write_ptx(info_.dir + "/scan.ptx", {scan}); !r) return r;
  info_.state = SessionState::kFinished;
  log_.reset();
  return write_manifest();
}

Result<void> Session::write_manifest() {
  nlohmann::json photos = nlohmann::json::array();
  for (const SessionPhoto& p : info_.photos)
    photos.push_back({{"index", p.index},
                      {"pan_deg", p.pan_deg},
                      {"time_s", p.time_s},
                      {"planned_pan_deg", p.planned_pan_deg},
                      {"sequence", p.sequence}});
  const nlohmann::json j = {
      {"id", info_.id},       {"state", state_name(info_.state)},   {"points", info_.points},
      {"lines", info_.lines}, {"lines_stored", info_.lines_stored}, {"photos", photos}};
  return replace_file(info_.dir + "/manifest.json", j.dump(1) + "\n");
}

std::vector<SessionInfo> list_sessions(const std::string& root,
                                       std::vector<std::string>* problems) {
  std::vector<SessionInfo> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(root, ec)) {
    if (!e.is_directory()) continue;
    auto info = read_manifest(e.path().string());
    if (!info) {
      if (problems) problems->push_back(info.error().message);
      continue;
    }
    // An interrupted session's manifest is older than its lines: count them.
    if (info->state == SessionState::kScanning) {
      uint64_t lines = 0;
      auto got = read_records(
          info->dir + "/lines.log",
          [&](uint32_t type, std::span<const uint8_t>) { lines += type == kLineRecord; });
      if (got) info->lines_stored = lines;
    }
    out.push_back(*info);
  }
  if (ec && problems) problems->push_back(root + ": " + ec.message());
  std::sort(out.begin(), out.end(),
            [](const SessionInfo& a, const SessionInfo& b) { return a.id < b.id; });
  return out;
}

}  // namespace scanrig
