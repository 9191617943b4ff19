#include <gtest/gtest.h>

#include <Eigen/Core>
#include <numbers>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <random>

#include "core/camera.hpp"

namespace scanrig {
namespace {

TsaiCamera random_tsai(std::mt19937& g, int w, int h) {
  std::uniform_real_distribution<double> U(-1, 1);
  TsaiCamera t;
  t.width = w;
  t.height = h;
  t.f = 1400 * (1 + 0.2 * U(g));
  // kappa1 in 1/px^2, as kappa1 * r^2 at the corners: barrel (> 0 in Tsai's
  // sign) up to 12%, pincushion to 4%, the range of real zoom lenses.
  const double r2 = 0.25 * (w * w + h * h);
  t.kappa1 = (0.04 + 0.08 * U(g)) / r2;
  t.cx = w / 2.0 + 30 * U(g);
  t.cy = h / 2.0 + 30 * U(g);
  t.sx = 1 + 0.01 * U(g);
  t.R = Eigen::AngleAxisd(U(g) * 3, Eigen::Vector3d(U(g), U(g), U(g)).normalized())
            .toRotationMatrix();
  t.T = Eigen::Vector3d(U(g), U(g), U(g)) * 0.3;
  return t;
}

TEST(TsaiExport, OpenCvReproducesTsaiOverTheWholeImage) {
  std::mt19937 g(11);
  for (int trial = 0; trial < 40; ++trial) {
    const bool portrait = trial % 2;
    const TsaiCamera ts = random_tsai(g, portrait ? 1024 : 1536, portrait ? 1536 : 1024);
    const OpenCvExport ex = to_opencv(ts);
    EXPECT_LE(ex.max_residual_px, 0.05) << "trial " << trial << " kappa1 " << ts.kappa1;
    // Independently of the export's own measure: project a dense grid of
    // laser points through both models, via cv::projectPoints for OpenCV.
    std::vector<cv::Point3d> pts;
    std::vector<Eigen::Vector2d> expect;
    for (int j = 0; j <= 30; ++j)
      for (int i = 0; i <= 30; ++i) {
        const Eigen::Vector2d px(i * (ts.width - 1) / 30.0, j * (ts.height - 1) / 30.0);
        const Eigen::Vector2d xu = ts.undistorted_sensor(px);
        const double depth = 2 + (i + j) % 7;
        const Eigen::Vector3d xc(xu.x() / ts.f * depth, xu.y() / ts.f * depth, depth);
        const Eigen::Vector3d xl = ts.R.transpose() * (xc - ts.T);
        const auto p = ts.project(xl);
        ASSERT_TRUE(p);
        EXPECT_NEAR((*p - px).norm(), 0, 1e-6);  // Tsai's own round trip
        pts.emplace_back(xl.x(), xl.y(), xl.z());
        expect.push_back(px);
      }
    cv::Mat K, R, rvec;
    cv::eigen2cv(ex.camera.K, K);
    cv::eigen2cv(ex.camera.R, R);
    cv::Rodrigues(R, rvec);
    const cv::Vec3d t(ex.camera.t.x(), ex.camera.t.y(), ex.camera.t.z());
    std::vector<cv::Point2d> uv;
    cv::projectPoints(pts, rvec, t, K,
                      std::vector<double>(ex.camera.dist.begin(), ex.camera.dist.end()), uv);
    double worst = 0;
    for (size_t k = 0; k < uv.size(); ++k)
      worst = std::max(worst, std::hypot(uv[k].x - expect[k].x(), uv[k].y - expect[k].y()));
    EXPECT_LE(worst, 0.05) << "trial " << trial;
  }
}

TEST(TsaiExport, ReportsWhenFiveCoefficientsCannotFollowTheLens) {
  // Strong pincushion: OpenCV's polynomial cannot follow Tsai's model to
  // 0.05 px, and the export must say so rather than hide it.
  TsaiCamera t;
  t.width = 1536;
  t.height = 1024;
  t.f = 1400;
  t.cx = 768;
  t.cy = 512;
  t.kappa1 = -0.15 / (0.25 * (1536.0 * 1536 + 1024 * 1024));
  const OpenCvExport ex = to_opencv(t);
  EXPECT_GT(ex.max_residual_px, 0.05);
  EXPECT_LT(ex.rms_residual_px, ex.max_residual_px);
}

TEST(OpenCvCamera, ProjectMatchesCvProjectPoints) {
  OpenCvCamera c;
  c.width = 1536;
  c.height = 1024;
  c.K << 1420, 0, 770, 0, 1415, 505, 0, 0, 1;
  c.dist = {-0.12, 0.04, 2e-4, -3e-4, 0.002};
  c.R = Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.2, 1, 0.1).normalized()).toRotationMatrix();
  c.t = {0.05, -0.2, 0.1};
  cv::Mat K, R, rvec;
  cv::eigen2cv(c.K, K);
  cv::eigen2cv(c.R, R);
  cv::Rodrigues(R, rvec);
  std::mt19937 g(3);
  std::uniform_real_distribution<double> U(-2, 2);
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector3d xc(U(g), U(g), 3 + U(g));
    const Eigen::Vector3d xl = c.R.transpose() * (xc - c.t);
    std::vector<cv::Point2d> uv;
    cv::projectPoints(std::vector<cv::Point3d>{{xl.x(), xl.y(), xl.z()}}, rvec,
                      cv::Vec3d(c.t.x(), c.t.y(), c.t.z()), K,
                      std::vector<double>(c.dist.begin(), c.dist.end()), uv);
    const auto p = c.project(xl);
    ASSERT_TRUE(p);
    EXPECT_NEAR(p->x(), uv[0].x, 1e-7);
    EXPECT_NEAR(p->y(), uv[0].y, 1e-7);
    // And the inverse of the distortion brings the pixel back to the ray.
    const Eigen::Vector2d xn = c.undistort_pixel(*p);
    EXPECT_NEAR(xn.x(), xc.x() / xc.z(), 1e-9);
    EXPECT_NEAR(xn.y(), xc.y() / xc.z(), 1e-9);
  }
}

