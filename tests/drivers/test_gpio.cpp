// GPIO: the simulated chip behind the Gpio interface (trigger pulses that
// fire the simulated camera, edges with timeouts, active-low lines, LED
// patterns), libgpiod's errors, and a real chip when the machine has one.
#include <gtest/gtest.h>

#include <filesystem>
#include <thread>

#include "drivers/gpio.hpp"
#include "drivers/v4l2/camera.hpp"
#include "simulators/gpio_sim.hpp"
#include "simulators/v4l2_sim.hpp"

namespace scanrig {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

sim::SimGpioChip rig_chip() {
  return sim::SimGpioChip("gpiochip0", {"CAM_TRIGGER", "LED", "HEAD_INDEX"});
}

TEST(GpioSim, TriggerPulseHasItsWidthAndFiresTheCamera) {
  sim::SimGpioChip chip = rig_chip();
  sim::V4l2SimOptions vo;
  vo.sizes = {{320, 240}};
  sim::V4l2SimDevice dev([](double) { return cv::Mat(240, 320, CV_8UC3, cv::Scalar(90, 90, 90)); },
                         vo);
  dev.set_trigger_mode(true);
  chip.wire("CAM_TRIGGER", [&](const sim::Transition& t) {
    if (t.level) dev.trigger();
  });
  auto cam = make_v4l2_camera(vo.path, dev);
  ASSERT_TRUE(cam->open({320, 240, PixelFormat::kMjpeg}));
  auto line = chip.output({"CAM_TRIGGER"}, false);
  ASSERT_TRUE(line) << line.error().message;
  ASSERT_TRUE(pulse(**line, 2000us));
  const auto h = chip.history("CAM_TRIGGER");
  ASSERT_EQ(h.size(), 3u);  // low at request, high, low
  EXPECT_TRUE(h[1].level);
  EXPECT_FALSE(h[2].level);
  const auto width = h[2].when - h[1].when;
  EXPECT_GE(width, 2ms);
  EXPECT_LT(width, 20ms);  // loose: a loaded CI machine oversleeps
  auto frame = cam->next_frame(1s);
  ASSERT_TRUE(frame) << frame.error().message;
  EXPECT_FALSE(pulse(**line, 0us));
}

TEST(GpioSim, WaitForAnEdgeTimesOutOrReportsIt) {
  sim::SimGpioChip chip = rig_chip();
  auto in = chip.input({"HEAD_INDEX"}, Edge::kRising);
  ASSERT_TRUE(in) << in.error().message;
  const auto t0 = Clock::now();
  auto none = (*in)->wait_edge(50ms);
  ASSERT_TRUE(none);
  EXPECT_FALSE(*none);
  EXPECT_GE(Clock::now() - t0, 45ms);
  EXPECT_LT(Clock::now() - t0, 300ms);
  std::jthread world([&] {
    std::this_thread::sleep_for(20ms);
    chip.drive("HEAD_INDEX", true);
    chip.drive("HEAD_INDEX", false);  // a falling edge: not asked for
    chip.drive("HEAD_INDEX", true);
  });
  auto first = (*in)->wait_edge(1s);
  auto second = (*in)->wait_edge(1s);
  ASSERT_TRUE(first && *first && second && *second);
  EXPECT_TRUE((*first)->rising && (*second)->rising);
  EXPECT_LE((*first)->when, (*second)->when);
  world.join();
  auto third = (*in)->wait_edge(20ms);
  ASSERT_TRUE(third);
  EXPECT_FALSE(*third) << "the falling edge was filtered out";
}

TEST(GpioSim, ActiveLowLinesAreInverted) {
  sim::SimGpioChip chip = rig_chip();
  auto led = chip.output({"LED", "scanrig", true}, false);
  ASSERT_TRUE(led);
  EXPECT_TRUE(chip.level("LED"));  // inactive = high
  ASSERT_TRUE((*led)->set(true));
  EXPECT_FALSE(chip.level("LED"));
  auto in = chip.input({"HEAD_INDEX", "scanrig", true}, Edge::kBoth);
  ASSERT_TRUE(in);
  chip.drive("HEAD_INDEX", true);  // physically rising: a falling edge as seen active-low
  auto e = (*in)->wait_edge(100ms);
  ASSERT_TRUE(e && *e);
  EXPECT_FALSE((*e)->rising);
}

TEST(GpioSim, UnknownAndBusyLinesAreNamed) {
  sim::SimGpioChip chip = rig_chip();
  auto a = chip.output({"CAM_TRIGGER"});
  ASSERT_TRUE(a);
  auto busy = chip.output({"0"});  // the same line by offset
  ASSERT_FALSE(busy);
  EXPECT_NE(busy.error().message.find("in use"), std::string::npos);
  auto none = chip.input({"NO_SUCH"}, Edge::kBoth);
  ASSERT_FALSE(none);
  EXPECT_NE(none.error().message.find("'NO_SUCH'"), std::string::npos);
  a->reset();  // released: free again
  EXPECT_TRUE(chip.output({"CAM_TRIGGER"}));
}

TEST(GpioSim, StatusLedPlaysPatternsAndEndsOff) {
  sim::SimGpioChip chip = rig_chip();
  auto line = chip.output({"LED"});
  ASSERT_TRUE(line);
  {
    StatusLed led(std::move(*line));
    const auto t0 = std::chrono::steady_clock::now();
    led.show(*parse_led_pattern("blink 20"));
    // Wait for eight changes however loaded the machine is (a sanitizer
    // build on two cores can be slow): a scheduler only delays a phase, so
    // what must hold is the alternation and that no phase is cut short.
    std::vector<sim::Transition> h;
    while ((h = chip.history("LED")).size() < 8 && std::chrono::steady_clock::now() - t0 < 5s)
      std::this_thread::sleep_for(5ms);
    ASSERT_GE(h.size(), 8u);
    for (std::size_t i = 1; i < h.size(); ++i) {
      EXPECT_NE(h[i].level, h[i - 1].level) << "change " << i;
      if (i >= 2) {  // h[0] is the request's initial level, not a phase
        EXPECT_GE(h[i].when - h[i - 1].when, 18ms) << "phase " << i << " cut short";
      }
    }
    led.show(LedPattern::on());
    const auto t1 = std::chrono::steady_clock::now();
    while (!chip.level("LED") && std::chrono::steady_clock::now() - t1 < 5s)
      std::this_thread::sleep_for(5ms);
    EXPECT_TRUE(chip.level("LED"));
    std::this_thread::sleep_for(60ms);  // "on" stays on: no phase follows
    EXPECT_TRUE(chip.level("LED"));
    EXPECT_FALSE(led.last_error());
  }
  EXPECT_FALSE(chip.level("LED"));
}

TEST(GpioLedPattern, ParsesAndNamesMistakes) {
  EXPECT_EQ(parse_led_pattern("blink 500")->phases.size(), 2u);
  EXPECT_EQ(parse_led_pattern("100 100 100 700")->phases.size(), 4u);
  EXPECT_TRUE(parse_led_pattern("on")->phases.size() == 1);
  EXPECT_TRUE(parse_led_pattern("off")->phases.empty());
  auto bad = parse_led_pattern("100 fast");
  ASSERT_FALSE(bad);
  EXPECT_NE(bad.error().message.find("'fast'"), std::string::npos);
  EXPECT_FALSE(parse_led_pattern("100 100 100"));
  EXPECT_FALSE(parse_led_pattern("blink"));
  EXPECT_FALSE(parse_led_pattern("blink 5"));
}

TEST(GpioChip, LibgpiodErrorsNameTheChip) {
  auto r = open_gpiod_chip("/dev/gpiochip-scanrig-nosuch");
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find("/dev/gpiochip-scanrig-nosuch"), std::string::npos);
}

// The real thing, when the machine has a GPIO chip. Only looks: driving a
// line of unknown hardware could do harm.
TEST(GpioChip, OpensARealChipWhenPresent) {
  std::string path;
  for (int i = 0; i < 8 && path.empty(); ++i)
    if (std::filesystem::exists("/dev/gpiochip" + std::to_string(i)))
      path = "/dev/gpiochip" + std::to_string(i);
  if (path.empty()) GTEST_SKIP() << "no /dev/gpiochip* here";
  auto chip = open_gpiod_chip(path);
  ASSERT_TRUE(chip) << chip.error().message;
  EXPECT_NE((*chip)->describe().find("gpiochip"), std::string::npos);
  auto none = (*chip)->output({"999999"});
  ASSERT_FALSE(none);
  EXPECT_NE(none.error().message.find("no line 999999"), std::string::npos);
}

}  // namespace
}  // namespace scanrig
