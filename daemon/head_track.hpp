// Where the scanner's head pointed at a moment of the host's clock, from
// the lines so far: the angle of each shot the daemon records.
//
// Each line gives the head's frame angle at the instrument's time of its
// first point (the records' timer). The instrument's clock is put on the
// host's by the smallest delays seen: a line's delay is its arrival, less
// the time the link took to carry its bytes, less its timer. Lines that
// wait in a buffer or behind a slow link only arrive later than the
// smallest, so they do not move the estimate, and a shot between two lines
// is placed by the instrument's own times, not by when the lines happened
// to arrive. The two clocks also run at rates a few tens of ppm apart (the
// instrument's crystal): the delays' floor is a line, not a constant — the
// line below every delay that is closest to them all (the lower convex
// hull's edge at their mean time; Moon, Skelly and Towsley, "Estimation
// and removal of clock skew from network delay measurements", 1999).
// With one constant, an instrument 40 ppm slow would be placed 3.7 ms late by
// the end of a 92 s frame, and the head turns 3.6 deg/s.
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
    floor_.clear();
    sum_timer_s_ = 0;
    delays_ = 0;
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
      add_delay(line.timer_s, sent_s - line.timer_s);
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
    const double at = track_time(t);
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
    return lines_.back().first >= track_time(t);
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
  // How much faster the host's clock runs than the instrument's (the
  // delays' floor's slope; 0 until two lines).
  double clock_skew() const { return clock_line().second; }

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
  // A delay (host less instrument seconds) at an instrument time, into the
  // floor's lower convex hull (times only grow between clears).
  void add_delay(double timer_s, double delay_s) {
    const auto below = [](const std::pair<double, double>& o, const std::pair<double, double>& a,
                          double t, double d) {  // a on or above the segment from o to (t, d)
      return (a.first - o.first) * (d - o.second) - (a.second - o.second) * (t - o.first) <= 0;
    };
    while (floor_.size() >= 2 && below(floor_[floor_.size() - 2], floor_.back(), timer_s, delay_s))
      floor_.pop_back();
    floor_.emplace_back(timer_s, delay_s);
    if (floor_.size() > kFloorKept) floor_.pop_front();
    sum_timer_s_ += timer_s;
    ++delays_;
  }
  // The delays' floor as delay = a + b * instrument time: the hull's edge
  // at the delays' mean time, or the smallest delay when that edge is
  // steeper than a clock can be off (a link whose delay changed for good,
  // not a clock).
  std::pair<double, double> clock_line() const {
    if (floor_.empty()) return {0.0, 0.0};
    if (floor_.size() == 1) return {floor_[0].second, 0.0};
    const double mean = sum_timer_s_ / double(delays_);
    size_t k = 1;
    while (k + 1 < floor_.size() && floor_[k].first < mean) ++k;
    const auto& [t0, d0] = floor_[k - 1];
    const auto& [t1, d1] = floor_[k];
    const double b = (d1 - d0) / (t1 - t0);
    if (std::abs(b) > kMaxSkew) {
      double least = floor_[0].second;
      for (const auto& p : floor_) least = std::min(least, p.second);
      return {least, 0.0};
    }
    return {d0 - b * t0, b};
  }
  // A host time on the lines' clock, and back.
  double track_time(Clock::time_point t) const {
    if (!by_timer_) return seconds(t);
    const auto [a, b] = clock_line();
    return (seconds(t) - a) / (1 + b);
  }
  Clock::time_point host_time(double track_s) const {
    double host = track_s;
    if (by_timer_) {
      const auto [a, b] = clock_line();
      host = a + (1 + b) * track_s;
    }
    return Clock::time_point(
        std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(host)));
  }
  static constexpr double kMaxSkew = 1e-3;       // 1000 ppm: no crystal is that far off
  static constexpr size_t kFloorKept = 4096;     // hull vertices kept, for a scan of any length
  std::deque<std::pair<double, double>> lines_;  // time (the instrument's or the host's), angle
  std::deque<std::pair<double, double>> floor_;  // the delays' lower hull: instrument s, delay s
  double sum_timer_s_ = 0;
  long delays_ = 0;
  bool by_timer_ = true;
};

}  // namespace scanrig
