// The simulated rig's end of the remote-device protocol
// (drivers/remote/wire.hpp): serves a V4L2 seam (the simulated camera) and a
// GPIO chip (the simulated chip) on a Unix socket, one thread per
// connection, so that the daemon's real drivers run on them from another
// process. A connection's open fds, mappings and lines are released when it
// closes, as the kernel does for a process that exits.
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "core/error.hpp"
#include "drivers/gpio.hpp"
#include "drivers/v4l2/syscalls.hpp"

namespace scanrig::sim {

class DeviceServer {
 public:
  // Either device may be null (its ops are refused). The socket file is
  // replaced if stale and removed on destruction.
  static Result<std::unique_ptr<DeviceServer>> listen(const std::string& path, V4l2Syscalls* camera,
                                                      Gpio* gpio);
  ~DeviceServer();
  DeviceServer(const DeviceServer&) = delete;
  DeviceServer& operator=(const DeviceServer&) = delete;
  int connections() const;

 private:
  DeviceServer() = default;
  void accept_loop();
  void serve(int fd);
  std::string path_;
  V4l2Syscalls* camera_ = nullptr;
  Gpio* gpio_ = nullptr;
  int listen_fd_ = -1, wake_[2] = {-1, -1};
  mutable std::mutex m_;
  std::vector<int> open_;  // connections being served
  std::vector<std::thread> threads_;
  std::thread acceptor_;
};

}  // namespace scanrig::sim
