// camera.yml (OpenCV FileStorage) and ground-truth JSON, as fixed in
// docs/architecture.md.
#pragma once

#include <optional>
#include <string>

#include "core/camera.hpp"
#include "core/error.hpp"

namespace scanrig {

struct CameraFile {
  OpenCvCamera camera;
  bool success = true;
  std::optional<TsaiCamera> tsai;  // written alongside when known
  bool has_pose = true;            // false for an intrinsics-only file
};

Result<void> write_camera_yml(const std::string& path, const CameraFile& file);
// Reads a camera.yml; with `intrinsics_only` the pose keys may be absent.
Result<CameraFile> read_camera_yml(const std::string& path, bool intrinsics_only = false);

// Ground truth: {"image_width","image_height","K","dist","R","t"}.
std::string format_truth_json(const OpenCvCamera& camera);
Result<void> write_truth_json(const std::string& path, const OpenCvCamera& camera);
Result<OpenCvCamera> parse_truth_json(const std::string& text, const std::string& name);
Result<OpenCvCamera> read_truth_json(const std::string& path);

}  // namespace scanrig
