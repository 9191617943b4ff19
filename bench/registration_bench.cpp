// Registration accuracy against ground truth over many seeded stations, in
// the three placement modes (user rectangle, pan angle, nothing) and the
// session mode (the pan mode, then every photo placed by the rig fitted to
// the station's registered photos: core/session_rig.hpp), with the
// per-stage times at the paper's resolution. Prints a table, writes JSON.
// Usage: registration_bench [--stations N] [--photos K]
//                           [--modes rect,rect-bare,pan,none,none-lens,session,bias]
//                           [--ransac ours|paper] [--json FILE] [--diagnose]
//                           [--first-seed S] [--real DIR|none]
//                           [--scanner lms-z210|multibeam] [--threads N]
//                           [--edge-prior-weight W] [--iterations N] [--candidates N]
//                           [--pan-fallback N] [--scene laboratory|farmhouse]
//                           [--edge-threshold window|scan] [--scan-scale F]
// rect-bare: the paper's setting, the rectangle and nothing else (no lens,
// no rig: `scanrig register --rect` without --config).
// The bias mode: the final edge refinement started from the best Tsai
// camera for the true lens, and how far from the truth it ends (the floor
// its objective puts under the registration's precision).
// --iterations: section 5's rounds at most (RegistrationOptions::max_iterations).
// --candidates: the places register_photo_anywhere registers in the none modes (6).
// --pan-fallback: the places near the pan angle register_photo_at_pan
// registers when the pan mode's photo fails the gate
// (RegistrationOptions::pan_fallback_candidates, 3; 0: off).
// --edge-threshold scan: the reflectance edges' threshold from the whole
// scan (RegistrationOptions::reflectance_edge_high) instead of each
// registration's window; rect and pan modes (the none modes take it
// always: register_photo_anywhere).
// --scene: only the stations of the range in that scene (a station's scene
// follows its seed, below).
// --scan-scale F: the LMS-Z210's frame at F times its 444 x 1850 points
// over the same field (0.25-1; 0.5: cells of 0.36 deg, as an operator who
// scans faster sets it), the photos as before.
// --scanner multibeam: a 64-row spinning lidar over outdoor scenes with its
// rig's camera and the lens given (--intrinsics), as its own table.
// --real: a real frame (scan.ptx, image.png, gt.json) registered with its
// intrinsics as its own rows; by default the one in ../shared/data/real.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

#include "core/camera_io.hpp"
#include "core/memory.hpp"
#include "core/photo.hpp"
#include "core/ptx.hpp"
#include "core/registration.hpp"
#include "core/session_rig.hpp"
#include "simulators/station.hpp"
#include "tools/register.hpp"

namespace {

using namespace scanrig;

struct Sample {
  bool success = false;
  double median_px = 1e9, p95_px = 1e9, rot_deg = 180, centre_m = 1e9, edge_px = -1, edge_mean = -1,
         coverage = 0, rms = 0;
  StageTimes times;
  int inliers = 0;
  std::string reason;
  double contrast = -1;
  double turn_deg = -1;  // from the rig's rotation, when the mode gives one
  double edge_fit = -1;
  nlohmann::json candidates = nlohmann::json::array();  // each camera weighed, against the truth
};

double pct(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5))];
}

// Reprojection error of `est` against `truth` over the scan points the true
// camera sees (every 3rd cell).
template <class Camera>  // TsaiCamera or OpenCvCamera
void score(const Scan& scan, const OpenCvCamera& truth, const Camera& est, Sample& s) {
  const std::vector<double> e = sim::reprojection_errors(scan, truth, est, 3);
  s.median_px = pct(e, 0.5);
  s.p95_px = pct(e, 0.95);
  s.rot_deg = Eigen::AngleAxisd(est.R * truth.R.transpose()).angle() * 180 / M_PI;
  if constexpr (std::is_same_v<Camera, OpenCvCamera>)
    s.centre_m = (est.centre_laser() - truth.centre_laser()).norm();
  else
    s.centre_m = ((-est.R.transpose() * est.T) - truth.centre_laser()).norm();
}

