#include "core/camera_io.hpp"

#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>
#include <sstream>

namespace scanrig {

namespace {

cv::Mat to_cv(const Eigen::MatrixXd& m) {
  cv::Mat out;
  cv::eigen2cv(m, out);
  return out;
}

Result<cv::Mat> read_matrix(const cv::FileStorage& fs, const std::string& path, const char* key,
                            int rows, int cols) {
  const cv::FileNode node = fs[key];
  if (node.empty()) return fail(ErrorCode::kInvalidInput, path + ": missing key '" + key + "'");
  cv::Mat m;
  try {
    node >> m;
  } catch (const cv::Exception&) {
    return fail(ErrorCode::kInvalidInput, path + ": key '" + key + "' is not a matrix");
  }
  if (m.empty() || m.total() != size_t(rows) * cols)
    return fail(ErrorCode::kInvalidInput, path + ": key '" + key + "' must be a " +
                                              std::to_string(rows) + "x" + std::to_string(cols) +
                                              " matrix");
  m.convertTo(m, CV_64F);
  m = m.reshape(1, rows);
  for (double v : cv::Mat_<double>(m))
    if (!std::isfinite(v))
      return fail(ErrorCode::kInvalidInput, path + ": key '" + key + "' holds a non-finite value");
  return m;
}

}  // namespace

Result<void> write_camera_yml(const std::string& path, const CameraFile& file) {
  try {
    cv::FileStorage fs(path, cv::FileStorage::WRITE);
    if (!fs.isOpened()) return fail(ErrorCode::kIo, path + ": cannot open for writing");
    const OpenCvCamera& c = file.camera;
    fs << "image_width" << c.width << "image_height" << c.height;
    fs << "camera_matrix" << to_cv(c.K);
    fs << "distortion_coefficients" << cv::Mat(cv::Matx<double, 1, 5>(c.dist.data()));
    if (file.has_pose) {
      fs << "rotation" << to_cv(c.R);
      fs << "translation" << to_cv(c.t);
      fs << "success" << (file.success ? 1 : 0);
    }
    if (file.tsai) {
      const TsaiCamera& t = *file.tsai;
      fs << "tsai"
         << "{";
      fs << "f" << t.f << "kappa1" << t.kappa1 << "cx" << t.cx << "cy" << t.cy << "sx" << t.sx;
      fs << "R" << to_cv(t.R) << "T" << to_cv(t.T);
      fs << "}";
    }
  } catch (const cv::Exception& e) {
    return fail(ErrorCode::kIo, path + ": " + e.what());
  }
  return {};
}

Result<CameraFile> read_camera_yml(const std::string& path, bool intrinsics_only) {
  CameraFile out;
  try {
    cv::FileStorage fs(path, cv::FileStorage::READ);
    if (!fs.isOpened())
      return fail(ErrorCode::kIo, path + ": cannot open or parse as OpenCV FileStorage");
    for (const char* key : {"image_width", "image_height"}) {
      const cv::FileNode n = fs[key];
      if (n.empty() || !n.isInt())
        return fail(ErrorCode::kInvalidInput, path + ": key '" + key + "' must be a whole number");
    }
    out.camera.width = static_cast<int>(fs["image_width"]);
    out.camera.height = static_cast<int>(fs["image_height"]);
    if (out.camera.width <= 0 || out.camera.height <= 0 || out.camera.width > 100000 ||
        out.camera.height > 100000)
      return fail(ErrorCode::kInvalidInput, path + ": image size is not plausible");
    auto K = read_matrix(fs, path, "camera_matrix", 3, 3);
    if (!K) return std::unexpected(K.error());
    cv::cv2eigen(*K, out.camera.K);
    if (out.camera.K(0, 0) <= 0 || out.camera.K(1, 1) <= 0)
      return fail(ErrorCode::kInvalidInput,
                  path + ": camera_matrix has a non-positive focal length");
    if (!fs["distortion_coefficients"].empty()) {
      cv::Mat d;
      fs["distortion_coefficients"] >> d;
      d.convertTo(d, CV_64F);
      if (d.total() < 4 || d.total() > 14)
        return fail(ErrorCode::kInvalidInput,
                    path + ": distortion_coefficients must hold 4 or 5 values (k1 k2 p1 p2 [k3])");
      if (d.total() > 5) {
        for (size_t i = 5; i < d.total(); ++i)
          if (d.at<double>(int(i)) != 0)
            return fail(ErrorCode::kInvalidInput,
                        path + ": rational/thin-prism distortion terms are not supported");
      }
      for (size_t i = 0; i < std::min<size_t>(5, d.total()); ++i)
        out.camera.dist[i] = d.at<double>(int(i));
    }
    if (!intrinsics_only) {
      auto R = read_matrix(fs, path, "rotation", 3, 3);
      if (!R) return std::unexpected(R.error());
      auto t = read_matrix(fs, path, "translation", 3, 1);
      if (!t) return std::unexpected(t.error());
      cv::cv2eigen(*R, out.camera.R);
      cv::cv2eigen(*t, out.camera.t);
      const double orth =
          (out.camera.R * out.camera.R.transpose() - Eigen::Matrix3d::Identity()).norm();
      if (orth > 1e-3 || out.camera.R.determinant() < 0)
        return fail(ErrorCode::kInvalidInput, path + ": 'rotation' is not a rotation matrix");
      const cv::FileNode s = fs["success"];
      out.success = s.empty() ? true : static_cast<int>(s) != 0;
    } else {
      out.has_pose = !fs["rotation"].empty();
    }
  } catch (const cv::Exception& e) {
    return fail(ErrorCode::kInvalidInput, path + ": " + e.what());
  }
  return out;
}

std::string format_truth_json(const OpenCvCamera& c) {
  nlohmann::ordered_json j;
  j["image_width"] = c.width;
  j["image_height"] = c.height;
  auto mat = [](const Eigen::Matrix3d& m) {
    nlohmann::json a = nlohmann::json::array();
    for (int r = 0; r < 3; ++r) a.push_back({m(r, 0), m(r, 1), m(r, 2)});
    return a;
  };
  j["K"] = mat(c.K);
  j["dist"] = c.dist;
  j["R"] = mat(c.R);
  j["t"] = {c.t.x(), c.t.y(), c.t.z()};
  return j.dump(1) + "\n";
}

Result<void> write_truth_json(const std::string& path, const OpenCvCamera& camera) {
  std::ofstream f(path, std::ios::trunc);
  if (!f) return fail(ErrorCode::kIo, path + ": cannot open for writing");
  f << format_truth_json(camera);
  if (!f) return fail(ErrorCode::kIo, path + ": write failed");
  return {};
}

Result<OpenCvCamera> parse_truth_json(const std::string& text, const std::string& name) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    return fail(ErrorCode::kInvalidInput, name + ": not JSON: " + e.what());
  }
  OpenCvCamera c;
  try {
    c.width = j.at("image_width").get<int>();
    c.height = j.at("image_height").get<int>();
    auto mat = [&](const char* key, Eigen::Matrix3d& m) {
      const auto& a = j.at(key);
      if (!a.is_array() || a.size() != 3)
        throw std::runtime_error(std::string(key) + " must be 3x3");
      for (int r = 0; r < 3; ++r) {
        if (!a[r].is_array() || a[r].size() != 3)
          throw std::runtime_error(std::string(key) + " must be 3x3");
        for (int k = 0; k < 3; ++k) m(r, k) = a[r][k].get<double>();
      }
    };
    mat("K", c.K);
    mat("R", c.R);
    const auto& t = j.at("t");
    if (!t.is_array() || t.size() != 3) throw std::runtime_error("t must hold 3 numbers");
    for (int k = 0; k < 3; ++k) c.t(k) = t[k].get<double>();
    if (j.contains("dist")) {
      const auto& d = j["dist"];
      if (!d.is_array() || d.size() < 4 || d.size() > 5)
        throw std::runtime_error("dist must hold 4 or 5 numbers");
      for (size_t k = 0; k < d.size(); ++k) c.dist[k] = d[k].get<double>();
    }
  } catch (const std::exception& e) {
    return fail(ErrorCode::kInvalidInput, name + ": " + e.what());
  }
  return c;
}

Result<OpenCvCamera> read_truth_json(const std::string& path) {
  std::ifstream f(path);
  if (!f) return fail(ErrorCode::kIo, path + ": cannot open for reading");
  std::stringstream ss;
  ss << f.rdbuf();
  return parse_truth_json(ss.str(), path);
}

}  // namespace scanrig
