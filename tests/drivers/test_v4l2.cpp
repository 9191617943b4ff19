// The V4L2 camera driver against the simulated V4L2 device behind the
// system-call seam (and against /dev/video0 when the machine has one):
// format negotiation, MJPEG and YUYV decoding, fresh frames on demand,
// triggers, controls, and every fault the device can show.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <linux/videodev2.h>
#include <sys/mman.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <thread>

#include "drivers/v4l2/camera.hpp"
#include "simulators/v4l2_sim.hpp"

namespace scanrig {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

// A picture whose colour says the pan angle, with detail for the codecs.
cv::Mat pattern(double pan_deg) {
  cv::Mat img(480, 640, CV_8UC3);
  const int base = static_cast<int>(pan_deg) % 200;
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x)
      img.at<cv::Vec3b>(y, x) =
          cv::Vec3b(uchar(base + (x / 40) % 2 * 20), uchar(60 + y / 8), uchar(40 + x / 8));
  return img;
}

sim::V4l2SimOptions small_device(double fps = 30) {
  sim::V4l2SimOptions o;
  o.sizes = {{640, 480}, {320, 240}};
  o.fps = fps;
  return o;
}

double mean_abs_diff(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat d;
  cv::absdiff(a, b, d);
  const cv::Scalar m = cv::mean(d);
  return (m[0] + m[1] + m[2]) / 3;
}

TEST(V4l2Sim, NegotiatesAndDecodesMjpegAndYuyv) {
  sim::V4l2SimDevice dev(pattern, small_device());
  dev.set_pan_deg(30);
  auto cam = make_v4l2_camera("/dev/video-sim0", dev);
  auto f = cam->open({640, 480, PixelFormat::kMjpeg});
  ASSERT_TRUE(f) << f.error().message;
  auto frame = cam->capture(1s);
  ASSERT_TRUE(frame) << frame.error().message;
  ASSERT_EQ(frame->bgr.size(), cv::Size(640, 480));
  EXPECT_LT(mean_abs_diff(frame->bgr, pattern(30)), 3.0);

  f = cam->open({320, 240, PixelFormat::kYuyv});
  ASSERT_TRUE(f) << f.error().message;
  frame = cam->capture(1s);
  ASSERT_TRUE(frame) << frame.error().message;
  cv::Mat expected;
  cv::resize(pattern(30), expected, {320, 240}, 0, 0, cv::INTER_AREA);
  ASSERT_EQ(frame->bgr.size(), cv::Size(320, 240));
  EXPECT_LT(mean_abs_diff(frame->bgr, expected), 3.0);
  EXPECT_EQ(cam->stats().frames, 2u);
}

TEST(V4l2Sim, ASizeOrDeviceItCannotHaveIsAnErrorNamingBoth) {
  sim::V4l2SimDevice dev(pattern, small_device());
  auto cam = make_v4l2_camera("/dev/video-sim0", dev);
  auto f = cam->open({1000, 700, PixelFormat::kMjpeg});
  ASSERT_FALSE(f);
  EXPECT_NE(
      f.error().message.find(
          "asked for MJPG 1000x700, the device offers MJPG 640x480 (sizes: 640x480, 320x240)"),
      std::string::npos)
      << f.error().message;
  EXPECT_EQ(dev.open_fds(), 0) << "a failed open must not keep the device";
  auto other = make_v4l2_camera("/dev/video7", dev)->open({640, 480, PixelFormat::kMjpeg});
  ASSERT_FALSE(other);
  EXPECT_NE(other.error().message.find("/dev/video7"), std::string::npos);
}

TEST(V4l2Sim, CaptureGivesAFrameExposedAfterTheRequest) {
  sim::V4l2SimDevice dev(pattern, small_device(30));
  dev.set_pan_deg(10);
  auto cam = make_v4l2_camera("/dev/video-sim0", dev);
  ASSERT_TRUE(cam->open({640, 480, PixelFormat::kMjpeg}));
  std::this_thread::sleep_for(300ms);  // every buffer now holds an old view
  dev.set_pan_deg(100);                // the head has turned
  const auto asked = Clock::now();
  auto frame = cam->capture(1s);
  ASSERT_TRUE(frame) << frame.error().message;
  EXPECT_GE(frame->exposed, asked - 1ms);
  EXPECT_LT(frame->exposed - asked, 200ms);
  EXPECT_LT(mean_abs_diff(frame->bgr, pattern(100)), 3.0) << "a stale view from before the turn";
}

