// A colour photo and what the rig recorded when it was taken.
#pragma once

#include <opencv2/core.hpp>
#include <optional>
#include <string>

#include "core/error.hpp"

namespace scanrig {

// The smallest photo read_photo takes, in pixels a side.
inline constexpr int kMinPhotoSide = 16;

struct Photo {
  cv::Mat bgr;                    // 8-bit, 3 channels
  std::optional<double> pan_deg;  // head angle at the shot
  std::optional<double> time_s;   // scan time at the shot
};

// Reads PHOTO (PNG/JPEG/...) and, if it exists, its metadata file beside it
// (same name, .json: {"pan_deg": A, "time_s": T}).
Result<Photo> read_photo(const std::string& image_path);
Result<void> parse_photo_meta(const std::string& text, const std::string& name, Photo& photo);

}  // namespace scanrig
