// What the daemon needs from a laser scanner, whatever the model: configure
// a frame scan, start and stop it, and take its lines in order.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "drivers/transport.hpp"

namespace scanrig {

struct FrameConfig {
  int points = 444;  // per line (paper: 444)
  int lines = 1850;  // per frame (paper: 1850)
  double elevation_min_deg = -40, elevation_max_deg = 40;
  double azimuth_start_deg = 0, azimuth_span_deg = 333;
};

struct ScanLine {
  uint32_t line = 0;           // number in the frame
  double frame_angle_deg = 0;  // head angle, clockwise from +x seen from above
  double timer_s = 0;          // instrument time at the first point
  // How long the link took to carry the line's records (their bytes at the
  // link's character time; 0 over TCP): `received` less this is about
  // when the instrument sent it.
  double transfer_s = 0;
  std::vector<float> range_m;    // 0: no return
  std::vector<float> amplitude;  // 0..1
  std::vector<float> line_angle_deg;
  std::chrono::steady_clock::time_point received;
};

struct ScannerStats {
  uint64_t lines = 0;            // delivered, once each, in order
  uint64_t duplicates = 0;       // records received again, dropped
  uint64_t gaps = 0;             // runs of points lost in the stream
  uint64_t resend_requests = 0;  // RL sent (a lost resend is asked for again)
  uint64_t restarts = 0;         // the stream restarted from the first missing line (ST)
  uint64_t reconnects = 0;
  uint64_t foreign_records = 0;  // records of another frame shape, ignored
  uint32_t block_points = 0;     // points per record now (the driver adapts it to the noise)
  double line_rate_hz = 0;       // lines delivered per second, recently (what the link carries)
  uint64_t corrupted_records = 0, skipped_bytes = 0;  // from the decoder
  uint64_t instrument_errors = 0;                     // mERROR:... messages
  std::string last_message;                           // the instrument's latest m-message
};

struct ScannerStatus {
  enum class State { kIdle, kScanning, kMoving } state = State::kIdle;
  uint32_t next_line = 0;  // the instrument's next line to send
  double head_deg = 0;     // the head's angle now
};

class Scanner {
 public:
  virtual ~Scanner() = default;
  virtual Result<void> configure(const FrameConfig& frame) = 0;
  // Starts the frame scan at `first_line` (a resumed session starts at its
  // first missing line).
  virtual Result<void> start(uint32_t first_line = 0) = 0;
  virtual Result<void> stop() = 0;
  // The next line in order, or nullopt when none came within the timeout.
  // Link failures are handled inside (reconnect with backoff, resume from
  // the first missing line); an error means the scanner is gone for good.
  virtual Result<std::optional<ScanLine>> next_line(std::chrono::milliseconds timeout) = 0;
  // Turns the head to `pan_deg` (not while scanning) and returns when it has
  // arrived, or an error after `timeout`.
  virtual Result<void> move_to(double pan_deg, std::chrono::milliseconds timeout) = 0;
  virtual Result<ScannerStatus> status() = 0;
  virtual bool finished() const = 0;
  virtual const ScannerStats& stats() const = 0;
};

struct LmsOptions {
  std::chrono::milliseconds reply_timeout{1000};
  std::chrono::milliseconds backoff_first{50}, backoff_max{2000};
  std::chrono::milliseconds give_up_after{30000};  // of failed reconnects in a row
  std::chrono::milliseconds line_timeout{2000};    // silence before the stream is restarted
  std::chrono::milliseconds resend_timeout{300};   // an RL not answered by then is sent again
  bool adaptive_blocks = true;                     // fit the record size to the line's noise (BK)
};

std::unique_ptr<Scanner> make_lms_z210(std::unique_ptr<Transport> link, const LmsOptions& options);

}  // namespace scanrig