// A host too slow for its camera's frame rate (here every frame costs the
// device 45 ms at 30 fps; an emulated or loaded head): there is always a
// frame waiting, and handing back the stale ones must still end. capture()
// keeps to its timeout, with a frame or an error. (The hook stops being
// slow after 150 frames, so a capture that never ends shows as a slow one.)
TEST(V4l2Sim, ACameraFasterThanItsHostCannotHoldCaptureBeyondItsTimeout) {
  sim::V4l2SimDevice dev(pattern, small_device(30));
  std::atomic<int> frames{0};
  dev.on_frame([&](uint32_t, double) {
    if (++frames < 150) std::this_thread::sleep_for(45ms);
  });
  auto cam = make_v4l2_camera("/dev/video-sim0", dev);
  ASSERT_TRUE(cam->open({640, 480, PixelFormat::kMjpeg}));
  std::this_thread::sleep_for(200ms);
  const auto t0 = Clock::now();
  auto frame = cam->capture(500ms);
  const auto took = Clock::now() - t0;
  EXPECT_LT(took, 2s) << "capture(500 ms) took "
                      << std::chrono::duration_cast<std::chrono::milliseconds>(took).count()
                      << " ms";
  if (frame) {
    EXPECT_GE(frame->exposed, t0 - 1ms);
  }
}

TEST(V4l2Sim, ExposureAndGainAreAppliedClampedAndVisible) {
  sim::V4l2SimDevice dev([](double) { return cv::Mat(480, 640, CV_8UC3, cv::Scalar(50, 50, 50)); },
                         small_device());
  auto cam = make_v4l2_camera("/dev/video-sim0", dev);
  ASSERT_TRUE(cam->open({640, 480, PixelFormat::kYuyv}));
  auto e = cam->set_exposure_us(20000);
  ASSERT_TRUE(e) << e.error().message;
  EXPECT_DOUBLE_EQ(*e, 20000);  // 200 units of 100 us
  auto frame = cam->capture(1s);
  ASSERT_TRUE(frame);
  EXPECT_NEAR(cv::mean(frame->bgr)[1], 100, 4);       // twice the 10 ms reference
  EXPECT_DOUBLE_EQ(*cam->set_exposure_us(5e6), 1e6);  // the device's longest
  EXPECT_DOUBLE_EQ(*cam->set_gain(1000), 255);
  EXPECT_DOUBLE_EQ(*cam->set_gain(16), 16);
  ASSERT_TRUE(cam->set_exposure_us(10000));
  frame = cam->capture(1s);
  ASSERT_TRUE(frame);
  EXPECT_NEAR(cv::mean(frame->bgr)[1], 25, 3);  // half the gain
}

TEST(V4l2Sim, TriggerModeGivesOneFramePerTrigger) {
  sim::V4l2SimDevice dev(pattern, small_device());
  dev.set_trigger_mode(true);
  auto cam = make_v4l2_camera("/dev/video-sim0", dev);
  ASSERT_TRUE(cam->open({640, 480, PixelFormat::kMjpeg}));
  const auto t0 = Clock::now();
  auto none = cam->next_frame(100ms);
  ASSERT_FALSE(none);
  EXPECT_NE(none.error().message.find("no frame within 100 ms"), std::string::npos);
  EXPECT_LT(Clock::now() - t0, 400ms);
  Clock::time_point fired;
  std::jthread trigger([&] {
    std::this_thread::sleep_for(50ms);
    fired = Clock::now();
    dev.trigger();
  });
  auto frame = cam->next_frame(1s);
  ASSERT_TRUE(frame) << frame.error().message;
  trigger.join();
  // The exposure starts a camera's latency after the edge (2 +- 0.5 ms).
  const auto lag = frame->exposed - fired;
  EXPECT_GT(lag, 1ms);
  EXPECT_LT(lag, 5ms);
  EXPECT_FALSE(cam->next_frame(100ms)) << "one trigger, one frame";
}

TEST(V4l2Sim, ATriggeredFrameShowsWhereTheHeadIsWhenTheExposureStarts) {
  // A head turning at 100 deg/s: the 2 ms from the edge to the exposure
  // are 0.2 deg, which a camera that looked at the edge would not show.
  sim::V4l2SimOptions o = small_device();
  o.trigger_jitter_s = 0;
  sim::V4l2SimDevice dev(pattern, o);
  const auto t0 = Clock::now();
  dev.set_pan_source(
      [t0](Clock::time_point t) { return 100.0 * std::chrono::duration<double>(t - t0).count(); });
  std::vector<double> shown;
  dev.on_frame([&](uint32_t, double pan) { shown.push_back(pan); });
  dev.set_trigger_mode(true);
  auto cam = make_v4l2_camera("/dev/video-sim0", dev);
  ASSERT_TRUE(cam->open({640, 480, PixelFormat::kMjpeg}));
  std::this_thread::sleep_for(20ms);
  auto deg_at = [t0](Clock::time_point t) {
    return 100.0 * std::chrono::duration<double>(t - t0).count();
  };
  const auto before = Clock::now();
  dev.trigger();
  const auto after = Clock::now();
  auto frame = cam->next_frame(1s);
  ASSERT_TRUE(frame) << frame.error().message;
  ASSERT_EQ(shown.size(), 1u);
  // The edge came between `before` and `after`; the exposure 2 ms later.
  EXPECT_GE(shown[0], deg_at(before) + 0.2 - 1e-6);
  EXPECT_LE(shown[0], deg_at(after) + 0.2 + 1e-6);
  // And its timestamp is that exposure's start.
  EXPECT_NEAR(deg_at(frame->exposed), shown[0], 0.01);
}

