// The LMS-Z210 driver against the scanner simulator over a real loopback TCP
// socket: with garbage on the line, damaged records, two pulled cables and a
// low-battery message, every line of the frame arrives once, in order, with
// its data, and the faults are counted.
#include <gtest/gtest.h>

#include <algorithm>
#include <set>
#include <thread>

#include "drivers/scanner.hpp"
#include "simulators/lms_sim.hpp"
#include "tests/drivers/lms_fixture.hpp"
#include "tests/drivers/loopback.hpp"

namespace scanrig {
namespace {

using namespace std::chrono_literals;

using testing::Loopback;
using testing::StopOnExit;
using testing::test_scan;

// The simulator serving `scan` on a loopback port, and the driver over TCP
// with `lo`, its frame configured and the scan started by start().
struct TcpScan {
  const Scan& scan;
  sim::LmsSimulator simulator;
  Loopback listener;
  std::jthread server;
  std::unique_ptr<Scanner> scanner;
  TcpScan(const Scan& s, const sim::LmsSimOptions& so, const LmsOptions& lo)
      : scan(s), simulator(s, so) {
    server = std::jthread([this] { simulator.serve(listener.fd.get()); });
    TcpOptions to;
    to.port = listener.port;
    scanner = make_lms_z210(make_tcp_transport(to), lo);
  }
  ~TcpScan() { simulator.stop(); }  // before the server thread is joined
  ::testing::AssertionResult start() {
    FrameConfig f;
    f.points = scan.rows;
    f.lines = scan.cols;
    if (auto r = scanner->configure(f); !r)
      return ::testing::AssertionFailure() << r.error().message;
    if (auto r = scanner->start(); !r) return ::testing::AssertionFailure() << r.error().message;
    return ::testing::AssertionSuccess();
  }
};

TEST(LmsZ210Tcp, EveryLineOnceInOrderThroughGarbageDamageAndTwoDisconnects) {
  const Scan scan = test_scan(60, 400);
  sim::LmsSimOptions so;
  so.faults.garbage_per_byte = 2e-4;  // about one record in eight damaged
  so.faults.corrupt_every = 37;
  so.faults.drop_after_lines = {120, 260};
  so.faults.low_batt_at_line = 150;
  LmsOptions lo;
  lo.line_timeout = 500ms;
  TcpScan rig(scan, so, lo);
  ASSERT_TRUE(rig.start());
  Scanner* scanner = rig.scanner.get();
  std::vector<ScanLine> got;
  const auto give_up = std::chrono::steady_clock::now() + 60s;
  while (!scanner->finished() && std::chrono::steady_clock::now() < give_up) {
    auto line = scanner->next_line(200ms);
    ASSERT_TRUE(line) << line.error().message;
    if (*line) got.push_back(std::move(**line));
  }
  rig.simulator.stop();
  ASSERT_EQ(static_cast<int>(got.size()), scan.cols);
  for (int c = 0; c < scan.cols; ++c) {
    ASSERT_EQ(got[c].line, uint32_t(c));
    ASSERT_EQ(static_cast<int>(got[c].range_m.size()), scan.rows);
    for (int r = 0; r < scan.rows; r += 7)
      EXPECT_NEAR(got[c].range_m[r], scan.valid(r, c) ? scan.range_m(r, c) : 0.f, 6e-4f);
    EXPECT_NEAR(got[c].frame_angle_deg, 0.01 * c * 180 / M_PI, 1e-3);
  }
  const ScannerStats& s = scanner->stats();
  EXPECT_EQ(s.lines, uint64_t(scan.cols));
  EXPECT_GE(s.reconnects, 2u);
  EXPECT_GT(s.corrupted_records, 0u);
  EXPECT_GT(s.gaps, 0u);
  EXPECT_GE(s.resend_requests, s.gaps);
  EXPECT_GE(s.instrument_errors, 1u);
  std::printf(
      "lines %llu, duplicates dropped %llu, gaps %llu, resends asked %llu, restarts %llu, "
      "reconnects %llu, corrupted %llu, garbage bytes %llu, block %u points\n",
      (unsigned long long)s.lines, (unsigned long long)s.duplicates, (unsigned long long)s.gaps,
      (unsigned long long)s.resend_requests, (unsigned long long)s.restarts,
      (unsigned long long)s.reconnects, (unsigned long long)s.corrupted_records,
      (unsigned long long)s.skipped_bytes, s.block_points);
}

// The target, on a smaller frame: 1e-3 garbage per byte damages
// nearly every whole-line record, so the driver shrinks the records and asks
// for the lost ones again; where the instrument no longer keeps a line, it
// restarts the stream from it.
void expect_whole_frame_under_heavy_noise(int retained_lines) {
  const Scan scan = test_scan(120, 300);
  sim::LmsSimOptions so;
  so.faults.garbage_per_byte = 1e-3;
  so.faults.drop_after_lines = {100, 200};
  so.retained_lines = retained_lines;
  LmsOptions lo;
  lo.line_timeout = 500ms;
  TcpScan rig(scan, so, lo);
  ASSERT_TRUE(rig.start());
  Scanner* scanner = rig.scanner.get();
  int got = 0;
  const auto give_up = std::chrono::steady_clock::now() + 60s;
  while (!scanner->finished() && std::chrono::steady_clock::now() < give_up) {
    auto line = scanner->next_line(200ms);
    ASSERT_TRUE(line) << line.error().message;
    if (!*line) continue;
    ASSERT_EQ((*line)->line, uint32_t(got));
    const int c = got++;
    for (int r = 0; r < scan.rows; r += 3)
      ASSERT_NEAR((*line)->range_m[r], scan.valid(r, c) ? scan.range_m(r, c) : 0.f, 6e-4f);
  }
  EXPECT_EQ(got, scan.cols);
  const ScannerStats& s = scanner->stats();
  EXPECT_GT(s.resend_requests, 0u);
  EXPECT_LT(s.block_points, uint32_t(scan.rows)) << "records were not shrunk for the noise";
  if (retained_lines > 0) {
    EXPECT_GT(s.restarts, 0u) << "RL for a line no longer kept";
  }
}

TEST(LmsZ210Tcp, WholeFrameUnderHeavyNoiseBySmallerRecordsAndResends) {
  expect_whole_frame_under_heavy_noise(0);
}

TEST(LmsZ210Tcp, ALineTheInstrumentNoLongerKeepsRestartsTheStream) {
  expect_whole_frame_under_heavy_noise(2);
}

TEST(LmsZ210Tcp, AStalledScannerIsAskedAgainAndNoCallOverrunsItsTimeout) {
  const Scan scan = test_scan(30, 80);
  sim::LmsSimOptions so;
  so.faults.stall_at_line = 40;
  so.faults.stall_ms = 1500;
  LmsOptions lo;
  lo.line_timeout = 400ms;
  TcpScan rig(scan, so, lo);
  ASSERT_TRUE(rig.start());
  Scanner* scanner = rig.scanner.get();
  std::vector<uint32_t> got;
  std::chrono::steady_clock::duration longest{};
  const auto give_up = std::chrono::steady_clock::now() + 20s;
  while (!scanner->finished() && std::chrono::steady_clock::now() < give_up) {
    const auto t0 = std::chrono::steady_clock::now();
    auto line = scanner->next_line(100ms);
    longest = std::max(longest, std::chrono::steady_clock::now() - t0);
    ASSERT_TRUE(line) << line.error().message;
    if (*line) got.push_back((*line)->line);
  }
  ASSERT_EQ(static_cast<int>(got.size()), scan.cols);
  for (int c = 0; c < scan.cols; ++c) ASSERT_EQ(got[c], uint32_t(c));
  EXPECT_GE(scanner->stats().restarts, 1u) << "the silence was not noticed";
  EXPECT_LT(longest, 400ms) << "next_line overran its 100 ms timeout";
}

TEST(LmsZ210Tcp, TheLineRateIsTheLinksAndARestartedScanStartsItAfresh) {
  const Scan scan = test_scan(10, 40);
  sim::LmsSimOptions so;
  so.line_rate_hz = 100;
  TcpScan rig(scan, so, {});
  ASSERT_TRUE(rig.start());
  Scanner* scanner = rig.scanner.get();
  auto take = [&](int n) {
    for (int i = 0; i < n; ++i) {
      auto line = scanner->next_line(500ms);
      ASSERT_TRUE(line) << line.error().message;
      ASSERT_TRUE(*line) << "no line within 500 ms";
    }
  };
  take(scan.cols);
  EXPECT_GT(scanner->stats().line_rate_hz, 60);
  EXPECT_LT(scanner->stats().line_rate_hz, 140);
  // Resumed after a pause: the rate is the new lines', not the pause's.
  std::this_thread::sleep_for(2500ms);
  ASSERT_TRUE(scanner->start(20));
  take(10);
  EXPECT_GT(scanner->stats().line_rate_hz, 60) << "the pause between the scans was counted";
  EXPECT_LT(scanner->stats().line_rate_hz, 140);
}

TEST(LmsZ210Tcp, TurnsTheHeadAndReportsItsStatus) {
  const Scan scan = test_scan(20, 30);
  sim::LmsSimOptions so;
  so.head_deg_per_s = 360;
  so.line_rate_hz = 100;
  sim::LmsSimulator simulator(scan, so);
  Loopback l;
  std::jthread server([&] { simulator.serve(l.fd.get()); });
  StopOnExit stopper{simulator};
  TcpOptions to;
  to.port = l.port;
  auto scanner = make_lms_z210(make_tcp_transport(to), {});
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_TRUE(scanner->move_to(90, 5s));
  const auto took = std::chrono::steady_clock::now() - t0;
  EXPECT_GE(took, 200ms) << "PA answers when the head has arrived";
  EXPECT_LT(took, 1s);
  auto st = scanner->status();
  ASSERT_TRUE(st) << st.error().message;
  EXPECT_EQ(st->state, ScannerStatus::State::kIdle);
  EXPECT_NEAR(st->head_deg, 90, 1e-3);
  auto late = scanner->move_to(0, 50ms);  // 0.25 s of turning
  ASSERT_FALSE(late);
  EXPECT_NE(late.error().message.find("no reply to PA"), std::string::npos) << late.error().message;

  FrameConfig f;
  f.points = scan.rows;
  f.lines = scan.cols;
  std::this_thread::sleep_for(300ms);
  ASSERT_TRUE(scanner->configure(f));
  ASSERT_TRUE(scanner->start());
  st = scanner->status();
  ASSERT_TRUE(st);
  EXPECT_EQ(st->state, ScannerStatus::State::kScanning);
  EXPECT_FALSE(scanner->move_to(10, 1s)) << "the head cannot be sent elsewhere mid-frame";
}

TEST(LmsZ210Tcp, APacedFrameTurnsTheHeadSteadilyAndTimesItsLinesByTheInstrumentsClock) {
  // 50 lines/s over lines 0.01 rad apart: the head turns 0.5 rad/s, through
  // each line's angle at the time its records' timer gives.
  const Scan scan = test_scan(20, 60);
  sim::LmsSimOptions so;
  so.line_rate_hz = 50;
  TcpScan rig(scan, so, {});
  ASSERT_TRUE(rig.start());
  std::vector<ScanLine> got;
  // The head sampled about every 2 ms while the lines come.
  std::vector<std::pair<std::chrono::steady_clock::time_point, double>> head;
  const auto give_up = std::chrono::steady_clock::now() + 10s;
  while (!rig.scanner->finished() && std::chrono::steady_clock::now() < give_up) {
    auto line = rig.scanner->next_line(2ms);
    ASSERT_TRUE(line) << line.error().message;
    if (*line) got.push_back(std::move(**line));
    const auto now = std::chrono::steady_clock::now();
    if (!got.empty() && got.size() < 50) head.emplace_back(now, rig.simulator.head_deg_at(now));
  }
  ASSERT_EQ(got.size(), 60u);
  // Real time, 20 ms a line, not the same count whatever the rate; on the
  // instrument's clock, so a line the simulator sends late on a loaded
  // machine still carries its time (to the timer's 10 us).
  for (size_t k = 1; k < got.size(); ++k)
    EXPECT_NEAR(got[k].timer_s - got[k - 1].timer_s, 0.020, 2e-5) << "line " << k;
  // Steadily: never back, and not in steps of a line (a head that jumped
  // from line to line would show one angle per 20 ms, about ten samples).
  ASSERT_GT(head.size(), 100u);
  std::set<long> distinct;
  for (size_t i = 0; i < head.size(); ++i) {
    if (i > 0) {
      EXPECT_GE(head[i].second, head[i - 1].second - 1e-9);
    }
    distinct.insert(std::lround(head[i].second * 1e5));
  }
  EXPECT_GT(distinct.size(), head.size() / 2);
  const double rate = (head.back().second - head.front().second) /
                      std::chrono::duration<double>(head.back().first - head.front().first).count();
  EXPECT_NEAR(rate, 0.5 * 180 / M_PI, 0.1 * 0.5 * 180 / M_PI);
}

TEST(LmsZ210Tcp, RefusedCommandsAndAGoneScannerAreErrors) {
  const Scan scan = test_scan(20, 50);
  sim::LmsSimulator simulator(scan, {});
  Loopback l;
  std::jthread server([&] { simulator.serve(l.fd.get()); });
  StopOnExit stopper{simulator};
  TcpOptions to;
  to.port = l.port;
  LmsOptions lo;
  lo.give_up_after = 300ms;
  auto scanner = make_lms_z210(make_tcp_transport(to), lo);
  FrameConfig f;
  f.points = 21;  // not what the instrument's line holds
  f.lines = 50;
  auto r = scanner->configure(f);
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find("LS refused: ERR:RANGE"), std::string::npos)
      << r.error().message;
  simulator.stop();
  server.join();
  l.fd.reset();  // nothing listens any more
  f.points = 20;
  auto gone = scanner->configure(f);
  EXPECT_FALSE(gone);
}

}  // namespace
}  // namespace scanrig
