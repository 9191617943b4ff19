#include <gtest/gtest.h>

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

}  // namespace
}  // namespace scanrig
