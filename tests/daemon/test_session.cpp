// A session directory: lines kept across a crash and a reopen, a torn tail
// dropped, photos with their metadata, and a finished session that reads as
// a station dataset (scan.ptx, photos/NN.png + NN.json, rig.toml).
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "core/photo.hpp"
#include "core/ptx.hpp"
#include "daemon/session.hpp"
#include "tests/drivers/lms_fixture.hpp"

namespace scanrig {
namespace {

namespace fs = std::filesystem;

// The line the scanner driver would deliver for column c of `s`.
ScanLine line_of(const Scan& s, int c) {
  ScanLine l;
  l.line = uint32_t(c);
  l.frame_angle_deg = -s.azimuth_rad(0, c) * 180 / M_PI;
  l.timer_s = 0.04 * c;
  for (int r = 0; r < s.rows; ++r) {
    l.range_m.push_back(s.valid(r, c) ? s.range_m(r, c) : 0.f);
    l.amplitude.push_back(s.reflectance(r, c));
    l.line_angle_deg.push_back(float(s.elevation_rad(r, c) * 180 / M_PI));
  }
  return l;
}

TEST(Session, LinesSurviveAReopenAndAFinishedSessionIsAStation) {
  const fs::path root = fs::temp_directory_path() / ("sessions-" + std::to_string(::getpid()));
  fs::remove_all(root);
  fs::create_directories(root);
  const Scan src = testing::test_scan(24, 60);
  RigConfig rig;
  rig.scanner.rows = src.rows;
  rig.scanner.columns = src.cols;
  std::string dir;
  {
    auto s = Session::create(root.string(), rig, {FsyncPolicy::kNever, {}}, "S1");
    ASSERT_TRUE(s) << s.error().message;
    dir = s->info().dir;
    for (int c = 0; c < 40; ++c) ASSERT_TRUE(s->append_line(line_of(src, c)));
    cv::Mat photo(32, 48, CV_8UC3, cv::Scalar(10, 20, 30));
    ASSERT_TRUE(s->add_photo({0, 12.5, 1.25}, photo));
    auto wrong = s->append_line(line_of(testing::test_scan(10, 60), 3));
    ASSERT_FALSE(wrong);
    EXPECT_NE(wrong.error().message.find("does not fit"), std::string::npos);
  }  // the daemon dies here: no finish
  // A torn last record, as a power cut mid-write leaves it.
  fs::resize_file(dir + "/lines.log", fs::file_size(dir + "/lines.log") - 7);
  auto again = Session::open(dir, {});
  ASSERT_TRUE(again) << again.error().message;
  EXPECT_EQ(again->info().state, SessionState::kScanning);
  ASSERT_EQ(again->lines().size(), 39u) << "every whole line, the torn one dropped";
  EXPECT_GT(again->recovery().torn_bytes, 0u);
  for (int c = 39; c < src.cols; ++c) ASSERT_TRUE(again->append_line(line_of(src, c)));
  ASSERT_TRUE(again->finish());

  auto listed = list_sessions(root.string());
  ASSERT_EQ(listed.size(), 1u);
  EXPECT_EQ(listed[0].state, SessionState::kFinished);
  EXPECT_EQ(listed[0].photos.size(), 1u);
  auto scan = read_ptx_scan(dir + "/scan.ptx");
  ASSERT_TRUE(scan) << scan.error().message;
  ASSERT_EQ(scan->rows, src.rows);
  ASSERT_EQ(scan->cols, src.cols);
  for (int c = 0; c < src.cols; c += 7)
    for (int r = 0; r < src.rows; r += 3) {
      ASSERT_EQ(scan->valid(r, c), src.valid(r, c)) << r << "," << c;
      if (src.valid(r, c)) {
        EXPECT_NEAR(scan->range_m(r, c), src.range_m(r, c), 1e-3);
      }
    }
  auto photo = read_photo(dir + "/photos/00.png");
  ASSERT_TRUE(photo) << photo.error().message;
  EXPECT_DOUBLE_EQ(*photo->pan_deg, 12.5);
  EXPECT_TRUE(load_rig_config(dir + "/rig.toml"));
  // Finished: no more lines.
  auto done = Session::open(dir, {});
  ASSERT_TRUE(done);
  EXPECT_FALSE(done->append_line(line_of(src, 0)));
  // A second session of the same name is refused; a broken one is listed as a problem.
  EXPECT_FALSE(Session::create(root.string(), rig, {}, "S1"));
  fs::create_directories(root / "junk");
  std::vector<std::string> problems;
  EXPECT_EQ(list_sessions(root.string(), &problems).size(), 1u);
  EXPECT_EQ(problems.size(), 1u);
  fs::remove_all(root);
}

TEST(Session, LineRecordsRefuseWhatTheyCannotHold) {
  ScanLine l;
  l.line = 5;
  l.range_m = {1, 2, 3};
  auto bytes = encode_scan_line(l);
  auto back = decode_scan_line(bytes);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->range_m, l.range_m);
  bytes.pop_back();
  EXPECT_FALSE(decode_scan_line(bytes));
  EXPECT_FALSE(decode_scan_line(std::span<const uint8_t>(bytes.data(), 3)));
}

TEST(Session, LinesThatHaveNotComeGetAnglesInStepWithTheOthers) {
  // A frame through +-180 degrees, 10 lines 1 degree apart, lines 0-1, 4
  // and 6 there: between them interpolated, beyond them extrapolated, and
  // the sweep unwrapped.
  const double d = M_PI / 180;
  std::vector<double> az(10, NAN);
  az[0] = 178 * d;
  az[1] = 177 * d;
  az[4] = 174 * d;
  az[6] = 172 * d;
  fill_line_angles(az);
  for (int c = 0; c < 10; ++c) EXPECT_NEAR(az[size_t(c)], (178 - c) * d, 1e-9) << c;
  // The instrument's angles wrap; the sweep's do not.
  ScannerConfig sc;
  sc.azimuth_start_deg = 100;
  sc.azimuth_span_deg = 200;
  EXPECT_NEAR(frame_angle_in_sweep(sc, -150), 210, 1e-9);
  EXPECT_NEAR(frame_angle_in_sweep(sc, 120), 120, 1e-9);
  EXPECT_NEAR(frame_angle_in_sweep(sc, 100 - 360), 100, 1e-9);
  // A partial frame: the lines so far, the rest without returns.
  const Scan src = testing::test_scan(8, 30);
  std::map<uint32_t, ScanLine> lines;
  for (int c = 0; c < 12; ++c) lines[uint32_t(c)] = line_of(src, c);
  const Scan part = scan_from_lines(lines, src.rows, src.cols);
  EXPECT_EQ(part.valid_count(), [&] {
    int n = 0;
    for (int c = 0; c < 12; ++c)
      for (int r = 0; r < src.rows; ++r) n += src.valid(r, c);
    return n;
  }());
  const double step = part.azimuth_rad(0, 11) - part.azimuth_rad(0, 10);
  EXPECT_NEAR(part.azimuth_rad(0, 29) - part.azimuth_rad(0, 11), 18 * step, 1e-4);
}

}  // namespace
}  // namespace scanrig
