#include "simulators/v4l2_sim.hpp"

#include <fcntl.h>
#include <linux/videodev2.h>
#include <sys/mman.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace scanrig::sim {

namespace {

using Clock = std::chrono::steady_clock;
constexpr uint32_t kOffsetStep = 1u << 20;  // mmap offset of buffer i: i * kOffsetStep

int err(int e) {
  errno = e;
  return -1;
}

timeval to_timeval(Clock::time_point t) {
  const auto us = std::chrono::duration_cast<std::chrono::microseconds>(t.time_since_epoch());
  timeval tv{};
  tv.tv_sec = static_cast<time_t>(us.count() / 1000000);
  tv.tv_usec = static_cast<suseconds_t>(us.count() % 1000000);
  return tv;
}

// BGR -> YUYV 4:2:2, BT.601 limited range (what cameras send and OpenCV's
// COLOR_YUV2BGR_YUYV reads).
void pack_yuyv(const cv::Mat& bgr, uint8_t* out) {
  for (int y = 0; y < bgr.rows; ++y) {
    const auto* p = bgr.ptr<cv::Vec3b>(y);
    uint8_t* o = out + size_t(y) * size_t(bgr.cols) * 2;
    for (int x = 0; x + 1 < bgr.cols; x += 2) {
      double u = 0, v = 0;
      for (int k = 0; k < 2; ++k) {
        const double b = p[x + k][0], g = p[x + k][1], r = p[x + k][2];
        o[2 * (x + k)] = cv::saturate_cast<uint8_t>(16 + 0.257 * r + 0.504 * g + 0.098 * b);
        u += 128 - 0.148 * r - 0.291 * g + 0.439 * b;
        v += 128 + 0.439 * r - 0.368 * g - 0.071 * b;
      }
      o[2 * x + 1] = cv::saturate_cast<uint8_t>(u / 2);
      o[2 * x + 3] = cv::saturate_cast<uint8_t>(v / 2);
    }
  }
}

}  // namespace

FrameSource world_view(std::shared_ptr<const Scene> scene, const OpenCvCamera& lens,
                       const CameraMount& mount, const PhotoEffects& effects, int threads) {
  return [=](double pan_deg) {
    OpenCvCamera cam = lens;
    const Eigen::Isometry3d pose = camera_from_laser(pan_deg, mount);
    cam.R = pose.linear();
    cam.t = pose.translation();
    return render_photo(*scene, cam, effects, threads);
  };
}

V4l2SimDevice::V4l2SimDevice(FrameSource source, V4l2SimOptions options)
    : source_(std::move(source)),
      o_(std::move(options)),
      pixelformat_(V4L2_PIX_FMT_MJPEG),
      size_(o_.sizes.at(0)),
      trigger_rng_(o_.seed) {}

V4l2SimDevice::~V4l2SimDevice() = default;

int V4l2SimDevice::open(const char* path, int flags) {
  std::lock_guard lock(m_);
  if (!path || o_.path != path || !plugged_) return err(ENOENT);
  if ((flags & O_ACCMODE) != O_RDWR) return err(EACCES);
  const int fd = next_fd_++;
  fds_[fd] = Fd{};
  fds_[fd].nonblocking = flags & O_NONBLOCK;
  return fd;
}

int V4l2SimDevice::close(int fd) {
  std::lock_guard lock(m_);
  auto it = fds_.find(fd);
  if (it == fds_.end()) return err(EBADF);
  fds_.erase(it);
  if (owner_ == fd) {
    // The kernel stops the stream and frees the buffers when they are no
    // longer mapped.
    streaming_ = false;
    owner_ = -1;
    free_buffers_locked();
  }
  return 0;
}

void V4l2SimDevice::free_buffers_locked() {
  queue_.clear();
  done_.clear();
  for (const Buffer& b : buffers_)
    if (b.mapped > 0) return;  // still mapped: kept until munmap
  buffers_.clear();
}

