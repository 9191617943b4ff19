// Tsai's camera calibration (R. Y. Tsai 1987) from laser points matched to
// photo pixels, as the seed paper uses it (section 3): the two-stage linear
// solution (coplanar or non-coplanar, chosen from the points' geometry), then
// Levenberg-Marquardt on all 11 parameters in pixels. Also the
// extrinsics-only case (known intrinsics), solved as PnP.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/camera.hpp"
#include "core/error.hpp"
#include "core/least_squares.hpp"

namespace scanrig {

struct Correspondence {
  Eigen::Vector3d laser;  // laser frame, metres
  Eigen::Vector2d pixel;  // photo pixel
};

enum class TsaiVariant { kAuto, kCoplanar, kNonCoplanar };

// What the rig already says about the camera (beyond the paper). Few,
// nearly coplanar control points leave focal length and distance to the
// scene entangled; a camera on the scanner head is known to sit close to the
// scanner, and its lens roughly known. Each term costs like every point
// being one pixel off per sigma.
struct CameraPrior {
  std::optional<Eigen::Vector3d> centre_laser;  // camera centre, laser frame
  double centre_sigma_m = 0.05;
  std::optional<double> focal_px;
  double focal_sigma_rel = 0.1;
  // A full starting camera (pan-angle prediction): tried beside Tsai's
  // linear stage, the better refined result is kept.
  std::optional<Eigen::Matrix3d> rotation;  // camera_from_laser
};

struct TsaiOptions {
  TsaiVariant variant = TsaiVariant::kAuto;
  // Coplanar when the smallest singular value of the centred points is below
  // this fraction of the largest (one wall: a few centimetres over metres).
  double coplanar_ratio = 0.03;
  bool refine = true;                  // stage 3: nonlinear refinement
  bool refine_principal_point = true;  // include (cx, cy) in it
  bool refine_scale_factor = true;     // include sx (non-coplanar only)
  std::optional<CameraPrior> prior;
  LmOptions lm;
};

struct TsaiResult {
  TsaiCamera camera;
  bool coplanar = false;
  double rms_px = 0;  // over the correspondences used
  int points = 0;
  LmSummary refinement;
  std::string message;
};

// Pixel distance between the projection of c.laser and c.pixel (1e6 when the
// point cannot be projected).
double reprojection_error(const TsaiCamera& camera, const Correspondence& c);

// Full calibration: intrinsics and extrinsics. At least 7 correspondences
// (non-coplanar) or 5 (coplanar, sx fixed at 1).
Result<TsaiResult> calibrate_tsai(std::span<const Correspondence> points, int width, int height,
                                  const TsaiOptions& options = {});

// Extrinsics only, with f, kappa1, cx, cy, sx of `intrinsics` held fixed.
// At least 4 correspondences.
Result<TsaiResult> calibrate_extrinsics(std::span<const Correspondence> points,
                                        const TsaiCamera& intrinsics,
                                        const TsaiOptions& options = {});

// Tsai calibration as a RANSAC estimator (core/ransac.hpp).
class TsaiEstimator {
 public:
  using Model = TsaiCamera;
  TsaiEstimator(std::span<const Correspondence> points, int width, int height, TsaiOptions options);
  // With known intrinsics: extrinsics only.
  TsaiEstimator(std::span<const Correspondence> points, const TsaiCamera& intrinsics,
                TsaiOptions options);
  int size() const { return static_cast<int>(points_.size()); }
  int min_sample() const;
  std::optional<TsaiCamera> fit(std::span<const int> sample) const;
  // Tsai's linear stage alone (the full fit with known intrinsics).
  std::optional<TsaiCamera> fit_quick(std::span<const int> sample) const;
  double residual(const TsaiCamera& m, int i) const { return reprojection_error(m, points_[i]); }

 private:
  std::vector<Correspondence> subset(std::span<const int> sample) const;
  std::span<const Correspondence> points_;
  int width_ = 0, height_ = 0;
  std::optional<TsaiCamera> intrinsics_;
  TsaiOptions options_;
};

}  // namespace scanrig
