// A simulated LMS-Z210 speaking docs/protocol/lms-z210.md over a socket, with
// lines from a simulated scan and faults on command: garbage bytes, damaged
// records, dropped connections, stalls and status messages.
#pragma once

#include <atomic>
#include <cstdint>
#include <vector>

#include "core/error.hpp"
#include "core/scan.hpp"

namespace scanrig::sim {

struct LmsFaults {
  double garbage_per_byte = 0;           // random bytes inserted into the stream
  int corrupt_every = 0;                 // damage one byte of every Nth record (0: never)
  std::vector<int> drop_after_lines;     // hang up once after sending this many lines in all
  int stall_at_line = -1, stall_ms = 0;  // go quiet before this line
  int low_batt_at_line = -1;             // send mERROR:LOW_BATT before this line
  uint32_t seed = 1;
};

struct LmsSimOptions {
  double line_rate_hz = 0;  // 0: as fast as the link takes them
  LmsFaults faults;
};

class LmsSimulator {
 public:
  LmsSimulator(const Scan& scan, const LmsSimOptions& options);
  // Serves connections accepted on `listen_fd` one after the other until
  // stop() (or the frame is done and the client hangs up).
  void serve(int listen_fd);
  void stop() { stop_ = true; }
  int lines_sent() const { return lines_sent_; }

 private:
  bool session(int fd);  // false when the simulator dropped the line on purpose
  const Scan& scan_;
  LmsSimOptions o_;
  std::atomic<bool> stop_{false};
  std::atomic<int> lines_sent_{0};
  size_t next_drop_ = 0;
  int records_ = 0;
};

}  // namespace scanrig::sim
