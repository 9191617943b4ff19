// The daemon's incremental processing (issue 6, docs/daemon.md): scan lines
// build the scan grid as they arrive; each photo is registered as soon as
// the lines cover its predicted field of view plus a margin, on a bounded
// pool of workers; each registered photo is blended into the preview
// texture at once (SESSION/preview/, replaced atomically); when the scan and
// every photo are done, the final texture and the textured model are written
// (SESSION/result/). The acquisition thread only hands over lines and photo
// files: it never waits for a worker. Photos wait on disk, not in memory.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "config/rig_config.hpp"
#include "core/camera.hpp"
#include "core/registration.hpp"
#include "core/session_rig.hpp"
#include "core/texture.hpp"
#include "drivers/scanner.hpp"

namespace scanrig {

enum class PhotoState { kPlanned, kTaken, kRegistering, kRegistered, kFailed, kMissed };
const char* photo_state_name(PhotoState s);

struct PhotoProgress {
  int index = 0;
  double planned_pan_deg = 0;
  double pan_deg = NAN;  // at the exposure
  PhotoState state = PhotoState::kPlanned;
  std::string note;  // why it failed or was missed
  std::string path;  // the photo's file
  // The edge distances at its camera (RegistrationReport): the median, in
  // whole cells mostly, and the mean capped at 5 px, which says more.
  double median_edge_px = -1, mean_edge_px = -1, rms_px = -1;
  int inliers = 0;
  double register_s = 0;
  double preview_s = 0;           // re-projecting it and re-blending the preview
  double preview_latency_s = -1;  // from the scan covering the photo to the preview holding it
  std::optional<OpenCvCamera> camera;
  bool by_rig = false;  // the camera is the session's rig's (core/session_rig.hpp)
  int attempt = 0;      // photos taken for this index (a retake replaces the photo)
  int rig_checks = 0;   // times the session's rig checked this photo (this attempt)
};

struct ProcessorOptions {
  int workers = 1;
  // Lines beyond the predicted field of view and the registration's window
  // around it before registering: the end of the lines so far is an edge
  // the photo does not have, kept out of what the registration looks at.
  double margin_deg = 2;
  BlendMode preview_blend = BlendMode::kWeighted;
  BlendMode final_blend = BlendMode::kMultiband;
  int texture_threads = 0;
  // Once the photos registered alone found a rig (fit_session_rig), the
  // rest are placed by it; at the end every photo is, by the final rig.
  bool session_rig = true;
  // The rig an earlier session measured (tools/learned_rig.hpp): with
  // session_rig, the photos are placed by it from the first, each also
  // registered alone (in the background) for the shot it gives this
  // session's own rig, which replaces it once the shots found one.
  std::optional<SessionRig> carried_rig;
};

struct FinalOutputs {
  bool ok = false;
  std::string error;
  std::string dir, texture, borders, glb;
  int registered = 0, photos = 0;
  double covered_fraction = 0, seconds = 0;
};

class Processor {
 public:
  Processor(const RigConfig& rig, std::string session_dir, const ProcessorOptions& options);
  ~Processor();  // lets running jobs end, drops queued ones
  Processor(const Processor&) = delete;
  Processor& operator=(const Processor&) = delete;

  void plan(const std::vector<double>& pan_deg);
  void add_line(const ScanLine& line);  // in order; cheap
  void photo_taken(int index, double pan_deg, const std::string& path);
  void photo_missed(int index, const std::string& why);
  // No more lines: every taken photo can be registered now.
  void scan_complete();
  // Queues the final texture and model, once every photo is settled.
  void write_final();
  bool busy() const;  // work queued or running

  std::vector<PhotoProgress> photos() const;
  std::optional<FinalOutputs> final_outputs() const;
  // The rig that placed the final texture's photos, for the next session
  // to start from: once the final outputs are written, when it placed at
  // least half the photos, each past its check.
  std::optional<SessionRig> rig_to_carry() const;
  nlohmann::json status() const;
  // Where the preview files are: SESSION/preview/texture.png, coverage.png.
  std::string preview_dir() const { return dir_ + "/preview"; }

