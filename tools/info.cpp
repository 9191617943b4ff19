#include "tools/info.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <numbers>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <vector>

#include "config/rig_config.hpp"
#include "core/camera_io.hpp"
#include "core/ptx.hpp"

namespace scanrig {

namespace {

constexpr double kRadToDeg = 180.0 / std::numbers::pi;

std::string lower_ext(const std::string& path) {
  std::string e = std::filesystem::path(path).extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return std::tolower(c); });
  return e;
}

double percentile(std::vector<float>& v, double q) {
  if (v.empty()) return 0;
  const size_t k = std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1)));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  return v[k];
}

void describe_camera(const OpenCvCamera& c, std::ostream& out) {
  out << "  image: " << c.width << " x " << c.height << "\n";
  out << "  fx, fy: " << c.K(0, 0) << ", " << c.K(1, 1) << " px   cx, cy: " << c.K(0, 2) << ", "
      << c.K(1, 2) << "\n";
  out << "  field of view: " << 2 * std::atan(c.width / (2 * c.K(0, 0))) * kRadToDeg << " x "
      << 2 * std::atan(c.height / (2 * c.K(1, 1))) * kRadToDeg << " deg\n";
  out << "  distortion k1 k2 p1 p2 k3: " << c.dist[0] << " " << c.dist[1] << " " << c.dist[2] << " "
      << c.dist[3] << " " << c.dist[4] << "\n";
  const Eigen::Vector3d C = c.centre_laser();
  const Eigen::Vector3d axis = c.R.row(2).transpose();  // optical axis in the laser frame
  out << "  centre in the laser frame: " << C.x() << " " << C.y() << " " << C.z() << " m\n";
  out << "  optical axis: azimuth " << std::atan2(axis.y(), axis.x()) * kRadToDeg
      << " deg, elevation " << std::asin(std::clamp(axis.z(), -1.0, 1.0)) * kRadToDeg << " deg\n";
}

int info_scan(const std::string& path, const InfoOptions& opt, std::ostream& out,
              std::ostream& err) {
  auto scans = read_ptx(path);
  if (!scans) {
    err << "scanrig info: " << scans.error().message << "\n";
    return 2;
  }
  out << path << ": PTX, " << scans->size() << " scan" << (scans->size() == 1 ? "" : "s") << "\n";
  for (size_t i = 0; i < scans->size(); ++i) {
    const Scan& s = (*scans)[i];
    std::vector<float> ranges, refl;
    float el_min = 1e9f, el_max = -1e9f;
    for (int r = 0; r < s.rows; ++r)
      for (int c = 0; c < s.cols; ++c) {
        if (!s.valid(r, c)) continue;
        ranges.push_back(s.range_m(r, c));
        refl.push_back(s.reflectance(r, c));
        el_min = std::min(el_min, s.elevation_rad(r, c));
        el_max = std::max(el_max, s.elevation_rad(r, c));
      }
    // Azimuth span from the first and last column (the panorama may wrap).
    const double az_first = s.azimuth_rad(s.rows / 2, 0),
                 az_last = s.azimuth_rad(s.rows / 2, s.cols - 1);
    double span = std::fmod(az_first - az_last + 4 * std::numbers::pi, 2 * std::numbers::pi);
    const int valid = s.valid_count();
    out << "scan " << i << ": " << s.rows << " rows x " << s.cols << " columns, " << valid
        << " returns (" << std::fixed << std::setprecision(1)
        << 100.0 * valid / (double(s.rows) * s.cols) << "%)" << (s.rgb ? ", with RGB" : "") << "\n";
    out << std::setprecision(2);
    out << "  elevation " << el_min * kRadToDeg << " .. " << el_max * kRadToDeg << " deg; azimuth "
        << az_first * kRadToDeg << " deg at the left, turning clockwise over "
        << span * kRadToDeg * s.cols / std::max(1, s.cols - 1) << " deg\n";
    if (!ranges.empty()) {
      out << "  range m: min " << percentile(ranges, 0) << ", median " << percentile(ranges, 0.5)
          << ", max " << percentile(ranges, 1) << "\n";
      out << "  reflectance: median " << percentile(refl, 0.5) << ", 5%.."
          << "95% " << percentile(refl, 0.05) << " .. " << percentile(refl, 0.95) << "\n";
    }
    out.unsetf(std::ios::fixed);
    out << std::setprecision(6);
    if (!opt.reflectance_png.empty() && i == 0) {
      if (!cv::imwrite(opt.reflectance_png, s.reflectance_image())) {
        err << "scanrig info: " << opt.reflectance_png << ": cannot write image\n";
        return 2;
      }
      out << "  reflectance image written to " << opt.reflectance_png << "\n";
    }
  }
  return 0;
}