// The rectangle a user would draw: the bounding box of the photo's true
// footprint in the reflectance image, off by a few percent.
cv::Rect2d user_rect(const Scan& scan, const OpenCvCamera& truth, std::mt19937& g) {
  cv::Rect2d b = sim::footprint_in_grid(scan, truth);
  std::normal_distribution<double> N(0, 0.03);
  b.x += N(g) * b.width;
  b.y += N(g) * b.height;
  b.width *= 1 + N(g);
  b.height *= 1 + N(g);
  return b;
}

// A real frame (a scan, a photo and its published calibration) registered
// as `scanrig register` does it for a user with a calibrated camera: the
// lens given, and for "pan" a nominal rig that puts the camera where the
// truth does, rounded to 10 cm, looking along the scan's +x (pan 0) with no
// tilt. Nothing else of the truth is used. Prints one line per mode.
void real_rows(const std::string& dir, const std::vector<std::string>& modes, nlohmann::json& out) {
  auto scan = read_ptx_scan(dir + "/scan.ptx");
  auto photo = read_photo(dir + "/image.png");
  auto truth = read_truth_json(dir + "/gt.json");
  if (!scan || !photo || !truth) {
    std::printf("\nReal frame %s: cannot read it (%s)\n", dir.c_str(),
                !scan    ? scan.error().message.c_str()
                : !photo ? photo.error().message.c_str()
                         : truth.error().message.c_str());
    return;
  }
  RigConfig rig;
  rig.camera.width = truth->width;
  rig.camera.height = truth->height;
  rig.camera.focal_px = truth->K(1, 1);
  const Eigen::Vector3d c = truth->centre_laser();
  auto r10 = [](double v) { return std::round(v * 10) / 10; };
  rig.mount.offset_m = {r10(c.x()), r10(-c.y()), r10(c.z())};  // forward, right, up at pan 0
  std::printf("\nReal frame %s: %d x %d scan, %d x %d photo, its lens given\n", dir.c_str(),
              scan->cols, scan->rows, photo->bgr.cols, photo->bgr.rows);
  std::printf("%-5s %5s %7s %7s %7s %7s %6s  %s\n", "mode", "gate", "med px", "p95 px", "rot deg",
              "ctr m", "total", "reason");
  for (const std::string& mode : modes) {
    if (mode == "rect" || mode == "rect-bare" || mode == "session")
      continue;  // no user to draw one; one photo
    // Its rig is known by the lens and the camera's centre, not a mount's
    // orientation: the none row is the lens alone already.
    if (mode == "none-lens") continue;
    RegisterInputs in;
    in.intrinsics = *truth;
    if (mode == "pan") {
      in.rig = rig;
      in.pan_deg = 0;
    }
    const auto t0 = std::chrono::steady_clock::now();
    const auto rep = register_with_rig(*scan, *photo, in);
    Sample s;
    s.times.total_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (!rep) {
      std::printf("%-5s error: %s\n", mode.c_str(), rep.error().message.c_str());
      continue;
    }
    if (rep->exported) score(*scan, *truth, rep->exported->camera, s);
    std::printf("%-5s %5s %7.2f %7.2f %7.2f %7.3f %6.2f  %s\n", mode.c_str(),
                rep->success ? "ok" : "FAIL", s.median_px, s.p95_px, s.rot_deg, s.centre_m,
                s.times.total_s, rep->reason.c_str());
    out[mode] = {{"success", rep->success}, {"median_px", s.median_px},
                 {"p95_px", s.p95_px},      {"rot_deg", s.rot_deg},
                 {"centre_m", s.centre_m},  {"total_s", s.times.total_s},
                 {"reason", rep->reason}};
  }
}

}  // namespace

