// The head's angle at a shot, from lines that arrive late and unevenly.
#include <gtest/gtest.h>

#include <cmath>

#include "daemon/head_track.hpp"

namespace scanrig {
namespace {

using Clock = HeadTrack::Clock;

Clock::time_point at(double s) {
  return Clock::time_point(
      std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(1000.0 + s)));
}

ScanLine line(double timer_s, double received_s, double transfer_s = 0) {
  ScanLine l;
  l.timer_s = timer_s;
  l.received = at(received_s);
  l.transfer_s = transfer_s;
  return l;
}

// A head turning 4 deg/s from 10 deg, lines every 50 ms, scanned from
// host time 5 s on (instrument time 0 then).
constexpr double kRate = 4, kStart = 10, kHostStart = 5;
double true_angle(double host_s) { return kStart + kRate * (host_s - kHostStart); }

TEST(HeadTrack, LinesThatArriveInBurstsStillPlaceAShotByTheInstrumentsTimes) {
  // Lines held back in a buffer and let go four at a time, 0-150 ms late;
  // the first one came straight through (1 ms).
  HeadTrack h;
  for (int k = 0; k < 40; ++k) {
    const double timer = 0.05 * k;
    const double host_line = kHostStart + timer;
    const double received =
        k == 0 ? host_line + 0.001 : kHostStart + 0.05 * (k / 4 * 4 + 3) + 0.001;
    h.add(line(timer, received), true_angle(host_line));
  }
  // Shots between lines 20 and 21, and beyond the last line.
  for (const double shot : {kHostStart + 1.012, kHostStart + 1.037, kHostStart + 1.98})
    EXPECT_NEAR(h.angle_at(at(shot)), true_angle(shot), kRate * 0.0015) << shot;
  EXPECT_TRUE(h.timed_by_instrument());
}

TEST(HeadTrack, ASlowLinksTransferTimeIsTakenOff) {
  // A serial line: each line takes 30 ms to carry, so it arrives 30 ms
  // after the instrument sent it, at its first point.
  HeadTrack h;
  for (int k = 0; k < 20; ++k) {
    const double timer = 0.05 * k;
    h.add(line(timer, kHostStart + timer + 0.030, 0.030), true_angle(kHostStart + timer));
  }
  const double shot = kHostStart + 0.96;
  EXPECT_NEAR(h.angle_at(at(shot)), true_angle(shot), 1e-6);
}

TEST(HeadTrack, SaysWhenTheHeadWillReachAnAngleBeforeAnyLinePastItHasCome) {
  // A serial line: each line arrives 30 ms after its first point. The head
  // reaches 10 + 4 * 1.01 deg at host 6.01 s, while the last line so far
  // (timer 0.95 s) is still 20 ms from arriving at 5.98 s.
  HeadTrack h;
  EXPECT_FALSE(h.when_at(12));
  for (int k = 0; k < 20; ++k) {
    const double timer = 0.05 * k;
    h.add(line(timer, kHostStart + timer + 0.030, 0.030), true_angle(kHostStart + timer));
  }
  const auto due = h.when_at(true_angle(kHostStart + 1.01));
  ASSERT_TRUE(due);
  EXPECT_NEAR(std::chrono::duration<double>(*due - at(kHostStart + 1.01)).count(), 0, 1e-6);
  // Behind the lines: a time past. Beyond half a second on: not known.
  ASSERT_TRUE(h.when_at(true_angle(kHostStart + 0.5)));
  EXPECT_LT(*h.when_at(true_angle(kHostStart + 0.5)), at(kHostStart + 0.96));
  EXPECT_FALSE(h.when_at(true_angle(kHostStart + 1.6)));
}

TEST(HeadTrack, AnInstrumentThatStopsBetweenTwoLinesStoodAtTheLatersAngle) {
  // Lines every 50 ms; after line 19 (timer 0.95 s, 13.8 deg) the
  // instrument stops for 1.5 s before it scans line 20 at 14.0 deg: it turned
  // through line 19 in 50 ms, then stood at 14.0 deg until 2.50 s.
  HeadTrack h;
  for (int k = 0; k < 20; ++k)
    h.add(line(0.05 * k, kHostStart + 0.05 * k), true_angle(kHostStart + 0.05 * k));
  const double stalled = kStart + kRate * 1.0;
  const double shot = kHostStart + 1.3;  // in the stall
  // Before a line past it has come, the head is taken no further than one
  // line past the last (the old extrapolation put it at 15.4 deg).
  EXPECT_FALSE(h.reached(at(shot)));
  EXPECT_NEAR(h.angle_at(at(shot)), stalled, 1e-9);
  EXPECT_NEAR(h.angle_at(at(kHostStart + 0.97)), kStart + kRate * 0.97, 1e-9);
  for (int k = 20; k < 25; ++k) {
    const double timer = 1.5 + 0.05 * k;
    h.add(line(timer, kHostStart + timer), kStart + kRate * 0.05 * k);
  }
  EXPECT_TRUE(h.reached(at(shot)));
  EXPECT_NEAR(h.angle_at(at(shot)), stalled, 1e-9);
  EXPECT_NEAR(h.angle_at(at(kHostStart + 0.97)), kStart + kRate * 0.97, 1e-9);   // turning still
  EXPECT_NEAR(h.angle_at(at(kHostStart + 2.51)), stalled + kRate * 0.01, 1e-9);  // on again
  // Lines lost in between (three records dropped) are no stall: the head
  // turned through them at its rate.
  HeadTrack g;
  for (int k = 0; k < 30; ++k)
    if (k < 10 || k > 12)
      g.add(line(0.05 * k, kHostStart + 0.05 * k), true_angle(kHostStart + 0.05 * k));
  EXPECT_NEAR(g.angle_at(at(kHostStart + 0.57)), true_angle(kHostStart + 0.57), 1e-9);
}

TEST(HeadTrack, ATimerThatStandsStillIsReplacedByTheArrivals) {
  HeadTrack h;
  for (int k = 0; k < 10; ++k)
    h.add(line(0, kHostStart + 0.05 * k), true_angle(kHostStart + 0.05 * k));
  EXPECT_FALSE(h.timed_by_instrument());
  const double shot = kHostStart + 0.43;
  EXPECT_NEAR(h.angle_at(at(shot)), true_angle(shot), 1e-6);
}

TEST(HeadTrack, ARestartedTimerStartsTheTrackAfresh) {
  HeadTrack h;
  for (int k = 0; k < 10; ++k) h.add(line(0.05 * k, 1 + 0.05 * k), 100 + k);
  // The scan restarted (a new ST) at host time 20 s: timer 0 again.
  for (int k = 0; k < 5; ++k) h.add(line(0.05 * k, 20 + 0.05 * k), 200 + k);
  EXPECT_NEAR(h.angle_at(at(20.125)), 202.5, 1e-6);
  EXPECT_TRUE(h.timed_by_instrument());
  EXPECT_TRUE(std::isnan(HeadTrack().angle_at(at(1))));
}

// The instrument's crystal 200 ppm slow, then fast, against the host's
// clock, over a 90 s frame whose lines each wait 1-40 ms on the way (most
// a few ms, one in ten long): the shots' angles by the delays' floor
// hold to the floor's millisecond (taken for no delay, as in the tests
// above) and half a millisecond more at the end of the frame, where one
// constant offset would be 18 ms off.
TEST(HeadTrack, AnInstrumentClockThatRunsSlowOrFastIsFollowed) {
  for (const double ppm : {-200.0, 200.0}) {
    SCOPED_TRACE(ppm);
    HeadTrack h;
    uint32_t g = 12345;
    auto uniform = [&] {  // the same sequence on every platform
      g = g * 1664525u + 1013904223u;
      return (g >> 8) / double(1 << 24);
    };
    const double rate = 1 + ppm * 1e-6;  // instrument seconds per host second
    const int lines = 1800;
    for (int k = 0; k < lines; ++k) {
      const double timer = 0.05 * k;
      const double host_line = kHostStart + timer / rate;
      const double u = uniform();
      const double delay = 0.001 + (u < 0.1 ? 0.039 * uniform() : 0.004 * uniform());
      h.add(line(timer, host_line + delay), true_angle(host_line));
    }
    EXPECT_NEAR(h.clock_skew(), -ppm * 1e-6, 20e-6);
    // Between the last lines, and seconds before.
    const double last = kHostStart + 0.05 * (lines - 1) / rate;
    for (const double shot : {last - 0.026, last - 0.51, last - 10.013})
      EXPECT_NEAR(h.angle_at(at(shot)), true_angle(shot), kRate * 0.0015) << shot;
    // And when the head gets to an angle, on the host's clock.
    const double angle = true_angle(last) + 0.1;
    const auto when = h.when_at(angle);
    ASSERT_TRUE(when);
    EXPECT_NEAR(std::chrono::duration<double>(*when - at(last)).count(), 0.1 / kRate, 0.0015);
  }
}

}  // namespace
}  // namespace scanrig