int info_image(const std::string& path, std::ostream& out, std::ostream& err) {
  const cv::Mat img = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (img.empty()) {
    err << "scanrig info: " << path << ": not a readable image\n";
    return 2;
  }
  const cv::Scalar mean = cv::mean(img);
  out << path << ": image " << img.cols << " x " << img.rows << ", " << img.channels()
      << " channel(s), " << (img.depth() == CV_8U ? 8 : 16) << " bit\n";
  out << "  mean per channel (B G R): " << mean[0] << " " << mean[1] << " " << mean[2] << "\n";
  return 0;
}

}  // namespace

int print_info(const std::string& path, const InfoOptions& opt, std::ostream& out,
               std::ostream& err) {
  if (!std::filesystem::is_regular_file(path)) {
    err << "scanrig info: " << path << ": no such file\n";
    return 2;
  }
  const std::string ext = lower_ext(path);
  if (ext == ".ptx") return info_scan(path, opt, out, err);
  if (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".tif" || ext == ".tiff")
    return info_image(path, out, err);
  if (ext == ".yml" || ext == ".yaml") {
    auto cam = read_camera_yml(path, true);
    if (!cam) {
      err << "scanrig info: " << cam.error().message << "\n";
      return 2;
    }
    if (cam->has_pose) {
      auto full = read_camera_yml(path, false);
      if (!full) {
        err << "scanrig info: " << full.error().message << "\n";
        return 2;
      }
      cam = full;
    }
    out << path << ": camera" << (cam->has_pose ? "" : " intrinsics") << ", success "
        << (cam->success ? 1 : 0) << "\n";
    describe_camera(cam->camera, out);
    return 0;
  }
  if (ext == ".json") {
    std::ifstream f(path);
    std::stringstream ss;
    ss << f.rdbuf();
    const std::string text = ss.str();
    if (text.find("\"pan_deg\"") != std::string::npos && text.find("\"K\"") == std::string::npos) {
      out << path << ": photo metadata " << text;
      return 0;
    }
    auto cam = parse_truth_json(text, path);
    if (!cam) {
      err << "scanrig info: " << cam.error().message << "\n";
      return 2;
    }
    out << path << ": ground-truth camera\n";
    describe_camera(*cam, out);
    return 0;
  }
  if (ext == ".toml") {
    auto cfg = load_rig_config(path);
    if (!cfg) {
      err << "scanrig info: " << cfg.error().message << "\n";
      return 2;
    }
    out << path << ": rig configuration (valid)\n";
    out << "  scanner " << cfg->scanner.rows << " x " << cfg->scanner.columns << ", camera "
        << cfg->camera.width << " x " << cfg->camera.height << " f " << cfg->camera.focal_px
        << " px, " << cfg->plan.pan_deg.size() << " planned photos\n";
    return 0;
  }
  err << "scanrig info: " << path << ": unknown file type '" << ext
      << "' (expected .ptx, .png/.jpg, .yml, .json or .toml)\n";
  return 2;
}

}  // namespace scanrig
