#include "drivers/lms_z210/codec.hpp"

#include <array>
#include <charconv>
#include <cstring>

#include "core/crc32.hpp"

namespace scanrig::lms {

namespace {

constexpr uint8_t kSync0 = 0xA5, kSync1 = 0x5A, kTypeLine = 0x4C, kVersion = 2;
constexpr uint8_t kFlagResent = 1;
constexpr size_t kMaxAscii = 256;

template <class T>
void put(std::vector<uint8_t>& out, T v) {
  for (size_t i = 0; i < sizeof(T); ++i)
    out.push_back(static_cast<uint8_t>(uint64_t(v) >> (8 * i)));
}

template <class T>
T get(const uint8_t* p) {
  uint64_t v = 0;
  for (size_t i = 0; i < sizeof(T); ++i) v |= uint64_t(p[i]) << (8 * i);
  return static_cast<T>(v);
}

// What may follow the '*' or 'm' of an ASCII unit: printable, but neither a
// unit's first byte nor lower case, so garbage in front of a unit can never
// swallow it.
bool unit_text(uint8_t c) { return c >= 0x20 && c <= 0x7E && c != '*' && !(c >= 'a' && c <= 'z'); }

bool reply_form(const std::string& t) {
  return t.size() >= 2 && t[0] >= 'A' && t[0] <= 'Z' && t[1] >= 'A' && t[1] <= 'Z' &&
         (t.size() == 2 || t[2] == '=');
}

bool message_form(const std::string& t) {
  for (const char* level : {"ERROR:", "WARN:", "INFO:"}) {
    const size_t n = std::strlen(level);
    if (t.size() > n && t.compare(0, n, level) == 0) return true;
  }
  return false;
}

}  // namespace

size_t point_bytes(uint8_t mask) {
  return 4 + (mask & kAmplitude ? 2 : 0) + (mask & kLineAngle ? 4 : 0) + (mask & kQuality ? 1 : 0);
}

Result<std::vector<uint8_t>> encode_line(const LineRecord& r) {
  const size_t n = r.range_mm.size();
  if (n == 0 || n > kMaxPoints)
    return fail(ErrorCode::kInvalidInput,
                "line " + std::to_string(r.line) + ": " + std::to_string(n) +
                    " points (the record carries 1 to " + std::to_string(kMaxPoints) + ")");
  const size_t line_points = r.line_points ? r.line_points : n;
  if (line_points > kMaxPoints || r.first_point + n > line_points)
    return fail(ErrorCode::kInvalidInput,
                "line " + std::to_string(r.line) + ": points " + std::to_string(r.first_point) +
                    "+" + std::to_string(n) + " beyond the line's " + std::to_string(line_points));
  if (!(r.mask & kRange) || (r.mask & ~0x0F))
    return fail(ErrorCode::kInvalidInput, "line " + std::to_string(r.line) + ": bad block mask");
  if ((r.mask & kAmplitude && r.amplitude.size() != n) ||
      (r.mask & kLineAngle && r.line_angle_ugon4.size() != n) ||
      (r.mask & kQuality && r.quality.size() != n))
    return fail(ErrorCode::kInvalidInput,
                "line " + std::to_string(r.line) + ": a block of the mask has the wrong length");
  std::vector<uint8_t> out;
  out.reserve(kHeaderBytes + n * point_bytes(r.mask) + kCrcBytes);
  out.push_back(kSync0);
  out.push_back(kSync1);
  out.push_back(kTypeLine);
  out.push_back(kVersion);
  put<uint32_t>(out, r.line);
  put<int32_t>(out, r.frame_angle_ugon4);
  put<uint32_t>(out, r.timer_10us);
  put<uint16_t>(out, r.first_point);
  put<uint16_t>(out, static_cast<uint16_t>(n));
  put<uint16_t>(out, static_cast<uint16_t>(line_points));
  out.push_back(r.mask);
  out.push_back(r.resent ? kFlagResent : 0);
  for (size_t i = 0; i < n; ++i) {
    put<uint32_t>(out, r.range_mm[i]);
    if (r.mask & kAmplitude) put<uint16_t>(out, r.amplitude[i]);
    if (r.mask & kLineAngle) put<int32_t>(out, r.line_angle_ugon4[i]);
    if (r.mask & kQuality) out.push_back(r.quality[i]);
  }
  put<uint32_t>(out, crc32(std::span(out).subspan(2)));
  return out;
}

std::string encode_reply(const Reply& r) {
  return "*" + r.command + (r.value.empty() ? "" : "=" + r.value) + "\r\n";
}

std::string encode_message(const Message& m) { return "m" + m.text + "\r\n"; }

std::string encode_command(const Command& c) {
  std::string s = c.name;
  for (size_t i = 0; i < c.args.size(); ++i) s += (i ? "," : "") + std::to_string(c.args[i]);
  return s + "\r";
}

Result<Command> parse_command(std::string_view line) {
  if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  if (line.size() > 64) return fail(ErrorCode::kInvalidInput, "command longer than 64 bytes");
  if (line.size() < 2 || line[0] < 'A' || line[0] > 'Z' || line[1] < 'A' || line[1] > 'Z')
    return fail(ErrorCode::kInvalidInput,
                "'" + std::string(line) + "': a command starts with two upper-case letters");
  Command c;
  c.name = std::string(line.substr(0, 2));
  std::string_view rest = line.substr(2);
  while (!rest.empty()) {
    int64_t v = 0;
    const auto [p, ec] = std::from_chars(rest.data(), rest.data() + rest.size(), v);
    if (ec != std::errc())
      return fail(ErrorCode::kInvalidInput,
                  "'" + std::string(line) + "': arguments are comma-separated integers");
    c.args.push_back(v);
    rest.remove_prefix(static_cast<size_t>(p - rest.data()));
    if (rest.empty()) break;
    if (rest[0] != ',' || rest.size() == 1)
      return fail(ErrorCode::kInvalidInput,
                  "'" + std::string(line) + "': arguments are comma-separated integers");
    rest.remove_prefix(1);
  }
  return c;
}

void Decoder::feed(std::span<const uint8_t> bytes) {
  // Drop what has been consumed before growing.
  if (pos_ > 0 && pos_ >= buf_.size() / 2) {
    buf_.erase(buf_.begin(), buf_.begin() + static_cast<std::ptrdiff_t>(pos_));
    pos_ = 0;
  }
  buf_.insert(buf_.end(), bytes.begin(), bytes.end());
  stats_.bytes += bytes.size();
}

void Decoder::skip(size_t n) {
  pos_ += n;
  stats_.skipped_bytes += n;
}

std::optional<Unit> Decoder::next() {
  while (pos_ < buf_.size()) {
    const uint8_t* p = buf_.data() + pos_;
    const size_t avail = buf_.size() - pos_;
    if (p[0] == kSync0) {
      if (avail < 2) return std::nullopt;
      if (p[1] != kSync1) {
        skip(1);
        continue;
      }
      if (avail < kHeaderBytes) return std::nullopt;
      const uint16_t first = get<uint16_t>(p + 16);
      const uint16_t n = get<uint16_t>(p + 18);
      const uint16_t line_points = get<uint16_t>(p + 20);
      const uint8_t mask = p[22], flags = p[23];
      if (p[2] != kTypeLine || p[3] != kVersion || n == 0 || line_points > kMaxPoints ||
          size_t(first) + n > line_points || !(mask & kRange) || (mask & ~0x0F) ||
          (flags & ~kFlagResent)) {
        skip(1);
        continue;
      }
      const size_t S = point_bytes(mask);
      const size_t total = kHeaderBytes + n * S + kCrcBytes;
      if (avail < total) return std::nullopt;
      const uint32_t want = get<uint32_t>(p + total - kCrcBytes);
      if (crc32(std::span(p + 2, total - kCrcBytes - 2)) != want) {
        ++stats_.corrupted_records;
        skip(1);
        continue;
      }
      LineRecord r;
      r.line = get<uint32_t>(p + 4);
      r.frame_angle_ugon4 = get<int32_t>(p + 8);
      r.timer_10us = get<uint32_t>(p + 12);
      r.first_point = first;
      r.line_points = line_points;
      r.resent = flags & kFlagResent;
      r.mask = mask;
      r.range_mm.resize(n);
      if (mask & kAmplitude) r.amplitude.resize(n);
      if (mask & kLineAngle) r.line_angle_ugon4.resize(n);
      if (mask & kQuality) r.quality.resize(n);
      const uint8_t* q = p + kHeaderBytes;
      for (size_t i = 0; i < n; ++i) {
        r.range_mm[i] = get<uint32_t>(q);
        q += 4;
        if (mask & kAmplitude) {
          r.amplitude[i] = get<uint16_t>(q);
          q += 2;
        }
        if (mask & kLineAngle) {
          r.line_angle_ugon4[i] = get<int32_t>(q);
          q += 4;
        }
        if (mask & kQuality) r.quality[i] = *q++;
      }
      pos_ += total;
      ++stats_.records;
      return r;
    }
    if (p[0] == '*' || p[0] == 'm') {
      size_t end = 1;
      bool bad = false;
      while (end < avail && end < kMaxAscii) {
        if (p[end] == '\r') break;
        if (!unit_text(p[end])) {
          bad = true;
          break;
        }
        ++end;
      }
      if (bad || end >= kMaxAscii) {
        skip(1);
        continue;
      }
      if (end + 1 >= avail) return std::nullopt;  // wait for <CR><LF>
      if (p[end + 1] != '\n') {
        skip(1);
        continue;
      }
      const std::string text(reinterpret_cast<const char*>(p + 1), end - 1);
      // ASCII units carry no checksum: only the protocol's own forms count.
      if (!(p[0] == 'm' ? message_form(text) : reply_form(text))) {
        skip(1);
        continue;
      }
      pos_ += end + 2;
      if (p[0] == 'm') {
        ++stats_.messages;
        return Message{text};
      }
      ++stats_.replies;
      const auto eq = text.find('=');
      return Reply{text.substr(0, eq), eq == std::string::npos ? "" : text.substr(eq + 1)};
    }
    skip(1);
  }
  return std::nullopt;
}

}  // namespace scanrig::lms
