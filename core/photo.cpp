#include "core/photo.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

namespace scanrig {

Result<void> parse_photo_meta(const std::string& text, const std::string& name, Photo& photo) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    return fail(ErrorCode::kInvalidInput, name + ": not JSON: " + e.what());
  }
  if (!j.is_object()) return fail(ErrorCode::kInvalidInput, name + ": expected a JSON object");
  for (const char* key : {"pan_deg", "time_s"}) {
    if (!j.contains(key)) continue;
    if (!j[key].is_number() || !std::isfinite(j[key].get<double>()))
      return fail(ErrorCode::kInvalidInput, name + ": '" + key + "' must be a finite number");
  }
  if (j.contains("pan_deg")) photo.pan_deg = j["pan_deg"].get<double>();
  if (j.contains("time_s")) photo.time_s = j["time_s"].get<double>();
  return {};
}

Result<Photo> read_photo(const std::string& image_path) {
  if (!std::filesystem::is_regular_file(image_path))
    return fail(ErrorCode::kIo, image_path + ": no such file");
  Photo p;
  p.bgr = cv::imread(image_path, cv::IMREAD_COLOR);
  if (p.bgr.empty())
    return fail(ErrorCode::kInvalidInput, image_path + ": not an image OpenCV can read");
  if (p.bgr.cols < kMinPhotoSide || p.bgr.rows < kMinPhotoSide)
    return fail(ErrorCode::kInvalidInput, image_path + ": " + std::to_string(p.bgr.cols) + " x " +
                                              std::to_string(p.bgr.rows) +
                                              " pixels; a photo needs " +
                                              std::to_string(kMinPhotoSide) + " a side at least");
  const std::filesystem::path meta = std::filesystem::path(image_path).replace_extension(".json");
  if (std::filesystem::is_regular_file(meta)) {
    std::ifstream f(meta);
    std::stringstream ss;
    ss << f.rdbuf();
    if (auto r = parse_photo_meta(ss.str(), meta.string(), p); !r)
      return std::unexpected(r.error());
  }
  return p;
}

}  // namespace scanrig
