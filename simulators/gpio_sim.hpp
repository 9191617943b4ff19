// A simulated GPIO chip: named lines that the daemon requests through the
// same Gpio interface as a real chip, with the world on the other side —
// inputs driven by a test or a simulator, outputs recorded with their times
// and wired, if asked, to a simulated device (the camera's trigger input).
#pragma once

#include <chrono>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "drivers/gpio.hpp"

namespace scanrig::sim {

struct Transition {
  bool level = false;  // the physical level after the change
  std::chrono::steady_clock::time_point when{};
};

// Lines it hands out borrow the chip: they must not outlive it.
class SimGpioChip final : public Gpio {
 public:
  SimGpioChip(std::string name, std::vector<std::string> line_names);
  ~SimGpioChip() override;

  Result<std::unique_ptr<OutputLine>> output(const LineRequest& request,
                                             bool initial = false) override;
  Result<std::unique_ptr<InputLine>> input(const LineRequest& request, Edge edge) override;
  std::string describe() const override { return "gpio " + name_ + " (simulated)"; }

  // The world's side.
  void drive(const std::string& line, bool level);  // an input's physical level
  bool level(const std::string& line) const;        // physical level now
  std::vector<Transition> history(const std::string& line) const;
  // Called (from the thread that set the line) on every physical change.
  void wire(const std::string& line, std::function<void(const Transition&)> to);

 private:
  friend class SimOutput;
  friend class SimInput;
  struct Line {
    std::string name;
    bool requested = false, output = false, active_low = false;
    Edge edge = Edge::kBoth;
    bool level = false;
    std::vector<Transition> history;
    std::deque<EdgeEvent> events;
    std::function<void(const Transition&)> wired;
  };
  Result<Line*> claim(const LineRequest& q);
  void set_level(Line& l, bool level, std::unique_lock<std::mutex>& lock);
  Line* find_locked(const std::string& id);
  const Line* find_locked(const std::string& id) const;

  std::string name_;
  mutable std::mutex m_;
  std::condition_variable cv_;
  std::vector<Line> lines_;
};

}  // namespace scanrig::sim
