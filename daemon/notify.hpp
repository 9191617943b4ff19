// systemd's service notifications through libsystemd: READY=1 once the
// hardware is open, STATUS= lines for `systemctl status`, WATCHDOG=1 from
// the acquisition loop (so a hung loop gets the daemon restarted), and
// STOPPING=1. Without systemd (no NOTIFY_SOCKET) every call does nothing.
#pragma once

#include <chrono>
#include <optional>
#include <string>

namespace scanrig {

class Notifier {
 public:
  Notifier();  // reads WATCHDOG_USEC / WATCHDOG_PID as systemd sets them
  void ready(const std::string& status);
  void status(const std::string& text);
  void stopping();
  // A watchdog ping, at most every half interval: call it from the loop
  // whose progress it vouches for, as often as convenient.
  void keep_alive();
  std::optional<std::chrono::microseconds> watchdog_interval() const { return watchdog_; }
  int pings() const { return pings_; }

 private:
  std::optional<std::chrono::microseconds> watchdog_;
  std::chrono::steady_clock::time_point last_ping_{};
  int pings_ = 0;
};

}  // namespace scanrig
