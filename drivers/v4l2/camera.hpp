// The V4L2 camera driver: capability check, format negotiation, mmap'd
// buffers, streaming, poll with timeouts, exposure and gain controls, and
// MJPEG or YUYV frames decoded to BGR. A device that goes quiet has its
// stream restarted; one that is unplugged is reopened on the next capture.
#pragma once

#include <chrono>
#include <memory>
#include <string>

#include "drivers/camera.hpp"
#include "drivers/v4l2/syscalls.hpp"

namespace scanrig {

struct V4l2Options {
  int buffers = 4;                 // mmap'd buffers asked for (the device may give more)
  int restart_after_timeouts = 2;  // silent captures in a row before the stream restarts
  std::chrono::milliseconds reopen_every{500};  // at most one reopen attempt this often
};

// `sys` is borrowed and must outlive the camera.
std::unique_ptr<Camera> make_v4l2_camera(const std::string& device, V4l2Syscalls& sys,
                                         const V4l2Options& options = {});

}  // namespace scanrig
