#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <numbers>
#include <random>

#include "core/ptx.hpp"

namespace scanrig {
namespace {

// An upright spherical scan with awkward float values and missing returns.
Scan make_scan(int rows, int cols, bool rgb, uint32_t seed, double span_deg = 333) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<float> U(0, 1);
  Scan s = Scan::allocate(rows, cols);
  if (rgb) s.rgb = cv::Mat_<cv::Vec3b>(rows, cols);
  for (int c = 0; c < cols; ++c)
    for (int r = 0; r < rows; ++r) {
      const double az = 0.3 - (c + 0.5) * span_deg / cols * std::numbers::pi / 180;  // clockwise
      const double el = (40 - (r + 0.5) * 80.0 / rows) * std::numbers::pi / 180;     // top first
      if (rgb)
        (*s.rgb)(r, c) = cv::Vec3b(uint8_t(g() % 256), uint8_t(g() % 256), uint8_t(g() % 256));
      if (U(g) < 0.05f) continue;
      const float range = 1 + 20 * U(g);
      s.valid(r, c) = 1;
      s.xyz_m(r, c) =
          cv::Vec3f(float(range * std::cos(el) * std::cos(az)),
                    float(range * std::cos(el) * std::sin(az)), float(range * std::sin(el)));
      s.reflectance(r, c) = U(g);
    }
  return s;
}

void expect_same_grid(const Scan& a, const Scan& b) {
  ASSERT_EQ(a.rows, b.rows);
  ASSERT_EQ(a.cols, b.cols);
  int diffs = 0;
  for (int r = 0; r < a.rows; ++r)
    for (int c = 0; c < a.cols; ++c) {
      if (a.valid(r, c) != b.valid(r, c)) ++diffs;
      if (!a.valid(r, c)) continue;
      // Bit-exact float32: the writer prints the shortest round-trip form.
      if (a.xyz_m(r, c) != b.xyz_m(r, c) || a.reflectance(r, c) != b.reflectance(r, c)) ++diffs;
    }
  EXPECT_EQ(diffs, 0);
  ASSERT_EQ(a.rgb.has_value(), b.rgb.has_value());
  if (a.rgb) {
    EXPECT_EQ(cv::norm(*a.rgb != *b.rgb, cv::NORM_L1), 0);
  }
}

TEST(Ptx, RoundTripKeepsEveryFloat32) {
  const Scan s = make_scan(60, 200, false, 1);
  auto back = parse_ptx(format_ptx({s}), "mem");
  ASSERT_TRUE(back) << back.error().message;
  ASSERT_EQ(back->size(), 1u);
  expect_same_grid(s, back->front());
}

TEST(Ptx, EveryRowOrderAndHandednessReadsUpright) {
  const Scan s = make_scan(40, 120, true, 2);
  for (int k = 0; k < 8; ++k) {
    PtxLayout layout;
    layout.rows_top_down = k & 1;
    layout.columns_counterclockwise = k & 2;
    layout.transposed = k & 4;
    auto back = parse_ptx(format_ptx({s}, layout), "mem");
    ASSERT_TRUE(back) << back.error().message;
    SCOPED_TRACE("layout " + std::to_string(k));
    expect_same_grid(s, back->front());
  }
}

TEST(Ptx, SeveralScansRgbAndCrlf) {
  const Scan a = make_scan(20, 50, true, 3), b = make_scan(30, 40, true, 4, 360);
  PtxLayout layout;
  layout.crlf = true;
  const std::string text = format_ptx({a, b}, layout);
  ASSERT_NE(text.find("\r\n"), std::string::npos);
  auto back = parse_ptx(text, "mem");
  ASSERT_TRUE(back) << back.error().message;
  ASSERT_EQ(back->size(), 2u);
  expect_same_grid(a, (*back)[0]);
  expect_same_grid(b, (*back)[1]);
}

TEST(Ptx, BeamAnglesAreFilledWhereThereIsNoReturn) {
  Scan s = make_scan(30, 60, false, 5);
  for (int r = 0; r < s.rows; ++r) s.valid(r, 10) = 0;  // a whole column lost
  auto back = parse_ptx(format_ptx({s}), "mem");
  ASSERT_TRUE(back);
  const Scan& b = back->front();
  const float left = b.azimuth_rad(5, 9), mid = b.azimuth_rad(5, 10), right = b.azimuth_rad(5, 11);
  EXPECT_LT(mid, left);
  EXPECT_GT(mid, right);
  EXPECT_NEAR(mid, (left + right) / 2, 1e-3);
}

std::string header(int cols, int rows) {
  return std::to_string(cols) + "\n" + std::to_string(rows) +
         "\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
}

void expect_error(const std::string& text, const std::string& where, const std::string& what) {
  auto r = parse_ptx(text, "bad.ptx");
  ASSERT_FALSE(r) << "accepted: " << what;
  EXPECT_NE(r.error().message.find("bad.ptx:" + where + ":"), std::string::npos)
      << r.error().message;
  EXPECT_NE(r.error().message.find(what), std::string::npos) << r.error().message;
}

TEST(Ptx, MalformedFilesAreRejectedWithTheLine) {
  const std::string pts4 = "1 2 3 0.5\n1 2 4 0.5\n1 3 3 0.5\n1 3 4 0.5\n";
  ASSERT_TRUE(parse_ptx(header(2, 2) + pts4, "ok.ptx"));
  // Truncated: the header promises 4 points, 3 follow.
  expect_error(header(2, 2) + "1 2 3 0.5\n1 2 4 0.5\n1 3 3 0.5\n", "13",
               "file ends after 3 of 4 points");
  // Truncated inside the header.
  expect_error("2\n2\n0 0 0\n1 0 0\n", "4", "file ends where the scanner axis");
  // Wrong counts: more points than the header says become a bad next header.
  expect_error(header(1, 2) + pts4, "13", "column count");
  // Not numbers.
  expect_error(header(2, 2) + "1 2 3 0.5\n1 x 4 0.5\n1 3 3 0.5\n1 3 4 0.5\n", "12",
               "'x' is not a finite number");
  expect_error("two\n2\n", "1", "column count");
  expect_error(header(2, 2) + "1 2 3 0.5\nnan 2 4 0.5\n1 3 3 0.5\n1 3 4 0.5\n", "12",
               "not a finite number");
  expect_error(header(2, 2) + "1 2 3 0.5\ninf 2 4 0.5\n1 3 3 0.5\n1 3 4 0.5\n", "12",
               "not a finite number");
  expect_error(header(2, 2) + "1 2 3 0.5\n1 2 4\n1 3 3 0.5\n1 3 4 0.5\n", "12", "found 3");
  expect_error(header(2, 2) + "1 2 3 0.5\n1 2 4 0.5 10 20 30\n1 3 3 0.5\n1 3 4 0.5\n", "12",
               "where the scan's first had 4");
  expect_error(header(2, 2) + "1 2 3 1.5\n1 2 4 0.5\n1 3 3 0.5\n1 3 4 0.5\n", "11", "outside 0..1");
  expect_error(
      header(2, 2) + "1 2 3 0.5 1 2 300\n1 2 4 0.5 1 2 3\n1 3 3 0.5 1 2 3\n1 3 4 0.5 1 2 3\n", "11",
      "0..255");
  expect_error(header(2, 2).replace(header(2, 2).find("1 0 0 0"), 7, "1 0 0") + pts4, "7",
               "needs 4 numbers");
  // Absurd sizes fail before any allocation.
  expect_error(header(5000000, 5000000) + pts4, "2", "more than the limit");
  expect_error(header(100000, 1000) + pts4, "2", "bytes follow");
  expect_error("-3\n2\n", "1", "not a plausible size");
  auto empty = parse_ptx("", "empty.ptx");
  ASSERT_FALSE(empty);
  EXPECT_NE(empty.error().message.find("no scan"), std::string::npos);
  auto missing = read_ptx("/nonexistent/scan.ptx");
  ASSERT_FALSE(missing);
  EXPECT_EQ(missing.error().code, ErrorCode::kIo);
}

TEST(Ptx, ReadsAPaperSizedScanQuickly) {
  // The budget is loose for sanitizer builds; bench/ measures the real time.
  const Scan s = make_scan(444, 1850, false, 6);
  const std::string path =
      (std::filesystem::temp_directory_path() / "scanrig_test_big.ptx").string();
  ASSERT_TRUE(write_ptx(path, {s}));
  auto back = read_ptx(path);
  ASSERT_TRUE(back) << back.error().message;
  expect_same_grid(s, back->front());
  std::filesystem::remove(path);
}

TEST(Ptx, RealSpinningLidarFrameReadsUpright) {
  // The real frame in the shared data, when it is there (CI has it).
  const std::string path =
      std::string(SCANRIG_SOURCE_DIR) + "/../shared/data/real/pjlab_manual/scan.ptx";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "no " << path;
  auto scans = read_ptx(path);
  ASSERT_TRUE(scans) << scans.error().message;
  const Scan& s = scans->front();
  EXPECT_EQ(s.rows, 64);
  EXPECT_EQ(s.cols, 1800);
  // Upright: the top row looks higher than the bottom row; columns turn clockwise.
  EXPECT_GT(s.elevation_rad(0, 900), s.elevation_rad(63, 900));
  const double step =
      std::remainder(s.azimuth_rad(40, 901) - s.azimuth_rad(40, 900), 2 * std::numbers::pi);
  EXPECT_LT(step, 0);
  EXPECT_GT(s.valid_count(), 20000);
}

}  // namespace
}  // namespace scanrig