TEST(V4l2Sim, SurvivesDamagedFramesLostSignalAndAQuietDevice) {
  sim::V4l2SimDevice dev(pattern, small_device(60));
  dev.flag_error_every(3);
  dev.truncate_jpeg_every(4);
  auto cam = make_v4l2_camera("/dev/video-sim0", dev);
  ASSERT_TRUE(cam->open({640, 480, PixelFormat::kMjpeg}));
  for (int i = 0; i < 8; ++i) {
    auto f = cam->next_frame(1s);
    ASSERT_TRUE(f) << f.error().message;
    EXPECT_NE(f->sequence % 3, 0u);
    EXPECT_NE(f->sequence % 4, 0u);
  }
  EXPECT_GE(cam->stats().damaged, 4u);
  dev.flag_error_every(0);
  dev.truncate_jpeg_every(0);

  dev.fail_next_dequeue();  // EIO: the signal was lost
  ASSERT_TRUE(cam->capture(1s));
  EXPECT_GE(cam->stats().restarts, 1u);

  dev.go_quiet(true);
  for (int i = 0; i < 3; ++i) {
    const auto t0 = Clock::now();
    auto f = cam->capture(150ms);
    ASSERT_FALSE(f);
    EXPECT_LT(Clock::now() - t0, 600ms);
  }
  EXPECT_EQ(cam->stats().timeouts, 3u);
  EXPECT_GE(cam->stats().restarts, 2u);
  dev.go_quiet(false);
  auto back = cam->capture(1s);
  ASSERT_TRUE(back) << back.error().message;
}

TEST(V4l2Sim, UnpluggedIsReportedAndTheCameraReopensWhenItIsBack) {
  sim::V4l2SimDevice dev(pattern, small_device());
  V4l2Options o;
  o.reopen_every = 50ms;
  {
    auto cam = make_v4l2_camera("/dev/video-sim0", dev, o);
    ASSERT_TRUE(cam->open({640, 480, PixelFormat::kMjpeg}));
    ASSERT_TRUE(cam->capture(1s));
    dev.unplug();
    const auto t0 = Clock::now();
    auto f = cam->capture(5s);
    ASSERT_FALSE(f);
    EXPECT_NE(f.error().message.find("unplugged"), std::string::npos) << f.error().message;
    EXPECT_LT(Clock::now() - t0, 1s) << "an unplugged camera is said at once, not at the timeout";
    EXPECT_EQ(dev.mapped_buffers(), 0) << "the buffers of a dead device are let go";
    std::this_thread::sleep_for(60ms);
    EXPECT_FALSE(cam->capture(200ms)) << "still unplugged";
    dev.replug();
    std::this_thread::sleep_for(60ms);
    auto again = cam->capture(1s);
    ASSERT_TRUE(again) << again.error().message;
    EXPECT_GE(cam->stats().reopens, 1u);
    EXPECT_EQ(dev.open_fds(), 1);
  }
  EXPECT_EQ(dev.open_fds(), 0);
  EXPECT_EQ(dev.mapped_buffers(), 0);
}

