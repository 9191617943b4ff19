// The remote-device protocol: the real V4L2 driver and the GPIO helpers in
// this process, the simulated camera and chip behind a device server, over
// a Unix socket, as the daemon meets the simulated rig.
#include <gtest/gtest.h>
#include <linux/videodev2.h>
#include <unistd.h>

#include <filesystem>
#include <thread>

#include "drivers/remote/remote.hpp"
#include "drivers/remote/wire.hpp"
#include "drivers/transport.hpp"
#include "drivers/v4l2/camera.hpp"
#include "simulators/device_server.hpp"
#include "simulators/gpio_sim.hpp"
#include "simulators/v4l2_sim.hpp"

namespace scanrig {
namespace {

using namespace std::chrono_literals;

cv::Mat flat(double pan_deg) {
  return cv::Mat(240, 320, CV_8UC3, cv::Scalar(40, 80, std::min(250.0, 100 + pan_deg)));
}

std::string socket_path(const char* name) {
  return (std::filesystem::temp_directory_path() /
          (std::string("scanrig-remote-") + name + "-" + std::to_string(::getpid())))
      .string();
}

sim::V4l2SimOptions small() {
  sim::V4l2SimOptions o;
  o.sizes = {{320, 240}};
  o.fps = 30;
  return o;
}

TEST(RemoteDevice, TheV4l2DriverCapturesThroughTheServer) {
  sim::V4l2SimDevice dev(flat, small());
  dev.set_pan_deg(50);
  const auto path = socket_path("v4l2");
  auto server = sim::DeviceServer::listen(path, &dev, nullptr);
  ASSERT_TRUE(server) << server.error().message;
  auto sys = make_remote_v4l2(path);
  auto cam = make_v4l2_camera("/dev/video-sim0", *sys);
  auto f = cam->open({320, 240, PixelFormat::kMjpeg});
  ASSERT_TRUE(f) << f.error().message;
  EXPECT_EQ(dev.mapped_buffers(), 4);
  for (int k = 0; k < 3; ++k) {
    auto frame = cam->capture(2s);
    ASSERT_TRUE(frame) << frame.error().message;
    ASSERT_EQ(frame->bgr.size(), cv::Size(320, 240));
    EXPECT_NEAR(frame->bgr.at<cv::Vec3b>(120, 160)[2], 150, 3);
  }
  // A wrong device path is the device's own error, passed through.
  auto other = make_v4l2_camera("/dev/video7", *sys);
  auto g = other->open({320, 240, PixelFormat::kMjpeg});
  ASSERT_FALSE(g);
  EXPECT_NE(g.error().message.find("/dev/video7"), std::string::npos) << g.error().message;
  cam->close();
  EXPECT_EQ(dev.mapped_buffers(), 0);
  EXPECT_EQ(dev.open_fds(), 0);
}

TEST(RemoteDevice, ALostServerIsAnUnpluggedCameraThatComesBack) {
  sim::V4l2SimDevice dev(flat, small());
  const auto path = socket_path("replug");
  auto server = sim::DeviceServer::listen(path, &dev, nullptr);
  ASSERT_TRUE(server);
  auto sys = make_remote_v4l2(path);
  V4l2Options vo;
  vo.reopen_every = 50ms;
  auto cam = make_v4l2_camera("/dev/video-sim0", *sys, vo);
  ASSERT_TRUE(cam->open({320, 240, PixelFormat::kMjpeg}));
  ASSERT_TRUE(cam->capture(2s));
  server->reset();  // the simulator's process went away: its fds and mappings with it
  EXPECT_EQ(dev.open_fds(), 0);
  EXPECT_EQ(dev.mapped_buffers(), 0);
  auto lost = cam->capture(300ms);
  ASSERT_FALSE(lost);
  server = sim::DeviceServer::listen(path, &dev, nullptr);
  ASSERT_TRUE(server);
  Result<CameraFrame> back = fail(ErrorCode::kIo, "not yet");
  for (int k = 0; k < 20 && !back; ++k) back = cam->capture(500ms);
  ASSERT_TRUE(back) << back.error().message;
  EXPECT_GE(cam->stats().reopens, 1u);
}

TEST(RemoteDevice, GpioLinesPulseAndWaitAcrossTheSocket) {
  sim::SimGpioChip chip("simchip", {"CAM_TRIGGER", "BUTTON"});
  const auto path = socket_path("gpio");
  auto server = sim::DeviceServer::listen(path, nullptr, &chip);
  ASSERT_TRUE(server);
  auto gpio = open_remote_gpio(path);
  ASSERT_TRUE(gpio) << gpio.error().message;
  auto trig = (*gpio)->output({"CAM_TRIGGER", "test", false});
  ASSERT_TRUE(trig) << trig.error().message;
  // The same line twice is refused by the chip, and the reason comes back.
  auto again = (*gpio)->output({"CAM_TRIGGER", "test", false});
  ASSERT_FALSE(again);
  EXPECT_NE(again.error().message.find("CAM_TRIGGER"), std::string::npos) << again.error().message;
  const auto called = std::chrono::steady_clock::now();
  const auto leading = pulse(**trig, 2000us);
  ASSERT_TRUE(leading) << leading.error().message;
  const auto h = chip.history("CAM_TRIGGER");
  ASSERT_GE(h.size(), 2u);
  EXPECT_TRUE(h[h.size() - 2].level);
  EXPECT_FALSE(h.back().level);
  // (The width is the pulse helper's, tested on the chip itself: across a
  // socket each edge's time is when its message was served.)
  EXPECT_GE(h.back().when, h[h.size() - 2].when);
  // The time it reports for the leading edge is the middle of the round trip
  // the chip served it in, not the moment before the call: the edge was
  // served in [called, 2 leading - called].
  const auto served = h[h.size() - 2].when;
  EXPECT_GE(served, called);
  EXPECT_LE(served, *leading + (*leading - called));

  auto button = (*gpio)->input({"BUTTON", "test", false}, Edge::kRising);
  ASSERT_TRUE(button) << button.error().message;
  auto none = (*button)->wait_edge(20ms);
  ASSERT_TRUE(none);
  EXPECT_FALSE(none->has_value());
  std::jthread press([&] {
    std::this_thread::sleep_for(30ms);
    chip.drive("BUTTON", true);
  });
  auto edge = (*button)->wait_edge(2s);
  ASSERT_TRUE(edge) << edge.error().message;
  ASSERT_TRUE(edge->has_value());
  EXPECT_TRUE((*edge)->rising);
  EXPECT_LT(std::chrono::steady_clock::now() - (*edge)->when, 1s);  // one clock for both processes

  trig->reset();  // closing the connection releases the line
  for (int k = 0; k < 100 && server.value()->connections() > 1; ++k)
    std::this_thread::sleep_for(5ms);
  EXPECT_TRUE((*gpio)->output({"CAM_TRIGGER", "test", false}));
}

TEST(RemoteDevice, GarbageOnTheSocketIsRefusedNotObeyed) {
  sim::V4l2SimDevice dev(flat, small());
  const auto path = socket_path("garbage");
  auto server = sim::DeviceServer::listen(path, &dev, nullptr);
  ASSERT_TRUE(server);
  UniqueFd s(remote::connect_seqpacket(path));
  ASSERT_TRUE(s);
  // An ioctl whose argument is shorter than its struct: EINVAL, not a read past it.
  remote::Writer w;
  w.put(remote::Op::kIoctl).put(int32_t(1000)).put(uint64_t(VIDIOC_QUERYCAP)).bytes("ab", 2);
  ASSERT_TRUE(remote::send_message(s.get(), w.data()));
  auto reply = remote::recv_message(s.get(), 2000);
  ASSERT_TRUE(reply);
  remote::Reader r(*reply);
  EXPECT_EQ(r.get<int32_t>(), -1);
  EXPECT_EQ(r.get<int32_t>(), EINVAL);
  // A truncated message and an unknown op: the server hangs up.
  ASSERT_TRUE(remote::send_message(s.get(), {uint8_t(remote::Op::kOpen), 7}));
  EXPECT_FALSE(remote::recv_message(s.get(), 2000));
  UniqueFd t(remote::connect_seqpacket(path));
  ASSERT_TRUE(remote::send_message(t.get(), {0xEE}));
  EXPECT_FALSE(remote::recv_message(t.get(), 2000));
  EXPECT_EQ(dev.open_fds(), 0);
}

}  // namespace
}  // namespace scanrig
