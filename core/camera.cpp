#include "core/camera.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <numbers>

namespace scanrig {

namespace {
constexpr double kDeg = std::numbers::pi / 180.0;
}

Eigen::Vector2d OpenCvCamera::distort(const Eigen::Vector2d& xn) const {
  const double x = xn.x(), y = xn.y();
  const double r2 = x * x + y * y;
  const double radial = 1 + r2 * (dist[0] + r2 * (dist[1] + r2 * dist[4]));
  return {x * radial + 2 * dist[2] * x * y + dist[3] * (r2 + 2 * x * x),
          y * radial + dist[2] * (r2 + 2 * y * y) + 2 * dist[3] * x * y};
}

Eigen::Vector2d OpenCvCamera::undistort_pixel(const Eigen::Vector2d& px) const {
  const double fx = K(0, 0), fy = K(1, 1), cx = K(0, 2), cy = K(1, 2), skew = K(0, 1);
  const double yd = (px.y() - cy) / fy;
  const Eigen::Vector2d target((px.x() - cx - skew * yd) / fx, yd);
  // Newton's method on distort(x) = target with a numeric Jacobian; converges
  // in a few steps for any lens a real camera has.
  Eigen::Vector2d x = target;
  for (int it = 0; it < 20; ++it) {
    const Eigen::Vector2d r = distort(x) - target;
    if (r.squaredNorm() < 1e-24) break;
    constexpr double h = 1e-7;
    Eigen::Matrix2d J;
    J.col(0) = (distort(x + Eigen::Vector2d(h, 0)) - distort(x - Eigen::Vector2d(h, 0))) / (2 * h);
    J.col(1) = (distort(x + Eigen::Vector2d(0, h)) - distort(x - Eigen::Vector2d(0, h))) / (2 * h);
    x -= J.inverse() * r;
  }
  return x;
}

std::optional<Eigen::Vector2d> OpenCvCamera::project(const Eigen::Vector3d& x_laser) const {
  const Eigen::Vector3d xc = to_camera(x_laser);
  if (xc.z() <= 1e-9) return std::nullopt;
  const Eigen::Vector2d d = distort(Eigen::Vector2d(xc.x() / xc.z(), xc.y() / xc.z()));
  return Eigen::Vector2d(K(0, 0) * d.x() + K(0, 1) * d.y() + K(0, 2), K(1, 1) * d.y() + K(1, 2));
}

double OpenCvCamera::max_ideal_radius() const {
  double r = 0;
  for (double u : {-0.5, width - 0.5})
    for (double v : {-0.5, height - 0.5}) r = std::max(r, undistort_pixel({u, v}).norm());
  return r;
}

std::optional<Eigen::Vector2d> OpenCvCamera::project_in_view(const Eigen::Vector3d& x_laser) const {
  return project_in_view(x_laser, max_ideal_radius());
}

std::optional<Eigen::Vector2d> OpenCvCamera::project_in_view(const Eigen::Vector3d& x_laser,
                                                             double max_radius) const {
  const Eigen::Vector3d xc = to_camera(x_laser);
  if (xc.z() <= 1e-9) return std::nullopt;
  const Eigen::Vector2d xn(xc.x() / xc.z(), xc.y() / xc.z());
  if (xn.norm() > 1.02 * max_radius) return std::nullopt;
  const auto p = project(x_laser);
  if (!p || p->x() < -0.5 || p->y() < -0.5 || p->x() > width - 0.5 || p->y() > height - 0.5)
    return std::nullopt;
  return p;
}

std::optional<double> TsaiCamera::distorted_radius(double ru) const {
  if (kappa1 == 0 || ru == 0) return ru;
  if (kappa1 < 0) {
    // rd (1 + k rd^2) peaks at rd = 1/sqrt(-3k): beyond it no image point exists.
    const double rd_peak = 1.0 / std::sqrt(-3 * kappa1);
    if (ru > rd_peak * (1 + kappa1 * rd_peak * rd_peak)) return std::nullopt;
  }
  // Newton from the first-order inverse, which is within (kappa1 ru^2)^2 of
  // the root and on the side it converges from.
  double rd = ru / (1 + kappa1 * ru * ru);
  for (int it = 0; it < 50; ++it) {
    const double g = rd * (1 + kappa1 * rd * rd) - ru;
    const double dg = 1 + 3 * kappa1 * rd * rd;
    const double step = g / dg;
    rd -= step;
    if (std::abs(step) < 1e-12 * (1 + ru)) break;
  }
  return rd;
}

std::optional<Eigen::Vector2d> TsaiCamera::project(const Eigen::Vector3d& x_laser) const {
  const Eigen::Vector3d xc = R * x_laser + T;
  if (xc.z() <= 1e-9) return std::nullopt;
  const double xu = f * xc.x() / xc.z(), yu = f * xc.y() / xc.z();
  const double ru = std::sqrt(xu * xu + yu * yu);  // no overflow to guard against here
  const auto rd = distorted_radius(ru);
  if (!rd) return std::nullopt;
  const double s = ru > 0 ? *rd / ru : 1.0;
  return Eigen::Vector2d(sx * xu * s + cx, yu * s + cy);
}

std::optional<TsaiCamera::Projection> TsaiCamera::project_camera_point(
    const Eigen::Vector3d& xc) const {
  if (xc.z() <= 1e-9) return std::nullopt;
  const double iz = 1 / xc.z();
  const Eigen::Vector2d u(f * xc.x() * iz, f * xc.y() * iz);  // undistorted sensor
  const double ru = u.norm();
  const auto rd = distorted_radius(ru);
  if (!rd) return std::nullopt;
  // q = u rd / ru, the distorted sensor point; pixels (sx q.x + cx, q.y + cy).
  Eigen::Matrix2d dq_du = Eigen::Matrix2d::Identity();
  Eigen::Vector2d dq_dk = Eigen::Vector2d::Zero();
  double s = 1;
  if (ru > 1e-12) {
    s = *rd / ru;
    // rd (1 + kappa1 rd^2) = ru: drd/dru = 1 / g', drd/dkappa1 = -rd^3 / g'.
    const double g1 = 1 + 3 * kappa1 * *rd * *rd;
    dq_du = s * Eigen::Matrix2d::Identity() + (1 / g1 - s) / (ru * ru) * u * u.transpose();
    dq_dk = u / ru * (-*rd * *rd * *rd / g1);
  }
  Eigen::Matrix<double, 2, 3> du_dxc;
  du_dxc << f * iz, 0, -u.x() * iz, 0, f * iz, -u.y() * iz;
  Projection p;
  p.px = Eigen::Vector2d(sx * u.x() * s + cx, u.y() * s + cy);
  Eigen::Matrix2d dpx_du = dq_du;
  dpx_du.row(0) *= sx;
  p.d_xc = dpx_du * du_dxc;
  p.d_log_f = dpx_du * u;
  p.d_kappa1 = Eigen::Vector2d(sx * dq_dk.x(), dq_dk.y());
  return p;
}

Eigen::Matrix3d so3_exp(const Eigen::Vector3d& w) {
  const double a = w.norm();
  return a > 0 ? Eigen::Matrix3d(Eigen::AngleAxisd(a, w / a).toRotationMatrix())
               : Eigen::Matrix3d::Identity();
}

Eigen::Matrix3d so3_left_jacobian(const Eigen::Vector3d& w) {
  const double a = w.norm();
  Eigen::Matrix3d W;
  W << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  if (a < 1e-8) return Eigen::Matrix3d::Identity() + 0.5 * W + W * W / 6;
  return Eigen::Matrix3d::Identity() + (1 - std::cos(a)) / (a * a) * W +
         (a - std::sin(a)) / (a * a * a) * W * W;
}

Eigen::Matrix3d view_rotation(const TsaiCamera& cam) {
  const Eigen::Vector2d xu = cam.undistorted_sensor(cam.centre());
  const Eigen::Vector3d ray = Eigen::Vector3d(xu.x(), xu.y(), cam.f).normalized();
  // The shortest turn that takes the ray to the optical axis.
  const Eigen::Matrix3d q =
      Eigen::Quaterniond::FromTwoVectors(ray, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return q * cam.R;
}

double view_turn_deg(const TsaiCamera& cam, const Eigen::Matrix3d& centred_rotation) {
  return Eigen::AngleAxisd(view_rotation(cam) * centred_rotation.transpose()).angle() * 180 /
         std::numbers::pi;
}

Eigen::Vector2d TsaiCamera::undistorted_sensor(const Eigen::Vector2d& px) const {
  const double xd = (px.x() - cx) / sx, yd = px.y() - cy;
  const double k = 1 + kappa1 * (xd * xd + yd * yd);
  return {xd * k, yd * k};
}

OpenCvExport to_opencv(const TsaiCamera& ts) {
  OpenCvExport out;
  OpenCvCamera& cv = out.camera;
  cv.width = ts.width;
  cv.height = ts.height;
  cv.K << ts.f * ts.sx, 0, ts.cx, 0, ts.f, ts.cy, 0, 0, 1;
  cv.R = ts.R;
  cv.t = ts.T;
  // Tsai's distortion is a function of the radius alone: the normalised ideal
  // radius r' maps to the normalised distorted radius r' * g(r'), g = rd/ru.
  // Fit g - 1 ~ k1 r'^2 + k2 r'^4 + k3 r'^6 by least squares in pixels, over
  // the radii the image actually reaches.
  double rd_max = 0;
  for (double u : {-0.5, ts.width - 0.5})
    for (double v : {-0.5, ts.height - 0.5})
      rd_max = std::max(rd_max, std::hypot((u - ts.cx) / ts.sx, v - ts.cy));
  const double ru_max = rd_max * (1 + ts.kappa1 * rd_max * rd_max);
  const int n = 400;
  Eigen::MatrixXd A(n, 3);
  Eigen::VectorXd b(n);
  const double fpx = ts.f * std::max(1.0, ts.sx);
  for (int i = 0; i < n; ++i) {
    const double ru = ru_max * (i + 1) / n;
    const double rd = ts.distorted_radius(ru).value_or(ru);
    const double rn = ru / ts.f, r2 = rn * rn;
    const double w = fpx * rn;  // a ratio error of e at rn is w * e pixels
    A(i, 0) = w * r2;
    A(i, 1) = w * r2 * r2;
    A(i, 2) = w * r2 * r2 * r2;
    b(i) = w * (rd / ru - 1);
  }
  // Least squares first, then Lawson's reweighting towards the minimax fit:
  // the contract bounds the worst pixel, not the mean.
  Eigen::VectorXd lw = Eigen::VectorXd::Ones(n);
  Eigen::Vector3d k = A.colPivHouseholderQr().solve(b);
  for (int it = 0; it < 60; ++it) {
    const Eigen::VectorXd e = (A * k - b).cwiseAbs();
    if (e.maxCoeff() <= 0) break;
    lw = lw.cwiseProduct(e);
    lw /= lw.sum();
    const Eigen::VectorXd sw = lw.cwiseSqrt();
    k = (sw.asDiagonal() * A).colPivHouseholderQr().solve(sw.asDiagonal() * b);
  }
  cv.dist = {k(0), k(1), 0, 0, k(2)};

  // Measure the agreement over a dense grid of image points.
  double max_e = 0, sum2 = 0;
  int count = 0;
  for (int j = 0; j <= 40; ++j)
    for (int i = 0; i <= 40; ++i) {
      const Eigen::Vector2d px(i * (ts.width - 1) / 40.0, j * (ts.height - 1) / 40.0);
      const Eigen::Vector2d xu = ts.undistorted_sensor(px);
      // A laser point on that pixel's ray, 5 m in front of the camera.
      const Eigen::Vector3d xc(xu.x() / ts.f * 5, xu.y() / ts.f * 5, 5);
      const Eigen::Vector3d xl = ts.R.transpose() * (xc - ts.T);
      const auto p_ts = ts.project(xl);
      const auto p_cv = cv.project(xl);
      if (!p_ts || !p_cv) continue;
      const double e = (*p_ts - *p_cv).norm();
      max_e = std::max(max_e, e);
      sum2 += e * e;
      ++count;
    }
  out.max_residual_px = max_e;
  out.rms_residual_px = count ? std::sqrt(sum2 / count) : 0;
  return out;
}

TsaiImport from_opencv(const OpenCvCamera& cv) {
  TsaiImport out;
  TsaiCamera& t = out.camera;
  t.width = cv.width;
  t.height = cv.height;
  t.f = cv.K(1, 1);
  t.sx = cv.K(0, 0) / cv.K(1, 1);
  t.cx = cv.K(0, 2);
  t.cy = cv.K(1, 2);
  t.R = cv.R;
  t.T = cv.t;
  // Least squares for kappa1 in ru = rd (1 + kappa1 rd^2) over the image's radii.
  double num = 0, den = 0;
  for (int j = 0; j <= 30; ++j)
    for (int i = 0; i <= 30; ++i) {
      const Eigen::Vector2d px(i * (cv.width - 1) / 30.0, j * (cv.height - 1) / 30.0);
      const Eigen::Vector2d xn = cv.undistort_pixel(px);
      const double xd = (px.x() - t.cx) / t.sx, yd = px.y() - t.cy;
      const double rd2 = xd * xd + yd * yd, ru = t.f * xn.norm(), rd = std::sqrt(rd2);
      if (rd < 1) continue;
      num += (ru / rd - 1) * rd2;
      den += rd2 * rd2;
    }
  t.kappa1 = den > 0 ? num / den : 0;
  for (int j = 0; j <= 30; ++j)
    for (int i = 0; i <= 30; ++i) {
      const Eigen::Vector2d px(i * (cv.width - 1) / 30.0, j * (cv.height - 1) / 30.0);
      const Eigen::Vector2d xn = cv.undistort_pixel(px);
      const Eigen::Vector3d xl = cv.R.transpose() * (Eigen::Vector3d(xn.x(), xn.y(), 1) * 5 - cv.t);
      if (const auto q = t.project(xl))
        out.max_residual_px = std::max(out.max_residual_px, (*q - px).norm());
    }
  return out;
}

Eigen::Isometry3d camera_from_laser(double pan_deg, const CameraMount& mount) {
  const double p = pan_deg * kDeg;
  const Eigen::Vector3d fwd(std::cos(p), -std::sin(p), 0);
  const Eigen::Vector3d right(-std::sin(p), -std::cos(p), 0);
  const Eigen::Vector3d up(0, 0, 1);
  Eigen::Matrix3d laser_from_nominal;
  laser_from_nominal.col(0) = right;
  laser_from_nominal.col(1) = -up;
  laser_from_nominal.col(2) = fwd;
  // Mount angles act in the nominal camera frame: yaw about y (down), pitch
  // about -x (so + looks up), roll about z.
  const Eigen::Matrix3d m = (Eigen::AngleAxisd(mount.yaw_deg * kDeg, Eigen::Vector3d::UnitY()) *
                             Eigen::AngleAxisd(mount.pitch_deg * kDeg, Eigen::Vector3d::UnitX()) *
                             Eigen::AngleAxisd(mount.roll_deg * kDeg, Eigen::Vector3d::UnitZ()))
                                .toRotationMatrix();
  const Eigen::Matrix3d laser_from_camera = laser_from_nominal * m;
  const Eigen::Vector3d centre =
      mount.offset_m.x() * fwd + mount.offset_m.y() * right + mount.offset_m.z() * up;
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = laser_from_camera.transpose();
  out.translation() = -laser_from_camera.transpose() * centre;
  return out;
}

}  // namespace scanrig
