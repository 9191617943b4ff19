#include "drivers/v4l2/camera.hpp"

#include <fcntl.h>
#include <linux/videodev2.h>
#include <sys/mman.h>

#include <cerrno>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <vector>

namespace scanrig {

std::string to_string(PixelFormat p) { return p == PixelFormat::kYuyv ? "yuyv" : "mjpeg"; }

Result<PixelFormat> parse_pixel_format(const std::string& s) {
  if (s == "mjpeg") return PixelFormat::kMjpeg;
  if (s == "yuyv") return PixelFormat::kYuyv;
  return fail(ErrorCode::kConfig, "pixel format '" + s + "': expected mjpeg or yuyv");
}

namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

uint32_t fourcc_of(PixelFormat p) {
  return p == PixelFormat::kYuyv ? V4L2_PIX_FMT_YUYV : V4L2_PIX_FMT_MJPEG;
}

std::string fourcc_name(uint32_t f) {
  std::string s(4, ' ');
  for (int i = 0; i < 4; ++i) s[i] = static_cast<char>((f >> (8 * i)) & 0xff);
  return s;
}

int remaining_ms(Clock::time_point deadline) {
  const auto left = std::chrono::ceil<milliseconds>(deadline - Clock::now());
  return static_cast<int>(std::max<int64_t>(0, left.count()));
}

// libstdc++'s steady_clock is CLOCK_MONOTONIC, the clock of V4L2 timestamps.
Clock::time_point to_steady(const timeval& tv) {
  return Clock::time_point(std::chrono::seconds(tv.tv_sec) + std::chrono::microseconds(tv.tv_usec));
}

class V4l2Camera final : public Camera {
 public:
  V4l2Camera(std::string device, V4l2Syscalls& sys, V4l2Options o)
      : path_(std::move(device)), sys_(sys), o_(o) {}
  ~V4l2Camera() override { close(); }

  std::string describe() const override { return "v4l2 " + path_; }
  const CameraStats& stats() const override { return stats_; }

  Result<CameraFormat> open(const CameraFormat& wanted) override {
    close();
    wanted_ = wanted;
    opened_once_ = true;
    auto r = open_device();
    if (!r) close();
    return r;
  }

  void close() override {
    if (fd_ < 0) return;
    if (streaming_) {
      int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      sys_.ioctl(fd_, VIDIOC_STREAMOFF, &type);
      streaming_ = false;
    }
    for (Mapped& m : maps_) sys_.munmap(m.data, m.length);
    maps_.clear();
    v4l2_requestbuffers req{};
    req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    req.memory = V4L2_MEMORY_MMAP;
    sys_.ioctl(fd_, VIDIOC_REQBUFS, &req);  // count 0: free them
    sys_.close(fd_);
    fd_ = -1;
  }

  Result<CameraFrame> capture(milliseconds timeout) override {
    const auto asked = Clock::now();
    const auto deadline = asked + timeout;
    if (auto r = ensure_open(); !r) return std::unexpected(r.error());
    // Frames already waiting were exposed before the request: hand them
    // back. At most one round of the buffers: a device that fills them as
    // fast as they are handed back (or a host too slow for its frame rate)
    // must not keep us here.
    for (size_t i = 0; i <= maps_.size(); ++i) {
      auto t = take(nullptr);
      if (!t) return std::unexpected(t.error());
      if (*t == Took::kNone) break;
    }
    for (;;) {
      auto f = wait_frame(deadline, timeout);
      if (!f) return f;
      if (f->exposed >= asked - milliseconds(1)) return f;
      if (Clock::now() >= deadline)
        return fail(ErrorCode::kIo, describe() + ": no frame exposed after the request within " +
                                        std::to_string(timeout.count()) + " ms");
    }
  }

  Result<CameraFrame> next_frame(milliseconds timeout) override {
    if (auto r = ensure_open(); !r) return std::unexpected(r.error());
    return wait_frame(Clock::now() + timeout, timeout);
  }

  Result<double> set_exposure_us(double us) override {
    if (auto r = ensure_open(); !r) return std::unexpected(r.error());
    // Manual exposure first, where the device has an automatic one.
    v4l2_queryctrl q{};
    q.id = V4L2_CID_EXPOSURE_AUTO;
    if (sys_.ioctl(fd_, VIDIOC_QUERYCTRL, &q) == 0) {
      v4l2_control c{V4L2_CID_EXPOSURE_AUTO, V4L2_EXPOSURE_MANUAL};
      if (sys_.ioctl(fd_, VIDIOC_S_CTRL, &c) != 0) return failed("manual exposure");
    }
    // V4L2_CID_EXPOSURE_ABSOLUTE counts 100 us units.
    auto applied = set_control(V4L2_CID_EXPOSURE_ABSOLUTE, "exposure", us / 100.0);
    if (!applied) return applied;
    return *applied * 100.0;
  }