uint32_t V4l2SimDevice::image_size_locked() const {
  const uint32_t px = uint32_t(size_.width) * uint32_t(size_.height);
  return pixelformat_ == V4L2_PIX_FMT_YUYV ? px * 2 : px * 3 / 2 + 65536;
}

int V4l2SimDevice::ioctl(int fd, unsigned long request, void* arg) {
  int r;
  {
    std::lock_guard lock(m_);
    r = do_ioctl(fd, request, arg);
  }
  cv_.notify_all();
  return r;
}

int V4l2SimDevice::do_ioctl(int fd, unsigned long request, void* arg) {
  auto it = fds_.find(fd);
  if (it == fds_.end()) return err(EBADF);
  if (!plugged_ || it->second.dead) return err(ENODEV);
  if (!arg) return err(EFAULT);
  constexpr uint32_t kCapture = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  switch (request) {
    case VIDIOC_QUERYCAP: {
      auto* c = static_cast<v4l2_capability*>(arg);
      std::memset(c, 0, sizeof *c);
      std::snprintf(reinterpret_cast<char*>(c->driver), sizeof c->driver, "scanrig-sim");
      std::snprintf(reinterpret_cast<char*>(c->card), sizeof c->card, "simulated rig camera");
      std::snprintf(reinterpret_cast<char*>(c->bus_info), sizeof c->bus_info, "platform:sim");
      c->version = (6u << 16) | (1u << 8);  // 6.1.0
      c->device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
      c->capabilities = c->device_caps | V4L2_CAP_DEVICE_CAPS;
      return 0;
    }
    case VIDIOC_ENUM_FMT: {
      auto* d = static_cast<v4l2_fmtdesc*>(arg);
      if (d->type != kCapture || d->index > 1) return err(EINVAL);
      const uint32_t index = d->index;
      std::memset(d, 0, sizeof *d);
      d->index = index;
      d->type = kCapture;
      d->pixelformat = index == 0 ? V4L2_PIX_FMT_MJPEG : V4L2_PIX_FMT_YUYV;
      d->flags = index == 0 ? V4L2_FMT_FLAG_COMPRESSED : 0;
      std::snprintf(reinterpret_cast<char*>(d->description), sizeof d->description, "%s",
                    index == 0 ? "Motion-JPEG" : "YUYV 4:2:2");
      return 0;
    }
    case VIDIOC_ENUM_FRAMESIZES: {
      auto* f = static_cast<v4l2_frmsizeenum*>(arg);
      if (f->pixel_format != V4L2_PIX_FMT_MJPEG && f->pixel_format != V4L2_PIX_FMT_YUYV)
        return err(EINVAL);
      if (f->index >= o_.sizes.size()) return err(EINVAL);
      f->type = V4L2_FRMSIZE_TYPE_DISCRETE;
      f->discrete.width = uint32_t(o_.sizes[f->index].width);
      f->discrete.height = uint32_t(o_.sizes[f->index].height);
      return 0;
    }
    case VIDIOC_G_FMT:
    case VIDIOC_S_FMT:
    case VIDIOC_TRY_FMT: {
      auto* f = static_cast<v4l2_format*>(arg);
      if (f->type != kCapture) return err(EINVAL);
      auto& pix = f->fmt.pix;
      uint32_t pf = pixelformat_;
      cv::Size size = size_;
      if (request != VIDIOC_G_FMT) {
        if (request == VIDIOC_S_FMT && !buffers_.empty()) return err(EBUSY);
        // As drivers do: an unsupported request is adjusted, not refused.
        pf = pix.pixelformat == V4L2_PIX_FMT_YUYV ? V4L2_PIX_FMT_YUYV : V4L2_PIX_FMT_MJPEG;
        const double want = double(pix.width) * pix.height;
        size = *std::min_element(o_.sizes.begin(), o_.sizes.end(), [&](cv::Size a, cv::Size b) {
          return std::abs(a.area() - want) < std::abs(b.area() - want);
        });
      }
      if (request == VIDIOC_S_FMT) {
        pixelformat_ = pf;
        size_ = size;
      }
      std::memset(&pix, 0, sizeof pix);
      pix.width = uint32_t(size.width);
      pix.height = uint32_t(size.height);
      pix.pixelformat = pf;
      pix.field = V4L2_FIELD_NONE;
      pix.bytesperline = pf == V4L2_PIX_FMT_YUYV ? uint32_t(size.width) * 2 : 0;
      const uint32_t px = uint32_t(size.width) * uint32_t(size.height);
      pix.sizeimage = pf == V4L2_PIX_FMT_YUYV ? px * 2 : px * 3 / 2 + 65536;
      pix.colorspace = V4L2_COLORSPACE_SRGB;
      return 0;
    }
    case VIDIOC_REQBUFS: {
      auto* q = static_cast<v4l2_requestbuffers*>(arg);
      if (q->type != kCapture || q->memory != V4L2_MEMORY_MMAP) return err(EINVAL);
      if (owner_ >= 0 && owner_ != fd) return err(EBUSY);
      if (streaming_) return err(EBUSY);
      for (const Buffer& b : buffers_)
        if (b.mapped > 0) return err(EBUSY);
      buffers_.clear();
      queue_.clear();
      done_.clear();
      q->capabilities = V4L2_BUF_CAP_SUPPORTS_MMAP;
      if (q->count == 0) {
        owner_ = -1;
        return 0;
      }
      q->count = std::clamp<uint32_t>(q->count, 2, 8);
      buffers_.resize(q->count);
      for (Buffer& b : buffers_) b.data.resize(image_size_locked());
      owner_ = fd;
      return 0;
    }
    case VIDIOC_QUERYBUF:
    case VIDIOC_QBUF:
    case VIDIOC_DQBUF: {
      auto* b = static_cast<v4l2_buffer*>(arg);
      if (b->type != kCapture || b->memory != V4L2_MEMORY_MMAP) return err(EINVAL);
      if (owner_ != fd) return err(EINVAL);
      if (request == VIDIOC_DQBUF) {
        if (!streaming_) return err(EINVAL);
        if (eio_next_) {
          eio_next_ = false;
          return err(EIO);
        }
        make_frames_locked();
        if (done_.empty()) return err(EAGAIN);  // the driver's fd is non-blocking
        b->index = uint32_t(done_.front());
        done_.erase(done_.begin());
      }
      if (b->index >= buffers_.size()) return err(EINVAL);
      Buffer& buf = buffers_[b->index];
      if (request == VIDIOC_QBUF) {
        if (buf.queued || buf.done) return err(EINVAL);
        buf.queued = true;
        queue_.push_back(int(b->index));
      } else if (request == VIDIOC_DQBUF) {
        buf.done = false;
      }
      const uint32_t index = b->index;
      std::memset(b, 0, sizeof *b);
      b->index = index;
      b->type = kCapture;
      b->memory = V4L2_MEMORY_MMAP;
      b->length = uint32_t(buf.data.size());
      b->m.offset = index * kOffsetStep;
      b->bytesused = buf.bytesused;
      b->sequence = buf.sequence;
      b->timestamp = buf.timestamp;
      b->field = V4L2_FIELD_NONE;
      b->flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC | (buf.mapped ? V4L2_BUF_FLAG_MAPPED : 0) |
                 (buf.queued ? V4L2_BUF_FLAG_QUEUED : 0) | (buf.done ? V4L2_BUF_FLAG_DONE : 0) |
                 (request == VIDIOC_DQBUF ? buf.flags : 0);
      return 0;
    }
    case VIDIOC_STREAMON:
    case VIDIOC_STREAMOFF: {
      if (*static_cast<int*>(arg) != int(kCapture)) return err(EINVAL);
      if (owner_ != fd || buffers_.empty()) return err(EINVAL);
      if (request == VIDIOC_STREAMON) {
        if (!streaming_) {
          streaming_ = true;
          next_frame_ = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                           std::chrono::duration<double>(1.0 / o_.fps));
        }
      } else {
        // Every buffer comes back to the application, neither queued nor done.
        streaming_ = false;
        queue_.clear();
        done_.clear();
        for (Buffer& b : buffers_) b.queued = b.done = false;
      }
      return 0;
    }
    case VIDIOC_QUERYCTRL: {
      auto* q = static_cast<v4l2_queryctrl*>(arg);
      const uint32_t id = q->id;
      std::memset(q, 0, sizeof *q);
      q->id = id;
      q->step = 1;
      if (id == V4L2_CID_EXPOSURE_AUTO) {
        q->type = V4L2_CTRL_TYPE_MENU;
        q->maximum = V4L2_EXPOSURE_APERTURE_PRIORITY;
        q->default_value = V4L2_EXPOSURE_APERTURE_PRIORITY;
      } else if (id == V4L2_CID_EXPOSURE_ABSOLUTE) {
        q->type = V4L2_CTRL_TYPE_INTEGER;
        q->minimum = 1;
        q->maximum = 10000;
        q->default_value = 100;
        if (exposure_auto_ != V4L2_EXPOSURE_MANUAL) q->flags = V4L2_CTRL_FLAG_INACTIVE;
      } else if (id == V4L2_CID_GAIN) {
        q->type = V4L2_CTRL_TYPE_INTEGER;
        q->maximum = 255;
        q->default_value = 32;
      } else {
        return err(EINVAL);
      }
      return 0;
    }
    case VIDIOC_G_CTRL:
    case VIDIOC_S_CTRL: {
      auto* c = static_cast<v4l2_control*>(arg);
      int* v = c->id == V4L2_CID_EXPOSURE_AUTO       ? &exposure_auto_
               : c->id == V4L2_CID_EXPOSURE_ABSOLUTE ? &exposure_
               : c->id == V4L2_CID_GAIN              ? &gain_
                                                     : nullptr;
      if (!v) return err(EINVAL);
      if (request == VIDIOC_G_CTRL) {
        c->value = *v;
        return 0;
      }
      if (c->id == V4L2_CID_EXPOSURE_AUTO) {
        if (c->value != V4L2_EXPOSURE_MANUAL && c->value != V4L2_EXPOSURE_APERTURE_PRIORITY)
          return err(EINVAL);
      } else if (c->value < (c->id == V4L2_CID_GAIN ? 0 : 1) ||
                 c->value > (c->id == V4L2_CID_GAIN ? 255 : 10000)) {
        return err(ERANGE);
      }
      *v = c->value;
      return 0;
    }
    default:
      return err(ENOTTY);  // what the kernel says to an ioctl it does not know
  }
}