TEST(TsaiCamera, PointsBeyondTheDistortionFoldDoNotProject) {
  TsaiCamera t;
  t.width = 100;
  t.height = 100;
  t.f = 100;
  t.kappa1 = -1e-3;  // fold at rd = 1/sqrt(3e-3) ~ 18 px
  EXPECT_TRUE(t.project({0.01, 0, 1}));
  EXPECT_FALSE(t.project({1.0, 0, 1}));
  EXPECT_FALSE(t.project({0, 0, -1}));  // behind the camera
}

TEST(TsaiCamera, ProjectionDerivativesMatchDifferences) {
  for (const double kappa1 : {-1.2e-7, 0.0, 2e-7}) {
    TsaiCamera t;
    t.width = 1536;
    t.height = 1024;
    t.f = 1400;
    t.kappa1 = kappa1;
    t.cx = 770;
    t.cy = 505;
    t.sx = 1.02;
    std::mt19937 g(7);
    std::uniform_real_distribution<double> U(-1, 1);
    for (int i = 0; i < 100; ++i) {
      const Eigen::Vector3d xc(1.5 * U(g), U(g), 3 + 0.5 * U(g));
      const auto p = t.project_camera_point(xc);
      ASSERT_TRUE(p);
      EXPECT_LT((p->px - *t.project(xc)).norm(), 1e-9);  // R = I, T = 0
      auto at = [&](const TsaiCamera& c, const Eigen::Vector3d& x) {
        return *c.project_camera_point(x);
      };
      const double h = 1e-6;
      for (int k = 0; k < 3; ++k) {
        const Eigen::Vector3d e = Eigen::Vector3d::Unit(k) * h;
        const Eigen::Vector2d d = (at(t, xc + e).px - at(t, xc - e).px) / (2 * h);
        EXPECT_LT((d - p->d_xc.col(k)).norm(), 1e-4 * (1 + d.norm())) << k;
      }
      TsaiCamera a = t, b = t;
      a.f *= std::exp(h);
      b.f *= std::exp(-h);
      const Eigen::Vector2d df = (at(a, xc).px - at(b, xc).px) / (2 * h);
      EXPECT_LT((df - p->d_log_f).norm(), 1e-4 * (1 + df.norm()));
      a = t;
      b = t;
      const double hk = 1e-12;
      a.kappa1 += hk;
      b.kappa1 -= hk;
      const Eigen::Vector2d dk = (at(a, xc).px - at(b, xc).px) / (2 * hk);
      EXPECT_LT((dk - p->d_kappa1).norm(), 1e-3 * (1 + dk.norm()));
    }
  }
}

