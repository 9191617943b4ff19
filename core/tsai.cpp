#include "core/tsai.hpp"

#include <Eigen/Dense>
#include <Eigen/Geometry>
#include <cmath>
#include <opencv2/calib3d.hpp>

namespace scanrig {

namespace {

constexpr double kUnprojectable = 1e6;

Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& m) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d r = svd.matrixU() * svd.matrixV().transpose();
  if (r.determinant() < 0) {
    Eigen::Matrix3d u = svd.matrixU();
    u.col(2) *= -1;
    r = u * svd.matrixV().transpose();
  }
  return r;
}

// Stage 2 shared by both variants: f and Tz by linear least squares (no
// distortion), from both image coordinates.
bool solve_f_tz(std::span<const Correspondence> pts, const std::vector<Eigen::Vector3d>& world,
                const Eigen::Matrix3d& R, double Tx, double Ty, double cx, double cy, double sx,
                double& f, double& Tz) {
  const int n = static_cast<int>(pts.size());
  Eigen::MatrixXd A(2 * n, 2);
  Eigen::VectorXd b(2 * n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d& X = world[i];
    const double x = R.row(0).dot(X) + Tx, y = R.row(1).dot(X) + Ty, w = R.row(2).dot(X);
    const double xd = (pts[i].pixel.x() - cx) / sx, yd = pts[i].pixel.y() - cy;
    A.row(2 * i) << x, -xd;
    b(2 * i) = w * xd;
    A.row(2 * i + 1) << y, -yd;
    b(2 * i + 1) = w * yd;
  }
  const Eigen::Vector2d s = A.colPivHouseholderQr().solve(b);
  f = s(0);
  Tz = s(1);
  return std::isfinite(f) && std::isfinite(Tz);
}

// Chooses the sign of Ty: a point far from the image centre must project on
// its own side of it.
int far_point(std::span<const Correspondence> pts, double cx, double cy) {
  int best = 0;
  double d = -1;
  for (int i = 0; i < static_cast<int>(pts.size()); ++i) {
    const double e = std::abs(pts[i].pixel.x() - cx) + std::abs(pts[i].pixel.y() - cy);
    if (e > d) {
      d = e;
      best = i;
    }
  }
  return best;
}

struct Linear {
  Eigen::Matrix3d R;
  Eigen::Vector3d T;
  double f = 0, sx = 1;
};

// Completes a stage-1 solution whose first two rotation rows are set: third
// row, orthonormalisation, stage 2 (f, Tz), and Tsai's sign fix when f < 0
// (the solution mirrored through the image plane).
std::optional<Linear> finish_linear(std::span<const Correspondence> pts,
                                    const std::vector<Eigen::Vector3d>& world, Eigen::Matrix3d R,
                                    double Tx, double Ty, double cx, double cy, double sx) {
  R.row(2) = R.row(0).cross(R.row(1));
  R = nearest_rotation(R);
  double f = 0, Tz = 0;
  if (!solve_f_tz(pts, world, R, Tx, Ty, cx, cy, sx, f, Tz)) return std::nullopt;
  if (f < 0) {
    R(0, 2) = -R(0, 2);
    R(1, 2) = -R(1, 2);
    R(2, 0) = -R(2, 0);
    R(2, 1) = -R(2, 1);
    R = nearest_rotation(R);
    if (!solve_f_tz(pts, world, R, Tx, Ty, cx, cy, sx, f, Tz)) return std::nullopt;
  }
  if (!(f > 0)) return std::nullopt;
  Linear out;
  out.R = R;
  out.T = {Tx, Ty, Tz};
  out.f = f;
  out.sx = sx;
  return out;
}

