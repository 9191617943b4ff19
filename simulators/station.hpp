// The station simulator: one scanner position in a procedural world, a laser
// scan as an LMS-Z210 would take it, and one photo per pan position from a
// camera on the head, with the ground truth of every photo and scan cell.
#pragma once

#include <algorithm>
#include <cstdint>
#include <opencv2/core.hpp>
#include <random>
#include <string>
#include <vector>

#include "config/rig_config.hpp"
#include "core/camera.hpp"
#include "core/error.hpp"
#include "core/scan.hpp"
#include "simulators/scene.hpp"
#include "simulators/worlds.hpp"

namespace scanrig::sim {

enum class MountKind {
  kLandscape,  // 1536 x 1024
  kPortrait,   // 1024 x 1536, upright (the paper's photos)
  kSideways,   // 1536 x 1024 with the camera on its side: content turned 90 degrees
};

struct LaserOptions {
  double range_noise_m = 0.025;  // LMS-Z210 class: about 25 mm
  double speckle = 0.07;         // multiplicative, log-normal sigma
  double max_range_m = 300;
  double dropout = 0.002;  // random lost returns
  bool noise = true;       // false: exact ranges and amplitudes (tests)
  int subbeams = 2;        // footprint sampling per axis for the amplitude
  // Per-row intensity gain, log-normal sigma: a multi-beam lidar's lasers
  // each have their own response, which leaves stripes along the rows that
  // no photo shows. 0 for a single-beam instrument.
  double row_gain_sigma = 0;
};

// A spinning 64-beam lidar (Pandar64 / HDL-64 class): 64 rows from +15 to
// -25 degrees, 2000 columns over the full turn, 2 cm range noise, stronger
// speckle and per-beam gains; and the camera such rigs carry (1920 x 1200,
// about 49 degrees across, 0.6 m ahead of the lidar and 0.35 m below).
ScannerConfig multibeam_scanner();
LaserOptions multibeam_laser();

struct PhotoEffects {
  double gain = 1;                   // exposure relative to the reference
  cv::Vec3d white_balance{1, 1, 1};  // per channel (R, G, B)
  double vignetting = 0.3;           // brightness lost in the corners
  double read_noise = 1.2;           // 8-bit levels
  double shot_noise = 0.08;          // 8-bit levels per level
  double blur_sigma_px = 0.6;
  int jpeg_quality = 90;  // 0: no compression loss
  uint32_t seed = 1;
};

PhotoEffects clean_effects();  // none of the above: for geometry tests

// Reference tone curve from linear radiance to 8-bit sRGB-like values.
uint8_t tone(float linear);

struct LaserTruth {
  cv::Mat_<cv::Vec3b> colour;  // BGR, the surface's reference colour; black where no return
};

Scan simulate_scan(const Scene& scene, const ScannerConfig& scanner, const LaserOptions& options,
                   uint32_t seed, LaserTruth* truth = nullptr, int threads = 0);

cv::Mat render_photo(const Scene& scene, const OpenCvCamera& camera, const PhotoEffects& effects,
                     int threads = 0);

struct StationOptions {
  uint32_t seed = 1;
  int photos = 12;
  SceneKind scene = SceneKind::kLaboratory;
  MountKind mount = MountKind::kLandscape;
  ScannerConfig scanner;
  LaserOptions laser;
  int threads = 0;                // 0: all cores
  bool render_photos = true;      // false: cameras and truth only (fast geometry tests)
  std::vector<int> only_photos;   // when not empty: render just these (the plan keeps all)
  bool multibeam_camera = false;  // the camera of multibeam_scanner()'s rigs, not the head's
};

struct Shot {
  cv::Mat image;  // BGR
  double pan_deg = 0;
  double time_s = 0;
  OpenCvCamera truth;
};

struct Station {
  RigConfig nominal;  // what rig.toml says
  Scan scan;
  cv::Mat truth_texture;
  std::vector<Shot> shots;
};

// The camera as it really is on a rig described by `nominal`: the mount
// and the lens differ from the description as a real rig's do. `lens` has
// the intrinsics and size; its pose is for camera_from_laser to give.
struct RigTruth {
  CameraMount mount;
  OpenCvCamera lens;
};
RigTruth draw_rig_truth(const RigConfig& nominal, std::mt19937& gen);

Station simulate_station(const StationOptions& options);
Result<void> write_station(const Station& station, const std::string& dir);

// Each scan cell (every `step`th each way) whose point the true camera sees
// inside its photo (only what the lens really sees, no ghosts of its
// polynomial): fn(row, column, point, its pixel in the true photo).
template <class Fn>
void for_each_cell_seen(const Scan& scan, const OpenCvCamera& truth, int step, Fn&& fn) {
  const double rmax = truth.max_ideal_radius();
  step = std::max(1, step);
  for (int r = 0; r < scan.rows; r += step)
    for (int c = 0; c < scan.cols; c += step) {
      if (!scan.valid(r, c)) continue;
      const cv::Vec3f v = scan.xyz_m(r, c);
      const Eigen::Vector3d X(v[0], v[1], v[2]);
      const auto pt = truth.project_in_view(X, rmax);
      if (!pt || pt->x() < 0 || pt->y() < 0 || pt->x() >= truth.width || pt->y() >= truth.height)
        continue;
      fn(r, c, X, *pt);
    }
}

// How far an estimated camera (TsaiCamera or OpenCvCamera) is from the true
// one: the distance, in photo pixels, between their projections of each
// scan point the true camera sees (for_each_cell_seen), 1e6 where the
// estimate cannot project it.
template <class Camera>
std::vector<double> reprojection_errors(const Scan& scan, const OpenCvCamera& truth,
                                        const Camera& estimate, int step) {
  std::vector<double> e;
  for_each_cell_seen(scan, truth, step,
                     [&](int, int, const Eigen::Vector3d& X, const Eigen::Vector2d& pt) {
                       const auto pe = estimate.project(X);
                       e.push_back(pe ? (*pe - pt).norm() : 1e6);
                     });
  return e;
}
// Their median (the tests' measure); 1e9 when the true camera sees none.
double median_error_px(const Scan& scan, const OpenCvCamera& truth, const OpenCvCamera& estimate,
                       int step = 4);

// The photo's footprint in the scan grid: the bounding box of the cells
// (every `step`th each way) whose points the true camera sees inside its
// photo; the rectangle a user would draw for `scanrig register --rect`.
cv::Rect footprint_in_grid(const Scan& scan, const OpenCvCamera& truth, int step = 2);

}  // namespace scanrig::sim
