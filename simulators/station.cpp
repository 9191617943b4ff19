#include "simulators/station.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numbers>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "core/camera_io.hpp"
#include "core/ptx.hpp"
#include "simulators/parallel.hpp"

namespace scanrig::sim {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// Deterministic per-cell randomness, independent of thread scheduling.
uint32_t mix32(uint32_t a, uint32_t b, uint32_t c) {
  uint32_t h = a * 0x9E3779B1u ^ (b + 0x7F4A7C15u) * 0x85EBCA77u ^ (c + 0x165667B1u) * 0xC2B2AE3Du;
  h ^= h >> 15;
  h *= 0x2C1B3C6Du;
  h ^= h >> 12;
  h *= 0x297A2D39u;
  h ^= h >> 15;
  return h;
}
double uniform01(uint32_t a, uint32_t b, uint32_t c) {
  return (mix32(a, b, c) + 0.5) / 4294967296.0;
}
double gauss(uint32_t a, uint32_t b, uint32_t c) {
  const double u1 = uniform01(a, b, c * 2 + 1), u2 = uniform01(a, b, c * 2 + 2);
  return std::sqrt(-2 * std::log(u1)) * std::cos(2 * std::numbers::pi * u2);
}

Vec3 beam(double az_rad, double el_rad) {
  return Vec3(static_cast<float>(std::cos(el_rad) * std::cos(az_rad)),
              static_cast<float>(std::cos(el_rad) * std::sin(az_rad)),
              static_cast<float>(std::sin(el_rad)));
}

bool is_glass(const Scene& s, const Hit& h) {
  return s.materials[h.material].pattern == Pattern::kGlass;
}

}  // namespace

uint8_t tone(float linear) {
  const float v = std::clamp(linear, 0.f, 1.f);
  return static_cast<uint8_t>(std::lround(255.f * std::pow(v, 1.f / 2.2f)));
}

ScannerConfig multibeam_scanner() {
  ScannerConfig s;
  s.rows = 64;
  s.columns = 2000;
  s.azimuth_start_deg = 0;
  s.azimuth_span_deg = 360;
  s.elevation_min_deg = -25;
  s.elevation_max_deg = 15;
  return s;
}

LaserOptions multibeam_laser() {
  LaserOptions o;
  o.range_noise_m = 0.02;
  o.speckle = 0.12;
  o.max_range_m = 200;
  o.dropout = 0.01;
  o.row_gain_sigma = 0.1;
  return o;
}

PhotoEffects clean_effects() {
  PhotoEffects e;
  e.vignetting = 0;
  e.read_noise = 0;
  e.shot_noise = 0;
  e.blur_sigma_px = 0;
  e.jpeg_quality = 0;
  return e;
}