// Non-coplanar stage 1 (7 unknowns) + stage 2, in a world frame with origin
// `origin` (see tsai-notes: Ty must not be near zero).
std::optional<Linear> linear_noncoplanar(std::span<const Correspondence> pts,
                                         const std::vector<Eigen::Vector3d>& world, double cx,
                                         double cy) {
  const int n = static_cast<int>(pts.size());
  Eigen::MatrixXd A(n, 7);
  Eigen::VectorXd b(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d& X = world[i];
    const double xd = pts[i].pixel.x() - cx, yd = pts[i].pixel.y() - cy;
    A.row(i) << yd * X.x(), yd * X.y(), yd * X.z(), yd, -xd * X.x(), -xd * X.y(), -xd * X.z();
    b(i) = xd;
  }
  const Eigen::VectorXd L = A.colPivHouseholderQr().solve(b);
  const double inv_ty = L.tail<3>().norm();
  if (!(inv_ty > 0) || !L.allFinite()) return std::nullopt;
  double Ty = 1 / inv_ty;
  const double sx = L.head<3>().norm() * Ty;
  if (!(sx > 0.5 && sx < 2)) return std::nullopt;
  const int k = far_point(pts, cx, cy);
  for (int attempt = 0; attempt < 2; ++attempt) {
    Eigen::Matrix3d R;
    R.row(0) = L.head<3>().transpose() * Ty / sx;
    R.row(1) = L.tail<3>().transpose() * Ty;
    const double Tx = L(3) * Ty / sx;
    const Eigen::Vector3d& X = world[k];
    const double x = R.row(0).dot(X) + Tx, y = R.row(1).dot(X) + Ty;
    const double xd = pts[k].pixel.x() - cx, yd = pts[k].pixel.y() - cy;
    if (attempt == 0 && (x * xd < 0 || y * yd < 0)) {
      Ty = -Ty;
      continue;
    }
    return finish_linear(pts, world, R, Tx, Ty, cx, cy, sx);
  }
  return std::nullopt;
}

// Coplanar stage 1 (5 unknowns, sx = 1) + stage 2; world points have z = 0.
std::optional<Linear> linear_coplanar(std::span<const Correspondence> pts,
                                      const std::vector<Eigen::Vector3d>& world, double cx,
                                      double cy) {
  const int n = static_cast<int>(pts.size());
  Eigen::MatrixXd A(n, 5);
  Eigen::VectorXd b(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d& X = world[i];
    const double xd = pts[i].pixel.x() - cx, yd = pts[i].pixel.y() - cy;
    A.row(i) << yd * X.x(), yd * X.y(), yd, -xd * X.x(), -xd * X.y();
    b(i) = xd;
  }
  const Eigen::VectorXd L = A.colPivHouseholderQr().solve(b);
  if (!L.allFinite()) return std::nullopt;
  const double r1 = L(0), r2 = L(1), r4 = L(3), r5 = L(4);
  const double Sr = r1 * r1 + r2 * r2 + r4 * r4 + r5 * r5;
  const double det = r1 * r5 - r4 * r2;
  double ty2;
  if (std::abs(det) > 1e-12 * Sr) {
    ty2 = (Sr - std::sqrt(std::max(0.0, Sr * Sr - 4 * det * det))) / (2 * det * det);
  } else {
    ty2 = 1 / std::max(r1 * r1 + r2 * r2, r4 * r4 + r5 * r5);
  }
  double Ty = std::sqrt(ty2);
  const int k = far_point(pts, cx, cy);
  for (int attempt = 0; attempt < 2; ++attempt) {
    const double R1 = r1 * Ty, R2 = r2 * Ty, R4 = r4 * Ty, R5 = r5 * Ty, Tx = L(2) * Ty;
    const Eigen::Vector3d& X = world[k];
    const double x = R1 * X.x() + R2 * X.y() + Tx, y = R4 * X.x() + R5 * X.y() + Ty;
    const double xd = pts[k].pixel.x() - cx, yd = pts[k].pixel.y() - cy;
    if (attempt == 0 && (x * xd < 0 || y * yd < 0)) {
      Ty = -Ty;
      continue;
    }
    Eigen::Matrix3d R;
    const double R3 = std::sqrt(std::max(0.0, 1 - R1 * R1 - R2 * R2));
    double R6 = std::sqrt(std::max(0.0, 1 - R4 * R4 - R5 * R5));
    if (R1 * R4 + R2 * R5 > 0) R6 = -R6;
    R.row(0) << R1, R2, R3;
    R.row(1) << R4, R5, R6;
    return finish_linear(pts, world, R, Tx, Ty, cx, cy, 1.0);
  }
  return std::nullopt;
}

double rms(const TsaiCamera& cam, std::span<const Correspondence> pts) {
  double s = 0;
  for (const auto& c : pts) s += std::pow(std::min(reprojection_error(cam, c), kUnprojectable), 2);
  return pts.empty() ? 0 : std::sqrt(s / pts.size());
}

// Parameters: [f, kappa1 * f^2, cx, cy, sx, w (3, rotation increment), T (3)].
struct Packing {
  Eigen::Matrix3d R0;
  bool intrinsics = true, principal_point = true, scale = true;
};

