// A simulated LMS-Z210 speaking docs/protocol/lms-z210.md over a TCP socket
// or a pseudo-terminal (the serial line), with lines from a simulated scan
// and faults on command: garbage bytes, damaged records, dropped connections
// or pulled cables, stalls and status messages. On a serial line it sends no
// faster than the baud rate carries, and a host at the wrong baud rate is
// heard as noise.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "core/scan.hpp"
#include "drivers/transport.hpp"

namespace scanrig::sim {

struct LmsFaults {
  double garbage_per_byte = 0;           // random bytes inserted into the stream
  int corrupt_every = 0;                 // damage one byte of every Nth record (0: never)
  std::vector<int> drop_after_lines;     // hang up once after sending this many lines in all
  int stall_at_line = -1, stall_ms = 0;  // go quiet before this line
  int low_batt_at_line = -1;             // send mERROR:LOW_BATT before this line
  // The instrument's timer runs this many parts per million fast (+) or
  // slow (-) against the host's clock, as a crystal does (tens of ppm).
  double clock_ppm = 0;
  uint32_t seed = 1;
};

struct LmsSimOptions {
  double line_rate_hz = 0;     // 0: as fast as the link takes them
  int baud = 0;                // serial: the instrument's baud rate, 8N1 (0: unlimited, any rate)
  double head_deg_per_s = 36;  // how fast PA turns the head
  int retained_lines = 0;      // lines kept for RL (0: the whole frame)
  LmsFaults faults;
};

// The instrument's end of a serial line: a pty master, with a symlink at
// `link_path` to the slave (the "device" the host opens). A pulled cable
// closes the master and makes a new pty, moving the symlink, as a USB
// adapter that re-enumerates under a new name.
class PtyLine {
 public:
  static Result<PtyLine> create(const std::string& link_path);
  PtyLine(PtyLine&&) noexcept;
  PtyLine& operator=(PtyLine&&) noexcept;
  ~PtyLine();
  Result<void> replug();  // a new pty behind the same link
  int master() const { return master_; }
  const std::string& link_path() const { return link_; }
  const std::string& slave_path() const { return slave_; }

 private:
  PtyLine() = default;
  int master_ = -1;
  std::string link_, slave_;
};

// The instrument's end of a TCP link: a socket listening on "HOST:PORT"
// (port 0: any free one); `port`, if given, gets the port it listens on.
Result<UniqueFd> listen_tcp(const std::string& address, uint16_t* port = nullptr);

class LmsSimulator {
 public:
  LmsSimulator(const Scan& scan, const LmsSimOptions& options);
  // Serves connections accepted on `listen_fd` one after the other until
  // stop() (or the frame is done and the client hangs up).
  void serve(int listen_fd);
  // Serves the host on the pty's slave, session after session, until stop().
  void serve(PtyLine& line);
  void stop() { stop_ = true; }
  int lines_sent() const { return lines_sent_; }
  // Where the head points at `t`, clockwise degrees. It turns steadily
  // during a paced frame, through each line's frame angle at the line's
  // time (which its records' timer gives), and at head_deg_per_s for PA; it
  // steps from line to line only when the lines go as fast as the link
  // takes them. A paced frame runs on the instrument's clock: a line is
  // scanned at its time and waits in the instrument until the link is free,
  // so the head's motion never depends on how promptly this process runs.
  // On a serial line the pace is no faster than the baud rate carries a
  // line (the instrument slows its frame to its link).
  double head_deg_at(std::chrono::steady_clock::time_point t) const {
    return head_ugon4_at(t) * 360.0 / 400.0 / 1e4;
  }
  double head_deg() const { return head_deg_at(std::chrono::steady_clock::now()); }

 private:
  struct Link {
    int fd = -1;
    bool socket = true;
  };
  bool session(const Link& link);  // false when the simulator dropped the line on purpose
  const Scan& scan_;
  LmsSimOptions o_;
  std::atomic<bool> stop_{false};
  std::atomic<int> lines_sent_{0};
  // The head's motion (kept across connections), in 10^-4 gon: from `from`
  // at t0 to `to` at t1, steadily; or a paced frame's, through line `first`
  // at t0 and each next line `line_s` later, held at line `last`; standing
  // `stall_s` at line `stall_line` (the stall fault) on the way.
  struct HeadMotion {
    std::chrono::steady_clock::time_point t0{}, t1{};
    double from = 0, to = 0;
    bool frame = false;
    int first = 0, last = 0;
    double line_s = 0;
    int stall_line = -1;
    double stall_s = 0;
  };
  void turn_head(std::chrono::steady_clock::time_point t0, double from,
                 std::chrono::steady_clock::time_point t1, double to);
  void hold_head(double at_ugon4);
  void scan_head(std::chrono::steady_clock::time_point t0, int first, int last, double line_s);
  int32_t line_ugon4(int line) const;  // the frame angle of a line
  double head_ugon4_at(std::chrono::steady_clock::time_point t) const;
  mutable std::mutex head_m_;
  HeadMotion head_;
  size_t next_drop_ = 0;
  int records_ = 0;
};

}  // namespace scanrig::sim
