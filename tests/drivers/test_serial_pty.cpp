// The serial transport and the LMS-Z210 driver over a real pseudo-terminal,
// through libserialport (the test runs with tests/drivers/pty_shim.cpp
// preloaded, which lets libserialport open a pty): bytes both ways through a
// symlinked device, a hang-up seen as one and not as a timeout, clear errors
// for a missing device and bad settings, the scan through noise and two
// pulled cables, the baud rate's throughput, and a wrong baud rate.
#include <gtest/gtest.h>
#include <poll.h>
#include <unistd.h>

#include <filesystem>
#include <thread>

#include "drivers/lms_z210/codec.hpp"
#include "drivers/scanner.hpp"
#include "simulators/lms_sim.hpp"
#include "tests/drivers/lms_fixture.hpp"

namespace scanrig {
namespace {

using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using testing::StopOnExit;
using testing::test_scan;

std::string temp_link(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          (name + "-" + std::to_string(::getpid()) + ".tty"))
      .string();
}

std::span<const uint8_t> bytes(const std::string& s) {
  return {reinterpret_cast<const uint8_t*>(s.data()), s.size()};
}

TEST(SerialPty, CarriesBytesBothWaysThroughLibserialport) {
  auto line = sim::PtyLine::create(temp_link("serial-bytes"));
  ASSERT_TRUE(line) << line.error().message;
  SerialOptions o;
  o.device = line->link_path();  // a symlink, as /dev/serial/by-id/... is
  o.baud = 115200;
  o.flow = FlowControl::kRtsCts;
  auto t = make_serial_transport(o);
  ASSERT_TRUE(t->open()) << t->open().error().message;
  EXPECT_NE(t->describe().find(line->slave_path()), std::string::npos) << t->describe();
  ASSERT_TRUE(t->write(bytes("ID\r"), 500ms));
  char got[8] = {};
  pollfd p{line->master(), POLLIN, 0};
  ASSERT_EQ(::poll(&p, 1, 1000), 1);
  ASSERT_EQ(::read(line->master(), got, sizeof got), 3);
  EXPECT_EQ(std::string(got, 3), "ID\r");
  ASSERT_EQ(::write(line->master(), "*ID\r\n", 5), 5);
  uint8_t buf[16];
  size_t n = 0;
  const auto give_up = Clock::now() + 1s;
  while (n < 5 && Clock::now() < give_up) {
    auto r = t->read(std::span(buf + n, sizeof buf - n), 200ms);
    ASSERT_TRUE(r) << r.error().message;
    n += *r;
  }
  EXPECT_EQ(std::string(reinterpret_cast<char*>(buf), n), "*ID\r\n");
  // Nothing more: a timeout, in about the time asked.
  const auto t0 = Clock::now();
  auto quiet = t->read(buf, 100ms);
  ASSERT_TRUE(quiet);
  EXPECT_EQ(*quiet, 0u);
  EXPECT_LT(Clock::now() - t0, 400ms);
}

TEST(SerialPty, HangUpIsAnErrorAndNotATimeout) {
  auto line = sim::PtyLine::create(temp_link("serial-hangup"));
  ASSERT_TRUE(line);
  SerialOptions o;
  o.device = line->link_path();
  auto t = make_serial_transport(o);
  ASSERT_TRUE(t->open());
  ASSERT_TRUE(line->replug());  // the cable is pulled: the old pty is gone
  const auto t0 = Clock::now();
  uint8_t buf[8];
  auto r = t->read(buf, 2000ms);
  ASSERT_FALSE(r);
  EXPECT_LT(Clock::now() - t0, 500ms) << "a hang-up must not wait for the timeout";
  EXPECT_NE(r.error().message.find("hung up"), std::string::npos) << r.error().message;
  EXPECT_FALSE(t->is_open());
  // The link now points at the new pty, and reopening follows it.
  ASSERT_TRUE(t->open()) << t->open().error().message;
  EXPECT_NE(t->describe().find(line->slave_path()), std::string::npos);
}

TEST(SerialPty, MissingDeviceAndBadSettingsAreNamed) {
  SerialOptions o;
  o.device = "/dev/ttyNOSUCH-scanrig";
  auto r = make_serial_transport(o)->open();
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find("/dev/ttyNOSUCH-scanrig"), std::string::npos);
  // A file that is no serial port.
  o.device = "/dev/null";
  r = make_serial_transport(o)->open();
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find("/dev/null"), std::string::npos) << r.error().message;
  o.device = "/dev/ttyS0";
  o.baud = 7;
  EXPECT_NE(o.validate().error().message.find("baud 7"), std::string::npos);
  o.baud = 9600;
  o.stop_bits = 3;
  EXPECT_FALSE(o.validate());
  EXPECT_FALSE(parse_parity("mark"));
  EXPECT_EQ(*parse_flow("rtscts"), FlowControl::kRtsCts);
  EXPECT_FALSE(parse_flow("hardware"));
}

// The driver and simulator on a pty; returns the lines, in the order given.
struct PtyRun {
  std::vector<ScanLine> lines;
  ScannerStats stats;
  double seconds = 0;
};

