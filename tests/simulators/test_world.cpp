// Would a wrong world be caught? The camera renderer, the laser and the
// ground-truth camera must agree on where every surface is.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "simulators/station.hpp"

namespace scanrig::sim {
namespace {

struct MarkerWall {
  Scene scene;
  std::vector<Eigen::Vector3d> centres;
};

// A wall 4 m ahead (+x) with a grid of black discs, lit evenly.
MarkerWall marker_wall() {
  MarkerWall w;
  Material white;
  white.base = Vec3(0.9f, 0.9f, 0.9f);
  const int wall = w.scene.add_material(white);
  w.scene.add_quad(Vec3(4, -4, -3), Vec3(0, 8, 0), Vec3(0, 0, 6), wall);
  const float half = 0.06f;
  const int marker = w.scene.add_material(marker_material(half, 0.04f));
  for (float y = -2.1f; y <= 2.11f; y += 0.6f)
    for (float z = -1.2f; z <= 1.61f; z += 0.4f) {
      // Quads spanned by (+y, +z) with their corner at (centre - half).
      w.scene.add_quad(Vec3(3.99f, y - half, z - half), Vec3(0, 2 * half, 0), Vec3(0, 0, 2 * half),
                       marker);
      w.centres.emplace_back(3.99, y, z);
    }
  w.scene.ambient = Vec3(1, 1, 1);
  w.scene.build();
  return w;
}

OpenCvCamera test_camera() {
  OpenCvCamera c;
  c.width = 1536;
  c.height = 1024;
  c.K << 1380 * 1.002, 0, 781.3, 0, 1380, 498.6, 0, 0, 1;
  c.dist = {-0.13, 0.05, 2e-4, -3e-4, 0};
  CameraMount m;
  m.offset_m = {0.05, 0.02, 0.25};
  m.yaw_deg = 1.5;
  m.pitch_deg = -1.2;
  m.roll_deg = 0.8;
  const Eigen::Isometry3d pose = camera_from_laser(0.4, m);
  c.R = pose.linear();
  c.t = pose.translation();
  return c;
}

TEST(World, RenderedMarkersLandWhereTheTruthCameraProjectsThem) {
  const MarkerWall w = marker_wall();
  const OpenCvCamera cam = test_camera();
  const cv::Mat photo = render_photo(w.scene, cam, clean_effects());
  cv::Mat grey;
  cv::cvtColor(photo, grey, cv::COLOR_BGR2GRAY);
  int measured = 0;
  double worst = 0;
  for (const Eigen::Vector3d& X : w.centres) {
    const auto p = cam.project(X);
    ASSERT_TRUE(p);
    const int R = 26;
    if (p->x() < R || p->y() < R || p->x() > cam.width - R - 1 || p->y() > cam.height - R - 1)
      continue;
    // Centroid of the dark disc around the predicted spot.
    double sx = 0, sy = 0, sw = 0;
    for (int v = int(p->y()) - R; v <= int(p->y()) + R; ++v)
      for (int u = int(p->x()) - R; u <= int(p->x()) + R; ++u) {
        const double wgt = std::max(0, 128 - int(grey.at<uint8_t>(v, u)));
        sx += wgt * u;
        sy += wgt * v;
        sw += wgt;
      }
    ASSERT_GT(sw, 0) << "no marker near " << p->transpose();
    const double err = std::hypot(sx / sw - p->x(), sy / sw - p->y());
    worst = std::max(worst, err);
    ++measured;
  }
  EXPECT_GE(measured, 40);  // markers out to the distorted corners
  EXPECT_LT(worst, 0.5);
}

TEST(World, ScanPointsProjectOntoTheSurfaceTheCameraSees) {
  const MarkerWall w = marker_wall();
  const OpenCvCamera cam = test_camera();
  ScannerConfig sc;
  sc.rows = 80;
  sc.columns = 120;
  sc.azimuth_start_deg = -30;
  sc.azimuth_span_deg = 60;
  sc.elevation_min_deg = -25;
  sc.elevation_max_deg = 25;
  LaserOptions exact;
  exact.noise = false;
  LaserTruth truth;
  const Scan scan = simulate_scan(w.scene, sc, exact, 1, &truth);
  const cv::Mat photo = render_photo(w.scene, cam, clean_effects());
  const Eigen::Vector3d centre = cam.centre_laser();
  int checked = 0, colour_agrees = 0, occluded = 0;
  for (int r = 0; r < scan.rows; ++r)
    for (int c = 0; c < scan.cols; ++c) {
      if (!scan.valid(r, c)) continue;
      const cv::Vec3f x = scan.xyz_m(r, c);
      const Eigen::Vector3d X(x[0], x[1], x[2]);
      const auto p = cam.project(X);
      if (!p || p->x() < 1 || p->y() < 1 || p->x() > cam.width - 2 || p->y() > cam.height - 2)
        continue;
      // The camera's ray through that pixel meets the same point.
      const Eigen::Vector2d xn = cam.undistort_pixel(*p);
      const Eigen::Vector3d d =
          (cam.R.transpose() * Eigen::Vector3d(xn.x(), xn.y(), 1)).normalized();
      const auto hit = w.scene.intersect(centre.cast<float>(), d.cast<float>());
      ASSERT_TRUE(hit);
      // Closer means a marker's edge hides the point from the camera but not
      // from the laser (parallax); farther would be a bug.
      const double behind = (X - centre).norm() - hit->t;
      ASSERT_GT(behind, -2e-3);
      if (behind > 2e-3) {
        ++occluded;
        continue;
      }
      EXPECT_NEAR((hit->p.cast<double>() - X).norm(), 0, 2e-3);
      // And the photo shows there the colour the cell has in the truth.
      const cv::Vec3b seen =
          photo.at<cv::Vec3b>(int(std::lround(p->y())), int(std::lround(p->x())));
      const cv::Vec3b want = truth.colour(r, c);
      if (std::abs(int(seen[1]) - int(want[1])) < 12) ++colour_agrees;
      ++checked;
    }
  EXPECT_GT(checked, 3000);
  EXPECT_LT(occluded, checked / 50);
  EXPECT_GT(colour_agrees, checked * 0.98);
}

TEST(World, BoxesCylindersAndSpheresAreHitFromOutsideAndInside) {
  Scene s;
  s.add_material(Material{});
  s.add_box(Vec3(2, -1, -1), Vec3(3, 1, 1), 0);
  s.add_cylinder(Vec3(-3, 0, -1), 0.5f, 2, 0);
  s.add_sphere(Vec3(0, 4, 0), 1, 0);
  s.add_box(Vec3(-10, -10, -10), Vec3(10, 10, 10), 0);  // a room around everything
  s.build();
  auto h = s.intersect(Vec3::Zero(), Vec3(1, 0, 0));
  ASSERT_TRUE(h);
  EXPECT_NEAR(h->t, 2, 1e-5);
  EXPECT_NEAR(h->n.x(), -1, 1e-6);
  h = s.intersect(Vec3::Zero(), Vec3(-1, 0, 0));
  ASSERT_TRUE(h);
  EXPECT_NEAR(h->t, 2.5, 1e-5);
  h = s.intersect(Vec3::Zero(), Vec3(0, 1, 0));
  ASSERT_TRUE(h);
  EXPECT_NEAR(h->t, 3, 1e-5);
  h = s.intersect(Vec3::Zero(), Vec3(0, 0, 1));
  ASSERT_TRUE(h);
  EXPECT_NEAR(h->t, 10, 1e-4);  // the room's ceiling, hit from inside
  EXPECT_TRUE(s.occluded(Vec3::Zero(), Vec3(1, 0, 0), 5));
  EXPECT_FALSE(s.occluded(Vec3::Zero(), Vec3(1, 0, 0), 1.5f));
}

}  // namespace
}  // namespace scanrig::sim