void* V4l2SimDevice::mmap(size_t length, int prot, int flags, int fd, off_t offset) {
  std::lock_guard lock(m_);
  auto it = fds_.find(fd);
  if (it == fds_.end()) return errno = EBADF, MAP_FAILED;
  if (!plugged_ || it->second.dead) return errno = ENODEV, MAP_FAILED;
  if (!(flags & MAP_SHARED) || !(prot & PROT_READ) || offset % kOffsetStep != 0)
    return errno = EINVAL, MAP_FAILED;
  const size_t i = size_t(offset) / kOffsetStep;
  if (i >= buffers_.size() || length == 0 || length > buffers_[i].data.size())
    return errno = EINVAL, MAP_FAILED;
  ++buffers_[i].mapped;
  return buffers_[i].data.data();
}

int V4l2SimDevice::munmap(void* addr, size_t) {
  std::lock_guard lock(m_);
  for (Buffer& b : buffers_)
    if (b.data.data() == addr && b.mapped > 0) {
      --b.mapped;
      if (owner_ < 0) free_buffers_locked();
      return 0;
    }
  return err(EINVAL);
}

int V4l2SimDevice::poll(pollfd* fds, nfds_t n, int timeout_ms) {
  if (n != 1) return err(EINVAL);
  pollfd& p = fds[0];
  std::unique_lock lock(m_);
  const auto deadline = Clock::now() + std::chrono::milliseconds(std::max(0, timeout_ms));
  for (;;) {
    p.revents = 0;
    auto it = fds_.find(p.fd);
    if (it == fds_.end()) {
      p.revents = POLLNVAL;
      return 1;
    }
    // vb2: an error when unplugged or not streaming.
    if (!plugged_ || it->second.dead || !streaming_ || owner_ != p.fd) {
      p.revents = POLLERR;
      return 1;
    }
    make_frames_locked();
    if (!done_.empty()) {
      p.revents = p.events & (POLLIN | POLLRDNORM);
      return 1;
    }
    const auto now = Clock::now();
    if (now >= deadline) return 0;
    auto wake = deadline;
    if (!trigger_mode_ && !quiet_ && !queue_.empty()) wake = std::min(wake, next_frame_);
    // A trigger's notify is not under m_ and may come just before the wait.
    if (trigger_mode_) wake = std::min(wake, now + std::chrono::milliseconds(20));
    cv_.wait_until(lock, wake);
  }
}

