// A triangle mesh from the structured scan grid, and its export: OBJ + MTL
// with a texture image, binary PLY with vertex colours, glTF 2.0 binary.
//
// Neighbouring cells are joined only when they lie on one surface: no
// triangle crosses a missing return or a depth jump (docs/texture.md).
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "core/error.hpp"
#include "core/scan.hpp"

namespace scanrig {

struct SurfaceOptions {
  // Two neighbouring returns belong to one surface when their ranges differ
  // by no more than a surface seen this obliquely would make them differ
  // (the beam spacing times tan of the angle), plus the range noise.
  double max_incidence_deg = 80;
  double noise_margin_m = 0.08;
};

// Decides whether neighbouring cells are joined, for one scan's beam spacing.
class SurfaceTest {
 public:
  SurfaceTest(const Scan& scan, const SurfaceOptions& options);
  bool joined(float range_a, float range_b) const {
    const float lo = std::min(range_a, range_b), hi = std::max(range_a, range_b);
    return lo > 0 && hi - lo <= relative_ * lo + absolute_;
  }
  double relative() const { return relative_; }

 private:
  float relative_ = 0, absolute_ = 0;
};

// Median angular step between neighbouring columns and rows, radians.
double beam_spacing_rad(const Scan& scan);

// Triangles over the grid, as cell indices (row * cols + col), wound
// counter-clockwise seen from the scanner. Each 2x2 block of cells gives up
// to two triangles, split along its shorter diagonal.
std::vector<std::array<int, 3>> triangulate_grid(const Scan& scan, const SurfaceOptions& options);

struct MeshStats {
  int vertices = 0, triangles = 0;
  size_t bytes = 0;
};

// Texture coordinates: cell (r, c) of a rows x cols grid sits at
// ((c + 0.5) / cols, (r + 0.5) / rows) of the texture image measured from its
// top-left corner, whatever the image's resolution (a zoomed texture covers
// the same extent).
//
// OBJ + MTL: `path` ends in .obj; the .mtl is written beside it and refers to
// `texture_file` (a name relative to the OBJ's folder).
Result<MeshStats> write_obj(const std::string& path, const Scan& scan,
                            const std::vector<std::array<int, 3>>& triangles,
                            const std::string& texture_file);
// Binary little-endian PLY with per-vertex colours (`colours`: BGR per cell).
Result<MeshStats> write_ply(const std::string& path, const Scan& scan,
                            const std::vector<std::array<int, 3>>& triangles,
                            const cv::Mat_<cv::Vec3b>& colours);
// glTF 2.0 binary with the texture embedded as PNG (`texture_bgr`) and an
// unlit material (the colours are measured, not to be shaded again). glTF is
// y-up: a laser point (x, y, z) is stored as (x, z, -y).
Result<MeshStats> write_glb(const std::string& path, const Scan& scan,
                            const std::vector<std::array<int, 3>>& triangles,
                            const cv::Mat& texture_bgr);

}  // namespace scanrig