 private:
  using Clock = std::chrono::steady_clock;
  void dispatch_locked();
  // Where the lines must reach before a photo is registered: its view,
  // the registration's window and the margin, and, unless the session's
  // rig will place it, the reach of the registration's fallback.
  double reach_locked(const PhotoProgress& p) const;
  bool covered_locked(const PhotoProgress& p) const;
  // These two catch what the others throw. rig_only: a photo that failed,
  // placed by a newer rig if it agrees with it, else left as it was.
  void register_job(int index, int attempt, bool rig_only = false);
  // A photo placed by a rig one photo founded (SessionRig::lone_shot),
  // registered alone for the shot it gives the rig; its own state is the
  // placement's.
  void shot_job(int index, int attempt);
  void final_job();
  void register_photo_now(int index, int attempt, bool rig_only);
  // A photo's registration alone, for the session's rig: refits it. True
  // when that gave a new rig; the photos that failed before are then given
  // to it (rig-only jobs). Nothing from an attempt since retaken.
  bool learn_from(int index, int attempt, const Scan& scan, const RegistrationReport& rep);
  // Before the final texture: the photos the final rig has not placed yet.
  void place_by_final_rig(const Scan& scan);
  void write_final_now();
  Scan snapshot(bool cropped) const;
  void worker();

  RigConfig rig_;
  std::string dir_;
  ProcessorOptions o_;
  double half_fov_deg_ = 30;
  double window_deg_ = 0;    // the registration's window beyond the view
  double fallback_deg_ = 0;  // and its fallback's views beyond that
  // The frame's last line: a photo whose reach lies beyond it is covered
  // once the lines get there, before the frame is finished and stored.
  double last_line_deg_ = 360;

  mutable std::mutex m_;  // photos_, jobs_, state
  std::condition_variable cv_;
  std::vector<PhotoProgress> photos_;
  std::map<int, Clock::time_point> covered_at_;
  // Photos the rig refused: they wait for the whole reach of a
  // registration alone (until retaken). With the version of the rig that
  // refused each and what it said: the same rig is not asked again.
  struct Refusal {
    int rig_version = 0;
    std::string reason;
  };
  std::map<int, Refusal> full_reach_;
  std::deque<std::function<void()>> jobs_;
  // Photos registered alone for the shot they give the rig (shot_job):
  // taken only when no photo waits for its place in the preview.
  std::deque<std::function<void()>> background_;
  int running_ = 0;
  bool stopping_ = false, complete_ = false;
  double max_angle_deg_ = -1e9;
  std::optional<FinalOutputs> final_;

  mutable std::mutex lines_m_;
  std::map<uint32_t, ScanLine> lines_;

  // The session's rig: fitted to the photos registered alone (own_shots_,
  // trusted those that passed), refitted as more come (rig_version_ counts the fits);
  // placed_with_ holds the version that placed a photo (0: alone).
  mutable std::mutex rig_m_;
  std::map<int, HeadShot> own_shots_;
  std::map<int, RegistrationReport> own_reports_;
  std::optional<SessionRig> session_rig_;
  std::atomic<bool> rig_fitted_ = false;  // session_rig_ holds one; read under m_ without rig_m_
  int rig_version_ = 0;
  // session_rig_ is o_.carried_rig still: no shots of this session fitted one.
  bool rig_carried_ = false;
  std::optional<SessionRig> rig_to_carry_;
  int shots_generation_ = 0;  // own_shots_ changes; a fit of an older set is dropped
  std::map<int, int> placed_with_;
  std::map<int, int> offered_to_;  // the rig version a failed photo was last offered to

  std::mutex blend_m_;  // one blend at a time; the layers blended so far
  std::vector<PhotoLayer> layers_;
  std::vector<PhotoReport> reports_;

  std::vector<std::thread> workers_;
};

}  // namespace scanrig
