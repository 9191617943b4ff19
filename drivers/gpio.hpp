// What the daemon needs from GPIO: drive an output line (the camera's
// trigger, the status LED) and wait for an edge on an input line with a
// timeout. Backends: libgpiod v1 on a real chip (gpiod_gpio.cpp) and the
// simulated one (simulators/gpio_sim.hpp). On top of any backend: a trigger
// pulse of a set width and LED patterns, both from the configuration.
#pragma once

#include <chrono>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/error.hpp"

namespace scanrig {

enum class Edge { kRising, kFalling, kBoth };

struct EdgeEvent {
  bool rising = true;
  std::chrono::steady_clock::time_point when{};  // kernel timestamp (CLOCK_MONOTONIC)
};

class OutputLine {
 public:
  virtual ~OutputLine() = default;  // releases the line
  virtual Result<void> set(bool active) = 0;
  virtual std::string describe() const = 0;
};

class InputLine {
 public:
  virtual ~InputLine() = default;
  // The next edge, or nullopt when none came within the timeout.
  virtual Result<std::optional<EdgeEvent>> wait_edge(std::chrono::milliseconds timeout) = 0;
  virtual std::string describe() const = 0;
};

struct LineRequest {
  std::string line;  // an offset ("17") or a line name ("CAM_TRIGGER")
  std::string consumer = "scanrig";
  bool active_low = false;
};

class Gpio {
 public:
  virtual ~Gpio() = default;
  virtual Result<std::unique_ptr<OutputLine>> output(const LineRequest& request,
                                                     bool initial = false) = 0;
  virtual Result<std::unique_ptr<InputLine>> input(const LineRequest& request, Edge edge) = 0;
  virtual std::string describe() const = 0;
};

// A GPIO chip through libgpiod v1: by name ("gpiochip0"), path, label or
// number, as gpiod_chip_open_lookup takes them.
Result<std::unique_ptr<Gpio>> open_gpiod_chip(const std::string& chip);

// Drives `line` active for `width`, then inactive: the camera trigger.
// Returns when the pulse is over, with the time of its leading edge: the
// middle of the call that drove the line active (an ioctl of microseconds on
// a chip; a round trip to a simulated chip can take milliseconds on a loaded
// machine, and the edge then falls anywhere inside it).
Result<std::chrono::steady_clock::time_point> pulse(OutputLine& line,
                                                    std::chrono::microseconds width);

// An LED pattern: durations alternating on, off, on, ... repeated; one
// duration of 0 means steady on, an empty pattern off.
struct LedPattern {
  std::vector<std::chrono::milliseconds> phases;
  static LedPattern on() { return {{std::chrono::milliseconds(0)}}; }
  static LedPattern off() { return {}; }
};
// "on" | "off" | "blink <ms>" (equal on and off) | "<ms> <ms> ..." (on, off, ...).
Result<LedPattern> parse_led_pattern(const std::string& text);

// Plays a pattern on a line from its own thread until another pattern is set
// or it is destroyed (which leaves the LED off).
class StatusLed {
 public:
  explicit StatusLed(std::unique_ptr<OutputLine> line);
  ~StatusLed();
  StatusLed(const StatusLed&) = delete;
  StatusLed& operator=(const StatusLed&) = delete;
  void show(const LedPattern& pattern);
  // The last error driving the line, if any (the thread keeps trying).
  std::optional<std::string> last_error() const;

 private:
  struct State;
  std::unique_ptr<State> s_;
  std::jthread thread_;
};

}  // namespace scanrig