TEST(V4l2Sim, IoctlsKeepTheirKernelSemantics) {
  sim::V4l2SimDevice dev(pattern, small_device());
  EXPECT_EQ(dev.open("/dev/video-sim0", O_RDONLY), -1);
  const int fd = dev.open("/dev/video-sim0", O_RDWR | O_NONBLOCK);
  ASSERT_GE(fd, 0);
  auto fails_with = [&](unsigned long req, void* arg, int e) {
    errno = 0;
    return dev.ioctl(fd, req, arg) == -1 && errno == e;
  };
  v4l2_format fmt{};
  fmt.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
  EXPECT_TRUE(fails_with(VIDIOC_S_FMT, &fmt, EINVAL));
  fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  fmt.fmt.pix.pixelformat = v4l2_fourcc('R', 'G', 'B', '3');
  fmt.fmt.pix.width = 300;
  fmt.fmt.pix.height = 200;
  ASSERT_EQ(dev.ioctl(fd, VIDIOC_S_FMT, &fmt), 0);  // adjusted, not refused
  EXPECT_EQ(fmt.fmt.pix.pixelformat, uint32_t(V4L2_PIX_FMT_MJPEG));
  EXPECT_EQ(fmt.fmt.pix.width, 320u);
  v4l2_requestbuffers req{};
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_USERPTR;
  req.count = 4;
  EXPECT_TRUE(fails_with(VIDIOC_REQBUFS, &req, EINVAL));
  req.memory = V4L2_MEMORY_MMAP;
  ASSERT_EQ(dev.ioctl(fd, VIDIOC_REQBUFS, &req), 0);
  EXPECT_TRUE(fails_with(VIDIOC_S_FMT, &fmt, EBUSY));
  v4l2_buffer b{};
  b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  b.memory = V4L2_MEMORY_MMAP;
  b.index = 9;
  EXPECT_TRUE(fails_with(VIDIOC_QUERYBUF, &b, EINVAL));
  b.index = 0;
  EXPECT_TRUE(fails_with(VIDIOC_DQBUF, &b, EINVAL));  // not streaming
  ASSERT_EQ(dev.ioctl(fd, VIDIOC_QBUF, &b), 0);
  EXPECT_TRUE(fails_with(VIDIOC_QBUF, &b, EINVAL));  // queued already
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  ASSERT_EQ(dev.ioctl(fd, VIDIOC_STREAMON, &type), 0);
  EXPECT_TRUE(fails_with(VIDIOC_DQBUF, &b, EAGAIN));  // nothing exposed yet
  v4l2_control c{V4L2_CID_GAIN, 999};
  EXPECT_TRUE(fails_with(VIDIOC_S_CTRL, &c, ERANGE));
  c.id = V4L2_CID_HUE;
  EXPECT_TRUE(fails_with(VIDIOC_S_CTRL, &c, EINVAL));
  EXPECT_TRUE(fails_with(VIDIOC_LOG_STATUS, &c, ENOTTY));
  EXPECT_EQ(dev.mmap(4096, PROT_READ, MAP_PRIVATE, fd, 0), MAP_FAILED);
  dev.unplug();
  EXPECT_TRUE(fails_with(VIDIOC_QUERYCAP, &c, ENODEV));
  EXPECT_EQ(dev.close(fd), 0);
  EXPECT_EQ(dev.close(fd), -1);
}

TEST(V4l2Sim, ServesTheWorldSimulatorsViewAtThePanAngle) {
  sim::StationOptions so;
  so.render_photos = false;
  so.photos = 2;
  const sim::Station st = sim::simulate_station(so);
  auto scene = std::make_shared<sim::Scene>(sim::make_world(so.scene, so.seed));
  OpenCvCamera lens = st.shots[0].truth;
  lens.width = 192;
  lens.height = 128;
  lens.K.topRows(2) *= 0.125;
  CameraMount mount;
  sim::V4l2SimOptions vo;
  vo.sizes = {{192, 128}};
  sim::V4l2SimDevice dev(sim::world_view(scene, lens, mount, sim::clean_effects(), 1), vo);
  auto cam = make_v4l2_camera(vo.path, dev);
  ASSERT_TRUE(cam->open({192, 128, PixelFormat::kYuyv}));
  dev.set_pan_deg(0);
  auto a = cam->capture(2s);
  dev.set_pan_deg(90);
  auto b = cam->capture(2s);
  ASSERT_TRUE(a && b);
  EXPECT_GT(mean_abs_diff(a->bgr, b->bgr), 5.0) << "turning the head must change the view";
}

// The real thing, when this machine has a camera.
TEST(V4l2Device, CapturesFromDevVideo0WhenPresent) {
  if (!std::filesystem::exists("/dev/video0")) GTEST_SKIP() << "no /dev/video0 here";
  auto cam = make_v4l2_camera("/dev/video0", kernel_v4l2());
  Result<CameraFormat> f = cam->open({640, 480, PixelFormat::kMjpeg});
  if (!f) f = cam->open({640, 480, PixelFormat::kYuyv});
  if (!f) GTEST_SKIP() << "/dev/video0 offers neither 640x480 format: " << f.error().message;
  auto frame = cam->capture(3s);
  ASSERT_TRUE(frame) << frame.error().message;
  EXPECT_EQ(frame->bgr.cols, 640);
}

}  // namespace
}  // namespace scanrig