TsaiCamera unpack(const Eigen::VectorXd& x, const TsaiCamera& base, const Packing& p) {
  TsaiCamera c = base;
  int i = 0;
  if (p.intrinsics) {
    c.f = x(i++);
    c.kappa1 = x(i++) / (c.f * c.f);
    if (p.principal_point) {
      c.cx = x(i++);
      c.cy = x(i++);
    }
    if (p.scale) c.sx = x(i++);
  }
  c.R = so3_exp(x.segment<3>(i)) * p.R0;
  i += 3;
  c.T = x.segment<3>(i);
  return c;
}

Eigen::VectorXd pack(const TsaiCamera& c, const Packing& p) {
  std::vector<double> v;
  if (p.intrinsics) {
    v.push_back(c.f);
    v.push_back(c.kappa1 * c.f * c.f);
    if (p.principal_point) {
      v.push_back(c.cx);
      v.push_back(c.cy);
    }
    if (p.scale) v.push_back(c.sx);
  }
  for (int k = 0; k < 3; ++k) v.push_back(0);
  for (int k = 0; k < 3; ++k) v.push_back(c.T(k));
  return Eigen::Map<Eigen::VectorXd>(v.data(), static_cast<int>(v.size()));
}

LmSummary refine(TsaiCamera& cam, std::span<const Correspondence> pts, const Packing& p,
                 const LmOptions& lm, const std::optional<CameraPrior>& prior) {
  Packing pk = p;
  pk.R0 = cam.R;
  Eigen::VectorXd x = pack(cam, pk);
  const TsaiCamera base = cam;
  const bool use_centre = prior && prior->centre_laser;
  const bool use_focal = prior && prior->focal_px && p.intrinsics;
  const int extra = (use_centre ? 3 : 0) + (use_focal ? 1 : 0);
  const double w = std::sqrt(double(pts.size()));
  const Eigen::Index n_rows = 2 * Eigen::Index(pts.size());
  auto prior_residuals = [&](const TsaiCamera& c) {
    Eigen::VectorXd r(extra);
    int k = 0;
    if (use_centre) {
      const Eigen::Vector3d centre = -c.R.transpose() * c.T;
      r.segment<3>(k) = w * (centre - *prior->centre_laser) / prior->centre_sigma_m;
      k += 3;
    }
    if (use_focal) r(k) = w * (c.f / *prior->focal_px - 1) / prior->focal_sigma_rel;
    return r;
  };
  auto residuals = [&](const Eigen::VectorXd& v) {
    const TsaiCamera c = unpack(v, base, pk);
    Eigen::VectorXd r(n_rows + extra);
    r.tail(extra) = prior_residuals(c);
    for (size_t i = 0; i < pts.size(); ++i) {
      const auto q = c.project(pts[i].laser);
      if (!q) {
        r(2 * i) = r(2 * i + 1) = 1e3;
        continue;
      }
      r(2 * i) = q->x() - pts[i].pixel.x();
      r(2 * i + 1) = q->y() - pts[i].pixel.y();
    }
    return r;
  };
  // The correspondences' rows analytically (forward differences would
  // project every point once per parameter, most of a RANSAC's time), the
  // prior's few by differences.
  const Eigen::Index n_intrinsics = x.size() - 6;
  auto jacobian = [&](const Eigen::VectorXd& v, const Eigen::VectorXd& r, Eigen::MatrixXd& J) {
    const TsaiCamera c = unpack(v, base, pk);
    J.setZero(r.size(), v.size());
    const Eigen::Matrix3d Jl = so3_left_jacobian(v.segment<3>(n_intrinsics));  // R = exp(w) R0
    for (Eigen::Index i = 0; i < Eigen::Index(pts.size()); ++i) {
      const Eigen::Vector3d u = c.R * pts[i].laser;
      const auto q = c.project_camera_point(u + c.T);
      if (!q) continue;  // the constant residual of a point that does not project
      auto rows = J.middleRows<2>(2 * i);
      Eigen::Index j = 0;
      if (pk.intrinsics) {
        // f, and kappa1 f^2 (kappa1 moves with f at a fixed parameter).
        rows.col(j++) = q->d_log_f / c.f - 2 * c.kappa1 / c.f * q->d_kappa1;
        rows.col(j++) = q->d_kappa1 / (c.f * c.f);
        if (pk.principal_point) {
          rows(0, j++) = 1;
          rows(1, j++) = 1;
        }
        if (pk.scale) rows(0, j++) = (q->px.x() - c.cx) / c.sx;
      }
      for (int k = 0; k < 2; ++k)
        rows.block<1, 3>(k, j) = u.cross(q->d_xc.row(k).transpose()).transpose() * Jl;
      rows.block<2, 3>(0, j + 3) = q->d_xc;
    }
    forward_differences(
        [&](const Eigen::VectorXd& y) { return prior_residuals(unpack(y, base, pk)); }, v,
        r.tail(extra), J, n_rows, lm.step_scale);
  };
  const LmSummary s = levenberg_marquardt(residuals, jacobian, x, lm);
  cam = unpack(x, base, pk);
  return s;
}

}  // namespace

