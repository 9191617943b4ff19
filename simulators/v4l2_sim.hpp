// A simulated V4L2 capture device behind the driver's system-call seam. It
// keeps the ioctls' real semantics — formats adjusted by S_FMT, EINVAL for a
// wrong buffer type or index, EBUSY for a format change while buffers exist,
// EAGAIN from a non-blocking DQBUF, ERANGE for a control out of range, EIO,
// ENODEV once unplugged — and serves frames rendered for the head's current
// pan angle, free-running at its frame rate or one per external trigger.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <vector>

#include "core/camera.hpp"
#include "drivers/v4l2/syscalls.hpp"
#include "simulators/station.hpp"

namespace scanrig::sim {

struct V4l2SimOptions {
  std::string path = "/dev/video-sim0";
  std::vector<cv::Size> sizes{{1536, 1024}, {768, 512}};  // offered, largest first
  double fps = 15;
  uint32_t seed = 1;
  // From a trigger edge to the start of the exposure: a machine-vision
  // camera's few milliseconds, drawn uniformly within the jitter each time.
  // The frame is complete (and can be dequeued) one frame time later.
  double trigger_latency_s = 0.002, trigger_jitter_s = 0.0005;
};

// Renders the view at a pan angle (BGR, at the largest offered size or any
// size: the device resizes). Called once per distinct angle.
using FrameSource = std::function<cv::Mat(double pan_deg)>;

// The world simulator's view from a camera on the head: `lens` gives the
// intrinsics and size, `mount` where the camera sits; each pan angle is
// rendered as render_photo would (the scene is shared, not copied).
FrameSource world_view(std::shared_ptr<const Scene> scene, const OpenCvCamera& lens,
                       const CameraMount& mount, const PhotoEffects& effects, int threads = 0);

class V4l2SimDevice final : public V4l2Syscalls {
 public:
  V4l2SimDevice(FrameSource source, V4l2SimOptions options = {});
  ~V4l2SimDevice() override;

  // The system calls.
  int open(const char* path, int flags) override;
  int close(int fd) override;
  int ioctl(int fd, unsigned long request, void* arg) override;
  void* mmap(size_t length, int prot, int flags, int fd, off_t offset) override;
  int munmap(void* addr, size_t length) override;
  int poll(pollfd* fds, nfds_t n, int timeout_ms) override;

  // The world around it.
  void set_pan_deg(double pan_deg);
  // Where the head points at a time, asked for each exposure's start
  // (instead of set_pan_deg): the simulated rig reads the scanner
  // simulator's head. A triggered exposure starts a little after its edge,
  // so the head is asked a few milliseconds ahead.
  void set_pan_source(std::function<double(std::chrono::steady_clock::time_point)> pan_at);
  // Called for every frame made, with its sequence number and the pan angle
  // it shows (the simulated rig's ground truth).
  void on_frame(std::function<void(uint32_t sequence, double pan_deg)> hook);
  void set_trigger_mode(bool on);  // frames only on trigger()
  void trigger();                  // the trigger input's edge: expose one frame now
  // Faults.
  void unplug();                    // every call on open fds: ENODEV; open: ENOENT
  void replug();                    // the device is back (old fds stay dead)
  void go_quiet(bool quiet);        // streaming, but no frames come
  void fail_next_dequeue();         // one DQBUF returns EIO (signal lost)
  void flag_error_every(int n);     // every nth frame has V4L2_BUF_FLAG_ERROR
  void truncate_jpeg_every(int n);  // every nth MJPEG frame is cut short

  uint32_t frames_made() const;
  int open_fds() const;
  int mapped_buffers() const;

 private:
  struct Buffer {
    std::vector<uint8_t> data;
    bool queued = false, done = false;
    int mapped = 0;
    uint32_t bytesused = 0, sequence = 0, flags = 0;
    timeval timestamp{};
  };
  struct Fd {
    bool dead = false;  // opened before an unplug
    bool nonblocking = false;
  };
  int do_ioctl(int fd, unsigned long request, void* arg);
  void make_frames_locked();
  void render_into_locked(Buffer& b, std::chrono::steady_clock::time_point when, double pan_deg);
  void free_buffers_locked();
  uint32_t image_size_locked() const;

  FrameSource source_;
  V4l2SimOptions o_;
  mutable std::mutex m_;
  std::condition_variable cv_;
  std::map<int, Fd> fds_;
  int next_fd_ = 1000;
  int owner_ = -1;  // the fd that owns the buffers
  bool plugged_ = true, quiet_ = false;
  // Read by trigger() without m_: a trigger edge never waits for a frame
  // being rendered (under m_), as a real camera's input does not.
  std::atomic<bool> trigger_mode_{false}, streaming_{false};
  bool eio_next_ = false;
  int error_every_ = 0, truncate_every_ = 0;
  uint32_t pixelformat_;
  cv::Size size_;
  std::vector<Buffer> buffers_;
  std::vector<int> queue_;  // queued buffer indices, in order
  std::vector<int> done_;   // filled, waiting for DQBUF, in order
  std::mutex trig_m_;       // after m_ when both are held
  // Exposures triggered, by their start, with the pan angle then.
  std::vector<std::pair<std::chrono::steady_clock::time_point, double>> triggers_;
  std::function<double(std::chrono::steady_clock::time_point)> pan_at_;  // under trig_m_
  std::mt19937 trigger_rng_;                                             // under trig_m_
  std::function<void(uint32_t, double)> on_frame_;
  std::chrono::steady_clock::time_point next_frame_{};
  uint32_t sequence_ = 0;
  std::atomic<double> pan_deg_{0};
  std::map<long, cv::Mat> rendered_;  // by pan angle in millidegrees
  int exposure_auto_ = 3, exposure_ = 100, gain_ = 32;
};

}  // namespace scanrig::sim