void V4l2SimDevice::make_frames_locked() {
  if (!streaming_ || !plugged_ || quiet_) return;
  const auto now = Clock::now();
  const auto period =
      std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1.0 / o_.fps));
  if (trigger_mode_) {
    std::vector<std::pair<Clock::time_point, double>> edges;
    {
      std::lock_guard t(trig_m_);
      edges.swap(triggers_);
    }
    std::vector<std::pair<Clock::time_point, double>> later;
    for (const auto& [exposed, pan] : edges) {
      // Complete one frame time after its exposure started.
      const auto complete = exposed + period;
      if (complete > now) {
        later.emplace_back(exposed, pan);
        continue;
      }
      ++sequence_;
      if (queue_.empty()) continue;  // no buffer: the frame is lost, as on a device
      const int i = queue_.front();
      queue_.erase(queue_.begin());
      render_into_locked(buffers_[size_t(i)], complete, pan);
      done_.push_back(i);
    }
    if (!later.empty()) {
      std::lock_guard t(trig_m_);
      triggers_.insert(triggers_.begin(), later.begin(), later.end());
    }
    return;
  }
  if (now < next_frame_) return;
  // Frames that came due while nobody read: only the last ones find buffers.
  const auto due = 1 + (now - next_frame_) / period;
  const auto skip = std::max<int64_t>(0, int64_t(due) - int64_t(queue_.size()));
  sequence_ += uint32_t(skip);
  auto when = next_frame_ + skip * period;
  for (int64_t k = skip; k < due; ++k, when += period) {
    ++sequence_;
    const int i = queue_.front();
    queue_.erase(queue_.begin());
    double pan = pan_deg_;
    {
      std::lock_guard t(trig_m_);
      if (pan_at_) pan = pan_at_(when - period);  // where the exposure started
    }
    render_into_locked(buffers_[size_t(i)], when, pan);
    done_.push_back(i);
  }
  next_frame_ += due * period;
}

