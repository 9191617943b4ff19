// Automatic registration of a photo to a laser scan, after Dias et al. 2002:
// rescaling (2.1), Harris + dfd point matching with two outlier filters
// (2.2), Tsai calibration inside RANSAC (3), and iterative re-matching on the
// re-projected red channel (5), with a quality gate on the median distance
// between reflectance edges and re-projected photo edges (4.1, 6.15 px in
// the paper).
#pragma once

#include <memory>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/camera.hpp"
#include "core/ransac.hpp"
#include "core/rescale.hpp"
#include "core/scan.hpp"
#include "core/tsai.hpp"

namespace scanrig {

struct MatchOptions {
  double harris_k = 0.04;         // paper 2.2: Weight = 0.04
  double harris_sigma = 1.5;      // Gaussian smoothing of the derivative products (ours)
  double harris_presmooth = 1.0;  // Gaussian on the image before the Sobel derivatives (ours)
  double harris_relative_threshold = 1e-4;         // of the strongest response (ours)
  int corner_grid_cols = 8, corner_grid_rows = 6;  // corners spread over buckets (ours)
  int max_corners = 500;                           // strongest corners kept (ours)
  int corner_spacing = 6;     // non-maximum suppression radius, reflectance pixels (ours)
  int template_size = 15;     // dfd window (paper: TemplateSize, value not given)
  int search_radius = 6;      // dfd search around the predicted position (ours)
  double cluster_radius = 4;  // eq. 3 threshold, reflectance pixels (value not given)
  // Eq. 4 keeps pairs whose displacement is below Dist * factor, Dist the
  // mean displacement; the paper's factor is 1/2. Ours: 2, never below the floor.
  double displacement_factor = 2.0;
  double displacement_floor = 2.0;
  int iterative_radius = 4;  // section 5: neighbouring corners searched, reflectance pixels
  // Section 5 matches corners found in both images; with few corners in
  // the re-projected red channel that starves the recalibration. Ours: search
  // the whole neighbourhood of each reflectance corner by dfd.
  bool iterative_corner_to_corner = false;
};

struct Match {
  cv::Point2d reflectance;  // scan cell (col, row)
  cv::Point2d photo;        // photo pixel
  Eigen::Vector3d laser;    // the cell's 3D point
  double dfd = 0;           // mean absolute gradient difference, 0..1
};

// Beyond the paper: a camera found from a rough one (the rig's nominal
// camera at the pan angle, say) by searching where it points, its roll and
// focal length so that the reflectance edges land on the photo's edges — a
// grid over the direction, a pattern search from the best places, then
// refine_on_edges. For when the planar rescaling cannot start the pipeline
// (a photo that a texture such as brickwork fills). The centre is kept.
struct PoseSearchOptions {
  double yaw_pitch_deg = 5;  // searched either way about the camera's x and y axes
  double step_deg = 0.5;     // of the grid
  double roll_deg = 3;
  double focal_rel = 0.08;
  bool refine_focal = true;  // in the final refine_on_edges
};
struct RegistrationOptions {
  RescaleOptions rescale;
  MatchOptions match;
  RansacOptions ransac = [] {
    RansacOptions r;
    r.threshold = 8;  // photo pixels; the paper's 15 lets wrong matches bend the lens model
    return r;
  }();
  TsaiOptions tsai;  // tsai.prior: what the rig says about the camera, if anything
  // Without a prior from the rig, assume the camera rides on the scanner
  // head (within this distance of the scanner's centre) and that its focal
  // length is about what the rescaling found (beyond the paper).
  bool assume_camera_on_scanner = true;
  double default_centre_sigma_m = 0.5;
  // With no pan angle: how the camera sits on the head, if the rig says.
  // register_photo_anywhere then searches the pan angle alone, the camera
  // turning with the head, instead of every tilt and roll, and registers
  // each pan it finds as if that pan angle had been given.
  std::optional<CameraMount> mount;
  // The camera's centre where the mount puts it, within this (a pan angle
  // found with the mount known).
  double mount_centre_sigma_m = 0.05;
  double rescaled_focal_sigma_rel = 0.2;
  int max_iterations = 3;  // section 5 rounds at most (docs/registration.md, step 5)
  // Beyond the paper: register_photo works on the scan's columns the
  // placement covers, widened by this fraction of their width on each side
  // (negative: the whole scan). The edge thresholds come from the images'
  // own gradients, so over the whole panorama a photo's result depended on
  // what the rest of the scan held, and the daemon's partial scan and the
  // finished one registered the same photo differently (docs/registration.md).
  double window_margin = 0.15;
  // The reflectance edges' Canny threshold (the edge fits, the pose search
  // and the gate's edge agreement; not the rescaling's). Unset: the
  // registered window's own, its strongest tenth of gradients, so that
  // nothing beyond the window moves it (the daemon's lines so far and the
  // finished scan agree). `reflectance_edge_threshold(scan)` gives the whole
  // scan's: then an open field's grass no longer passes for edges because
  // the window holds nothing stronger (docs/registration.md, Known limits);
  // register_photo_anywhere, which searches the whole scan, takes it unset.
  std::optional<double> reflectance_edge_high;
  // Beyond the paper: the pose (and focal length, without given intrinsics)
  // refined on edges at the photo's resolution after section 5
  // (refine_on_edges). Kept unless the edge agreement at the scan's
  // resolution gets worse by more than the tolerance (a capped mean that is
  // coarse: the refinement is finer than the measure).
  bool edge_refinement = true;
  double edge_refinement_tolerance = 0.05;
  // The prior's camera centre and focal length (tsai.prior: the rig's, or
  // what the rescaling implies) hold in the edge refinements too, with this
  // weight (0: off): a centre or focal length one sigma from the prior
  // costs as much as every edge's distance growing by this many cells in
  // quadrature. Without it the refinements moved the centre freely, to a
  // median 4.8 cm from the truth where the rig's mount is within 3 cm on
  // each axis. Measured (registration_bench, pan mode, stations 1000-1011,
  // 144 photos; under 2 px / under 1 px / median centre error): weight 0:
  // 108 / 40 / 4.8 cm; 0.02: 112 / 50 / 3.2; 0.05: 115 / 58 / 2.2; 0.1:
  // 115 / 53 / 2.1; 0.3: 111 / 41 / 2.2; 1: 79 / 19 / 2.6 (the lens's
  // focal length, 3 % off its nominal, is then held too hard).
  double edge_prior_weight = 0.05;
  // Beyond the paper: when the planar path's camera fails the gate and the
  // prior says where the camera looks (a pan angle and the rig's mount),
  // the rig's camera is turned by search_pose_on_edges and, if it passes
  // the gate, kept as it comes out of the search (section 5 does not run
  // again from it: its corner matches are coarser than the edge fit).
  bool pose_search_fallback = true;
  // And when the prior gives the rotation, the pose search runs even after
  // the planar camera passed; of two cameras that pass the gate, the one
  // whose reflectance edges fit the photo's edges closer is kept. Measured
  // (registration_bench, pan mode, stations 1000-1029, 360 photos): the
  // planar camera was under 2 px on 156, the pose search's on 227, the one
  // kept on 238 (either of the two on 248). The rotation may also be the
  // one the rescaling implies (a rectangle, a place found in the panorama):
  // rect mode, stations 1000-1005, 72 photos: 38 under 2 px and 16 under
  // 1 px with the search as a fallback only, 42 and 25 weighed.
  bool pose_search_compare = true;
  PoseSearchOptions pose_search;
  // Beyond the paper: with a pan angle given (register_photo_at_pan), a
  // photo that fails the gate from the rig's camera there is registered
  // again from this many of the rotation search's best places within
  // pan_fallback_window_deg of the pan (0: no fallback). The planar
  // rescaling and the pose search start from one place; a degree or two
  // away the same pipeline often converges where it did not.
  int pan_fallback_candidates = 3;
  double pan_fallback_window_deg = 6;
  double gate_median_edge_px =
      4.0;  // success needs the median edge distance below this (reflectance px)
  int gate_min_inliers = 15;
  // The camera is trusted only where its control points were: a calibration
  // from one corner of the photo extrapolates badly (beyond the paper).
  double gate_min_coverage = 0.25;
  double gate_max_rms_px = 5.0;
  // Beyond the paper: a scan coarser than this many photo pixels to a cell
  // (at the placement) is registered on its grid upsampled
  // (Scan::upsampled) by the nearest whole factor, at most 4, so that a
  // photo's view holds as many cells, and corners, as on the LMS-Z210's
  // full frame (4.4-4.7 pixels a cell of a 1400 px focal length), where
  // every default was set. Only for cells about square (within 1.5 : 1 in
  // photo pixels). 0: never.
  double target_cell_px = 4.5;
  double gate_mean_edge_px = 0.85;  // capped mean edge distance (reflectance px)
  // The edge contrast (RegistrationReport::edge_contrast) must reach this;
  // a camera in a sharp minimum (contrast at least gate_sharp_edge_contrast)
  // may have a capped mean edge distance up to gate_mean_edge_sharp_px: the
  // grid-resolution edge measure depends on how much the scene's
  // near-infrared and red edges agree, the contrast much less.
  double gate_min_edge_contrast = 1.05;
  double gate_sharp_edge_contrast = 1.6;
  double gate_mean_edge_sharp_px = 1.25;
  // Beyond the paper: a camera the photo's intensities confirm — its
  // intensity contrast (RegistrationReport::intensity_contrast) at least
  // gate_confirm_intensity_contrast and its edge contrast at least
  // gate_confirm_edge_contrast — needs only gate_confirm_inlier_fraction of
  // gate_min_inliers, and the coverage, rms and mean edge distance limits
  // are waived: two measures blind to each other's failures agree on it.
  // The gate's other checks hold. A contrast of 0 or less: never.
  double gate_confirm_intensity_contrast = 1.05;
  double gate_confirm_edge_contrast = 1.3;
  double gate_confirm_inlier_fraction = 0.5;
  // The intensity contrast asked of the places a search over the whole
  // panorama found (register_photo_anywhere): of the many weighed one is
  // kept, so a wrong place's chance to pass grows with their number.
  double gate_confirm_intensity_contrast_anywhere = 1.08;
  // When the caller's prior gives the camera's rotation (a pan angle and the
  // rig's mount), a camera turned further from it than this fails the gate:
  // the rig is trusted to this much, as the pose search (about 5 degrees
  // about x and y) trusts it. Measured: a planar camera 6.7 degrees off the
  // truth passed the other checks (bench, station 1005).
  double gate_max_turn_from_rig_deg = 5.0;
  // The principal point a calibration found (without --intrinsics) must lie
  // within this fraction of the photo's larger side from its centre. Lenses
  // put it within a percent or two (the real frame's: 1.3 %); measured,
  // right cameras within 2.3 % (the simulator's lenses within 10 px, 0.7 %)
  // and cameras tens of pixels off the truth up to 5 % (bench, pan mode).
  double gate_max_principal_offset = 0.04;
};

// Where the photo is expected in the reflectance image.
struct Placement {
  PlanarTransform transform;
  std::string source;  // "rect", "pan", "search"
};

struct StageTimes {
  double rescale_s = 0, matching_s = 0, calibration_s = 0, iterative_s = 0, edge_refine_s = 0,
         pose_search_s = 0, total_s = 0;
};

struct IterationReport {
  int matches = 0, inliers = 0;
  double median_edge_px = 0;
  bool accepted = false;
};

struct RegistrationReport {
  bool success = false;
  std::string reason;  // why it failed, or a summary when it succeeded
  std::optional<TsaiCamera> camera;
  std::optional<OpenCvExport> exported;
  Placement placement;
  // The grid the registration worked on was the scan's this many times
  // finer each way (RegistrationOptions::target_cell_px). The placement,
  // the rescaling's transform and the matches are given on the scan's own
  // grid; the edge distances are in the finer grid's cells.
  int grid_upsampling = 1;
  RescaleResult rescale;
  int corners = 0;
  int matches_raw = 0, matches_after_cluster_filter = 0, matches_after_displacement_filter = 0;
  int inliers = 0;
  RansacStop ransac_stop = RansacStop::kNoModel;
  int ransac_trials = 0;
  double median_edge_before_px = -1;  // after rescaling, before calibration
  double median_edge_after_px = -1;   // with the final camera
  double mean_edge_after_px = -1;     // the same, mean capped at 5 px
  double inlier_coverage = 0;         // convex hull of the inliers / photo area
  // The edge distance of the camera turned by three cells over its own
  // (edge_contrast in registration.cpp): how sharp a minimum it sits in.
  double edge_contrast = -1;
  // The mutual information between the reflectance and the photo's red
  // channel at the camera over the largest of the camera turned by three
  // cells (intensity_contrast in registration.cpp); -1 when not measured.
  double intensity_contrast = -1;
  double rms_px = 0;
  // The angle between the camera's rotation and the one the caller's prior
  // gave (the rig's mount at the pan angle); -1 without one.
  double turn_from_rig_deg = -1;
  std::vector<IterationReport> iterations;
  struct {
    bool run = false, accepted = false;
    int edges = 0;
    double mean_before_px = -1, mean_after_px = -1;  // photo pixels, truncated
    double agreement_before = -1, agreement_after = -1;
  } edge_refinement;
  struct {
    bool run = false, used = false;  // used: the camera comes from the pose search
    double score_before_px = -1, score_after_px = -1;
  } pose_search;
  // Set when a session's rig placed the photo (core/session_rig.hpp): the
  // camera is then the rig's at the photo's pan angle, and the inliers,
  // coverage and rms above are its own registration's.
  struct {
    bool used = false;
    int shots = 0;                // registered photos the rig was fitted to
    int edge_photos = 0;          // photos whose edges it was refined on; 0: not refined
    double own_residual_px = -1;  // the photo's own camera against the rig's, median px
  } session;
  // The final camera's edge fit: the mean distance, in photo pixels and
  // capped at two scan cells, from the reflectance edges it sees to the
  // photo's edges that run their way (what the edge refinement minimises).
  double edge_fit_px = -1;
  // Every camera the registration weighed (the planar path's, then the pose
  // search's), each with its gate figures; the report is about one of them.
  struct Candidate {
    std::string source;  // "planar", "pose search"; register_photo_anywhere: the place
    bool success = false;
    std::string reason;
    std::optional<TsaiCamera> camera;
    int inliers = 0;
    double inlier_coverage = 0, rms_px = 0, edge_contrast = -1, mean_edge_px = -1, edge_fit_px = -1,
           turn_from_rig_deg = -1, intensity_contrast = -1;
  };
  std::vector<Candidate> candidates;
  StageTimes times;
  std::vector<Match> matches;        // the first matching's pairs (after the filters)
  std::vector<uint8_t> inlier_mask;  // over `matches`
};

// Predicted placement from the rig's nominal camera at a pan angle.
std::optional<Placement> predict_placement(const Scan& scan, cv::Size photo_size, double focal_px,
                                           const CameraMount& mount, double pan_deg);
// The same from a camera's rotation (camera_from_laser) at the scanner's centre.
std::optional<Placement> placement_of_camera(const Scan& scan, cv::Size photo_size, double focal_px,
                                             const Eigen::Matrix3d& camera_from_laser_rotation);
// With the focal length known and the camera near the scanner's centre: the
// best `candidates` distinct rotations over a grid of where the camera may
// point (every 3 degrees of pan and tilt over the scan's elevations) and its
// roll (upright or turned 90 degrees either way), each scored by how close
// the panorama's reflectance edges in its view land on the photo's edges
// that run their way (the pose search's oriented score, coarse). With the
// camera's `mount` known, over the pan angle (every 3 degrees) with the
// mount's roll and yaw and its tilt within 9 degrees (the offset's
// parallax); the refinement then turns each of the best cells (twice
// `candidates`, 20 at least) a few degrees any way, as a mount's tolerance
// needs, and the best `candidates` distinct ones after it are returned.
// With `near` as well as the mount: only the pans within its half width of
// its pan angle, every degree (and places 2.5 degrees apart distinct).
// `reflectance_high`: the reflectance edges' threshold, as
// RegistrationOptions::reflectance_edge_high (not positive: the scan's own).
struct PanWindow {
  double pan_deg = 0, half_width_deg = 6;
};
std::vector<Eigen::Matrix3d> search_rotations(const Scan& scan, const cv::Mat& photo_bgr,
                                              double focal_px, int candidates,
                                              const std::optional<CameraMount>& mount = {},
                                              const std::optional<PanWindow>& near = {},
                                              double reflectance_high = -1);
// The photo's area found by a coarse search over the whole panorama: the
// best `candidates` distinct places (field of view 40-70 degrees unless the
// focal length is known, upright or turned 90 degrees), each refined by the
// rescaling.
std::vector<Placement> search_placements(const Scan& scan, const cv::Mat& photo_bgr, int candidates,
                                         const RescaleOptions& options = {},
                                         std::optional<double> known_focal_px = std::nullopt);

// The scan's columns (window_margin in RegistrationOptions) a
// registration from `placement` works on.
cv::Range placement_columns(const Scan& scan, const PlanarTransform& placement, double margin);
// The Canny threshold the scan's reflectance edges would have over the
// whole scan (RegistrationOptions::reflectance_edge_high); -1 for a scan too
// small to tell.
double reflectance_edge_threshold(const Scan& scan);

RegistrationReport register_photo(const Scan& scan, const cv::Mat& photo_bgr,
                                  const Placement& placement,
                                  const RegistrationOptions& options = {},
                                  const std::optional<TsaiCamera>& intrinsics = std::nullopt);

// `prior` with the rotation and centre of the rig's camera at the pan angle
// (the mount's offset turned with the head), the centre within the sigma.
CameraPrior prior_at_pan(CameraPrior prior, double pan_deg, const CameraMount& mount,
                         double centre_sigma_m);

// With the pan angle given and the rig's mount: registered from the rig's
// camera at the pan (its placement, and the camera as the prior, its centre
// within options.mount_centre_sigma_m); `focal_px` is the rig's lens. If
// that fails the gate, the fallback (pan_fallback_candidates) registers the
// rotation search's best places near the pan and keeps the best of those
// that pass (better_placed), with the gate's turn measured from the rig's
// camera at the pan given. The report's `candidates` are then each place's.
RegistrationReport register_photo_at_pan(
    const Scan& scan, const cv::Mat& photo_bgr, double pan_deg, const CameraMount& mount,
    double focal_px, const RegistrationOptions& options = {},
    const std::optional<TsaiCamera>& intrinsics = std::nullopt);

// Of two registrations of one photo from different places, whether `a` is
// the better: one that passed the gate beats one that failed it, and then
// the higher edge contrast wins (how much worse the camera fits turned by
// three cells). The contrast tells the right place better than the mean
// edge distance, which is as much the scene's edge density as the fit: a
// wrong place with many dense edges fits about as close as the right one,
// but not in a sharp minimum. Over the bench's 360 photos with the mount
// known, the mean edge distance picked 261 under 2 px, the contrast 275
// (docs/registration.md, "With nothing known").
bool better_placed(const RegistrationReport& a, const RegistrationReport& b);

// With no placement at all: registers the photo from each candidate and
// keeps the best (better_placed). The candidates are search_rotations'
// when the focal length is known (the intrinsics' or the prior's),
// registered as from a pan angle with the rotation as the prior's (with
// `options.mount`, each rotation's pan angle, and the rig's camera there
// as the prior: exactly as if that pan angle had been given); else
// search_placements' places. The report's `candidates` are then each
// place's registration, in the order tried. Unless the options give the
// reflectance edges' threshold, it is the whole scan's
// (reflectance_edge_threshold): the search reads the whole scan anyway.
RegistrationReport register_photo_anywhere(
    const Scan& scan, const cv::Mat& photo_bgr, const RegistrationOptions& options = {},
    const std::optional<TsaiCamera>& intrinsics = std::nullopt, int candidates = 6);

// A one-channel photo warped into the scan grid by the planar transform
// (smoothed to the cell size first); `mask` marks the cells inside the photo.
cv::Mat warp_to_reflectance(const cv::Mat& photo1, const PlanarTransform& t, cv::Size grid,
                            cv::Mat* mask);

// The photo's channel re-projected into the scan grid by `camera` (no
// occlusion test); `mask` marks the cells that landed inside the photo.
cv::Mat reproject_channel(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& camera,
                          int channel, cv::Mat* mask);
// How well two images of the scan grid agree on edges: from each reflectance
// edge inside the mask to the nearest edge of the other image, the median
// (the paper's measure) and the mean capped at 5 px (finer, for decisions).
struct EdgeAgreement {
  double median = -1, mean_capped = -1;
  int edges = 0;
};
// Section 5's matching: each reflectance corner inside `rr_mask` (and the
// scan's valid cells) searched by dfd around itself in `rr`, the photo's
// channel re-projected into the grid by `cam`; each pair is the corner's 3D
// point and the photo pixel `cam` gives the matched cell. It runs on
// `window` of the grid, by default `matching_window`: the photo's view and
// the reach of the filters around it, which gives what the whole grid gives
// on a fraction of the cells.
std::vector<Correspondence> match_around(const Scan& scan, const cv::Mat& reflectance8,
                                         const cv::Mat& valid, const cv::Mat& rr,
                                         const cv::Mat& rr_mask, const TsaiCamera& camera,
                                         const MatchOptions& options, cv::Rect window = {});
cv::Rect matching_window(const cv::Mat& mask, const MatchOptions& options);

// `reflectance_high`: the reflectance edges' Canny threshold; not positive,
// the image's own (RegistrationOptions::reflectance_edge_high).
EdgeAgreement edge_agreement(const cv::Mat& reflectance8, const cv::Mat& other8,
                             const cv::Mat& mask, double reflectance_high = -1);
// Median distance (reflectance pixels) from the reflectance edges inside
// `mask` to the edges of `other` (same grid); -1 with too few edges. The
// threshold as edge_agreement takes it.
double median_edge_distance(const cv::Mat& reflectance8, const cv::Mat& other8, const cv::Mat& mask,
                            double reflectance_high = -1);

// Beyond the paper: the camera's pose (and focal length when asked) refined
// at the photo's resolution. Every reflectance edge cell, placed at its
// sub-cell position, is projected into the photo and its distance to the
// nearest edge of the photo (smoothed to the scan's scale) is minimised,
// truncated, coarse to fine. Thousands of edges average away the cell's
// quantisation that limits the corner matches.
struct EdgeRefinement {
  TsaiCamera camera;
  int edges = 0;
  double mean_before_px = -1, mean_after_px = -1;   // truncated mean distance, photo px
  EdgeAgreement agreement_before, agreement_after;  // at the scan's resolution
  std::string message;
};
// With a prior, its centre and focal length hold with `prior_weight`
// (RegistrationOptions::edge_prior_weight); with a prior and the focal
// length, the principal point is refined too, held at the photo's centre.
EdgeRefinement refine_on_edges(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& camera,
                               bool refine_focal, const std::optional<CameraPrior>& prior = {},
                               double prior_weight = 0);
// The measure register_photo picks its camera by (RegistrationReport::
// edge_fit_px): the mean oriented edge distance, capped at two cells, in
// photo pixels; -1 when the camera sees under 100 reflectance edges.
double edge_fit(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& camera);
// The measure the gate confirms a camera by (RegistrationReport::
// intensity_contrast): the mutual information between the reflectance and
// the photo's red channel at the camera over the largest of the camera
// turned by three cells; -1 when it sees too few cells.
double intensity_contrast(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& camera);

struct PoseSearch {
  TsaiCamera camera;
  int edges = 0;
  double score_before_px = -1, score_after_px = -1;  // truncated mean edge distance
  std::string message;
};
PoseSearch search_pose_on_edges(const Scan& scan, const cv::Mat& photo_bgr,
                                const TsaiCamera& initial, const PoseSearchOptions& options = {});

// The quality gate's edge figures for a camera that comes from elsewhere
// (the session's rig at the photo's pan angle): the median and capped mean
// edge distance between the reflectance and the photo's red channel
// re-projected by it, its edge contrast and its edge fit (-1 each where
// there is too little to measure).
struct CameraCheck {
  double median_edge_px = -1, mean_edge_px = -1, edge_contrast = -1, edge_fit_px = -1;
};
CameraCheck check_camera(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& camera);

// A photo's edge fit (edge_fit) as a function of its camera, for fits over
// several photos at once (the session's rig): the reflectance edges the
// starting camera sees and the photo's oriented edge maps, built once.
class EdgeFitObjective {
 public:
  EdgeFitObjective(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& camera);
  ~EdgeFitObjective();
  EdgeFitObjective(EdgeFitObjective&&) noexcept;
  int edges() const;
  const std::vector<Eigen::Vector3d>& points() const;  // the edges' points, laser frame
  double pixels_per_cell() const;
  // Each edge's oriented distance in photo pixels, capped: edges() values.
  void distances(const TsaiCamera& camera, double cap, double* out) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Diagnostics like the paper's figures.
cv::Mat draw_edge_overlay(const cv::Mat& reflectance8, const cv::Mat& other8, const cv::Mat& mask);
cv::Mat draw_matches(const cv::Mat& reflectance8, const cv::Mat& photo_bgr,
                     const std::vector<Match>& m, const std::vector<uint8_t>& inliers);

}  // namespace scanrig