TEST(So3, TheLeftJacobianCarriesAChangeOfTheRotationVector) {
  for (const Eigen::Vector3d& w : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0.3, -0.2, 0.5),
                                   Eigen::Vector3d(1e-10, 0, 2e-10), Eigen::Vector3d(0, 2.5, 0)}) {
    const Eigen::Vector3d dw(2e-6, -1e-6, 1.5e-6);
    const Eigen::Matrix3d lhs = so3_exp(w + dw);
    const Eigen::Matrix3d rhs = so3_exp(so3_left_jacobian(w) * dw) * so3_exp(w);
    EXPECT_LT((lhs - rhs).norm(), 1e-10) << w.transpose();
    // exp(w) turns by |w| about w.
    EXPECT_NEAR(Eigen::AngleAxisd(so3_exp(w)).angle(), w.norm(), 1e-12);
    EXPECT_LT((so3_exp(w) * w - w).norm(), 1e-12);
    // And it is not the identity once w is large: the test above can fail.
    if (w.norm() > 1) {
      EXPECT_GT((so3_exp(dw) * so3_exp(w) - lhs).norm(), 1e-7);
    }
  }
}

// The view is where the photo's centre pixel looks: a principal point off
// the centre turns it as much as the rotation would, and the two cancel.
TEST(TsaiCamera, TheViewIsTheRayThroughThePhotosCentre) {
  std::mt19937 g(7);
  for (int i = 0; i < 20; ++i) {
    TsaiCamera t = random_tsai(g, 1600, 1200);
    const Eigen::Vector2d centre(799.5, 599.5);
    const Eigen::Vector2d xu = t.undistorted_sensor(centre);
    const Eigen::Vector3d ray = t.R.transpose() * Eigen::Vector3d(xu.x(), xu.y(), t.f).normalized();
    const Eigen::Matrix3d v = view_rotation(t);
    EXPECT_LT((v.transpose() * Eigen::Vector3d::UnitZ() - ray).norm(), 1e-12) << i;
    EXPECT_NEAR(view_turn_deg(t, v), 0, 1e-6);
    // The same view from a centred principal point: the rotation alone.
    TsaiCamera c = t;
    c.cx = centre.x();
    c.cy = centre.y();
    c.R = v;
    EXPECT_NEAR(view_turn_deg(c, v), 0, 1e-6);
    EXPECT_LT((view_rotation(c) - v).norm(), 1e-12);
    // The principal point moved by 1 % of the width and nothing else: the
    // view turns by the angle of that many pixels (of width f sx) at the
    // focal length.
    c.cx += 16;
    EXPECT_NEAR(view_turn_deg(c, v), std::atan(16 / (c.sx * c.f)) * 180 / std::numbers::pi, 1e-4)
        << i;
  }
}

TEST(CameraMount, PanTurnsClockwiseAndAnglesMeanWhatTheySay) {
  CameraMount m;
  auto axis = [](const Eigen::Isometry3d& p) { return Eigen::Vector3d(p.linear().row(2)); };
  EXPECT_TRUE(axis(camera_from_laser(0, m)).isApprox(Eigen::Vector3d(1, 0, 0), 1e-12));
  // Clockwise seen from above: +x turns towards -y.
  EXPECT_TRUE(axis(camera_from_laser(90, m)).isApprox(Eigen::Vector3d(0, -1, 0), 1e-12));
  // Image y points down, image x to the right.
  const Eigen::Isometry3d p0 = camera_from_laser(0, m);
  EXPECT_TRUE(Eigen::Vector3d(p0.linear().row(1)).isApprox(Eigen::Vector3d(0, 0, -1), 1e-12));
  EXPECT_TRUE(Eigen::Vector3d(p0.linear().row(0)).isApprox(Eigen::Vector3d(0, -1, 0), 1e-12));
  m.pitch_deg = 10;
  EXPECT_GT(axis(camera_from_laser(0, m)).z(), 0.17);
  m.pitch_deg = 0;
  m.yaw_deg = 10;  // to the right = clockwise = towards -y at pan 0
  EXPECT_LT(axis(camera_from_laser(0, m)).y(), -0.17);
  m.yaw_deg = 0;
  m.offset_m = {0.1, 0.2, 0.3};
  const Eigen::Isometry3d p = camera_from_laser(90, m);
  const Eigen::Vector3d centre = -p.linear().transpose() * p.translation();
  // forward (0,-1,0)*0.1 + right (-1,0,0)*0.2 + up 0.3
  EXPECT_TRUE(centre.isApprox(Eigen::Vector3d(-0.2, -0.1, 0.3), 1e-12));
}

}  // namespace
}  // namespace scanrig
