// What the daemon needs from a camera, whatever the device: open it with a
// format, take a frame now or the next one (for example on an external
// trigger), each with the time it was exposed, and set exposure and gain.
#pragma once

#include <chrono>
#include <cstdint>
#include <opencv2/core.hpp>
#include <string>

#include "core/error.hpp"

namespace scanrig {

enum class PixelFormat { kMjpeg, kYuyv };

struct CameraFormat {
  int width = 1536, height = 1024;  // the paper's photos (landscape)
  PixelFormat pixel = PixelFormat::kMjpeg;
};

std::string to_string(PixelFormat p);
Result<PixelFormat> parse_pixel_format(const std::string& s);  // mjpeg | yuyv

struct CameraFrame {
  cv::Mat bgr;
  uint32_t sequence = 0;                            // the device's frame counter
  std::chrono::steady_clock::time_point exposed{};  // when the exposure started (monotonic)
};

struct CameraStats {
  uint64_t frames = 0;    // delivered
  uint64_t damaged = 0;   // flagged by the device or undecodable, dropped
  uint64_t timeouts = 0;  // captures that got no frame in time
  uint64_t restarts = 0;  // streaming stopped and started again
  uint64_t reopens = 0;   // device closed and opened again (unplugged, gone quiet)
};

class Camera {
 public:
  virtual ~Camera() = default;
  // Opens (or reopens) the device and starts streaming; returns the format the
  // device agreed to. A device that cannot give the wanted pixel format or
  // size is an error naming both.
  virtual Result<CameraFormat> open(const CameraFormat& wanted) = 0;
  virtual void close() = 0;
  // A frame whose exposure began after this call, within the timeout.
  virtual Result<CameraFrame> capture(std::chrono::milliseconds timeout) = 0;
  // The next frame the device delivers (on a trigger, in trigger mode).
  virtual Result<CameraFrame> next_frame(std::chrono::milliseconds timeout) = 0;
  // Manual exposure; returns what the device applied (it rounds and clamps).
  virtual Result<double> set_exposure_us(double us) = 0;
  virtual Result<double> set_gain(double gain) = 0;
  virtual const CameraStats& stats() const = 0;
  virtual std::string describe() const = 0;
};

}  // namespace scanrig