Scan simulate_scan(const Scene& scene, const ScannerConfig& sc, const LaserOptions& opt,
                   uint32_t seed, LaserTruth* truth, int threads) {
  Scan scan = Scan::allocate(sc.rows, sc.columns);
  if (truth) truth->colour = cv::Mat_<cv::Vec3b>(sc.rows, sc.columns, cv::Vec3b(0, 0, 0));
  const double col_step = sc.azimuth_span_deg / sc.columns * kDeg;
  const double row_step = (sc.elevation_max_deg - sc.elevation_min_deg) / sc.rows * kDeg;
  const Vec3 origin = Vec3::Zero();
  const int sub = std::max(1, opt.subbeams);
  parallel_rows(sc.columns, threads, [&](int c) {
    // Columns are lines of the frame scan: pan clockwise = azimuth decreasing.
    const double pan = sc.azimuth_start_deg * kDeg + (c + 0.5) * col_step;
    for (int r = 0; r < sc.rows; ++r) {
      const double el = sc.elevation_max_deg * kDeg - (r + 0.5) * row_step;
      const double az = -pan;
      scan.azimuth_rad(r, c) = static_cast<float>(std::remainder(az, 2 * std::numbers::pi));
      scan.elevation_rad(r, c) = static_cast<float>(el);
      const Vec3 d = beam(az, el);
      const auto hit = scene.intersect(origin, d);
      if (!hit || hit->t > opt.max_range_m) continue;
      const uint32_t cell = static_cast<uint32_t>(c) * 65536u + static_cast<uint32_t>(r);
      const Vec3 rgb = scene.albedo(*hit);
      const float ir = scene.ir_albedo(*hit, rgb);
      const float cosi = std::abs(hit->n.dot(d));
      // Lost returns: glass, grazing incidence, too little signal, random.
      if (opt.noise) {
        if (is_glass(scene, *hit) && uniform01(seed, cell, 1) < 0.85) continue;
        if (cosi < 0.08f && uniform01(seed, cell, 2) < 0.8) continue;
        if (uniform01(seed, cell, 3) < opt.dropout) continue;
      }
      const double signal = ir * cosi / std::max(1.0, double(hit->t) * hit->t) * 100;
      if (signal < 0.02) continue;
      // Amplitude over the beam's footprint: sub-beams that miss or hit a
      // darker neighbour mix into the cell (mixed pixels at edges).
      double amp = 0;
      for (int i = 0; i < sub; ++i)
        for (int j = 0; j < sub; ++j) {
          const double daz = ((i + 0.5) / sub - 0.5) * col_step,
                       del = ((j + 0.5) / sub - 0.5) * row_step;
          const Vec3 ds = beam(az - daz, el + del);
          const auto h = sub == 1 ? hit : scene.intersect(origin, ds);
          if (!h || h->t > opt.max_range_m) continue;
          const float ir_s = scene.ir_albedo(*h, scene.albedo(*h));
          const double cs = std::abs(h->n.dot(ds));
          amp += ir_s *
                 std::pow(std::max(cs, 1e-3), double(scene.materials[h->material].ir_incidence)) /
                 (1 + 0.025 * h->t);
        }
      amp /= sub * sub;
      if (opt.row_gain_sigma > 0)  // the same gain for a row's every cell: one laser's response
        amp *=
            std::exp(opt.row_gain_sigma * gauss(seed, 0xFFFF0000u + static_cast<uint32_t>(r), 7));
      double range = hit->t;
      if (opt.noise) {
        range += opt.range_noise_m * gauss(seed, cell, 4);
        amp = amp * std::exp(opt.speckle * gauss(seed, cell, 5)) + 0.006 * gauss(seed, cell, 6);
      }
      if (range <= 0.05) continue;
      const Vec3 p = d * static_cast<float>(range);
      scan.valid(r, c) = 1;
      scan.xyz_m(r, c) = cv::Vec3f(p.x(), p.y(), p.z());
      scan.range_m(r, c) = static_cast<float>(range);
      scan.reflectance(r, c) = static_cast<float>(std::clamp(amp, 0.0, 1.0));
      // Beam angles as the instrument reports them (of the noisy point).
      scan.azimuth_rad(r, c) = std::atan2(p.y(), p.x());
      scan.elevation_rad(r, c) = std::atan2(p.z(), std::hypot(p.x(), p.y()));
      if (truth) {
        const Vec3 L = scene.radiance(*hit, d);
        truth->colour(r, c) = cv::Vec3b(tone(L.z()), tone(L.y()), tone(L.x()));
      }
    }
  });
  return scan;
}

cv::Mat render_photo(const Scene& scene, const OpenCvCamera& cam, const PhotoEffects& fx,
                     int threads) {
  const int W = cam.width, H = cam.height;
  cv::Mat_<cv::Vec3f> lin(H, W);
  const Eigen::Matrix3f laser_from_cam = cam.R.transpose().cast<float>();
  const Vec3 centre = cam.centre_laser().cast<float>();
  parallel_rows(H, threads, [&](int v) {
    for (int u = 0; u < W; ++u) {
      const Eigen::Vector2d xn = cam.undistort_pixel(Eigen::Vector2d(u, v));
      const Vec3 d = (laser_from_cam * Vec3(float(xn.x()), float(xn.y()), 1.f)).normalized();
      const auto hit = scene.intersect(centre, d);
      const Vec3 L = hit ? scene.radiance(*hit, d) : scene.sky(d);
      lin(v, u) = cv::Vec3f(L.z(), L.y(), L.x());  // BGR
    }
  });
  // Exposure, white balance and vignetting act on linear light.
  const double cx = cam.K(0, 2), cy = cam.K(1, 2);
  const double rmax2 = std::pow(std::hypot(std::max(cx, W - cx), std::max(cy, H - cy)), 2);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const double r2 = ((u - cx) * (u - cx) + (v - cy) * (v - cy)) / rmax2;
      const double k = fx.gain * (1 - fx.vignetting * r2);
      cv::Vec3f& p = lin(v, u);
      p[0] *= float(k * fx.white_balance[2]);
      p[1] *= float(k * fx.white_balance[1]);
      p[2] *= float(k * fx.white_balance[0]);
    }
  if (fx.blur_sigma_px > 0) cv::GaussianBlur(lin, lin, cv::Size(0, 0), fx.blur_sigma_px);
  cv::Mat out(H, W, CV_8UC3);
  std::mt19937 gen(fx.seed);
  std::normal_distribution<float> n01(0.f, 1.f);
  const bool noisy = fx.read_noise > 0 || fx.shot_noise > 0;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u)
      for (int ch = 0; ch < 3; ++ch) {
        float val = 255.f * std::pow(std::clamp(lin(v, u)[ch], 0.f, 1.f), 1.f / 2.2f);
        if (noisy)
          val += n01(gen) * float(std::sqrt(fx.read_noise * fx.read_noise + fx.shot_noise * val));
        out.at<cv::Vec3b>(v, u)[ch] = cv::saturate_cast<uint8_t>(val);
      }
  if (fx.jpeg_quality > 0) {
    std::vector<uint8_t> buf;
    cv::imencode(".jpg", out, buf, {cv::IMWRITE_JPEG_QUALITY, fx.jpeg_quality});
    out = cv::imdecode(buf, cv::IMREAD_COLOR);
  }
  return out;
}

