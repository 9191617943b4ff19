// scanrigd: the acquisition daemon (docs/daemon.md). One acquisition thread
// runs the state machine (idle -> scanning -> finishing -> idle; error when
// the hardware is gone for good) and pings systemd's watchdog once per
// loop; a camera thread fires and fetches the photos (and, after the scan,
// turns the head back for the shots that were missed); the control thread
// answers the socket; the processor's workers register and blend.
#pragma once

#include <atomic>
#include <memory>
#include <string>

#include "core/error.hpp"

namespace scanrig {

struct DaemonOptions {
  std::string config_path;
  // Test only: the acquisition loop hangs after this many lines (so that a
  // test can see the watchdog notice); -1: never.
  int debug_stall_after_lines = -1;
};

class Daemon {
 public:
  // Loads and checks the configuration, opens the control socket and the
  // devices it can (a device that cannot be opened yet is reported in
  // `status` and tried again at `start`).
  static Result<std::unique_ptr<Daemon>> create(const DaemonOptions& options);
  virtual ~Daemon() = default;
  // Runs until `stop` is set; returns the process's exit code.
  virtual int run(const std::atomic<bool>& stop) = 0;
};

}  // namespace scanrig