  Result<double> set_gain(double gain) override {
    if (auto r = ensure_open(); !r) return std::unexpected(r.error());
    return set_control(V4L2_CID_GAIN, "gain", gain);
  }

 private:
  struct Mapped {
    void* data = nullptr;
    size_t length = 0;
  };

  std::unexpected<Error> failed(const std::string& what, int err = errno) {
    return std::unexpected(
        Error{ErrorCode::kIo, describe() + ": " + what + ": " + std::strerror(err)});
  }

  Result<CameraFormat> open_device() {
    fd_ = sys_.open(path_.c_str(), O_RDWR | O_NONBLOCK);
    if (fd_ < 0) return failed("cannot open");
    v4l2_capability cap{};
    if (sys_.ioctl(fd_, VIDIOC_QUERYCAP, &cap) != 0) return failed("not a V4L2 device (QUERYCAP)");
    const uint32_t caps =
        (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
    if (!(caps & V4L2_CAP_VIDEO_CAPTURE))
      return fail(ErrorCode::kIo, describe() + ": " + reinterpret_cast<const char*>(cap.card) +
                                      " cannot capture video");
    if (!(caps & V4L2_CAP_STREAMING))
      return fail(ErrorCode::kIo, describe() + ": no streaming I/O");

    // The pixel format must be one the device lists.
    const uint32_t want = fourcc_of(wanted_.pixel);
    std::string listed;
    bool has = false;
    for (uint32_t i = 0;; ++i) {
      v4l2_fmtdesc d{};
      d.index = i;
      d.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      if (sys_.ioctl(fd_, VIDIOC_ENUM_FMT, &d) != 0) break;
      listed += (listed.empty() ? "" : ", ") + fourcc_name(d.pixelformat);
      has |= d.pixelformat == want;
    }
    if (!has)
      return fail(ErrorCode::kIo, describe() + ": no " + fourcc_name(want) + " format (has " +
                                      (listed.empty() ? "none" : listed) + ")");
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    fmt.fmt.pix.width = static_cast<uint32_t>(wanted_.width);
    fmt.fmt.pix.height = static_cast<uint32_t>(wanted_.height);
    fmt.fmt.pix.pixelformat = want;
    fmt.fmt.pix.field = V4L2_FIELD_NONE;
    if (sys_.ioctl(fd_, VIDIOC_S_FMT, &fmt) != 0) return failed("S_FMT");
    if (sys_.ioctl(fd_, VIDIOC_G_FMT, &fmt) != 0) return failed("G_FMT");
    // The driver adjusts what it cannot do; a photo of another size would
    // not match the camera model, so that is an error, listing the sizes.
    if (fmt.fmt.pix.pixelformat != want || int(fmt.fmt.pix.width) != wanted_.width ||
        int(fmt.fmt.pix.height) != wanted_.height) {
      std::string sizes;
      for (uint32_t i = 0; i < 64; ++i) {
        v4l2_frmsizeenum fs{};
        fs.index = i;
        fs.pixel_format = want;
        if (sys_.ioctl(fd_, VIDIOC_ENUM_FRAMESIZES, &fs) != 0) break;
        if (fs.type != V4L2_FRMSIZE_TYPE_DISCRETE) {
          sizes += (sizes.empty() ? "" : ", ") + std::string("any size up to ") +
                   std::to_string(fs.stepwise.max_width) + "x" +
                   std::to_string(fs.stepwise.max_height);
          break;
        }
        sizes += (sizes.empty() ? "" : ", ") + std::to_string(fs.discrete.width) + "x" +
                 std::to_string(fs.discrete.height);
      }
      return fail(ErrorCode::kIo,
                  describe() + ": asked for " + fourcc_name(want) + " " +
                      std::to_string(wanted_.width) + "x" + std::to_string(wanted_.height) +
                      ", the device offers " + fourcc_name(fmt.fmt.pix.pixelformat) + " " +
                      std::to_string(fmt.fmt.pix.width) + "x" + std::to_string(fmt.fmt.pix.height) +
                      (sizes.empty() ? "" : " (sizes: " + sizes + ")"));
    }
    bytes_per_line_ = fmt.fmt.pix.bytesperline ? fmt.fmt.pix.bytesperline : fmt.fmt.pix.width * 2;

    v4l2_requestbuffers req{};
    req.count = static_cast<uint32_t>(o_.buffers);
    req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    req.memory = V4L2_MEMORY_MMAP;
    if (sys_.ioctl(fd_, VIDIOC_REQBUFS, &req) != 0) return failed("REQBUFS");
    if (req.count < 2)
      return fail(ErrorCode::kIo, describe() + ": only " + std::to_string(req.count) + " buffer");
    for (uint32_t i = 0; i < req.count; ++i) {
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      b.memory = V4L2_MEMORY_MMAP;
      b.index = i;
      if (sys_.ioctl(fd_, VIDIOC_QUERYBUF, &b) != 0) return failed("QUERYBUF");
      void* p = sys_.mmap(b.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, b.m.offset);
      if (p == MAP_FAILED) return failed("mmap");
      maps_.push_back({p, b.length});
    }
    if (auto r = start_stream(); !r) return std::unexpected(r.error());
    timeouts_in_row_ = 0;
    return CameraFormat{int(fmt.fmt.pix.width), int(fmt.fmt.pix.height), wanted_.pixel};
  }

  Result<void> start_stream() {
    for (uint32_t i = 0; i < maps_.size(); ++i) {
      v4l2_buffer b{};
      b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
      b.memory = V4L2_MEMORY_MMAP;
      b.index = i;
      if (sys_.ioctl(fd_, VIDIOC_QBUF, &b) != 0) return failed("QBUF");
    }
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (sys_.ioctl(fd_, VIDIOC_STREAMON, &type) != 0) return failed("STREAMON");
    streaming_ = true;
    return {};
  }

  // Stops and starts the stream: buffers come back to the driver, queued again.
  Result<void> restart_stream() {
    ++stats_.restarts;
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (sys_.ioctl(fd_, VIDIOC_STREAMOFF, &type) != 0) return gone("STREAMOFF");
    streaming_ = false;
    if (auto r = start_stream(); !r) return gone("STREAMON");
    return {};
  }

  // The device failed: close it so the next call reopens it.
  std::unexpected<Error> gone(const std::string& what, int err = errno) {
    auto e = failed(what, err);
    close();
    return e;
  }

  Result<void> ensure_open() {
    if (fd_ >= 0) return {};
    if (!opened_once_) return fail(ErrorCode::kIo, describe() + ": not open");
    const auto now = Clock::now();
    if (now < next_reopen_)
      return fail(ErrorCode::kIo, describe() + ": device gone, next reopen in " +
                                      std::to_string(remaining_ms(next_reopen_)) + " ms");
    next_reopen_ = now + o_.reopen_every;
    ++stats_.reopens;
    auto r = open_device();
    if (!r) {
      close();
      return std::unexpected(r.error());
    }
    return {};
  }

  enum class Took { kNone, kFrame, kDamaged };

  // One buffer from the done queue, decoded into `out` (unless null) and
  // queued again. kNone when no buffer is waiting.
  Result<Took> take(CameraFrame* out) {
    v4l2_buffer b{};
    b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    b.memory = V4L2_MEMORY_MMAP;
    if (sys_.ioctl(fd_, VIDIOC_DQBUF, &b) != 0) {
      if (errno == EAGAIN) return Took::kNone;
      if (errno == EIO) {
        // Lost signal or an internal error: the stream is restarted.
        ++stats_.damaged;
        if (auto r = restart_stream(); !r) return std::unexpected(r.error());
        return Took::kDamaged;
      }
      return gone(errno == ENODEV ? "unplugged (DQBUF)" : "DQBUF");
    }
    Took took = Took::kDamaged;
    if (!(b.flags & V4L2_BUF_FLAG_ERROR) && b.index < maps_.size()) {
      if (!out) {
        took = Took::kFrame;
      } else if (auto f = decode(b)) {
        *out = std::move(*f);
        took = Took::kFrame;
      }
    }
    if (took == Took::kDamaged) ++stats_.damaged;
    if (sys_.ioctl(fd_, VIDIOC_QBUF, &b) != 0)
      return gone(errno == ENODEV ? "unplugged (QBUF)" : "QBUF");
    return took;
  }

  std::optional<CameraFrame> decode(const v4l2_buffer& b) {
    const auto* data = static_cast<const uint8_t*>(maps_[b.index].data);
    const size_t used = std::min<size_t>(b.bytesused, maps_[b.index].length);
    CameraFrame f;
    f.sequence = b.sequence;
    f.exposed = to_steady(b.timestamp);
    if (wanted_.pixel == PixelFormat::kMjpeg) {
      // A whole JPEG starts with SOI and ends with EOI (some cameras pad
      // with zeros after it); a cut one would decode to grey rows.
      size_t end = used;
      while (end > 4 && data[end - 1] == 0) --end;
      if (end < 4 || data[0] != 0xFF || data[1] != 0xD8 || data[end - 2] != 0xFF ||
          data[end - 1] != 0xD9)
        return std::nullopt;
      f.bgr =
          cv::imdecode(cv::Mat(1, int(used), CV_8U, const_cast<uint8_t*>(data)), cv::IMREAD_COLOR);
    } else {
      if (used < size_t(bytes_per_line_) * size_t(wanted_.height)) return std::nullopt;
      const cv::Mat yuyv(wanted_.height, wanted_.width, CV_8UC2, const_cast<uint8_t*>(data),
                         bytes_per_line_);
      cv::cvtColor(yuyv, f.bgr, cv::COLOR_YUV2BGR_YUYV);
    }
    if (f.bgr.empty() || f.bgr.cols != wanted_.width || f.bgr.rows != wanted_.height)
      return std::nullopt;
    return f;
  }

  Result<CameraFrame> wait_frame(Clock::time_point deadline, milliseconds timeout) {
    for (;;) {
      CameraFrame f;
      auto t = take(&f);
      if (!t) return std::unexpected(t.error());
      if (*t == Took::kFrame) {
        ++stats_.frames;
        timeouts_in_row_ = 0;
        return f;
      }
      if (*t == Took::kDamaged) {
        // Damaged frames count against the deadline like silence does.
        if (Clock::now() >= deadline)
          return fail(ErrorCode::kIo, describe() + ": only damaged frames within " +
                                          std::to_string(timeout.count()) + " ms");
        continue;
      }
      pollfd p{fd_, POLLIN, 0};
      const int r = sys_.poll(&p, 1, remaining_ms(deadline));
      if (r < 0 && errno == EINTR) continue;
      if (r < 0) return gone("poll");
      if (r > 0 && (p.revents & (POLLERR | POLLHUP | POLLNVAL)))
        return gone("unplugged (poll)", ENODEV);
      if (r == 0) {
        ++stats_.timeouts;
        // A device that has gone quiet: restart its stream, and reopen it
        // if that does not help either.
        if (++timeouts_in_row_ >= o_.restart_after_timeouts) {
          if (timeouts_in_row_ >= 2 * o_.restart_after_timeouts) {
            close();
            ++stats_.reopens;
            next_reopen_ = Clock::now();
          } else if (auto rs = restart_stream(); !rs) {
            return std::unexpected(rs.error());
          }
        }
        return fail(ErrorCode::kIo,
                    describe() + ": no frame within " + std::to_string(timeout.count()) + " ms");
      }
    }
  }

  Result<double> set_control(uint32_t id, const char* name, double value) {
    v4l2_queryctrl q{};
    q.id = id;
    if (sys_.ioctl(fd_, VIDIOC_QUERYCTRL, &q) != 0 || (q.flags & V4L2_CTRL_FLAG_DISABLED))
      return fail(ErrorCode::kIo, describe() + ": the device has no " + name + " control");
    const int step = std::max(1, q.step);
    long v = std::lround(value);
    v = std::clamp<long>(v, q.minimum, q.maximum);
    v = q.minimum + (v - q.minimum) / step * step;
    v4l2_control c{id, static_cast<int32_t>(v)};
    if (sys_.ioctl(fd_, VIDIOC_S_CTRL, &c) != 0) return failed(std::string("set ") + name);
    if (sys_.ioctl(fd_, VIDIOC_G_CTRL, &c) != 0) return failed(std::string("read ") + name);
    return double(c.value);
  }

  std::string path_;
  V4l2Syscalls& sys_;
  V4l2Options o_;
  CameraFormat wanted_;
  bool opened_once_ = false, streaming_ = false;
  int fd_ = -1;
  uint32_t bytes_per_line_ = 0;
  std::vector<Mapped> maps_;
  int timeouts_in_row_ = 0;
  Clock::time_point next_reopen_{};
  CameraStats stats_;
};

}  // namespace

std::unique_ptr<Camera> make_v4l2_camera(const std::string& device, V4l2Syscalls& sys,
                                         const V4l2Options& options) {
  return std::make_unique<V4l2Camera>(device, sys, options);
}

}  // namespace scanrig