double reprojection_error(const TsaiCamera& camera, const Correspondence& c) {
  const auto p = camera.project(c.laser);
  if (!p) return kUnprojectable;
  return (*p - c.pixel).norm();
}

Result<TsaiResult> calibrate_tsai(std::span<const Correspondence> pts, int width, int height,
                                  const TsaiOptions& opt) {
  const int n = static_cast<int>(pts.size());
  // Coplanarity from the centred points' spread.
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& c : pts) mean += c.laser;
  if (n > 0) mean /= n;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& c : pts) cov += (c.laser - mean) * (c.laser - mean).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  const Eigen::Vector3d sv = eig.eigenvalues().cwiseMax(0).cwiseSqrt();
  const bool coplanar = opt.variant == TsaiVariant::kCoplanar ||
                        (opt.variant == TsaiVariant::kAuto && sv(0) < opt.coplanar_ratio * sv(2));
  const int needed = coplanar ? 5 : 7;
  if (n < needed)
    return fail(ErrorCode::kNumerical, "Tsai calibration needs at least " + std::to_string(needed) +
                                           " correspondences, has " + std::to_string(n));
  const double cx = (width - 1) / 2.0, cy = (height - 1) / 2.0;
  // World origin at the control point farthest from the image's horizontal
  // centre line, so that Ty is far from zero (tsai-notes, first pitfall).
  int o = 0;
  for (int i = 1; i < n; ++i)
    if (std::abs(pts[i].pixel.y() - cy) > std::abs(pts[o].pixel.y() - cy)) o = i;
  const Eigen::Vector3d origin = pts[o].laser;
  // In the coplanar case the world frame also puts the plane at z = 0.
  Eigen::Matrix3d frame = Eigen::Matrix3d::Identity();  // world = frame * (laser - origin)
  if (coplanar) {
    frame.row(0) = eig.eigenvectors().col(2).transpose();
    frame.row(1) = eig.eigenvectors().col(1).transpose();
    frame.row(2) = frame.row(0).cross(frame.row(1));
  }
  std::vector<Eigen::Vector3d> world(n);
  for (int i = 0; i < n; ++i) {
    world[i] = frame * (pts[i].laser - origin);
    if (coplanar) world[i].z() = 0;
  }
  const auto lin =
      coplanar ? linear_coplanar(pts, world, cx, cy) : linear_noncoplanar(pts, world, cx, cy);
  if (!lin)
    return fail(ErrorCode::kNumerical, "Tsai's linear stage found no camera (degenerate points?)");
  TsaiResult res;
  res.coplanar = coplanar;
  res.points = n;
  TsaiCamera& cam = res.camera;
  cam.width = width;
  cam.height = height;
  cam.f = lin->f;
  cam.sx = lin->sx;
  cam.cx = cx;
  cam.cy = cy;
  cam.kappa1 = 0;
  // Back to the laser frame: X_c = R frame (X - o) + T.
  cam.R = lin->R * frame;
  cam.T = lin->T - cam.R * origin;
  if (opt.refine) {
    // First f, kappa1 and the pose with the centre fixed, then everything.
    Packing p;
    p.principal_point = false;
    p.scale = false;
    res.refinement = refine(cam, pts, p, opt.lm, opt.prior);
    p.principal_point = opt.refine_principal_point;
    p.scale = opt.refine_scale_factor && !coplanar;
    res.refinement = refine(cam, pts, p, opt.lm, opt.prior);
    // The rig's own prediction as a second start.
    if (opt.prior && opt.prior->rotation && opt.prior->centre_laser && opt.prior->focal_px) {
      TsaiCamera alt = cam;
      alt.R = *opt.prior->rotation;
      alt.T = -alt.R * *opt.prior->centre_laser;
      alt.f = *opt.prior->focal_px;
      alt.kappa1 = 0;
      alt.sx = 1;
      alt.cx = cx;
      alt.cy = cy;
      Packing q;
      q.principal_point = false;
      q.scale = false;
      refine(alt, pts, q, opt.lm, opt.prior);
      const LmSummary s2 = refine(alt, pts, p, opt.lm, opt.prior);
      if (s2.final_cost < res.refinement.final_cost) {
        cam = alt;
        res.refinement = s2;
      }
    }
  }
  res.rms_px = rms(cam, pts);
  res.message = std::string(coplanar ? "coplanar" : "non-coplanar") + " Tsai on " +
                std::to_string(n) + " points, rms " + std::to_string(res.rms_px) + " px";
  if (!(cam.f > 0) || !cam.R.allFinite() || !cam.T.allFinite())
    return fail(ErrorCode::kNumerical, "Tsai calibration diverged");
  return res;
}

