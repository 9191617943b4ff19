// Camera models. Frames: X_camera = R * X_laser + t (camera_from_laser), with
// the camera looking down +z, x to the right and y down (OpenCV). Pixel
// coordinates put the centre of pixel (i, j) at (i, j).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <optional>

namespace scanrig {

// OpenCV's pinhole + Brown distortion (k1 k2 p1 p2 k3), the convention of
// camera.yml and of the ground truth.
struct OpenCvCamera {
  int width = 0;
  int height = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  std::array<double, 5> dist{0, 0, 0, 0, 0};
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();  // camera_from_laser rotation
  Eigen::Vector3d t = Eigen::Vector3d::Zero();      // metres

  Eigen::Vector3d to_camera(const Eigen::Vector3d& x_laser) const { return R * x_laser + t; }
  // Normalised ideal coordinates -> normalised distorted coordinates.
  Eigen::Vector2d distort(const Eigen::Vector2d& xn) const;
  // Pixel -> normalised ideal coordinates (iterative inverse of distort).
  Eigen::Vector2d undistort_pixel(const Eigen::Vector2d& px) const;
  // Laser point -> pixel; nullopt when the point is not in front of the camera.
  std::optional<Eigen::Vector2d> project(const Eigen::Vector3d& x_laser) const;
  // The pixel where the camera really sees x_laser, or nullopt: behind the
  // camera, outside the image, or outside the lens's field of view. The
  // polynomial model folds back far outside the field of view and would put
  // such points inside the image (ghosts); they are rejected by comparing
  // the ideal radius with the image corners'.
  std::optional<Eigen::Vector2d> project_in_view(const Eigen::Vector3d& x_laser) const;
  // The same with max_ideal_radius() computed once by the caller (loops).
  std::optional<Eigen::Vector2d> project_in_view(const Eigen::Vector3d& x_laser,
                                                 double max_ideal_radius) const;
  double max_ideal_radius() const;  // largest ideal normalised radius of the image corners
  Eigen::Vector3d centre_laser() const { return -R.transpose() * t; }
};

// Tsai (1987) with dx = dy = 1 pixel: the paper's 11 parameters.
// Undistorted sensor coords Xu = f x/z, Yu = f y/z; Xu = Xd (1 + kappa1 rd^2);
// pixels Xf = sx Xd + cx, Yf = Yd + cy.
struct TsaiCamera {
  int width = 0;
  int height = 0;
  double f = 1000;    // pixels
  double kappa1 = 0;  // 1/pixel^2
  double cx = 0, cy = 0;
  double sx = 1;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d T = Eigen::Vector3d::Zero();

  // Undistorted sensor radius -> distorted radius; nullopt beyond the fold of
  // the cubic (no real image point), which happens only for kappa1 < 0.
  std::optional<double> distorted_radius(double ru) const;
  std::optional<Eigen::Vector2d> project(const Eigen::Vector3d& x_laser) const;
  // project() of a point already in the camera frame (R x + T), with the
  // pixel's derivatives: by that point, by log f and by kappa1. For
  // Gauss-Newton over many points, where a numeric Jacobian would project
  // each point once per parameter.
  struct Projection {
    Eigen::Vector2d px;
    Eigen::Matrix<double, 2, 3> d_xc;
    Eigen::Vector2d d_log_f, d_kappa1;
  };
  std::optional<Projection> project_camera_point(const Eigen::Vector3d& xc) const;
  // Pixel -> undistorted sensor coordinates (closed form in Tsai's model).
  Eigen::Vector2d undistorted_sensor(const Eigen::Vector2d& px) const;
  // The photo's centre pixel, and the principal point's offset from it.
  Eigen::Vector2d centre() const { return {(width - 1) / 2.0, (height - 1) / 2.0}; }
  Eigen::Vector2d principal_offset() const { return Eigen::Vector2d(cx, cy) - centre(); }
};

// The rotation by the rotation vector w (angle |w| about w / |w|): how the
// refinements turn a camera from where they started, as exp(w) R0.
Eigen::Matrix3d so3_exp(const Eigen::Vector3d& w);
// SO(3)'s left Jacobian: exp(w + dw) = exp(J_l(w) dw) exp(w) to first order.
// A point u = exp(w) R0 X moves by -[u]x J_l(w) dw, for the refinements that
// turn a camera by exp(w) from where they started.
Eigen::Matrix3d so3_left_jacobian(const Eigen::Vector3d& w);
// Where the photo looks, as a rotation (camera_from_laser): R turned so that
// its optical axis is the ray through the photo's centre pixel. A principal
// point off the centre and a rotation can trade for one another; this does
// not move when they do, so a turn measured with it is the view's.
Eigen::Matrix3d view_rotation(const TsaiCamera& cam);
// The angle in degrees between the views of a camera and of a rotation whose
// principal point is the photo's centre (a rig's prediction).
double view_turn_deg(const TsaiCamera& cam, const Eigen::Matrix3d& centred_rotation);

struct OpenCvExport {
  OpenCvCamera camera;
  double max_residual_px = 0;  // over a dense grid covering the image
  double rms_residual_px = 0;
};

// Fit OpenCV's k1, k2, k3 (p1 = p2 = 0) to Tsai's radial model so that the
// two projections agree over the whole image; reports the residual.
OpenCvExport to_opencv(const TsaiCamera& tsai);

// Tsai intrinsics (f, kappa1, cx, cy, sx) closest to an OpenCV camera's
// (radial terms only; tangential terms are dropped), with the worst
// disagreement in pixels over the image. The pose is copied.
struct TsaiImport {
  TsaiCamera camera;
  double max_residual_px = 0;
};
TsaiImport from_opencv(const OpenCvCamera& camera);

// The rig's nominal geometry: the camera on the scanner head.
// pan_deg: head angle, clockwise from the laser +x axis seen from above (z up).
// The head frame at pan p: forward (cos p, -sin p, 0), right (-sin p, -cos p, 0), up z.
struct CameraMount {
  Eigen::Vector3d offset_m{0, 0, 0};  // camera centre: forward, right, up in the head frame
  double yaw_deg = 0;                 // + turns the optical axis to the right
  double pitch_deg = 0;               // + tilts it up
  double roll_deg = 0;                // about the optical axis (90 = camera on its side)
};

// camera_from_laser for a camera on the head at pan_deg.
Eigen::Isometry3d camera_from_laser(double pan_deg, const CameraMount& mount);

}  // namespace scanrig
