// The recent-rate estimator behind ScannerStats::line_rate_hz: steady lines
// give their rate, and a burst after a stall does not read as a fast link.
#include <gtest/gtest.h>

#include "drivers/recent_rate.hpp"

namespace scanrig {
namespace {

using namespace std::chrono_literals;
using Clock = RecentRate::Clock;

TEST(RecentRate, SteadyLinesGiveTheirRate) {
  RecentRate r;
  EXPECT_EQ(r.hz(), 0) << "no rate before two lines";
  const Clock::time_point t0{};
  for (int i = 0; i < 300; ++i) r.add(t0 + i * 16667us);  // 60 lines/s
  EXPECT_NEAR(r.hz(), 60, 0.1);
}

TEST(RecentRate, ABurstAfterAStallCountsTheStall) {
  RecentRate r;
  Clock::time_point t{};
  for (int i = 0; i < 600; ++i) r.add(t += 16667us);  // 10 s at 60 lines/s
  t += 1s;  // the link stalls, then the held-back lines arrive at once
  for (int i = 0; i < 60; ++i) r.add(t += 100us);
  // Over the last 2 s: about 60 lines before the stall and 60 in the burst.
  EXPECT_GT(r.hz(), 45);
  EXPECT_LT(r.hz(), 75);
}

TEST(RecentRate, SlowLinesAreAveragedOverTheLastTwentyOfThem) {
  RecentRate r;
  Clock::time_point t{};
  for (int i = 0; i < 40; ++i) r.add(t += 2s);  // half a line a second
  EXPECT_NEAR(r.hz(), 0.5, 1e-9);
  r.add(t += 1ms);  // one quick line barely moves it
  EXPECT_NEAR(r.hz(), 20.0 / 38.001, 1e-6);
}

TEST(RecentRate, LinesAtOneInstantGiveNoRate) {
  RecentRate r;
  const Clock::time_point t{};
  r.add(t);
  r.add(t);
  EXPECT_EQ(r.hz(), 0);
}

}  // namespace
}  // namespace scanrig
