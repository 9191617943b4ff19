#include "daemon/notify.hpp"

#include <systemd/sd-daemon.h>

namespace scanrig {

Notifier::Notifier() {
  uint64_t usec = 0;
  if (sd_watchdog_enabled(0, &usec) > 0 && usec > 0) watchdog_ = std::chrono::microseconds(usec);
}

void Notifier::ready(const std::string& status) {
  sd_notifyf(0, "READY=1\nSTATUS=%s", status.c_str());
}

void Notifier::status(const std::string& text) { sd_notifyf(0, "STATUS=%s", text.c_str()); }

void Notifier::stopping() { sd_notify(0, "STOPPING=1"); }

void Notifier::keep_alive() {
  if (!watchdog_) return;
  const auto now = std::chrono::steady_clock::now();
  if (pings_ > 0 && now - last_ping_ < *watchdog_ / 2) return;
  sd_notify(0, "WATCHDOG=1");
  last_ping_ = now;
  ++pings_;
}

}  // namespace scanrig