PtyRun run_scan(const Scan& scan, const sim::LmsSimOptions& so, int host_baud) {
  PtyRun out;
  auto line = sim::PtyLine::create(temp_link("serial-scan"));
  EXPECT_TRUE(line);
  if (!line) return out;
  sim::LmsSimulator simulator(scan, so);
  std::jthread server([&] { simulator.serve(*line); });
  StopOnExit stopper{simulator};
  SerialOptions o;
  o.device = line->link_path();
  o.baud = host_baud;
  LmsOptions lo;
  lo.line_timeout = 500ms;
  auto scanner = make_lms_z210(make_serial_transport(o), lo);
  FrameConfig f;
  f.points = scan.rows;
  f.lines = scan.cols;
  const auto t0 = Clock::now();
  auto c = scanner->configure(f);
  EXPECT_TRUE(c) << c.error().message;
  if (!c || !scanner->start()) return out;
  const auto give_up = Clock::now() + 60s;
  while (!scanner->finished() && Clock::now() < give_up) {
    auto l = scanner->next_line(200ms);
    EXPECT_TRUE(l) << l.error().message;
    if (!l) break;
    if (*l) out.lines.push_back(std::move(**l));
  }
  out.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  out.stats = scanner->stats();
  return out;
}

TEST(LmsZ210Pty, EveryLineOnceInOrderThroughNoiseAndTwoPulledCables) {
  const Scan scan = test_scan(40, 300);
  sim::LmsSimOptions so;
  so.baud = 2000000;
  so.faults.garbage_per_byte = 2e-4;
  so.faults.corrupt_every = 29;
  so.faults.drop_after_lines = {90, 200};
  so.faults.low_batt_at_line = 100;
  const PtyRun run = run_scan(scan, so, 2000000);
  ASSERT_EQ(static_cast<int>(run.lines.size()), scan.cols);
  for (int c = 0; c < scan.cols; ++c) {
    ASSERT_EQ(run.lines[c].line, uint32_t(c));
    for (int r = 0; r < scan.rows; r += 5)
      EXPECT_NEAR(run.lines[c].range_m[r], scan.valid(r, c) ? scan.range_m(r, c) : 0.f, 6e-4f);
  }
  EXPECT_GE(run.stats.reconnects, 2u);
  EXPECT_GT(run.stats.corrupted_records, 0u);
  EXPECT_GE(run.stats.instrument_errors, 1u);
}

TEST(LmsZ210Pty, LineRateFollowsTheBaudRate) {
  // 20 points of 10 bytes: 228-byte records; 9600 baud carries 960 bytes/s.
  const Scan scan = test_scan(20, 16);
  sim::LmsSimOptions so;
  so.baud = 9600;
  const PtyRun run = run_scan(scan, so, 9600);
  ASSERT_EQ(static_cast<int>(run.lines.size()), scan.cols);
  const double bytes = scan.cols * (lms::kHeaderBytes + 20 * 10 + lms::kCrcBytes);
  EXPECT_GT(run.seconds, 0.9 * bytes / 960) << "faster than 9600 baud carries";
  EXPECT_LT(run.seconds, 1.5 * bytes / 960 + 1.0);
}

TEST(LmsZ210Pty, APacedFrameTooFastForTheLinkRunsAtTheLinksPaceOnTheInstrumentsClock) {
  // 100 lines/s asked for, 228-byte records at 9600 baud: 0.2375 s a line
  // on the wire, so the instrument scans a line every 0.2375 s (+2 %), each
  // at its time whatever this process does (a pace set by the sends would
  // show the wire's 0.2375 s and the simulator's delays).
  const Scan scan = test_scan(20, 8);
  sim::LmsSimOptions so;
  so.baud = 9600;
  so.line_rate_hz = 100;
  const PtyRun run = run_scan(scan, so, 9600);
  ASSERT_EQ(static_cast<int>(run.lines.size()), scan.cols);
  const double wire_s = (lms::kHeaderBytes + 20 * 10 + lms::kCrcBytes) / 960.0;
  for (size_t k = 1; k < run.lines.size(); ++k)
    EXPECT_NEAR(run.lines[k].timer_s - run.lines[k - 1].timer_s, 1.02 * wire_s, 2e-5)
        << "line " << k;
  // The driver knows what the wire took: the daemon's shot angles need it.
  for (const ScanLine& l : run.lines) EXPECT_NEAR(l.transfer_s, wire_s, 1e-9);
}

TEST(LmsZ210Pty, WrongBaudRateIsAClearErrorNotAHang) {
  const Scan scan = test_scan(20, 16);
  sim::LmsSimOptions so;
  so.baud = 115200;
  auto line = sim::PtyLine::create(temp_link("serial-baud"));
  ASSERT_TRUE(line);
  sim::LmsSimulator simulator(scan, so);
  std::jthread server([&] { simulator.serve(*line); });
  StopOnExit stopper{simulator};
  SerialOptions o;
  o.device = line->link_path();
  o.baud = 9600;
  LmsOptions lo;
  lo.reply_timeout = 300ms;
  auto scanner = make_lms_z210(make_serial_transport(o), lo);
  FrameConfig f;
  f.points = 20;
  f.lines = 16;
  const auto t0 = Clock::now();
  auto r = scanner->configure(f);
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find("no reply to LS"), std::string::npos) << r.error().message;
  EXPECT_LT(Clock::now() - t0, 3s);
}

}  // namespace
}  // namespace scanrig
