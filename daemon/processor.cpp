#include "daemon/processor.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>

#include "core/photo.hpp"
#include "daemon/session.hpp"
#include "tools/learned_rig.hpp"
#include "tools/register.hpp"
#include "tools/texture.hpp"

namespace scanrig {

namespace fs = std::filesystem;

const char* photo_state_name(PhotoState s) {
  switch (s) {
    case PhotoState::kPlanned:
      return "planned";
    case PhotoState::kTaken:
      return "taken";
    case PhotoState::kRegistering:
      return "registering";
    case PhotoState::kRegistered:
      return "registered";
    case PhotoState::kFailed:
      return "failed";
    case PhotoState::kMissed:
      return "missed";
  }
  return "?";
}

namespace {

std::string photo_name(int index) {
  char name[16];
  std::snprintf(name, sizeof name, "%02d", index);
  return name;
}

Result<void> replace_png(const std::string& path, const cv::Mat& img) {
  std::vector<uint8_t> png;
  if (img.empty() || !cv::imencode(".png", img, png, {cv::IMWRITE_PNG_COMPRESSION, 1}))
    return fail(ErrorCode::kIo, path + ": cannot encode");
  return replace_file(path, std::string(png.begin(), png.end()));
}

// Columns re-projected beside those a photo sees: the outline discs and
// shadow beams of cells at its border, and the layer's own one-cell rim.
constexpr int kPreviewMarginColumns = 8;

// What the registration of a photo at that pan angle is given: the rig.
RegisterInputs inputs_at(const RigConfig& rig, double pan_deg) {
  RegisterInputs in;
  in.rig = rig;
  in.pan_deg = pan_deg;
  return in;
}

double since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace

Processor::Processor(const RigConfig& rig, std::string session_dir, const ProcessorOptions& o)
    : rig_(rig), dir_(std::move(session_dir)), o_(o) {
  // The half field of view across the scan lines: the photo's horizontal
  // extent as the mount turns it, plus its yaw.
  const double r = rig.mount.roll_deg * M_PI / 180;
  const double across =
      std::abs(std::cos(r)) * rig.camera.width + std::abs(std::sin(r)) * rig.camera.height;
  const double half_view_deg = std::atan(across / 2 / rig.camera.focal_px) * 180 / M_PI;
  half_fov_deg_ = half_view_deg + std::abs(rig.mount.yaw_deg);
  // The registration works on the columns of the view widened on each side
  // (RegistrationOptions::window_margin), and when that fails the gate, on
  // those of views up to pan_fallback_window_deg further on
  // (register_photo_at_pan): those must all be there. The session rig's
  // check of a photo at its camera needs the first only.
  const RegistrationOptions ro;
  window_deg_ = 2 * half_view_deg * std::max(0.0, ro.window_margin);
  fallback_deg_ = ro.pan_fallback_candidates > 0 ? ro.pan_fallback_window_deg : 0;
  const ScannerConfig& sc = rig.scanner;
  last_line_deg_ =
      sc.azimuth_start_deg + sc.azimuth_span_deg * (sc.columns - 1.0) / std::max(1, sc.columns);
  if (o_.session_rig && o_.carried_rig) {
    session_rig_ = o_.carried_rig;
    session_rig_->lone_shot = false;
    session_rig_->members.clear();
    session_rig_->residual_px.clear();
    session_rig_->edge_photos = 0;
    rig_fitted_ = true;
    rig_carried_ = true;
    rig_version_ = 1;
  }
  std::error_code ec;
  fs::create_directories(preview_dir(), ec);
  for (int i = 0; i < std::max(1, o_.workers); ++i) workers_.emplace_back([this] { worker(); });
}

Processor::~Processor() {
  {
    std::lock_guard lock(m_);
    stopping_ = true;
    jobs_.clear();
    background_.clear();
  }
  cv_.notify_all();
  for (auto& t : workers_) t.join();
}

void Processor::plan(const std::vector<double>& pan_deg) {
  std::lock_guard lock(m_);
  photos_.clear();
  for (size_t i = 0; i < pan_deg.size(); ++i) {
    PhotoProgress p;
    p.index = int(i);
    p.planned_pan_deg = pan_deg[i];
    photos_.push_back(p);
  }
}

void Processor::add_line(const ScanLine& line) {
  {
    std::lock_guard lock(lines_m_);
    lines_[line.line] = line;
  }
  std::lock_guard lock(m_);
  max_angle_deg_ =
      std::max(max_angle_deg_, frame_angle_in_sweep(rig_.scanner, line.frame_angle_deg));
  dispatch_locked();
}

void Processor::photo_taken(int index, double pan_deg, const std::string& path) {
  std::lock_guard lock(m_);
  if (index < 0 || index >= int(photos_.size())) return;
  PhotoProgress& p = photos_[size_t(index)];
  p.state = PhotoState::kTaken;
  p.pan_deg = pan_deg;
  p.path = path;
  p.note.clear();
  ++p.attempt;
  p.rig_checks = 0;
  covered_at_.erase(index);
  full_reach_.erase(index);
  dispatch_locked();
}

void Processor::photo_missed(int index, const std::string& why) {
  std::lock_guard lock(m_);
  if (index < 0 || index >= int(photos_.size())) return;
  photos_[size_t(index)].state = PhotoState::kMissed;
  photos_[size_t(index)].note = why;
}

void Processor::scan_complete() {
  std::lock_guard lock(m_);
  complete_ = true;
  dispatch_locked();
}

double Processor::reach_locked(const PhotoProgress& p) const {
  const bool by_rig = rig_fitted_ && !full_reach_.contains(p.index);
  const double beyond = window_deg_ + (by_rig ? 0 : fallback_deg_) + o_.margin_deg;
  return std::min(p.pan_deg + half_fov_deg_ + beyond, last_line_deg_);
}

bool Processor::covered_locked(const PhotoProgress& p) const {
  return complete_ || max_angle_deg_ >= reach_locked(p);
}

void Processor::dispatch_locked() {
  for (PhotoProgress& p : photos_) {
    if (p.state != PhotoState::kTaken || !covered_locked(p)) continue;
    p.state = PhotoState::kRegistering;
    covered_at_[p.index] = Clock::now();
    jobs_.push_back([this, i = p.index, a = p.attempt] { register_job(i, a); });
  }
  cv_.notify_all();
}

void Processor::write_final() {
  std::lock_guard lock(m_);
  jobs_.push_back([this] { final_job(); });
  cv_.notify_all();
}

bool Processor::busy() const {
  std::lock_guard lock(m_);
  return running_ > 0 || !jobs_.empty() || !background_.empty();
}

void Processor::worker() {
  for (;;) {
    std::function<void()> job;
    {
      std::unique_lock lock(m_);
      cv_.wait(lock, [&] { return stopping_ || !jobs_.empty() || !background_.empty(); });
      if (stopping_) return;
      auto& from = jobs_.empty() ? background_ : jobs_;
      job = std::move(from.front());
      from.pop_front();
      ++running_;
    }
    job();
    std::lock_guard lock(m_);
    --running_;
  }
}

Scan Processor::snapshot(bool cropped) const {
  std::lock_guard lock(lines_m_);
  // Cropped: the lines so far only, a narrower panorama rather than one
  // with an empty rest. The registration's edge thresholds come from the
  // whole reflectance image, and an empty part lowers them: more weak
  // edges, a worse edge agreement, photos refused (rig_bench: 1 of 12
  // registered uncropped; see the issue notes for cropped).
  const int columns = cropped && !lines_.empty()
                          ? std::min(rig_.scanner.columns, int(lines_.rbegin()->first) + 1)
                          : rig_.scanner.columns;
  return scan_from_lines(lines_, rig_.scanner.rows, columns);
}

void Processor::register_job(int index, int attempt, bool rig_only) {
  // A worker must not take the daemon down: whatever the engine throws
  // (OpenCV on a photo it cannot handle) fails this photo only.
  try {
    register_photo_now(index, attempt, rig_only);
  } catch (const std::exception& e) {
    std::lock_guard lock(m_);
    if (photos_[size_t(index)].attempt != attempt) return;
    if (rig_only) return;  // its failure stands
    photos_[size_t(index)].state = PhotoState::kFailed;
    photos_[size_t(index)].note = std::string("registration stopped: ") + e.what();
  }
}

void Processor::shot_job(int index, int attempt) {
  try {
    std::string path;
    double pan = NAN;
    {
      std::lock_guard lock(m_);
      if (photos_[size_t(index)].attempt != attempt) return;
      path = photos_[size_t(index)].path;
      pan = photos_[size_t(index)].pan_deg;
    }
    auto photo = read_photo(path);
    if (!photo) return;
    const Scan lines_so_far = snapshot(true);
    const RegisterInputs in = inputs_at(rig_, pan);
    if (auto r = register_with_rig(lines_so_far, *photo, in))
      learn_from(index, attempt, lines_so_far, *r);
  } catch (const std::exception&) {  // no shot from it; its placement stands
  }
}

void Processor::final_job() {
  try {
    write_final_now();
  } catch (const std::exception& e) {
    FinalOutputs out;
    out.error = std::string("the texture stopped: ") + e.what();
    std::lock_guard lock(m_);
    final_ = out;
  }
}

void Processor::register_photo_now(int index, int attempt, bool rig_only) {
  const auto t0 = Clock::now();
  PhotoProgress p;
  Clock::time_point covered;
  {
    std::lock_guard lock(m_);
    p = photos_[size_t(index)];
    covered = covered_at_[index];
  }
  const std::string name = photo_name(index);
  const std::string out_dir = dir_ + "/registration/" + name;
  const Scan lines_so_far = snapshot(true);
  auto photo = read_photo(p.path);
  const RegisterInputs in = inputs_at(rig_, p.pan_deg);
  std::optional<RegistrationReport> rep;
  std::string problem;
  int version = 0;  // of the rig that placed it; 0: registered alone
  if (!photo) {
    problem = photo.error().message;
  } else {
    // With a rig, the photo is placed by it (a check of its edges, a
    // fraction of a registration's time); alone only if it disagrees.
    std::optional<SessionRig> rig_now;
    bool carried = false;
    if (o_.session_rig) {
      std::lock_guard lock(rig_m_);
      rig_now = session_rig_;
      version = rig_version_;
      carried = rig_carried_;
    }
    std::string rig_said;
    if (rig_now) {
      // Requeued after this rig refused it: its answer stands.
      std::lock_guard lock(m_);
      if (const auto it = full_reach_.find(index); it != full_reach_.end() &&
                                                   photos_[size_t(index)].attempt == attempt &&
                                                   it->second.rig_version == version) {
        rig_said = it->second.reason;
        rig_now.reset();
      }
    }
    if (rig_now) {
      RegistrationReport r = place_by_session_alone(lines_so_far, *photo, in, *rig_now);
      {
        std::lock_guard lock(m_);
        if (photos_[size_t(index)].attempt == attempt) ++photos_[size_t(index)].rig_checks;
      }
      if (r.success) {
        rep = std::move(r);
        // A rig one photo founded (SessionRigOptions::lone_trusted_shot),
        // or one carried from an earlier session, needs the shots of the
        // photos it places: each is registered alone as well, after its
        // placement is in the preview.
        if ((rig_now->lone_shot || carried) && !rig_only) {
          std::lock_guard lock(m_);
          background_.push_back([this, index, attempt] { shot_job(index, attempt); });
          cv_.notify_all();
        }
      } else {
        rig_said = r.reason;
        spdlog::info("photo {}: the {} rig (v{}) disagrees, registering it alone: {}", name,
                     carried ? "carried" : "session's", version, r.reason);
      }
    }
    if (!rep && rig_only) return;  // no rig, or one it disagrees with: its failure stands
    if (!rep && rig_now) {
      // Dispatched for the rig's check, it is registered alone: once the
      // lines cover that registration's whole reach (at once if they do).
      std::lock_guard lock(m_);
      if (photos_[size_t(index)].attempt == attempt &&
          full_reach_.try_emplace(index, Refusal{version, rig_said}).second) {
        photos_[size_t(index)].state = PhotoState::kTaken;
        dispatch_locked();
        return;
      }
    }
    if (!rep) {
      version = 0;
      auto r = register_with_rig(lines_so_far, *photo, in);
      if (r) {
        rep = std::move(*r);
        if (!rig_said.empty() && !rep->success) rep->reason += "; " + rig_said;
        if (learn_from(index, attempt, lines_so_far, *rep) && !rep->success) {
          // The rig this photo has just completed places it at once.
          {
            std::lock_guard lock(rig_m_);
            rig_now = session_rig_;
            version = rig_version_;
          }
          if (rig_now) place_by_session(lines_so_far, *photo, in, *rig_now, *rep);
          if (!rep->session.used) version = 0;
        }
      } else {
        problem = r.error().message;
      }
    }
    // camera.yml and report.json now; the pictures once the photo is in
    // the preview (they are most of the writing's time).
    if (rep)
      if (auto w = write_registration(lines_so_far, *photo, in, *rep, out_dir, false); !w)
        problem = w.error().message;
  }
  const double register_s = since(t0);
  const bool ok = rep && rep->success && rep->exported;
  const auto t1 = Clock::now();
  if (ok) {
    // Into the preview at once: this photo's layer, then every layer
    // blended on the whole frame's grid. The layer is re-projected on the
    // columns the photo sees only: the per-scan work of a builder (meshes,
    // filled gaps, outlines) over the whole frame was most of the preview's
    // time, and nothing outside those columns can hide a cell the photo sees.
    std::lock_guard blend(blend_m_);
    TextureOptions topt;
    topt.blend = o_.preview_blend;
    topt.threads = o_.texture_threads;
    const OpenCvCamera& camera = rep->exported->camera;
    const cv::Range seen = columns_in_view(lines_so_far, camera, kPreviewMarginColumns);
    if (seen.size() == 0) {
      problem = "its camera sees none of the lines so far";
    } else {
      const Scan part = lines_so_far.columns(seen.start, seen.size());
      TextureBuilder builder(part, topt);
      if (auto a = builder.add_photo(name, photo->bgr, camera); !a) {
        problem = a.error().message;
      } else if (builder.layers().empty()) {
        problem = builder.reports().back().note;  // add_photo reports every photo it takes
      } else {
        PhotoLayer layer = builder.layers().back();
        layer.box.x += seen.start * builder.grid().zoom;
        // A retaken photo replaces its earlier layer.
        const auto same = [&](const auto& x) { return x.name == name; };
        std::erase_if(layers_, same);
        std::erase_if(reports_, same);
        layers_.push_back(std::move(layer));
        reports_.push_back(builder.reports().back());
        const TextureGrid whole = make_texture_grid(snapshot(false), topt.zoom, topt.surface);
        const TextureResult preview = compose_texture(whole, layers_, reports_, topt);
        replace_png(preview_dir() + "/texture.png", draw_photo_borders(preview));
        replace_png(preview_dir() + "/coverage.png", draw_coverage(preview));
      }
    }
  }
  const double preview_s = ok ? since(t1) : 0;
  const auto blended = Clock::now();
  if (rep && photo) write_registration_pictures(lines_so_far, *photo, in, *rep, out_dir);
  std::string said;  // logged once the locks are let go: a slow journal must not hold the lines
  {
    std::lock_guard lock(m_);
    PhotoProgress& q = photos_[size_t(index)];
    if (q.attempt != attempt) return;  // retaken meanwhile: that photo's job counts
    q.register_s = register_s;
    q.preview_s = preview_s;
    if (rep) {
      q.inliers = rep->inliers;
      q.median_edge_px = rep->median_edge_after_px;
      q.mean_edge_px = rep->mean_edge_after_px;
      q.rms_px = rep->rms_px;
    }
    if (ok && problem.empty()) {
      q.state = PhotoState::kRegistered;
      q.camera = rep->exported->camera;
      q.by_rig = rep->session.used;
      q.preview_latency_s = std::chrono::duration<double>(blended - covered).count();
      said = fmt::format(
          "registered {}, mean edge distance {:.2f} px, {} inliers; in the preview {:.2f} s after "
          "its lines",
          rep->session.used ? "by the session rig v" + std::to_string(version) : "alone",
          q.mean_edge_px, q.inliers, q.preview_latency_s);
      std::lock_guard rig_lock(rig_m_);
      placed_with_[index] = rep->session.used ? version : 0;
    } else {
      q.state = PhotoState::kFailed;
      q.note = !problem.empty() ? problem : rep ? rep->reason : "registration failed";
      said = "not registered: " + q.note;
    }
  }
  spdlog::info("photo {}: {}", name, said);
}

bool Processor::learn_from(int index, int attempt, const Scan& scan,
                           const RegistrationReport& rep) {
  if (!o_.session_rig) return false;
  double pan = NAN;
  {
    std::lock_guard plock(m_);  // before rig_m_: the order the others take them in
    // A photo retaken while this one registered (a slow camera's first
    // take, far from its planned angle): this is no shot of the retake's
    // pan angle, and the retake's own job will give one.
    if (photos_[size_t(index)].attempt != attempt) return false;
    pan = photos_[size_t(index)].pan_deg;
  }
  // The work outside the locks: m_ is taken by the acquisition thread for
  // every line, and the end of a registration holds it while taking rig_m_.
  std::optional<HeadShot> shot;
  if (rep.camera && std::isfinite(pan))  // trusted when it passed the gate
    shot = HeadShot{pan, *rep.camera, points_in_view(scan, *rep.camera), rep.success};
  RegistrationReport kept = rep;
  kept.matches.clear();  // the pictures are written; the final pass needs the figures
  kept.inlier_mask.clear();
  std::vector<HeadShot> shots;
  int generation = 0;
  {
    std::lock_guard lock(rig_m_);
    own_reports_[index] = std::move(kept);
    const bool had = own_shots_.erase(index) > 0;  // a retake replaces its photo
    if (!shot && !had) return false;               // nothing changed
    if (shot) own_shots_[index] = *shot;
    for (const auto& [i, s] : own_shots_) shots.push_back(s);
    generation = ++shots_generation_;
  }
  auto fitted = fit_session_rig(shots);
  int version = 0;
  bool was_carried = false;
  std::optional<size_t> members;  // of the new rig, if there is one
  {
    std::lock_guard lock(rig_m_);
    if (generation != shots_generation_) return false;  // a later photo's fit has more to go on
    // (A camera remounted since: the carried rig's checks refuse the
    // photos, which then register alone and agree on the session's own.)
    if (fitted && rig_carried_ && !replaces_measured_rig(*fitted)) fitted.reset();
    if (!fitted && (!session_rig_ || rig_carried_)) return false;  // a carried rig stands till then
    was_carried = rig_carried_;
    rig_carried_ = false;
    session_rig_ = std::move(fitted);
    rig_fitted_ = session_rig_.has_value();
    version = ++rig_version_;
    if (session_rig_) members = session_rig_->members.size();
  }
  // (Outside rig_m_, as above.)
  if (!members) {
    spdlog::info("session rig: the shots no longer agree on one; photos register alone");
    return false;
  }
  spdlog::info("session rig v{}: fitted to {} of {} photos' shots{}", version, *members,
               shots.size(),
               was_carried ? ", in place of the rig carried from an earlier session" : "");
  // The photos that failed before this rig: offered to it (a check of
  // their edges at its camera), each once per rig.
  std::lock_guard lock(m_);
  std::lock_guard rig_lock(rig_m_);
  for (const PhotoProgress& p : photos_) {
    if (p.index == index || p.state != PhotoState::kFailed || p.path.empty() ||
        !std::isfinite(p.pan_deg) || offered_to_[p.index] == version)
      continue;
    offered_to_[p.index] = version;
    jobs_.push_back([this, i = p.index, a = p.attempt] { register_job(i, a, true); });
  }
  cv_.notify_all();
  return true;
}

void Processor::place_by_final_rig(const Scan& scan) {
  std::optional<SessionRig> rig;
  std::map<int, RegistrationReport> own;
  {
    std::lock_guard lock(rig_m_);
    if (!session_rig_) return;
    rig = session_rig_;
    own = own_reports_;
  }
  // The settled photos with a pan angle, read once for both steps below.
  struct Settled {
    PhotoProgress progress;
    Photo photo;
  };
  std::vector<Settled> settled;
  {
    std::vector<PhotoProgress> photos;
    {
      std::lock_guard lock(m_);
      photos = photos_;
    }
    for (const PhotoProgress& p : photos) {
      const bool done = p.state == PhotoState::kRegistered || p.state == PhotoState::kFailed;
      if (!done || p.path.empty() || !std::isfinite(p.pan_deg)) continue;
      if (auto photo = read_photo(p.path)) settled.push_back({p, std::move(*photo)});
    }
  }
  // The rig refined on every photo's edges at once, on the whole scan
  // (core/session_rig.hpp): each photo is then placed by it.
  {
    std::vector<RigPhoto> rig_photos;
    for (const Settled& s : settled) rig_photos.push_back({s.progress.pan_deg, &s.photo.bgr});
    rig = refine_rig_on_edges(scan, rig_photos, *rig);
  }
  int version = 0;
  std::map<int, int> placed;
  {
    std::lock_guard lock(rig_m_);
    if (rig->edge_photos > 0) {
      session_rig_ = rig;
      rig_fitted_ = true;
      ++rig_version_;
    }
    version = rig_version_;
    placed = placed_with_;
  }
  for (const Settled& s : settled) {
    const PhotoProgress& p = s.progress;
    if (p.by_rig && placed[p.index] == version) continue;  // this rig placed it already
    const Photo* photo = &s.photo;
    const RegisterInputs in = inputs_at(rig_, p.pan_deg);
    RegistrationReport rep;
    if (const auto it = own.find(p.index); it != own.end()) {
      rep = it->second;
      place_by_session(scan, *photo, in, *rig, rep);
    } else {
      rep = place_by_session_alone(scan, *photo, in, *rig);
    }
    if (!rep.session.used || !rep.exported) continue;  // what it had stands
    if (!write_registration(scan, *photo, in, rep, dir_ + "/registration/" + photo_name(p.index)))
      continue;
    std::lock_guard lock(m_);
    PhotoProgress& q = photos_[size_t(p.index)];
    if (q.attempt != p.attempt) continue;
    q.state = PhotoState::kRegistered;
    q.note.clear();
    q.camera = rep.exported->camera;
    q.by_rig = true;
    q.median_edge_px = rep.median_edge_after_px;
    q.mean_edge_px = rep.mean_edge_after_px;
    std::lock_guard rig_lock(rig_m_);
    placed_with_[p.index] = version;
  }
  // Carried to the next session when it placed half the photos or more:
  // their edges at its cameras are its evidence.
  std::lock_guard lock(m_);
  std::lock_guard rig_lock(rig_m_);
  int by_rig = 0;
  for (const Settled& s : settled) {
    const PhotoProgress& q = photos_[size_t(s.progress.index)];
    by_rig += q.state == PhotoState::kRegistered && q.by_rig && placed_with_[q.index] == version;
  }
  if (!settled.empty() && 2 * by_rig >= int(settled.size())) rig_to_carry_ = rig;
}

std::optional<SessionRig> Processor::rig_to_carry() const {
  std::lock_guard lock(rig_m_);
  return rig_to_carry_;
}

void Processor::write_final_now() {
  const auto t0 = Clock::now();
  FinalOutputs out;
  out.dir = dir_ + "/result";
  std::vector<PhotoProgress> photos;
  {
    std::lock_guard lock(m_);
    photos = photos_;
  }
  const Scan scan = snapshot(false);
  place_by_final_rig(scan);
  {
    std::lock_guard lock(m_);
    photos = photos_;
  }
  TextureOptions topt;
  topt.blend = o_.final_blend;
  topt.threads = o_.texture_threads;
  TextureBuilder builder(scan, topt);
  for (const PhotoProgress& p : photos) {
    const std::string name = photo_name(p.index);
    ++out.photos;
    if (p.state != PhotoState::kRegistered || !p.camera) {
      builder.skip(name,
                   std::string(photo_state_name(p.state)) + (p.note.empty() ? "" : ": " + p.note));
      continue;
    }
    auto photo = read_photo(p.path);
    if (!photo) {
      builder.skip(name, photo.error().message);
      continue;
    }
    if (auto r = builder.add_photo(name, photo->bgr, *p.camera); !r)
      builder.skip(name, r.error().message);
    else
      ++out.registered;
  }
  const TextureResult result = builder.finish();
  auto w = write_texture_outputs(scan, builder, result, topt, out.dir);
  if (w) {
    out.ok = true;
    out.covered_fraction = w->covered_fraction;
    out.texture = out.dir + "/texture.png";
    out.borders = out.dir + "/texture_borders.png";
    out.glb = out.dir + "/model.glb";
    replace_png(preview_dir() + "/texture.png", draw_photo_borders(result));
    replace_png(preview_dir() + "/coverage.png", draw_coverage(result));
  } else {
    out.error = w.error().message;
  }
  out.seconds = since(t0);
  std::lock_guard lock(m_);
  final_ = out;
}

std::vector<PhotoProgress> Processor::photos() const {
  std::lock_guard lock(m_);
  return photos_;
}

std::optional<FinalOutputs> Processor::final_outputs() const {
  std::lock_guard lock(m_);
  return final_;
}

nlohmann::json Processor::status() const {
  std::lock_guard lock(m_);
  nlohmann::json photos = nlohmann::json::array();
  for (const PhotoProgress& p : photos_) {
    nlohmann::json j = {{"index", p.index},
                        {"planned_pan_deg", p.planned_pan_deg},
                        {"state", photo_state_name(p.state)}};
    if (std::isfinite(p.pan_deg)) j["pan_deg"] = p.pan_deg;
    if (!p.note.empty()) j["note"] = p.note;
    if (p.state == PhotoState::kRegistered || p.state == PhotoState::kFailed) {
      j["median_edge_px"] = p.median_edge_px;
      j["mean_edge_px"] = p.mean_edge_px;
      j["inliers"] = p.inliers;
      j["rms_px"] = p.rms_px;
      j["register_s"] = p.register_s;
      j["rig_checks"] = p.rig_checks;
      if (p.preview_latency_s >= 0) {
        j["preview_latency_s"] = p.preview_latency_s;
        j["preview_s"] = p.preview_s;
      }
      j["registration"] = dir_ + "/registration/" + photo_name(p.index);
      if (p.state == PhotoState::kRegistered)
        j["placed_by"] = p.by_rig ? "session rig" : "registration";
    }
    photos.push_back(j);
  }
  nlohmann::json j = {{"photos", photos}, {"preview", preview_dir() + "/texture.png"}};
  {
    std::lock_guard rig_lock(rig_m_);  // after m_, as everywhere
    nlohmann::json rig = {{"shots", own_shots_.size()},
                          {"fitted", session_rig_ && !rig_carried_},
                          {"carried", rig_carried_}};
    if (session_rig_) {
      rig["fitted_to"] = session_rig_->members.size();
      rig["founded_by_one_photo"] = session_rig_->lone_shot;
      rig["refined_on_edges"] = session_rig_->edge_photos;
    }
    j["session_rig"] = rig;
  }
  if (final_) {
    j["result"] = {{"ok", final_->ok},           {"dir", final_->dir},
                   {"texture", final_->texture}, {"borders", final_->borders},
                   {"glb", final_->glb},         {"registered", final_->registered},
                   {"photos", final_->photos},   {"covered_fraction", final_->covered_fraction},
                   {"seconds", final_->seconds}};
    if (!final_->error.empty()) j["result"]["error"] = final_->error;
  }
  return j;
}

}  // namespace scanrig
