// The rate of recent events (the scanner's lines off the link): the
// events over a window that spans at least `min_events` intervals and at
// least `min_span`, divided by that window's length. A burst after a stall
// is counted with the stall that held it back, so the rate says what the
// link carries, not how fast the last few arrived.
#pragma once

#include <chrono>
#include <cstddef>
#include <deque>

namespace scanrig {

class RecentRate {
 public:
  using Clock = std::chrono::steady_clock;

  explicit RecentRate(std::size_t min_events = 20,
                      std::chrono::milliseconds min_span = std::chrono::milliseconds(2000))
      : min_events_(min_events), min_span_(min_span) {}

  void add(Clock::time_point t) {
    times_.push_back(t);
    // Drop the oldest while what is left still spans both minimums.
    while (times_.size() > min_events_ + 1 && times_.back() - times_[1] >= min_span_)
      times_.pop_front();
  }

  // Events per second; 0 until two events have been seen, or when they all
  // came at the same instant.
  double hz() const {
    if (times_.size() < 2) return 0;
    const double span = std::chrono::duration<double>(times_.back() - times_.front()).count();
    return span > 0 ? double(times_.size() - 1) / span : 0;
  }

 private:
  std::size_t min_events_;
  std::chrono::milliseconds min_span_;
  std::deque<Clock::time_point> times_;
};

}  // namespace scanrig