void V4l2SimDevice::render_into_locked(Buffer& b, Clock::time_point when, double pan_deg) {
  b.queued = false;
  b.done = true;
  b.sequence = sequence_;
  // The exposure started one frame time before the frame was complete.
  b.timestamp = to_timeval(when - std::chrono::duration_cast<Clock::duration>(
                                      std::chrono::duration<double>(1.0 / o_.fps)));
  b.flags = (error_every_ > 0 && sequence_ % uint32_t(error_every_) == 0) ? V4L2_BUF_FLAG_ERROR : 0;
  if (on_frame_) on_frame_(sequence_, pan_deg);
  const long key = std::lround(pan_deg * 1000);
  auto it = rendered_.find(key);
  if (it == rendered_.end()) {
    if (rendered_.size() > 16) rendered_.clear();
    it = rendered_.emplace(key, source_(pan_deg)).first;
  }
  cv::Mat img;
  if (it->second.size() == size_)
    img = it->second.clone();
  else
    cv::resize(it->second, img, size_, 0, 0, cv::INTER_AREA);
  const double exposure = exposure_auto_ == V4L2_EXPOSURE_MANUAL ? exposure_ / 100.0 : 1.0;
  img.convertTo(img, -1, exposure * gain_ / 32.0);
  if (pixelformat_ == V4L2_PIX_FMT_YUYV) {
    pack_yuyv(img, b.data.data());
    b.bytesused = uint32_t(size_.area() * 2);
    return;
  }
  std::vector<uint8_t> jpeg;
  cv::imencode(".jpg", img, jpeg, {cv::IMWRITE_JPEG_QUALITY, 92});
  size_t n = std::min(jpeg.size(), b.data.size());
  if (truncate_every_ > 0 && sequence_ % uint32_t(truncate_every_) == 0) n /= 3;
  std::memcpy(b.data.data(), jpeg.data(), n);
  b.bytesused = uint32_t(n);
}

