// Beyond the paper: the photos of one session are taken by one camera on one
// mount, turned by the scanner's head. Each registered photo therefore
// measures the same camera-from-head transform and the same lens; a few
// confident photos fix both, and then every photo's camera follows from its
// recorded pan angle (the head's encoder: a few hundredths of a degree),
// including photos that hold too little structure to be placed alone (a
// horizon over grass).
#pragma once

#include <Eigen/Geometry>
#include <opencv2/core.hpp>
#include <optional>
#include <span>
#include <vector>

#include "core/camera.hpp"
#include "core/registration.hpp"
#include "core/scan.hpp"

namespace scanrig {

// The head's frame at pan p, as a rotation of the laser frame: the nominal
// camera's axes (x right, y down, z forward) on a head turned to p, centred
// on the scanner. camera_from_laser(p, mount) is then
// camera_from_head(mount) * head_from_laser(p) for every mount.
Eigen::Isometry3d head_from_laser(double pan_deg);

struct HeadShot {
  double pan_deg = 0;
  TsaiCamera camera;                    // a photo's camera from its own registration
  std::vector<Eigen::Vector3d> points;  // scan points it sees (points_in_view)
  // It passed its registration's gate. A camera that failed it (too few
  // control points, say) may still be right: it joins the fit when it
  // agrees with trusted ones, and never founds one.
  bool trusted = true;
};

// Up to `max_points` scan points, spread evenly over the grid, that `camera`
// projects inside its photo.
std::vector<Eigen::Vector3d> points_in_view(const Scan& scan, const TsaiCamera& camera,
                                            int max_points = 200);

struct SessionRigOptions {
  // Two shots agree when one's camera, carried to the other's pan angle,
  // projects the other's points within this many pixels (median) of where
  // the other's camera does. Comparing projections, not parameters: a
  // camera's principal point and its rotation trade against each other
  // from photo to photo.
  double agree_px = 4;
  // Shots further apart than agree_px, but within this, agree when one rig
  // fitted to the two of them is within agree_px of each.
  double pair_fit_px = 60;
  // After the joint fit, a shot stays a member when the fit projects its
  // points within this (median) of its own camera.
  double member_px = 3;
  // Agreeing shots needed for a fit, of which trusted. The set is always
  // gathered around a trusted shot; the others may have failed their gates
  // and still be right (a gate refuses many right cameras: too few control
  // points, a mean edge distance pulled up by edges the photo lacks). Two
  // such shots agreeing with a trusted one found a rig (docs/registration.md:
  // registration_bench --photos 4, session under 2 px 109 -> 115 of 120).
  int min_shots = 3;
  int min_trusted = 1;
  // Or two trusted shots that agree, when no other two shots do: a small
  // session (four photos, two of which passed) has a rig, while two pairs
  // that each agree, or a pair beside a set, leave it to min_shots.
  bool lone_trusted_pair = true;
  // Or, when only one shot passed its gate, that shot (with the shots that
  // agree with it): a session of photos that mostly fail alone still has a
  // rig, to be refined on all their edges (refine_rig_on_edges) before it
  // places them; one camera carried to other pan angles also carries the
  // trade of its centre for its turn, and the edge checks of the placement
  // refuse the pan angles it is far off at. registration_bench --photos 4:
  // session under 2 px 115 -> 117 of 120, none worse.
  bool lone_trusted_shot = true;
};

struct SessionRig {
  Eigen::Isometry3d camera_from_head = Eigen::Isometry3d::Identity();
  TsaiCamera lens;           // the intrinsics (width, height, f, kappa1, cx, cy, sx); pose unused
  std::vector<int> members;  // the shots that agree, by index into the fit's input
  std::vector<double> residual_px;  // per input shot: median distance of the fit from it
  int edge_photos = 0;              // photos it was refined on (refine_rig_on_edges); 0: not
  bool lone_shot = false;           // founded by SessionRigOptions::lone_trusted_shot alone
};

// The largest set of shots that agree (options), then one camera-from-head
// transform and one lens fitted to all of them at once: least squares over
// the pixel distances between the fit's projections of each member's points
// and the member's own. nullopt with fewer than min_shots agreeing shots.
std::optional<SessionRig> fit_session_rig(std::span<const HeadShot> shots,
                                          const SessionRigOptions& options = {});

// Beyond the fit to the photos' own cameras: the rig refined on all its
// photos' edges at once (the sum over photos of each one's mean squared
// oriented edge distance, capped at 1.5 then 0.8 cells, each photo weighing
// the same), started from `rig`; the photos that failed alone count as much
// as the others. Photos whose camera sees under 100 reflectance edges are
// left out; with fewer than two photos, or when the refinement moves the
// edges' projections by more than `max_move_px` (median), the rig is
// returned as it came.
struct RigPhoto {
  double pan_deg = 0;
  const cv::Mat* photo = nullptr;  // BGR
};
SessionRig refine_rig_on_edges(const Scan& scan, std::span<const RigPhoto> photos,
                               const SessionRig& rig, double max_move_px = 5);

// The camera the rig has at a pan angle.
TsaiCamera predict_camera(const SessionRig& rig, double pan_deg);
// And back: the rig one camera at a pan angle gives (its pose taken back to
// the head, its lens).
SessionRig rig_of_camera(const TsaiCamera& camera, double pan_deg);

// A session's photos as registered one by one: the rig fitted to those with
// a camera and a pan angle, those that passed their gate trusted. Its
// members and residuals are indexed by photo (residual_px holds 1e9 for a
// photo outside the fit).
std::optional<SessionRig> fit_session_rig(const Scan& scan,
                                          std::span<const std::optional<double>> pan_deg,
                                          std::span<const RegistrationReport* const> reports,
                                          const SessionRigOptions& options = {});

// The photo placed by the session's rig at its pan angle, when the photo
// agrees with the rig there: the rig's camera passes the registration's
// edge checks (edge contrast at least gate_min_edge_contrast, median edge
// distance at most gate_median_edge_px). The rig's camera is then the
// photo's, whether its own registration passed or not: fitted to many
// photos, it is closer than any one of them (docs/registration.md). A photo
// that disagrees keeps its own result, with the disagreement in its reason.
void apply_session_rig(const Scan& scan, const cv::Mat& photo_bgr, double pan_deg,
                       const SessionRig& rig, RegistrationReport& report,
                       const RegistrationOptions& gate = {});

}  // namespace scanrig