int main(int argc, char** argv) {
  scanrig::keep_freed_image_memory();  // core/memory.hpp
  int stations = 30, photos = 12;
  std::string modes_arg = "rect,pan,none", json_path = "bench-registration.json";
  bool paper_ransac = false;  // --ransac paper: 5 trials, a third of the pairs, 15 px (section 3.2)
  // --diagnose: per photo, the first matching's inliers against the truth,
  // the error of the best Tsai camera for the true lens (the model's floor)
  // and where the edge refinement takes that camera (the objective's bias).
  bool diagnose = false;
  unsigned first_seed = 1000;  // --first-seed: stations first_seed, first_seed + 1, ...
  std::string real_dir = std::string(SCANRIG_SOURCE_DIR) + "/../shared/data/real/pjlab_manual";
  bool multibeam = false;
  double scan_scale = 1;
  // The target is per photo on one core: OpenCV's own threads off unless
  // asked (--threads 0: all cores). The simulator renders on all of them.
  int threads = 1;
  double edge_prior_weight = RegistrationOptions{}.edge_prior_weight;  // --edge-prior-weight W
  int max_iterations = RegistrationOptions{}.max_iterations;           // --iterations N
  int candidates = 6;  // --candidates N: places the none modes register
  int pan_fallback = RegistrationOptions{}.pan_fallback_candidates;  // --pan-fallback N
  std::string only_scene;       // --scene laboratory|farmhouse: the stations of the range in it
  bool scan_threshold = false;  // --edge-threshold scan
  for (int i = 1; i < argc; ++i) {
    const bool has_value = i + 1 < argc;
    if (!std::strcmp(argv[i], "--diagnose"))
      diagnose = true;
    else if (has_value && !std::strcmp(argv[i], "--stations"))
      stations = std::max(0, std::atoi(argv[++i]));  // 0: the real frame only
    else if (has_value && !std::strcmp(argv[i], "--first-seed"))
      first_seed = unsigned(std::max(0, std::atoi(argv[++i])));
    else if (has_value && !std::strcmp(argv[i], "--photos"))
      photos = std::max(1, std::atoi(argv[++i]));
    else if (has_value && !std::strcmp(argv[i], "--modes"))
      modes_arg = argv[++i];
    else if (has_value && !std::strcmp(argv[i], "--json"))
      json_path = argv[++i];
    else if (has_value && !std::strcmp(argv[i], "--scanner"))
      multibeam = !std::strcmp(argv[++i], "multibeam");
    else if (has_value && !std::strcmp(argv[i], "--real"))
      real_dir = argv[++i];
    else if (has_value && !std::strcmp(argv[i], "--edge-prior-weight"))
      edge_prior_weight = std::max(0.0, std::atof(argv[++i]));
    else if (has_value && !std::strcmp(argv[i], "--iterations"))
      max_iterations = std::max(0, std::atoi(argv[++i]));
    else if (has_value && !std::strcmp(argv[i], "--candidates"))
      candidates = std::max(1, std::atoi(argv[++i]));
    else if (has_value && !std::strcmp(argv[i], "--pan-fallback"))
      pan_fallback = std::max(0, std::atoi(argv[++i]));
    else if (has_value && !std::strcmp(argv[i], "--threads"))
      threads = std::max(0, std::atoi(argv[++i]));
    else if (has_value && !std::strcmp(argv[i], "--scene") &&
             (!std::strcmp(argv[i + 1], "laboratory") || !std::strcmp(argv[i + 1], "farmhouse")))
      only_scene = argv[++i];
    else if (has_value && !std::strcmp(argv[i], "--edge-threshold") &&
             (!std::strcmp(argv[i + 1], "window") || !std::strcmp(argv[i + 1], "scan")))
      scan_threshold = !std::strcmp(argv[++i], "scan");
    else if (has_value && !std::strcmp(argv[i], "--scan-scale") && std::atof(argv[i + 1]) >= 0.25 &&
             std::atof(argv[i + 1]) <= 1)
      scan_scale = std::atof(argv[++i]);
    else if (has_value && !std::strcmp(argv[i], "--ransac"))
      paper_ransac = !std::strcmp(argv[++i], "paper");
    else {
      std::fprintf(stderr, "registration_bench: unknown or incomplete option '%s'\n", argv[i]);
      return 2;
    }
  }
  cv::setNumThreads(threads == 0 ? -1 : threads);
  std::vector<std::string> modes;
  {
    std::stringstream ss(modes_arg);
    for (std::string m; std::getline(ss, m, ',');) modes.push_back(m);
  }
  // The session mode needs the pan mode's registrations first.
  const bool session = std::find(modes.begin(), modes.end(), "session") != modes.end();
  std::vector<std::string> run_modes;
  for (const std::string& m : modes)
    if (m != "session") run_modes.push_back(m);
  if (session && std::find(run_modes.begin(), run_modes.end(), "pan") == run_modes.end())
    run_modes.push_back("pan");
  std::map<std::string, std::vector<Sample>> results;
  cv::Size scan_size, photo_size;
  nlohmann::json per_photo = nlohmann::json::array();
  for (int k = 0; k < stations; ++k) {
    sim::StationOptions so;
    so.seed = first_seed + k;
    so.photos = photos;
    // Scene and mount follow the seed, not the station's place in this run,
    // so that --first-seed S gives station S as a run from 1000 gives it:
    // 1002, 1005, ... farmhouse; 1001, 1005, ... portrait; 1003, 1007, ...
    // sideways.
    const unsigned idx = so.seed + 2000;  // 1000 -> 3000: multiples of 3 and 4
    so.scene = idx % 3 == 2 ? sim::SceneKind::kFarmhouse : sim::SceneKind::kLaboratory;
    so.mount = idx % 4 == 1   ? sim::MountKind::kPortrait
               : idx % 4 == 3 ? sim::MountKind::kSideways
                              : sim::MountKind::kLandscape;
    if (!only_scene.empty() && !multibeam &&
        only_scene != (so.scene == sim::SceneKind::kFarmhouse ? "farmhouse" : "laboratory"))
      continue;
    so.scanner.rows = int(std::lround(so.scanner.rows * scan_scale));
    so.scanner.columns = int(std::lround(so.scanner.columns * scan_scale));
    if (multibeam) {  // outdoors, a landscape camera fixed beside the lidar
      so.scene = sim::SceneKind::kFarmhouse;
      so.mount = sim::MountKind::kLandscape;
      so.scanner = sim::multibeam_scanner();
      so.laser = sim::multibeam_laser();
      so.multibeam_camera = true;
    }
    const sim::Station st = sim::simulate_station(so);
    const std::optional<double> edge_high =
        scan_threshold ? std::optional(reflectance_edge_threshold(st.scan)) : std::nullopt;
    if (scan_size.empty()) {
      scan_size = cv::Size(st.scan.cols, st.scan.rows);
      photo_size = st.shots.front().image.size();
    }
    std::mt19937 g(so.seed);
    // A registration's figures, and each camera it weighed, against the truth.
    auto fill = [&](const RegistrationReport& rep, const sim::Shot& shot, Sample& s) {
      s.success = rep.success;
      s.edge_px = rep.median_edge_after_px;
      s.inliers = rep.inliers;
      s.edge_mean = rep.mean_edge_after_px;
      s.coverage = rep.inlier_coverage;
      s.rms = rep.rms_px;
      s.reason = rep.reason;
      s.contrast = rep.edge_contrast;
      s.turn_deg = rep.turn_from_rig_deg;
      s.edge_fit = rep.edge_fit_px;
      for (const auto& c : multibeam ? decltype(rep.candidates){} : rep.candidates) {
        Sample t;
        if (c.camera) score(st.scan, shot.truth, *c.camera, t);
        nlohmann::json j = candidate_json(c);
        j["median_px"] = t.median_px;  // against the truth
        s.candidates.push_back(j);
      }
      if (multibeam && rep.exported)
        score(st.scan, shot.truth, rep.exported->camera, s);
      else if (rep.camera)
        score(st.scan, shot.truth, *rep.camera, s);
    };
    auto record = [&](const std::string& mode, int p, const Sample& s) {
      results[mode].push_back(s);
      per_photo.push_back({{"station", so.seed},
                           {"photo", p},
                           {"mode", mode},
                           {"success", s.success},
                           {"median_px", s.median_px},
                           {"p95_px", s.p95_px},
                           {"rot_deg", s.rot_deg},
                           {"centre_m", s.centre_m},
                           {"edge_px", s.edge_px},
                           {"edge_mean_px", s.edge_mean},
                           {"coverage", s.coverage},
                           {"rms_px", s.rms},
                           {"inliers", s.inliers},
                           {"edge_contrast", s.contrast},
                           {"turn_from_rig_deg", s.turn_deg},
                           {"edge_fit_px", s.edge_fit},
                           {"total_s", s.times.total_s},
                           {"stage_s",
                            {{"rescale", s.times.rescale_s},
                             {"matching", s.times.matching_s},
                             {"calibration", s.times.calibration_s},
                             {"iterative", s.times.iterative_s},
                             {"edge_refine", s.times.edge_refine_s},
                             {"pose_search", s.times.pose_search_s}}},
                           {"candidates", s.candidates}});
      std::fprintf(stderr,
                   "station %d photo %2d %-4s: %s median %.1f px rot %.2f deg inliers %d cover "
                   "%.2f rms %.2f edge %.2f contrast %.2f turn %.1f%s%s\n",
                   so.seed, p, mode.c_str(), s.success ? "ok  " : "FAIL", s.median_px, s.rot_deg,
                   s.inliers, s.coverage, s.rms, s.edge_mean, s.contrast, s.turn_deg,
                   s.success ? "" : " -- ", s.success ? "" : s.reason.c_str());
    };
    // The pan mode's reports, for the session mode's second pass.
    std::vector<std::optional<RegistrationReport>> pan_reps(photos);
    std::vector<double> pan_total_s(photos, 0);
    for (int p = 0; p < photos; ++p) {
      const sim::Shot& shot = st.shots[p];
      for (const std::string& mode : run_modes) {
        if (mode == "bias") {
          // The edge refinement's bias: from the best Tsai camera for the
          // true lens (a fraction of a pixel from the truth), where the
          // pan mode's final refinement takes it, with its prior (the
          // rig's camera at the pan angle, the lens's focal length).
          Sample s;
          const auto t0 = std::chrono::steady_clock::now();
          const RegistrationOptions ro;
          CameraPrior lens;
          lens.focal_px = st.nominal.camera.focal_px;
          const EdgeRefinement e = refine_on_edges(
              st.scan, shot.image, from_opencv(shot.truth).camera, true,
              prior_at_pan(lens, shot.pan_deg, st.nominal.mount, ro.mount_centre_sigma_m),
              edge_prior_weight);
          s.times.edge_refine_s = s.times.total_s =
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
          s.success = e.message == "ok";
          s.reason = e.message;
          s.edge_mean = e.mean_after_px;
          score(st.scan, shot.truth, e.camera, s);
          record(mode, p, s);
          continue;
        }
        std::optional<Placement> place;
        RegistrationOptions ro;
        ro.edge_prior_weight = edge_prior_weight;
        ro.max_iterations = max_iterations;
        ro.reflectance_edge_high = edge_high;
        if (paper_ransac) {
          ro.ransac.adaptive = false;
          ro.ransac.min_trials = 5;
          ro.ransac.sample_size = -3;  // a third of the pairs, resolved per call
          ro.ransac.threshold = 15;
          ro.ransac.local_optimisation = false;  // every trial a full calibration, as the paper's
        }
        CameraPrior prior;
        prior.focal_px = st.nominal.camera.focal_px;
        prior.centre_laser = Eigen::Vector3d::Zero();
        prior.centre_sigma_m = std::max(0.1, st.nominal.mount.offset_m.norm());
        std::optional<cv::Rect2d> rect;
        if (mode == "rect" || mode == "rect-bare") {
          rect = user_rect(st.scan, shot.truth, g);
          place = Placement{PlanarTransform::from_rect(*rect, shot.image.size(),
                                                       -st.nominal.mount.roll_deg * M_PI / 180),
                            "rect"};
          if (mode == "rect") ro.tsai.prior = prior;
        } else if (mode == "pan") {
          // register_photo_at_pan puts the rig's camera at the pan angle
          // as the prior; the lens is the rig's.
          CameraPrior lens;
          lens.focal_px = st.nominal.camera.focal_px;
          ro.tsai.prior = lens;
        } else if (mode == "none") {
          // As `scanrig register --config` without a rectangle or a pan
          // angle: the rig's lens, its mount and how far the camera sits
          // from the scanner's centre are known, not where the head was.
          ro.tsai.prior = prior;
          ro.mount = st.nominal.mount;
        } else if (mode == "none-lens") {
          // The lens alone (`scanrig register --intrinsics`, no rig): any
          // tilt and roll.
          ro.tsai.prior = prior;
        }
        const bool anywhere = mode == "none" || mode == "none-lens";
        ro.pan_fallback_candidates = pan_fallback;
        Sample s;
        if (place || anywhere || mode == "pan") {
          const auto t0 = std::chrono::steady_clock::now();
          RegistrationReport rep;
          if (multibeam) {
            // As `scanrig register --intrinsics` does it: the lens known.
            RegisterInputs in;
            in.intrinsics = shot.truth;
            if (mode != "none-lens") in.rig = st.nominal;
            if (mode == "pan") in.pan_deg = shot.pan_deg;
            in.rect = rect;
            auto r = register_with_rig(st.scan, Photo{shot.image, {}, {}}, in);
            if (r) rep = *r;
          } else {
            rep = anywhere
                      ? register_photo_anywhere(st.scan, shot.image, ro, std::nullopt, candidates)
                  : mode == "pan"
                      ? register_photo_at_pan(st.scan, shot.image, shot.pan_deg, st.nominal.mount,
                                              st.nominal.camera.focal_px, ro)
                      : register_photo(st.scan, shot.image, *place, ro);
          }
          s.times = rep.times;
          s.times.total_s =
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
          if (mode == "pan") {
            pan_reps[p] = rep;
            pan_total_s[p] = s.times.total_s;
          }
          fill(rep, shot, s);
          if (diagnose) {
            std::vector<double> ex, ey, en;
            for (size_t i = 0; i < rep.matches.size(); ++i) {
              if (i >= rep.inlier_mask.size() || !rep.inlier_mask[i]) continue;
              const auto pt = shot.truth.project(rep.matches[i].laser);
              if (!pt) continue;
              ex.push_back(rep.matches[i].photo.x - pt->x());
              ey.push_back(rep.matches[i].photo.y - pt->y());
              en.push_back(std::hypot(ex.back(), ey.back()));
            }
            {
              const TsaiImport ti = from_opencv(shot.truth);
              Sample s3;
              score(st.scan, shot.truth, ti.camera, s3);
              const EdgeRefinement et = refine_on_edges(st.scan, shot.image, ti.camera, true);
              Sample s4;
              score(st.scan, shot.truth, et.camera, s4);
              std::fprintf(stderr,
                           "  best Tsai camera: max residual %.2f px, median error %.2f px, edge "
                           "fit %.3f; refined from there: %.2f px (mean %.2f -> %.2f)\n",
                           ti.max_residual_px, s3.median_px,
                           edge_fit(st.scan, shot.image, ti.camera), s4.median_px,
                           et.mean_before_px, et.mean_after_px);
            }
            if (mode == "pan") {
              const Eigen::Isometry3d pose = camera_from_laser(shot.pan_deg, st.nominal.mount);
              TsaiCamera nom;
              nom.width = shot.image.cols;
              nom.height = shot.image.rows;
              nom.f = st.nominal.camera.focal_px;
              nom.cx = (nom.width - 1) / 2.0;
              nom.cy = (nom.height - 1) / 2.0;
              nom.R = pose.linear();
              nom.T = pose.translation();
              const auto t1 = std::chrono::steady_clock::now();
              const PoseSearch ps = search_pose_on_edges(st.scan, shot.image, nom);
              Sample a, b;
              score(st.scan, shot.truth, nom, a);
              score(st.scan, shot.truth, ps.camera, b);
              const double secs =
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
              // Both cameras on the measure the registration picks by.
              const double fit_ps = edge_fit(st.scan, shot.image, ps.camera);
              const double fit_rep = rep.edge_fit_px;
              std::fprintf(
                  stderr,
                  "  pose search from the nominal camera: %.1f -> %.2f px (score %.2f -> %.2f, "
                  "%.2f s); edge fit %.3f, the registration's %.3f\n",
                  a.median_px, b.median_px, ps.score_before_px, ps.score_after_px, secs, fit_ps,
                  fit_rep);
            }
            std::fprintf(stderr,
                         "  first-matching inliers vs truth: n %zu median |e| %.2f px, median dx "
                         "%.2f dy %.2f, p90 %.2f\n",
                         en.size(), pct(en, 0.5), pct(ex, 0.5), pct(ey, 0.5), pct(en, 0.9));
          }
        }
        if (std::find(modes.begin(), modes.end(), mode) != modes.end()) record(mode, p, s);
      }
    }
    if (session) {
      // The session mode: the pan mode's registrations, then the rig fitted
      // to those that passed, and every photo placed by it where it agrees
      // (as `scanrig process` and the daemon do it).
      const auto t0 = std::chrono::steady_clock::now();
      std::vector<std::optional<double>> pans;
      std::vector<const RegistrationReport*> ptrs;
      for (int p = 0; p < photos; ++p) {
        pans.push_back(st.shots[p].pan_deg);
        ptrs.push_back(pan_reps[p] ? &*pan_reps[p] : nullptr);
      }
      auto rig = fit_session_rig(st.scan, pans, ptrs);
      if (rig) {  // and refined on every photo's edges
        std::vector<RigPhoto> rp;
        for (int p = 0; p < photos; ++p) rp.push_back({st.shots[p].pan_deg, &st.shots[p].image});
        rig = refine_rig_on_edges(st.scan, rp, *rig);
      }
      const double fit_s =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::fprintf(
          stderr, "station %d session: %s\n", so.seed,
          rig ? ("rig fitted to " + std::to_string(rig->members.size()) + " photos").c_str()
              : "no rig (too few registered photos agree)");
      for (int p = 0; p < photos; ++p) {
        if (!pan_reps[p]) continue;
        const sim::Shot& shot = st.shots[p];
        const auto t1 = std::chrono::steady_clock::now();
        RegistrationReport rep = *pan_reps[p];
        RegisterInputs in;
        in.rig = st.nominal;
        in.pan_deg = shot.pan_deg;
        if (multibeam) in.intrinsics = shot.truth;
        if (rig) place_by_session(st.scan, Photo{shot.image, {}, {}}, in, *rig, rep);
        Sample s;
        fill(rep, shot, s);
        s.times = rep.times;
        s.times.total_s =
            pan_total_s[p] + fit_s / photos +
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
        record("session", p, s);
      }
    }
  }
  std::printf(
      "\nRegistration against ground truth: %d stations x %d photos (%s: %d x %d scan, "
      "%d x %d photos%s)\n",
      stations, photos, multibeam ? "64-beam lidar, outdoors" : "LMS-Z210", scan_size.width,
      scan_size.height, photo_size.width, photo_size.height, multibeam ? ", lens given" : "");
  std::printf("%-9s %6s %6s %6s %7s %7s %7s %7s %7s %6s | %5s %5s %5s %5s %5s %5s %5s %5s %5s\n",
              "mode", "gate", "<2px", "wrong", "med px", "med ok", "p95 px", "rot deg", "ctr m",
              "edge", "resc", "match", "calib", "iter", "edge", "pose", "total", "p95 t", "max t");
  nlohmann::json summary = nlohmann::json::object();
  for (const std::string& mode : modes) {
    const auto& v = results[mode];
    if (v.empty()) continue;
    std::vector<double> med, med_ok, p95, rot, ctr, edge, tr, tm, tc, ti, te, tp, tt;
    int ok = 0, good = 0, under2 = 0, wrong = 0;
    for (const Sample& s : v) {
      ok += s.success;
      med.push_back(s.median_px);
      if (s.success) med_ok.push_back(s.median_px);
      p95.push_back(s.p95_px);
      rot.push_back(s.rot_deg);
      ctr.push_back(s.centre_m);
      if (s.edge_px >= 0) edge.push_back(s.edge_px);
      good += s.median_px < 5;
      under2 += s.median_px < 2;
      wrong += s.success && s.median_px > 5;
      tr.push_back(s.times.rescale_s);
      tm.push_back(s.times.matching_s);
      tc.push_back(s.times.calibration_s);
      ti.push_back(s.times.iterative_s);
      te.push_back(s.times.edge_refine_s);
      tp.push_back(s.times.pose_search_s);
      tt.push_back(s.times.total_s);
    }
    const double n = double(v.size());
    std::printf(
        "%-9s %5.0f%% %5.0f%% %6d %7.2f %7.2f %7.2f %7.2f %7.3f %6.2f | %5.2f %5.2f %5.2f %5.2f "
        "%5.2f %5.2f %5.2f %5.2f %5.2f\n",
        mode.c_str(), 100 * ok / n, 100 * under2 / n, wrong, pct(med, 0.5), pct(med_ok, 0.5),
        pct(p95, 0.5), pct(rot, 0.5), pct(ctr, 0.5), pct(edge, 0.5), pct(tr, 0.5), pct(tm, 0.5),
        pct(tc, 0.5), pct(ti, 0.5), pct(te, 0.5), pct(tp, 0.5), pct(tt, 0.5), pct(tt, 0.95),
        pct(tt, 1.0));
    summary[mode] = {{"photos", v.size()},
                     {"success_rate", ok / n},
                     {"under_2px_rate", under2 / n},
                     {"accepted_but_over_5px", wrong},
                     {"median_of_median_px_accepted", pct(med_ok, 0.5)},
                     {"good_under_5px_rate", good / n},
                     {"median_of_median_px", pct(med, 0.5)},
                     {"p95_of_median_px", pct(med, 0.95)},
                     {"median_of_p95_px", pct(p95, 0.5)},
                     {"median_rot_deg", pct(rot, 0.5)},
                     {"median_centre_m", pct(ctr, 0.5)},
                     {"median_edge_px", pct(edge, 0.5)},
                     {"median_times_s",
                      {{"rescaling", pct(tr, 0.5)},
                       {"matching", pct(tm, 0.5)},
                       {"calibration", pct(tc, 0.5)},
                       {"iterative", pct(ti, 0.5)},
                       {"edge_refinement", pct(te, 0.5)},
                       {"pose_search", pct(tp, 0.5)},
                       {"total", pct(tt, 0.5)}}},
                     {"p95_total_s", pct(tt, 0.95)},
                     {"max_total_s", pct(tt, 1.0)},
                     {"opencv_threads", threads}};
  }
  std::printf(
      "(gate: passed the quality gate; <2px: median reprojection error under 2 px (the target's\n"
      " success); wrong: passed the gate but more than 5 px off. med px: per photo, the median\n"
      " reprojection error against the true camera over the scan points it sees, medians over all\n"
      " photos and over those the gate passed; p95: median of the per-photo 95th percentiles.\n"
      " Times: median seconds per stage and of the whole chain, its 95th percentile and maximum;\n"
      " OpenCV on %d thread(s), --threads.)\n",
      threads);
  std::printf(
      "Paper (Table 1, Pentium III 850 MHz, one photo): rescaling 7 s, matching 4 s, calibration "
      "10 s;\n"
      " median edge distance 6.15 px after calibration.\n");
  nlohmann::json real = nlohmann::json::object();
  if (real_dir != "none" && std::ifstream(real_dir + "/gt.json"))
    real_rows(real_dir, modes, real);
  else if (real_dir != "none")
    std::printf("\n(no real frame at %s: --real DIR)\n", real_dir.c_str());
  std::ofstream(json_path)
      << nlohmann::json{{"summary", summary}, {"photos", per_photo}, {"real_frame", real}}.dump(1)
      << "\n";
  return 0;
}