void V4l2SimDevice::set_pan_deg(double pan_deg) {
  std::lock_guard lock(m_);
  pan_deg_ = pan_deg;
}

void V4l2SimDevice::set_pan_source(std::function<double(Clock::time_point)> pan_at) {
  std::lock_guard t(trig_m_);
  pan_at_ = std::move(pan_at);
}

void V4l2SimDevice::on_frame(std::function<void(uint32_t, double)> hook) {
  std::lock_guard lock(m_);
  on_frame_ = std::move(hook);
}

void V4l2SimDevice::set_trigger_mode(bool on) {
  std::lock_guard lock(m_);
  trigger_mode_ = on;
  std::lock_guard t(trig_m_);
  triggers_.clear();
  next_frame_ = Clock::now();
}

void V4l2SimDevice::trigger() {
  {
    std::lock_guard t(trig_m_);
    if (trigger_mode_ && streaming_) {
      std::uniform_real_distribution<double> jitter(-o_.trigger_jitter_s, o_.trigger_jitter_s);
      const double latency = std::max(0.0, o_.trigger_latency_s + jitter(trigger_rng_));
      const auto exposed = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                              std::chrono::duration<double>(latency));
      triggers_.emplace_back(exposed, pan_at_ ? pan_at_(exposed) : pan_deg_.load());
    }
  }
  cv_.notify_all();
}

void V4l2SimDevice::unplug() {
  {
    std::lock_guard lock(m_);
    plugged_ = false;
    for (auto& [fd, f] : fds_) f.dead = true;
    streaming_ = false;
  }
  cv_.notify_all();
}

void V4l2SimDevice::replug() {
  std::lock_guard lock(m_);
  plugged_ = true;
}

void V4l2SimDevice::go_quiet(bool quiet) {
  std::lock_guard lock(m_);
  quiet_ = quiet;
  next_frame_ = Clock::now();
}

void V4l2SimDevice::fail_next_dequeue() {
  std::lock_guard lock(m_);
  eio_next_ = true;
}

void V4l2SimDevice::flag_error_every(int n) {
  std::lock_guard lock(m_);
  error_every_ = n;
}

void V4l2SimDevice::truncate_jpeg_every(int n) {
  std::lock_guard lock(m_);
  truncate_every_ = n;
}

uint32_t V4l2SimDevice::frames_made() const {
  std::lock_guard lock(m_);
  return sequence_;
}

int V4l2SimDevice::open_fds() const {
  std::lock_guard lock(m_);
  return int(fds_.size());
}

int V4l2SimDevice::mapped_buffers() const {
  std::lock_guard lock(m_);
  int n = 0;
  for (const Buffer& b : buffers_) n += b.mapped > 0;
  return n;
}

}  // namespace scanrig::sim