RigTruth draw_rig_truth(const RigConfig& rig, std::mt19937& gen) {
  std::normal_distribution<double> n01(0, 1);
  auto U = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(gen); };
  auto clampN = [&](double sigma, double lim) { return std::clamp(sigma * n01(gen), -lim, lim); };
  // As much as a real rig differs from its description.
  RigTruth t;
  CameraMount& mount = t.mount;
  mount = rig.mount;
  mount.offset_m += Eigen::Vector3d(clampN(0.015, 0.03), clampN(0.015, 0.03), clampN(0.015, 0.03));
  mount.yaw_deg += clampN(1.2, 2.5);
  mount.pitch_deg += clampN(1.2, 2.5);
  mount.roll_deg += clampN(1.0, 2.0);
  const double f = rig.camera.focal_px * (1 + clampN(0.03, 0.06));
  const double aspect = 1 + clampN(0.002, 0.004);
  const double cx = (rig.camera.width - 1) / 2.0 + clampN(10, 25);
  const double cy = (rig.camera.height - 1) / 2.0 + clampN(10, 25);
  const std::array<double, 5> dist{U(-0.15, -0.03), U(-0.02, 0.06), clampN(2e-4, 5e-4),
                                   clampN(2e-4, 5e-4), 0.0};
  t.lens.width = rig.camera.width;
  t.lens.height = rig.camera.height;
  t.lens.K << f * aspect, 0, cx, 0, f, cy, 0, 0, 1;
  t.lens.dist = dist;
  return t;
}

