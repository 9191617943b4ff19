#include "tools/register.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "config/rig_config.hpp"
#include "core/camera_io.hpp"
#include "core/photo.hpp"
#include "core/ptx.hpp"
#include "core/registration.hpp"

namespace scanrig {

namespace {

constexpr int kMinRectCells = 4;  // the smallest --rect side, in reflectance pixels

std::optional<cv::Rect2d> parse_rect(const std::string& s) {
  std::stringstream ss(s);
  double v[4];
  char comma;
  for (int i = 0; i < 4; ++i) {
    if (!(ss >> v[i])) return std::nullopt;
    if (i < 3 && !(ss >> comma && comma == ',')) return std::nullopt;
  }
  std::string rest;
  if (ss >> rest || v[2] <= 0 || v[3] <= 0) return std::nullopt;
  return cv::Rect2d(v[0], v[1], v[2], v[3]);
}

const char* stop_name(RansacStop s) {
  switch (s) {
    case RansacStop::kConfidence:
      return "confidence";
    case RansacStop::kMaxTrials:
      return "max_trials";
    case RansacStop::kFixedTrials:
      return "fixed_trials";
    case RansacStop::kTooFewPoints:
      return "too_few_points";
    case RansacStop::kNoModel:
      return "no_model";
  }
  return "?";
}

// A crop of the scan grid around the photo's area, for the pictures.
cv::Rect area(const RegistrationReport& r, cv::Size grid) {
  const auto o = r.rescale.transform.photo_outline_in_reflectance();
  cv::Rect b = cv::boundingRect(std::vector<cv::Point2f>(o.begin(), o.end()));
  b.x -= b.width / 8;
  b.y -= b.height / 8;
  b.width += b.width / 4;
  b.height += b.height / 4;
  return b & cv::Rect(0, 0, grid.width, grid.height);
}

// Tsai's model has one radial term. A calibrated lens it cannot follow
// within half a pixel (k2, k3, tangential terms) is taken out of the photo
// first: the photo is resampled to the pinhole of the same camera matrix,
// and that pinhole is registered. The result keeps the given lens.
constexpr double kRadialModelTolerancePx = 0.5;

struct PreparedPhoto {
  Photo photo;                           // what is registered
  std::optional<TsaiCamera> intrinsics;  // of that photo
  std::optional<OpenCvCamera> lens;      // set when the photo was undistorted
};

PreparedPhoto prepare(const Photo& photo, const RegisterInputs& in) {
  PreparedPhoto p{photo, std::nullopt, std::nullopt};
  if (!in.intrinsics) return p;
  const TsaiImport radial = from_opencv(*in.intrinsics);
  if (radial.max_residual_px <= kRadialModelTolerancePx) {
    p.intrinsics = radial.camera;
    return p;
  }
  const OpenCvCamera& lens = *in.intrinsics;
  cv::Mat K, dist;
  cv::eigen2cv(lens.K, K);
  dist = cv::Mat(1, 5, CV_64F, const_cast<double*>(lens.dist.data())).clone();
  cv::Mat ideal;  // a new image: photo.bgr's pixels are shared with the caller's
  cv::undistort(photo.bgr, ideal, K, dist, K);
  p.photo.bgr = ideal;
  TsaiCamera pin = radial.camera;  // the same camera matrix, without its distortion
  pin.kappa1 = 0;
  p.intrinsics = pin;
  p.lens = lens;
  return p;
}

// The registered pinhole's pose with the given lens (after prepare()).
void restore_lens(const PreparedPhoto& p, RegistrationReport& rep) {
  if (!p.lens || !rep.exported) return;
  rep.exported->camera.K = p.lens->K;
  rep.exported->camera.dist = p.lens->dist;
  rep.exported->max_residual_px = 0;
  rep.reason += "; the photo was undistorted with the given lens first";
}

Result<RegistrationReport> register_prepared(const Scan& scan, const PreparedPhoto& prepared,
                                             const RegisterInputs& in) {
  const Photo* photo = &prepared.photo;
  const std::optional<RigConfig>& rig = in.rig;
  const std::optional<TsaiCamera>& intrinsics = prepared.intrinsics;
  // Where to start: the user's rectangle, the pan angle with the rig's
  // nominal mount, or a search over the whole panorama.
  std::optional<Placement> place;
  if (in.rect) {
    const double roll = rig ? rig->mount.roll_deg * CV_PI / 180 : 0;
    place = Placement{PlanarTransform::from_rect(*in.rect, photo->bgr.size(), -roll), "rect"};
  }
  const std::optional<double> pan = pan_of(*photo, in);
  if (pan) {
    if (!std::isfinite(*pan))
      return fail(ErrorCode::kInvalidInput, "--pan-deg: not a finite angle");
    if (!rig)
      return fail(ErrorCode::kInvalidInput,
                  "--pan-deg needs --config (the rig's nominal mount and lens)");
    if (!place &&
        !predict_placement(scan, photo->bgr.size(), rig->camera.focal_px, rig->mount, *pan))
      return fail(ErrorCode::kInvalidInput, "cannot predict the photo's area from the pan angle");
  }

  RegistrationOptions ropt;
  if (in.scan_edge_threshold) ropt.reflectance_edge_high = reflectance_edge_threshold(scan);
  if (rig) {
    // The rig's description: the lens, and with a pan angle the camera
    // where the mount puts it there (register_photo_at_pan does that
    // without a rectangle).
    CameraPrior prior;
    prior.focal_px = rig->camera.focal_px;
    if (pan && place) {
      prior = prior_at_pan(prior, *pan, rig->mount, ropt.mount_centre_sigma_m);
    } else if (!pan) {
      prior.centre_laser = Eigen::Vector3d::Zero();
      prior.centre_sigma_m = std::max(0.1, rig->mount.offset_m.norm());
      ropt.mount = rig->mount;  // the search turns the camera with the head
    }
    ropt.tsai.prior = prior;
  }
  if (place) return register_photo(scan, photo->bgr, *place, ropt, intrinsics);
  if (pan)
    return register_photo_at_pan(scan, photo->bgr, *pan, rig->mount, rig->camera.focal_px, ropt,
                                 intrinsics);
  // Without a rectangle or a pan angle: search the panorama.
  return register_photo_anywhere(scan, photo->bgr, ropt, intrinsics);
}

// The principal point from the photo's centre, in pixels; null without a
// camera.
nlohmann::json principal_offset_json(const std::optional<TsaiCamera>& cam) {
  if (!cam) return nullptr;
  const Eigen::Vector2d o = cam->principal_offset();
  return {o.x(), o.y()};
}
}  // namespace

Result<RegistrationReport> register_with_rig(const Scan& scan, const Photo& photo,
                                             const RegisterInputs& in) {
  const PreparedPhoto prepared = prepare(photo, in);
  auto rep = register_prepared(scan, prepared, in);
  if (rep) restore_lens(prepared, *rep);
  return rep;
}

std::optional<double> pan_of(const Photo& photo, const RegisterInputs& in) {
  if (in.pan_deg) return in.pan_deg;
  return !in.rect && in.rig ? photo.pan_deg : std::nullopt;
}

void place_by_session(const Scan& scan, const Photo& photo, const RegisterInputs& in,
                      const SessionRig& rig, RegistrationReport& rep) {
  const std::optional<double> pan = pan_of(photo, in);
  if (!pan) return;
  const PreparedPhoto prepared = prepare(photo, in);
  const bool before = rep.session.used;
  apply_session_rig(scan, prepared.photo.bgr, *pan, rig, rep);
  if (rep.session.used && !before) restore_lens(prepared, rep);
}

RegistrationReport place_by_session_alone(const Scan& scan, const Photo& photo,
                                          const RegisterInputs& in, const SessionRig& rig) {
  RegistrationReport rep;
  rep.reason = "not registered alone";
  const std::optional<double> pan = pan_of(photo, in);
  if (!pan || !in.rig) {
    rep.reason += "; no pan angle for the session's rig";
    return rep;
  }
  // The pan angle's placement, for the report and the pictures.
  if (auto place =
          predict_placement(scan, photo.bgr.size(), in.rig->camera.focal_px, in.rig->mount, *pan)) {
    rep.placement = *place;
    rep.rescale.transform = place->transform;
  }
  place_by_session(scan, photo, in, rig, rep);
  return rep;
}

Result<RegistrationReport> register_and_write(const Scan& scan, const Photo& photo,
                                              const RegisterInputs& in,
                                              const std::string& out_dir) {
  auto registered = register_with_rig(scan, photo, in);
  if (!registered) return registered;
  if (auto w = write_registration(scan, photo, in, *registered, out_dir); !w)
    return std::unexpected(w.error());
  return registered;
}

Result<void> write_registration(const Scan& scan, const Photo& photo_in, const RegisterInputs& in,
                                const RegistrationReport& rep, const std::string& out_dir,
                                bool pictures) {
  const PreparedPhoto prepared = prepare(photo_in, in);
  const Photo* photo = &prepared.photo;
  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  if (ec) return fail(ErrorCode::kIo, out_dir + ": cannot create: " + ec.message());
  CameraFile cf;
  cf.success = rep.success;
  if (rep.camera) {
    cf.camera = rep.exported->camera;
    if (!prepared.lens) cf.tsai = rep.camera;  // else it is of the undistorted photo
  } else {
    // No camera at all: a placeholder the reader can parse, marked failed.
    cf.camera.width = photo->bgr.cols;
    cf.camera.height = photo->bgr.rows;
    cf.camera.K << photo->bgr.cols, 0, photo->bgr.cols / 2.0, 0, photo->bgr.cols,
        photo->bgr.rows / 2.0, 0, 0, 1;
  }
  if (auto w = write_camera_yml(out_dir + "/camera.yml", cf); !w) return std::unexpected(w.error());

  nlohmann::ordered_json j;
  j["success"] = rep.success;
  j["reason"] = rep.reason;
  j["placement"] = rep.placement.source;
  j["grid_upsampling"] = rep.grid_upsampling;
  // Without a rectangle or an angle the panorama is searched, with the
  // whole scan's threshold (register_photo_anywhere).
  const bool searched = !in.rect && !pan_of(photo_in, in);
  j["edge_threshold"] = in.scan_edge_threshold || searched ? "scan" : "window";
  j["times_s"] = {{"rescaling", rep.times.rescale_s},
                  {"matching", rep.times.matching_s},
                  {"calibration", rep.times.calibration_s},
                  {"iterative", rep.times.iterative_s},
                  {"edge_refinement", rep.times.edge_refine_s},
                  {"pose_search", rep.times.pose_search_s},
                  {"total", rep.times.total_s}};
  const PlanarTransform& t = rep.rescale.transform;
  j["rescaling"] = {{"tx", t.tx},
                    {"ty", t.ty},
                    {"sx", t.sx},
                    {"sy", t.sy},
                    {"angle_deg", t.angle_rad * 180 / CV_PI},
                    {"mean_edge_distance_before_px", rep.rescale.mean_distance_before_px},
                    {"mean_edge_distance_after_px", rep.rescale.mean_distance_after_px},
                    {"history_px", rep.rescale.history}};
  j["corners"] = rep.corners;
  j["matches"] = {{"raw", rep.matches_raw},
                  {"after_cluster_filter", rep.matches_after_cluster_filter},
                  {"after_displacement_filter", rep.matches_after_displacement_filter}};
  j["inliers"] = rep.inliers;
  j["ransac"] = {{"trials", rep.ransac_trials}, {"stop", stop_name(rep.ransac_stop)}};
  j["median_edge_distance_px"] = {{"before", rep.median_edge_before_px},
                                  {"after", rep.median_edge_after_px}};
  j["rms_px"] = rep.rms_px;
  j["inlier_coverage"] = rep.inlier_coverage;
  j["edge_contrast"] = rep.edge_contrast;
  if (rep.intensity_contrast >= 0) j["intensity_contrast"] = rep.intensity_contrast;
  if (rep.turn_from_rig_deg >= 0) j["turn_from_rig_deg"] = rep.turn_from_rig_deg;
  j["principal_offset_px"] = principal_offset_json(rep.camera);
  nlohmann::json its = nlohmann::json::array();
  for (const auto& it : rep.iterations)
    its.push_back({{"matches", it.matches},
                   {"inliers", it.inliers},
                   {"median_edge_px", it.median_edge_px},
                   {"accepted", it.accepted}});
  j["iterations"] = its;
  if (const auto& e = rep.edge_refinement; e.run)
    j["edge_refinement"] = {{"accepted", e.accepted},
                            {"edges", e.edges},
                            {"mean_distance_before_px", e.mean_before_px},
                            {"mean_distance_after_px", e.mean_after_px},
                            {"edge_agreement_before", e.agreement_before},
                            {"edge_agreement_after", e.agreement_after}};
  if (const auto& q = rep.pose_search; q.run)
    j["pose_search"] = {{"used", q.used},
                        {"score_before_px", q.score_before_px},
                        {"score_after_px", q.score_after_px}};
  j["edge_fit_px"] = rep.edge_fit_px;
  if (rep.session.shots > 0)
    j["session"] = {{"used", rep.session.used},
                    {"shots", rep.session.shots},
                    {"edge_photos", rep.session.edge_photos},
                    {"own_residual_px", rep.session.own_residual_px}};
  nlohmann::json cands = nlohmann::json::array();
  for (const auto& c : rep.candidates) cands.push_back(candidate_json(c));
  j["candidates"] = cands;
  if (rep.exported) j["opencv_export_max_residual_px"] = rep.exported->max_residual_px;
  std::ofstream(out_dir + "/report.json") << j.dump(1) << "\n";
  if (pictures) write_registration_pictures(scan, photo_in, in, rep, out_dir);
  return {};
}

void write_registration_pictures(const Scan& scan, const Photo& photo_in, const RegisterInputs& in,
                                 const RegistrationReport& rep, const std::string& out_dir) {
  const PreparedPhoto prepared = prepare(photo_in, in);
  const Photo* photo = &prepared.photo;  // the pictures show what was registered
  const PlanarTransform& t = rep.rescale.transform;
  // Diagnostic pictures (the paper's Figs. 3, 4 and 5).
  const cv::Mat refl8 = scan.reflectance_image();
  const cv::Rect crop = area(rep, refl8.size());
  if (crop.area() > 0) {
    cv::Mat grey, wm, wm0;
    cv::cvtColor(photo->bgr, grey, cv::COLOR_BGR2GRAY);
    const cv::Mat warped = warp_to_reflectance(grey, t, refl8.size(), &wm);
    const cv::Mat warped0 = warp_to_reflectance(grey, rep.placement.transform, refl8.size(), &wm0);
    auto up = [](const cv::Mat& m) {
      cv::Mat o;
      cv::resize(m, o, cv::Size(), 2, 2, cv::INTER_NEAREST);
      return o;
    };
    cv::imwrite(out_dir + "/edges_initial.png", up(draw_edge_overlay(refl8, warped0, wm0)(crop)));
    cv::imwrite(out_dir + "/edges_rescaled.png", up(draw_edge_overlay(refl8, warped, wm)(crop)));
    if (rep.camera) {
      cv::Mat m;
      const cv::Mat rr = reproject_channel(scan, photo->bgr, *rep.camera, 2, &m);
      cv::imwrite(out_dir + "/edges_calibrated.png", up(draw_edge_overlay(refl8, rr, m)(crop)));
      cv::imwrite(out_dir + "/reprojected_red.png", up(rr(crop)));
    }
    cv::imwrite(out_dir + "/matches.png",
                draw_matches(refl8, photo->bgr, rep.matches, rep.inlier_mask));
  }
}

nlohmann::json candidate_json(const RegistrationReport::Candidate& c) {
  return {{"source", c.source},
          {"success", c.success},
          {"reason", c.reason},
          {"inliers", c.inliers},
          {"inlier_coverage", c.inlier_coverage},
          {"rms_px", c.rms_px},
          {"edge_contrast", c.edge_contrast},
          {"mean_edge_px", c.mean_edge_px},
          {"edge_fit_px", c.edge_fit_px},
          {"turn_from_rig_deg", c.turn_from_rig_deg},
          {"intensity_contrast", c.intensity_contrast},
          {"principal_offset_px", principal_offset_json(c.camera)}};
}

int run_register(const RegisterArgs& a, std::ostream& out, std::ostream& err) {
  auto bad = [&](const std::string& m) {
    err << "scanrig register: " << m << "\n";
    return 2;
  };
  auto loaded = read_ptx_scan(a.scan, a.scan_index);
  if (!loaded) return bad(loaded.error().message);
  const Scan& scan = *loaded;
  auto photo = read_photo(a.photo);
  if (!photo) return bad(photo.error().message);
  std::optional<RigConfig> rig;
  if (!a.config.empty()) {
    auto c = load_rig_config(a.config);
    if (!c) return bad(c.error().message);
    rig = *c;
  }
  std::optional<OpenCvCamera> intrinsics;
  if (!a.intrinsics.empty()) {
    auto f = read_camera_yml(a.intrinsics, true);
    if (!f) return bad(f.error().message);
    if (f->camera.width != photo->bgr.cols || f->camera.height != photo->bgr.rows)
      return bad(a.intrinsics + ": intrinsics are for " + std::to_string(f->camera.width) + " x " +
                 std::to_string(f->camera.height) + " images, the photo is " +
                 std::to_string(photo->bgr.cols) + " x " + std::to_string(photo->bgr.rows));
    intrinsics = f->camera;
  }

  RegisterInputs in;
  in.rig = rig;
  in.intrinsics = intrinsics;
  in.pan_deg = a.pan_deg;
  in.scan_edge_threshold = a.scan_edge_threshold;
  if (!a.rect.empty()) {
    in.rect = parse_rect(a.rect);
    if (!in.rect)
      return bad("--rect '" + a.rect + "': expected x,y,w,h with positive width and height");
    // In reflectance pixels: a photo's area of a few cells (a rectangle
    // given in some other unit) or one off the grid is no place to start.
    const cv::Rect2d grid(0, 0, scan.cols, scan.rows);
    if (in.rect->width < kMinRectCells || in.rect->height < kMinRectCells ||
        (*in.rect & grid).area() <= 0)
      return bad("--rect '" + a.rect + "': expected the photo's area on the scan's " +
                 std::to_string(scan.cols) + " x " + std::to_string(scan.rows) +
                 " reflectance grid, at least " + std::to_string(kMinRectCells) + " cells a side");
  }
  auto done = register_and_write(scan, *photo, in, a.out_dir);
  if (!done) return bad(done.error().message);
  const RegistrationReport& rep = *done;
  out << (rep.success ? "" : "FAILED: ") << rep.reason << " (" << rep.placement.source
      << " placement, " << rep.times.total_s << " s)\n";
  return rep.success ? 0 : 3;
}

}  // namespace scanrig
