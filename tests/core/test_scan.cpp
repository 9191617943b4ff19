#include <gtest/gtest.h>

#include <cmath>

#include "core/scan.hpp"

namespace scanrig {
namespace {

TEST(Scan, ReflectanceImageIsBlackWhereThereIsNoReturn) {
  Scan s = Scan::allocate(2, 3);
  s.valid(0, 0) = 1;
  s.reflectance(0, 0) = 1.0f;
  s.valid(1, 2) = 1;
  s.reflectance(1, 2) = 0.5f;
  s.reflectance(0, 1) = 0.9f;  // no return: must not show
  const cv::Mat img = s.reflectance_image();
  EXPECT_EQ(img.at<uint8_t>(0, 0), 255);
  EXPECT_EQ(img.at<uint8_t>(1, 2), 128);
  EXPECT_EQ(img.at<uint8_t>(0, 1), 0);
  EXPECT_EQ(s.valid_count(), 2);
}

// A 3 x 4 grid looking along +x: a wall 2 m away in columns 0-1, one 6 m
// away in columns 2-3, and no return at row 2, column 0.
Scan two_walls() {
  Scan s = Scan::allocate(3, 4);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) {
      const float az = -0.01f * float(c), el = 0.01f * float(1 - r);
      const float d = c < 2 ? 2.f : 6.f;
      s.azimuth_rad(r, c) = az;
      s.elevation_rad(r, c) = el;
      if (r == 2 && c == 0) continue;
      s.valid(r, c) = 1;
      s.xyz_m(r, c) = cv::Vec3f(d * std::cos(el) * std::cos(az), d * std::cos(el) * std::sin(az),
                                d * std::sin(el));
      s.range_m(r, c) = d;
      s.reflectance(r, c) = 0.1f * float(c + 1);
    }
  return s;
}

TEST(Scan, UpsamplingInterpolatesWithinASurfaceAndNeverBetweenTwo) {
  const Scan s = two_walls();
  const Scan f = s.upsampled(2);
  ASSERT_EQ(f.rows, 6);
  ASSERT_EQ(f.cols, 8);
  // Fine (1, 1) lies a quarter of a cell from coarse (0, 0) towards (1, 1),
  // all four on the near wall: interpolated.
  EXPECT_EQ(f.valid(1, 1), 1);
  EXPECT_NEAR(f.range_m(1, 1), 2.f, 1e-3f);
  EXPECT_NEAR(f.reflectance(1, 1), 0.75f * 0.1f + 0.25f * 0.2f, 1e-6f);
  EXPECT_NEAR(f.azimuth_rad(1, 1), -0.0025f, 1e-6f);
  // Fine columns 3 and 4 lie between coarse 1 (near) and 2 (far): each
  // takes its nearer cell, never a point between the walls.
  for (int r = 0; r < 4; ++r) {
    EXPECT_NEAR(f.range_m(r, 3), 2.f, 1e-5f) << r;
    EXPECT_NEAR(f.range_m(r, 4), 6.f, 1e-5f) << r;
  }
  // Beside the cell without a return: its own fine cells have none, and a
  // fine cell nearer a returning one copies it.
  EXPECT_EQ(f.valid(5, 0), 0);
  EXPECT_EQ(f.valid(4, 1), 0);
  EXPECT_EQ(f.valid(3, 1), 1);
  EXPECT_EQ(f.valid(5, 2), 1);
  EXPECT_NEAR(f.range_m(5, 2), 2.f, 1e-5f);
  // Every fine point lies on one of the two walls.
  for (int r = 0; r < f.rows; ++r)
    for (int c = 0; c < f.cols; ++c)
      if (f.valid(r, c)) {
        const float d = f.range_m(r, c);
        EXPECT_TRUE(std::abs(d - 2.f) < 1e-3f || std::abs(d - 6.f) < 1e-3f) << r << "," << c;
      }
  EXPECT_EQ(s.upsampled(1).cols, 4);
}

}  // namespace
}  // namespace scanrig