Station simulate_station(const StationOptions& opt) {
  Station st;
  const Scene scene = make_world(opt.scene, opt.seed);
  std::mt19937 gen(opt.seed * 7919u + 17u);
  std::normal_distribution<double> n01(0, 1);
  auto U = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(gen); };
  auto clampN = [&](double sigma, double lim) { return std::clamp(sigma * n01(gen), -lim, lim); };

  // The nominal rig, as a field engineer would describe it.
  RigConfig& rig = st.nominal;
  rig.scanner = opt.scanner;
  rig.camera.width = opt.mount == MountKind::kPortrait ? 1024 : 1536;
  rig.camera.height = opt.mount == MountKind::kPortrait ? 1536 : 1024;
  rig.camera.focal_px = 1400;
  rig.mount.offset_m = {0.04, 0.0, 0.26};
  if (opt.multibeam_camera) {
    rig.camera.width = opt.mount == MountKind::kPortrait ? 1200 : 1920;
    rig.camera.height = opt.mount == MountKind::kPortrait ? 1920 : 1200;
    rig.camera.focal_px = 2100;
    rig.mount.offset_m = {0.6, 0.0, -0.35};
  }
  rig.mount.roll_deg = opt.mount == MountKind::kSideways ? 90 : 0;
  rig.plan.pan_deg = spread_pan_positions(opt.scanner, opt.photos);

  // The truth: the mount and lens differ from the description.
  const RigTruth truth_rig = draw_rig_truth(rig, gen);
  const CameraMount& mount = truth_rig.mount;

  LaserTruth truth;
  st.scan = simulate_scan(scene, opt.scanner, opt.laser, opt.seed, &truth, opt.threads);
  st.truth_texture = truth.colour;

  const double line_rate_hz = 20;  // frame scan: one line per column
  for (int k = 0; k < opt.photos; ++k) {
    Shot shot;
    shot.pan_deg = rig.plan.pan_deg[k] + clampN(0.03, 0.1);
    shot.time_s = (shot.pan_deg - opt.scanner.azimuth_start_deg) / opt.scanner.azimuth_span_deg *
                  opt.scanner.columns / line_rate_hz;
    OpenCvCamera& cam = shot.truth;
    cam = truth_rig.lens;
    const Eigen::Isometry3d pose = camera_from_laser(shot.pan_deg, mount);
    cam.R = pose.linear();
    cam.t = pose.translation();
    PhotoEffects fx;
    fx.gain = std::exp(clampN(0.18, 0.4));
    fx.white_balance = {1 + clampN(0.03, 0.08), 1, 1 + clampN(0.03, 0.08)};
    fx.vignetting = U(0.15, 0.35);
    fx.seed = opt.seed * 1000u + static_cast<uint32_t>(k);
    const bool wanted =
        opt.only_photos.empty() ||
        std::find(opt.only_photos.begin(), opt.only_photos.end(), k) != opt.only_photos.end();
    if (opt.render_photos && wanted) shot.image = render_photo(scene, cam, fx, opt.threads);
    st.shots.push_back(std::move(shot));
  }
  return st;
}

double median_error_px(const Scan& scan, const OpenCvCamera& truth, const OpenCvCamera& est,
                       int step) {
  std::vector<double> e = reprojection_errors(scan, truth, est, step);
  if (e.empty()) return 1e9;
  std::nth_element(e.begin(), e.begin() + long(e.size() / 2), e.end());
  return e[e.size() / 2];
}

Result<void> write_station(const Station& st, const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  for (const char* sub : {"photos", "truth", "preview"}) {
    fs::create_directories(fs::path(dir) / sub, ec);
    if (ec) return fail(ErrorCode::kIo, dir + "/" + sub + ": cannot create: " + ec.message());
  }
  if (auto r = write_ptx((fs::path(dir) / "scan.ptx").string(), {st.scan}); !r) return r;
  {
    std::ofstream f(fs::path(dir) / "rig.toml");
    f << format_rig_config(st.nominal);
    if (!f) return fail(ErrorCode::kIo, dir + "/rig.toml: write failed");
  }
  auto png = [&](const fs::path& p, const cv::Mat& img) -> Result<void> {
    if (!cv::imwrite(p.string(), img, {cv::IMWRITE_PNG_COMPRESSION, 3}))
      return fail(ErrorCode::kIo, p.string() + ": cannot write image");
    return {};
  };
  if (auto r = png(fs::path(dir) / "truth" / "texture.png", st.truth_texture); !r) return r;
  if (auto r = png(fs::path(dir) / "preview" / "reflectance.png", st.scan.reflectance_image()); !r)
    return r;
  for (size_t k = 0; k < st.shots.size(); ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "%02zu", k);
    const Shot& s = st.shots[k];
    if (s.image.empty()) continue;  // not rendered (only_photos)
    if (auto r = png(fs::path(dir) / "photos" / (std::string(name) + ".png"), s.image); !r)
      return r;
    std::ofstream meta(fs::path(dir) / "photos" / (std::string(name) + ".json"));
    meta << nlohmann::json{{"pan_deg", s.pan_deg}, {"time_s", s.time_s}}.dump() << "\n";
    if (!meta) return fail(ErrorCode::kIo, dir + "/photos/" + name + ".json: write failed");
    if (auto r = write_truth_json(
            (fs::path(dir) / "truth" / (std::string(name) + ".json")).string(), s.truth);
        !r)
      return r;
  }
  return {};
}

cv::Rect footprint_in_grid(const Scan& scan, const OpenCvCamera& truth, int step) {
  std::vector<cv::Point> seen;
  for_each_cell_seen(scan, truth, step,
                     [&](int r, int c, const auto&, const auto&) { seen.emplace_back(c, r); });
  return seen.empty() ? cv::Rect() : cv::boundingRect(seen);
}

}  // namespace scanrig::sim