Result<TsaiResult> calibrate_extrinsics(std::span<const Correspondence> pts, const TsaiCamera& intr,
                                        const TsaiOptions& opt) {
  const int n = static_cast<int>(pts.size());
  if (n < 4)
    return fail(ErrorCode::kNumerical,
                "extrinsic calibration needs at least 4 correspondences, has " + std::to_string(n));
  // Undistort with the known intrinsics (closed form in Tsai's model) and
  // solve PnP on ideal normalised coordinates.
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  for (const auto& c : pts) {
    const Eigen::Vector2d u = intr.undistorted_sensor(c.pixel) / intr.f;
    obj.emplace_back(c.laser.x(), c.laser.y(), c.laser.z());
    img.emplace_back(u.x(), u.y());
  }
  cv::Mat rvec, tvec;
  const int method = n >= 6 ? cv::SOLVEPNP_SQPNP : cv::SOLVEPNP_EPNP;
  bool ok = false;
  try {
    ok = cv::solvePnP(obj, img, cv::Mat::eye(3, 3, CV_64F), cv::noArray(), rvec, tvec, false,
                      method);
  } catch (const cv::Exception& e) {
    return fail(ErrorCode::kNumerical, std::string("PnP failed: ") + e.what());
  }
  if (!ok) return fail(ErrorCode::kNumerical, "PnP found no pose");
  cv::Mat Rm;
  cv::Rodrigues(rvec, Rm);
  TsaiResult res;
  res.points = n;
  res.camera = intr;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) res.camera.R(r, c) = Rm.at<double>(r, c);
    res.camera.T(r) = tvec.at<double>(r);
  }
  if (opt.refine) {
    Packing p;
    p.intrinsics = false;
    res.refinement = refine(res.camera, pts, p, opt.lm, opt.prior);
  }
  res.rms_px = rms(res.camera, pts);
  res.message = "extrinsics (PnP) on " + std::to_string(n) + " points, rms " +
                std::to_string(res.rms_px) + " px";
  return res;
}

TsaiEstimator::TsaiEstimator(std::span<const Correspondence> points, int width, int height,
                             TsaiOptions options)
    : points_(points), width_(width), height_(height), options_(std::move(options)) {}

TsaiEstimator::TsaiEstimator(std::span<const Correspondence> points, const TsaiCamera& intrinsics,
                             TsaiOptions options)
    : points_(points),
      width_(intrinsics.width),
      height_(intrinsics.height),
      intrinsics_(intrinsics),
      options_(std::move(options)) {}

int TsaiEstimator::min_sample() const { return intrinsics_ ? 4 : 7; }

std::vector<Correspondence> TsaiEstimator::subset(std::span<const int> sample) const {
  std::vector<Correspondence> sub;
  sub.reserve(sample.size());
  for (int i : sample) sub.push_back(points_[i]);
  return sub;
}

std::optional<TsaiCamera> TsaiEstimator::fit(std::span<const int> sample) const {
  const std::vector<Correspondence> sub = subset(sample);
  // Small samples: the linear stage plus a short refinement keeps trials cheap.
  TsaiOptions o = options_;
  if (static_cast<int>(sub.size()) < 2 * min_sample()) {
    o.refine_principal_point = false;
    o.refine_scale_factor = false;
  }
  auto r = intrinsics_ ? calibrate_extrinsics(sub, *intrinsics_, o)
                       : calibrate_tsai(sub, width_, height_, o);
  if (!r) return std::nullopt;
  return r->camera;
}

std::optional<TsaiCamera> TsaiEstimator::fit_quick(std::span<const int> sample) const {
  if (intrinsics_) return fit(sample);
  TsaiOptions o = options_;
  o.refine = false;
  auto r = calibrate_tsai(subset(sample), width_, height_, o);
  if (!r) return std::nullopt;
  return r->camera;
}

}  // namespace scanrig
