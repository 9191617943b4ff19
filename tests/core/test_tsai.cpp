#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "core/ransac.hpp"
#include "core/tsai.hpp"

namespace scanrig {
namespace {

// A rig-like truth: the camera 26 cm above the laser origin, looking out
// horizontally at pan `pan_deg`, with lens distortion; the tsai-notes
// pitfall (Ty ~ 0 in the laser frame) is built in.
TsaiCamera truth_camera(std::mt19937& g, double pan_deg, bool portrait = false) {
  std::normal_distribution<double> N(0, 1);
  TsaiCamera t;
  t.width = portrait ? 1024 : 1536;
  t.height = portrait ? 1536 : 1024;
  t.f = 1400 * (1 + 0.03 * N(g));
  t.kappa1 = (0.02 + 0.02 * std::abs(N(g))) / (t.f * t.f);  // barrel, a few % at the edge
  t.cx = (t.width - 1) / 2.0 + 8 * N(g);
  t.cy = (t.height - 1) / 2.0 + 8 * N(g);
  t.sx = 1 + 0.002 * N(g);
  CameraMount m;
  m.offset_m = {0.04, 0.01 * N(g), 0.26};
  m.yaw_deg = N(g);
  m.pitch_deg = N(g);
  m.roll_deg = N(g);
  const Eigen::Isometry3d pose = camera_from_laser(pan_deg, m);
  t.R = pose.linear();
  t.T = pose.translation();
  return t;
}

// Points the camera sees: on a box room around it (non-coplanar), or on
// the one wall in front (coplanar), with pixel noise.
std::vector<Correspondence> observe(const TsaiCamera& cam, std::mt19937& g, int n, bool one_wall,
                                    double noise_px) {
  std::uniform_real_distribution<double> U(0, 1);
  std::normal_distribution<double> N(0, noise_px);
  std::vector<Correspondence> out;
  const Eigen::Matrix3d laser_from_cam = cam.R.transpose();
  const Eigen::Vector3d centre = -laser_from_cam * cam.T;
  while (static_cast<int>(out.size()) < n) {
    const Eigen::Vector2d px(U(g) * (cam.width - 1), U(g) * (cam.height - 1));
    const Eigen::Vector2d xu = cam.undistorted_sensor(px);
    const Eigen::Vector3d d = laser_from_cam * Eigen::Vector3d(xu.x() / cam.f, xu.y() / cam.f, 1);
    // Depth: a wall 5 m ahead seen at 40 degrees (a wall square to the
    // optical axis leaves f and Tz inseparable, Tsai 1987), or anything
    // between 2 and 9 m.
    const Eigen::Vector3d dn = d.normalized();
    const Eigen::Vector3d normal =
        Eigen::AngleAxisd(40 * M_PI / 180, Eigen::Vector3d::UnitZ()) * laser_from_cam.col(2);
    const double range =
        one_wall ? 5.0 * laser_from_cam.col(2).dot(normal) / dn.dot(normal) : 2 + 7 * U(g);
    const Eigen::Vector3d X = centre + dn * range;
    Correspondence c;
    c.laser = X;
    c.pixel = px + Eigen::Vector2d(N(g), N(g));
    out.push_back(c);
  }
  return out;
}

double rot_err_deg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle() * 180 / M_PI;
}

// Mean reprojection difference between two cameras over the image.
double image_error(const TsaiCamera& a, const TsaiCamera& b) {
  double s = 0;
  int n = 0;
  for (int j = 1; j < 10; ++j)
    for (int i = 1; i < 10; ++i) {
      const Eigen::Vector2d px(i * a.width / 10.0, j * a.height / 10.0);
      const Eigen::Vector2d xu = a.undistorted_sensor(px);
      const Eigen::Vector3d X =
          a.R.transpose() * (Eigen::Vector3d(xu.x() / a.f, xu.y() / a.f, 1) * 4 - a.T);
      const auto q = b.project(X);
      s += q ? (*q - px).norm() : 1e6;
      ++n;
    }
  return s / n;
}

TEST(Tsai, NonCoplanarRecoversTheCamera) {
  std::mt19937 g(5);
  for (int trial = 0; trial < 10; ++trial) {
    const TsaiCamera truth = truth_camera(g, 30 * trial, trial % 3 == 0);
    const auto pts = observe(truth, g, 80, false, 0.3);
    auto r = calibrate_tsai(pts, truth.width, truth.height);
    ASSERT_TRUE(r) << r.error().message;
    EXPECT_FALSE(r->coplanar);
    EXPECT_LT(r->rms_px, 0.6) << r->message;
    EXPECT_LT(rot_err_deg(r->camera.R, truth.R), 0.3);
    EXPECT_LT(std::abs(r->camera.f / truth.f - 1), 0.02);
    EXPECT_LT(image_error(r->camera, truth), 0.5);
  }
}

TEST(Tsai, LinearStageAloneIsClose) {
  std::mt19937 g(6);
  const TsaiCamera truth = truth_camera(g, 100);
  const auto pts = observe(truth, g, 60, false, 0.0);
  TsaiOptions o;
  o.refine = false;
  auto r = calibrate_tsai(pts, truth.width, truth.height, o);
  ASSERT_TRUE(r) << r.error().message;
  EXPECT_LT(rot_err_deg(r->camera.R, truth.R), 2.0);
  EXPECT_LT(std::abs(r->camera.f / truth.f - 1), 0.1);
}

TEST(Tsai, CoplanarPointsUseTheCoplanarVariant) {
  std::mt19937 g(7);
  for (int trial = 0; trial < 5; ++trial) {
    TsaiCamera truth = truth_camera(g, 50 + 40 * trial);
    truth.sx = 1;  // the coplanar variant cannot find sx
    const auto pts = observe(truth, g, 80, true, 0.3);
    auto r = calibrate_tsai(pts, truth.width, truth.height);
    ASSERT_TRUE(r) << r.error().message;
    EXPECT_TRUE(r->coplanar);
    EXPECT_LT(r->rms_px, 0.6) << r->message;
    // Off the plane one wall constrains the camera less: measured 1.1-2.4 px
    // at 4 m on a plane square to the axis, against under 0.5 px from a room.
    EXPECT_LT(image_error(r->camera, truth), 3.0);
  }
}

TEST(Tsai, ExtrinsicsOnlyWithKnownIntrinsics) {
  std::mt19937 g(8);
  const TsaiCamera truth = truth_camera(g, 200);
  const auto pts = observe(truth, g, 30, false, 0.3);
  TsaiCamera intr = truth;
  intr.R = Eigen::Matrix3d::Identity();
  intr.T.setZero();
  auto r = calibrate_extrinsics(pts, intr);
  ASSERT_TRUE(r) << r.error().message;
  EXPECT_LT(rot_err_deg(r->camera.R, truth.R), 0.1);
  EXPECT_LT((r->camera.T - truth.T).norm(), 0.02);
  EXPECT_DOUBLE_EQ(r->camera.f, truth.f);
}

TEST(Tsai, TooFewPointsIsAnError) {
  std::mt19937 g(9);
  const TsaiCamera truth = truth_camera(g, 0);
  const auto pts = observe(truth, g, 6, false, 0);
  auto r = calibrate_tsai(pts, truth.width, truth.height);
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find("at least 7"), std::string::npos);
}

