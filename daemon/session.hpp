// A session on disk: one directory per scan under the storage path.
//
//   SESSION/manifest.json   state, frame, photos; replaced by atomic rename
//   SESSION/rig.toml        the rig the session was taken with
//   SESSION/lines.log       scan lines as they arrive (record_log.hpp)
//   SESSION/photos/NN.png   each photo, with NN.json (pan_deg, time_s)
//   SESSION/scan.ptx        written when the session is finished
//
// A finished session is a station dataset (docs/architecture.md): `scanrig
// process SESSION` reprocesses it. An interrupted one is found by
// list_sessions and reopened with every intact line.
#pragma once

#include <map>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "config/rig_config.hpp"
#include "core/atomic_file.hpp"
#include "core/error.hpp"
#include "core/scan.hpp"
#include "daemon/record_log.hpp"
#include "drivers/scanner.hpp"

namespace scanrig {

enum class SessionState { kScanning, kFinished };

struct SessionPhoto {
  int index = 0;                   // in the plan
  double pan_deg = 0, time_s = 0;  // the head's angle and the scan's time at the exposure
  double planned_pan_deg = 0;
  uint32_t sequence = 0;  // the camera's frame number
};

struct SessionInfo {
  std::string id, dir;
  SessionState state = SessionState::kScanning;
  int points = 0, lines = 0;  // the frame
  uint64_t lines_stored = 0;  // intact lines in lines.log
  std::vector<SessionPhoto> photos;
};

// Where a session keeps photo `index`: DIR/photos/NN.png (NN.json beside it).
std::string session_photo_path(const std::string& dir, int index);

// A line as a record payload, and back (errors name what is wrong).
std::vector<uint8_t> encode_scan_line(const ScanLine& line);
Result<ScanLine> decode_scan_line(std::span<const uint8_t> payload);

// The scan grid of a frame from its lines (missing lines: no returns). The
// points of a line run from the top down; the frame angle is clockwise.
// Azimuths (radians) for the lines that are NaN: interpolated between the
// lines that came, extrapolated at the mean step beyond them; unwrapped.
void fill_line_angles(std::vector<double>& az);
Scan scan_from_lines(const std::map<uint32_t, ScanLine>& lines, int points, int columns);

class Session {
 public:
  // A new session directory under `root`, named by the time (or `id`).
  static Result<Session> create(const std::string& root, const RigConfig& rig,
                                const RecordLogOptions& log, std::string id = {});
  // An existing session, with every intact line read back.
  static Result<Session> open(const std::string& dir, const RecordLogOptions& log);

  Result<void> append_line(const ScanLine& line);
  Result<void> add_photo(const SessionPhoto& photo, const cv::Mat& bgr);
  // The same in two steps, so that the slow one (encoding and writing the
  // files) needs no lock on the session: any thread, then record_photo.
  static Result<void> write_photo(const std::string& dir, const SessionPhoto& photo,
                                  const cv::Mat& bgr);
  Result<void> record_photo(const SessionPhoto& photo);
  // The lines stored so far, on disk (fsync), whatever the policy.
  Result<void> sync_lines();
  // Writes scan.ptx and marks the session finished.
  Result<void> finish();

  const SessionInfo& info() const { return info_; }
  const std::map<uint32_t, ScanLine>& lines() const { return lines_; }
  const RigConfig& rig() const { return rig_; }
  const LogRecovery& recovery() const { return recovery_; }

 private:
  Session() = default;
  Result<void> write_manifest();
  SessionInfo info_;
  RigConfig rig_;
  std::optional<RecordLog> log_;
  std::map<uint32_t, ScanLine> lines_;
  LogRecovery recovery_;
};

// Sessions under `root`, oldest first; unreadable ones are skipped with their
// reason in `problems`.
std::vector<SessionInfo> list_sessions(const std::string& root,
                                       std::vector<std::string>* problems = nullptr);

}  // namespace scanrig
