// Where the scanner's head pointed at a moment of the host's clock, from
// the lines so far: the angle of each shot the daemon records.
//
// Each line gives the head's frame angle at the instrument's time of its
// first point (the records' timer). The instrument's clock is put on the
// host's by the smallest delay seen so far: a line's arrival, less the
// time the link took to carry its bytes, less its timer. Lines that wait in
// a buffer or behind a slow link only arrive later than that, so they do
// not move the estimate, and a shot between two lines is placed by the
// instrument's own times, not by when the lines happened to arrive.
// An instrument whose timer does not advance from line to line is timed
// by the lines' arrivals instead. The same mapping says when the head will
// reach an angle (when_at): the daemon fires each shot then, before any
// line past it has come, and records the shot's angle once one has
// (reached): only the lines on both sides of a moment say where the head
// was, also when the instrument stopped in between.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <optional>
#include <utility>
#include <vector>

#include "drivers/scanner.hpp"

namespace scanrig {

class HeadTrack {
 public:
  using Clock = std::chrono::steady_clock;

  void clear() {
    lines_.clear();
    offset_s_.reset();
  }

  // A line's head angle (`angle_deg`, in the daemon's sweep).
  void add(const ScanLine& line, double angle_deg) {
    const double sent_s = seconds(line.received) - line.transfer_s;
    if (by_timer_ && !lines_.empty() && line.timer_s <= lines_.back().first) {
      if (line.timer_s == lines_.back().first) {
        by_timer_ = false;  // a timer that stands still times nothing
        clear();
      } else {
        clear();  // the instrument's timer restarted: a new scan, or it wrapped
      }
    }
    if (!by_timer_) {
      lines_.emplace_back(sent_s, angle_deg);
    } else {
      const double offset = sent_s - line.timer_s;
      if (!offset_s_ || offset < *offset_s_) offset_s_ = offset;
      lines_.emplace_back(line.timer_s, angle_deg);
    }
    if (lines_.size() > kKept) lines_.pop_front();
  }

  // The head's angle at `t`: between the two lines around it, before the
  // first line that line's angle. Timed by the instrument, the head turns
  // at its steady rate (the recent lines' median): two lines further apart
  // in time than their angles take at it mean the instrument stopped
  // between them (a stall), and the head is taken to have turned on at its
  // rate to the later line's angle and stood there until that line began.
  // Past the last line it goes on for one line's time at the rate and no
  // further: a shot there waits for the next line (reached). Timed by the
  // arrivals (bursts, no steady spacing), it goes between the lines
  // evenly, and past the last at the last two's rate for half a second.
  // NAN without lines.
  double angle_at(Clock::time_point t) const {
    if (lines_.empty()) return NAN;
    if (lines_.size() == 1) return lines_.back().second;
    const double at = by_timer_ ? seconds(t) - offset_s_.value_or(0) : seconds(t);
    size_t k = 1;
    while (k + 1 < lines_.size() && lines_[k].first < at) ++k;
    const auto& [t0, a0] = lines_[k - 1];
    const auto& [t1, a1] = lines_[k];
    const double span = t1 - t0;
    if (span <= 0) return a1;
    if (!by_timer_) {
      const double u = std::min(at - t0, span + kAhead_s) / span;
      return a0 + (a1 - a0) * std::max(0.0, u);
    }
    const auto [rate, line_s] = steady_rate();
    if (at > t1) return a1 + rate * std::min(at - t1, line_s);
    const double turn = std::abs(a1 - a0);
    if (rate == 0 || span <= kStallFactor * turn / std::abs(rate))
      return a0 + (a1 - a0) * std::max(0.0, (at - t0) / span);  // the head's steady turn
    return a0 + std::copysign(std::min(turn, std::abs(rate) * std::max(0.0, at - t0)), a1 - a0);
  }

  // Whether a line scanned after `t` has come: angle_at(t) then lies
  // between two lines and no later line changes it.
  bool reached(Clock::time_point t) const {
    if (lines_.empty()) return false;
    const double at = by_timer_ ? seconds(t) - offset_s_.value_or(0) : seconds(t);
    return lines_.back().first >= at;
  }

  // When the head reaches `angle_deg`, on the host's clock: on from the
  // last two lines at their rate (a time past for an angle behind them),
  // as far as angle_at goes on, half a second. Nothing with fewer than two
  // lines, a head that stands still or an angle further on.
  std::optional<Clock::time_point> when_at(double angle_deg) const {
    if (lines_.size() < 2) return std::nullopt;
    const auto& [t0, a0] = lines_[lines_.size() - 2];
    const auto& [t1, a1] = lines_.back();
    if (t1 <= t0 || a1 == a0) return std::nullopt;
    const double t = t1 + (angle_deg - a1) * (t1 - t0) / (a1 - a0);
    if (t > t1 + kAhead_s) return std::nullopt;
    return host_time(t);
  }

  bool timed_by_instrument() const { return by_timer_; }

 private:
  static constexpr size_t kKept = 256;     // lines: seconds of a frame at any line rate
  static constexpr double kAhead_s = 0.5;  // how far past the last line when_at goes on
  // Two lines this many times further apart than their angles take at the
  // steady rate: the instrument stopped between them.
  static constexpr double kStallFactor = 1.25;
  static constexpr size_t kRateLines = 32;  // the steady rate: the median of these last pairs
  // The head's steady rate (deg/s, signed) and line time (s): the medians
  // over the last kRateLines pairs of lines.
  std::pair<double, double> steady_rate() const {
    std::vector<double> rates, times;
    for (size_t i = lines_.size() > kRateLines ? lines_.size() - kRateLines : 1; i < lines_.size();
         ++i) {
      const double dt = lines_[i].first - lines_[i - 1].first;
      if (dt <= 0) continue;
      rates.push_back((lines_[i].second - lines_[i - 1].second) / dt);
      times.push_back(dt);
    }
    if (rates.empty()) return {0.0, 0.0};
    auto median = [](std::vector<double>& v) {
      std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
      return v[v.size() / 2];
    };
    return {median(rates), median(times)};
  }
  static double seconds(Clock::time_point t) {
    return std::chrono::duration<double>(t.time_since_epoch()).count();
  }
  // A time of the lines' clock on the host's.
  Clock::time_point host_time(double track_s) const {
    const double host = by_timer_ ? track_s + offset_s_.value_or(0) : track_s;
    return Clock::time_point(
        std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(host)));
  }
  std::deque<std::pair<double, double>> lines_;  // time (the instrument's or the host's), angle
  std::optional<double> offset_s_;               // the host's seconds less the instrument's
  bool by_timer_ = true;
};

}  // namespace scanrig