TEST(TsaiRansac, FindsThePlantedOutliers) {
  std::mt19937 g(10);
  const TsaiCamera truth = truth_camera(g, 150);
  auto pts = observe(truth, g, 120, false, 0.5);
  std::uniform_real_distribution<double> U(0, 1);
  std::vector<uint8_t> planted(pts.size(), 0);
  for (size_t i = 0; i < pts.size(); i += 3) {  // a third are wrong matches
    pts[i].pixel = {U(g) * truth.width, U(g) * truth.height};
    planted[i] = 1;
  }
  for (bool known_intrinsics : {false, true}) {
    TsaiCamera intr = truth;
    const TsaiEstimator est = known_intrinsics
                                  ? TsaiEstimator(pts, intr, TsaiOptions{})
                                  : TsaiEstimator(pts, truth.width, truth.height, TsaiOptions{});
    RansacOptions o;
    o.threshold = 3;
    const auto rep = ransac(est, o);
    ASSERT_TRUE(rep.model) << rep.message;
    int wrong = 0;
    for (size_t i = 0; i < pts.size(); ++i)
      if (rep.inliers[i] == planted[i]) {
        // An inlier flagged where we planted an outlier, or the reverse; a
        // random outlier can land within 3 px of the truth by chance.
        if (!planted[i] || reprojection_error(truth, pts[i]) > 3) ++wrong;
      }
    EXPECT_LE(wrong, 2) << rep.message;
    EXPECT_LT(image_error(*rep.model, truth), 1.0);
    EXPECT_EQ(rep.stop, RansacStop::kConfidence);
  }
}

