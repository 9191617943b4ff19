// The daemon's side of the remote-device protocol (wire.hpp): a V4L2 seam
// and a GPIO chip whose calls go to a device server in another process —
// the simulated rig. The real V4L2 driver and the daemon's GPIO code run on
// top of them unchanged. Selected in scanrig.toml with `device = "sim:PATH"`
// and `chip = "sim:PATH"`.
#pragma once

#include <memory>
#include <optional>
#include <string>

#include "drivers/gpio.hpp"
#include "drivers/v4l2/syscalls.hpp"

namespace scanrig {

// "sim:PATH" -> PATH; anything else -> nullopt.
std::optional<std::string> remote_device_path(const std::string& device);

// System calls served at `socket_path`. A lost server makes every call fail
// with ENODEV (the driver's "unplugged"); the next open() connects again.
std::unique_ptr<V4l2Syscalls> make_remote_v4l2(const std::string& socket_path);

// A GPIO chip served at `socket_path`; each line is a connection of its own.
Result<std::unique_ptr<Gpio>> open_remote_gpio(const std::string& socket_path);

}  // namespace scanrig
