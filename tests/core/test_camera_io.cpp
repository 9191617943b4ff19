#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>

#include "core/camera_io.hpp"

namespace scanrig {
namespace {

std::string tmp(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("scanrig_test_" + name)).string();
}

OpenCvCamera sample() {
  OpenCvCamera c;
  c.width = 1536;
  c.height = 1024;
  c.K << 1401.25, 0, 771.5, 0, 1399.75, 509.25, 0, 0, 1;
  c.dist = {-0.1, 0.03, 1e-4, -2e-4, 0.001};
  c.R = Eigen::AngleAxisd(1.1, Eigen::Vector3d(0.3, -1, 0.2).normalized()).toRotationMatrix();
  c.t = {0.01, -0.25, 0.04};
  return c;
}

TEST(CameraYml, RoundTripAndReadableByFileStorage) {
  CameraFile f;
  f.camera = sample();
  f.success = false;
  TsaiCamera t;
  t.f = 1400;
  f.tsai = t;
  const std::string path = tmp("camera.yml");
  ASSERT_TRUE(write_camera_yml(path, f));
  auto back = read_camera_yml(path);
  ASSERT_TRUE(back) << back.error().message;
  EXPECT_FALSE(back->success);
  EXPECT_TRUE(back->camera.K.isApprox(f.camera.K, 1e-12));
  EXPECT_TRUE(back->camera.R.isApprox(f.camera.R, 1e-12));
  EXPECT_TRUE(back->camera.t.isApprox(f.camera.t, 1e-12));
  for (int i = 0; i < 5; ++i) EXPECT_DOUBLE_EQ(back->camera.dist[i], f.camera.dist[i]);
  // The contract's keys, read the way any OpenCV program would.
  cv::FileStorage fs(path, cv::FileStorage::READ);
  ASSERT_TRUE(fs.isOpened());
  cv::Mat K, d, R, tr;
  fs["camera_matrix"] >> K;
  fs["distortion_coefficients"] >> d;
  fs["rotation"] >> R;
  fs["translation"] >> tr;
  EXPECT_EQ(K.rows, 3);
  EXPECT_EQ(d.total(), 5u);
  EXPECT_EQ(R.rows, 3);
  EXPECT_EQ(tr.total(), 3u);
  EXPECT_EQ(static_cast<int>(fs["image_width"]), 1536);
  EXPECT_EQ(static_cast<int>(fs["success"]), 0);
}

TEST(CameraYml, IntrinsicsOnlyAndBadFiles) {
  const std::string path = tmp("intr.yml");
  {
    cv::FileStorage fs(path, cv::FileStorage::WRITE);
    fs << "image_width" << 1920 << "image_height" << 1200;
    fs << "camera_matrix" << cv::Mat(cv::Matx33d(2000, 0, 960, 0, 2000, 600, 0, 0, 1));
    fs << "distortion_coefficients" << cv::Mat(cv::Matx<double, 1, 4>(-0.1, 0.1, 0, 0));
  }
  auto intr = read_camera_yml(path, true);
  ASSERT_TRUE(intr) << intr.error().message;
  EXPECT_FALSE(intr->has_pose);
  EXPECT_DOUBLE_EQ(intr->camera.dist[1], 0.1);
  auto full = read_camera_yml(path, false);
  ASSERT_FALSE(full);
  EXPECT_NE(full.error().message.find("'rotation'"), std::string::npos);

  const std::string bad = tmp("bad.yml");
  std::ofstream(bad) << "%YAML:1.0\n---\nimage_width: 10\nimage_height: 10\ncamera_matrix: 3\n";
  auto r = read_camera_yml(bad, true);
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find("camera_matrix"), std::string::npos) << r.error().message;
  std::ofstream(bad) << "this is : not : yaml : [";
  EXPECT_FALSE(read_camera_yml(bad, true));
  EXPECT_FALSE(read_camera_yml(tmp("missing.yml")));
}

TEST(TruthJson, RoundTripAndErrors) {
  const OpenCvCamera c = sample();
  auto back = parse_truth_json(format_truth_json(c), "t.json");
  ASSERT_TRUE(back) << back.error().message;
  EXPECT_EQ(back->width, c.width);
  EXPECT_TRUE(back->K.isApprox(c.K, 1e-15));
  EXPECT_TRUE(back->R.isApprox(c.R, 1e-15));
  EXPECT_TRUE(back->t.isApprox(c.t, 1e-15));
  EXPECT_EQ(back->dist, c.dist);
  auto r = parse_truth_json("{\"image_width\": 3}", "t.json");
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find("t.json"), std::string::npos);
  EXPECT_FALSE(parse_truth_json("{", "t.json"));
  EXPECT_FALSE(parse_truth_json(
      R"({"image_width":1,"image_height":1,"K":[[1,0],[0,1]],"R":[[1,0,0],[0,1,0],[0,0,1]],"t":[0,0,0]})",
      "t.json"));
}

}  // namespace
}  // namespace scanrig

#include <opencv2/imgcodecs.hpp>

#include "core/photo.hpp"

namespace scanrig {
namespace {

TEST(Photo, ReadsImageAndMetadataBesideIt) {
  const std::string img = tmp("photo.png"), meta = tmp("photo.json");
  cv::imwrite(img, cv::Mat(20, 30, CV_8UC3, cv::Scalar(1, 2, 3)));
  std::ofstream(meta) << R"({"pan_deg": 41.5, "time_s": 12.25})";
  auto p = read_photo(img);
  ASSERT_TRUE(p) << p.error().message;
  EXPECT_EQ(p->bgr.cols, 30);
  EXPECT_DOUBLE_EQ(*p->pan_deg, 41.5);
  EXPECT_DOUBLE_EQ(*p->time_s, 12.25);
  std::ofstream(meta) << R"({"pan_deg": "east"})";
  auto bad = read_photo(img);
  ASSERT_FALSE(bad);
  EXPECT_NE(bad.error().message.find("'pan_deg' must be a finite number"), std::string::npos);
  std::filesystem::remove(meta);
  auto plain = read_photo(img);
  ASSERT_TRUE(plain);
  EXPECT_FALSE(plain->pan_deg);
  cv::imwrite(img, cv::Mat(2, 3000, CV_8UC3, cv::Scalar(1, 2, 3)));  // a strip, no photo
  auto strip = read_photo(img);
  ASSERT_FALSE(strip);
  EXPECT_NE(strip.error().message.find("3000 x 2 pixels; a photo needs 16 a side"),
            std::string::npos)
      << strip.error().message;
  std::ofstream(img) << "not a png";
  EXPECT_FALSE(read_photo(img));
  EXPECT_FALSE(read_photo(tmp("nothing.png")));
}

}  // namespace
}  // namespace scanrig