// A line y = a x + b through 2-D points: the quick fit passes through two
// of them, the full one is least squares; both count their calls.
struct LineEstimator {
  using Model = Eigen::Vector2d;  // a, b
  std::span<const Eigen::Vector2d> pts;
  mutable int quick_fits = 0, full_fits = 0;
  int size() const { return static_cast<int>(pts.size()); }
  int min_sample() const { return 2; }
  std::optional<Model> fit_quick(std::span<const int> s) const {
    ++quick_fits;
    const Eigen::Vector2d p = pts[s[0]], q = pts[s[1]];
    if (std::abs(q.x() - p.x()) < 1e-9) return std::nullopt;
    const double a = (q.y() - p.y()) / (q.x() - p.x());
    return Model(a, p.y() - a * p.x());
  }
  std::optional<Model> fit(std::span<const int> s) const {
    ++full_fits;
    Eigen::MatrixXd A(s.size(), 2);
    Eigen::VectorXd y(s.size());
    for (size_t i = 0; i < s.size(); ++i) {
      A.row(Eigen::Index(i)) << pts[s[i]].x(), 1;
      y(Eigen::Index(i)) = pts[s[i]].y();
    }
    return Model(A.colPivHouseholderQr().solve(y));
  }
  double residual(const Model& m, int i) const {
    return std::abs(pts[i].y() - (m(0) * pts[i].x() + m(1)));
  }
};

TEST(Ransac, LocallyOptimisedFitsInFullOnlyTheTrialsThatFindMoreInliers) {
  // 200 points, 60 % of them anywhere, the rest within noise of y = 0.5 x + 2.
  std::mt19937 g(12);
  std::uniform_real_distribution<double> U(0, 100);
  std::normal_distribution<double> N(0, 0.5);
  std::vector<Eigen::Vector2d> pts;
  std::vector<uint8_t> on_line;
  for (int i = 0; i < 200; ++i) {
    const double x = U(g);
    on_line.push_back(i % 5 < 2);
    pts.emplace_back(x, on_line.back() ? 0.5 * x + 2 + N(g) : U(g));
  }
  RansacOptions o;
  o.threshold = 2;
  const LineEstimator lo{pts};
  const auto a = ransac(lo, o);
  o.local_optimisation = false;
  const LineEstimator plain{pts};
  const auto b = ransac(plain, o);
  ASSERT_TRUE(a.model && b.model);
  // Every trial of the plain run is a full fit; the optimised run's trials
  // are quick, and a full fit follows only a better quick one (each at
  // least one more inlier: a few of the 200), plus the final refit.
  EXPECT_EQ(plain.quick_fits, 0);
  EXPECT_EQ(plain.full_fits, b.trials + 1);
  EXPECT_EQ(lo.quick_fits, a.trials);
  EXPECT_LT(lo.full_fits, 20) << a.trials << " trials";
  EXPECT_GT(a.trials, lo.full_fits);
  for (const auto* r : {&a, &b}) {
    EXPECT_NEAR((*r->model)(0), 0.5, 0.01);
    EXPECT_NEAR((*r->model)(1), 2, 0.5);
    int missed = 0;
    for (size_t i = 0; i < pts.size(); ++i) missed += on_line[i] && !r->inliers[i];
    EXPECT_LE(missed, 2);
  }
}

TEST(Ransac, PaperSettingsRunExactlyFiveTrials) {
  std::mt19937 g(11);
  const TsaiCamera truth = truth_camera(g, 10);
  const auto pts = observe(truth, g, 60, false, 0.5);
  const TsaiEstimator est(pts, truth.width, truth.height, TsaiOptions{});
  RansacOptions o;  // paper section 3.2: 5 trials, a third of the pairs, 15 px
  o.adaptive = false;
  o.sample_size = -3;            // a third of the pairs
  o.local_optimisation = false;  // each trial a full calibration
  const auto rep = ransac(est, o);
  EXPECT_EQ(rep.trials, 5);
  EXPECT_EQ(rep.stop, RansacStop::kFixedTrials);
  ASSERT_TRUE(rep.model);
  EXPECT_EQ(rep.num_inliers, 60);
}

}  // namespace
}  // namespace scanrig
