// The colour texture map of a scan (paper section 4): every registered photo
// re-projected into the laser grid through a Z-buffer of the scan's surface,
// then blended. Beyond the paper: per-photo exposure and white-balance gains
// and the lens's vignetting estimated from the overlaps, and multi-band
// blending. See docs/texture.md.
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/camera.hpp"
#include "core/error.hpp"
#include "core/mesh.hpp"
#include "core/scan.hpp"

namespace scanrig {

enum class BlendMode {
  kAverage,      // equal weights (paper Table 1b)
  kRectangular,  // distance to the photo's rectangular frame, in photo pixels (Table 1b)
  kWeighted,     // paper eq. 5: distance to the border of the photo's area in the texture
  kMultiband,    // ours: Laplacian-pyramid blend of the eq. 5 winner per cell
};
std::optional<BlendMode> parse_blend_mode(std::string_view name);
const char* blend_mode_name(BlendMode mode);

struct TextureOptions {
  BlendMode blend = BlendMode::kMultiband;
  int zoom = 1;  // texture cells per scan cell along each axis (paper 4.1, last paragraph)
  SurfaceOptions surface;  // what joins neighbouring cells (zoom interpolation, Z-buffer mesh)
  // A stricter test for where the scanner's view stops at an edge and a
  // shadow beam is drawn: a step of 0.2 m at 10 m (a ledge on a wall) joins
  // the surface above, but hides from a camera what is just beneath it.
  SurfaceOptions shadow{70, 0.05};
  double shadow_depth_m = 1.0;  // how far behind its edge an unscanned occluder may reach
  // How much the range must bend at a shadow edge: about 2.5 sigma of the
  // second difference of 25 mm range noise, plus a share of the range.
  double shadow_bend_rel = 0.005, shadow_bend_m = 0.12;
  // Missing returns enclosed on all four sides, within this many cells, by
  // returns that fit one plane are taken for that plane in the Z-buffer
  // (fill_occluder_gaps): a roof or an eave seen at grazing incidence, whose
  // returns the scanner mostly lost, still hides what lies behind it from a
  // camera beside the scanner. 0: off.
  int occluder_fill_cells = 3;
  // A cell is seen by the camera unless the Z-buffer holds a surface nearer
  // than the cell's own depth by more than this.
  double occlusion_tolerance_rel = 0.005;
  double occlusion_tolerance_m = 0.03;
  bool compensate_exposure = true;    // per-photo, per-channel gain from the overlaps
  bool compensate_vignetting = true;  // one radial fall-off shared by the photos
  bool prefilter = true;  // smooth each photo to the texture cell's footprint before sampling
  int bands = 5;          // multi-band levels
  int threads = 0;        // 0: one per hardware thread
};

// The grid the texture lives on: the scan's own, or "zoomed" by an integer
// factor with each extra 3D position interpolated from the neighbouring
// cells that lie on the same surface (never across a depth jump).
struct TextureGrid {
  int zoom = 1;
  cv::Mat_<cv::Vec3f> xyz;
  cv::Mat_<uint8_t> valid;
  cv::Mat_<float> reflectance;
  int rows() const { return xyz.rows; }
  int cols() const { return xyz.cols; }
};
TextureGrid make_texture_grid(const Scan& scan, int zoom, const SurfaceOptions& options);

// One photo re-projected into the grid, inside its bounding box.
struct PhotoLayer {
  std::string name;
  cv::Rect box;                // in the texture grid
  cv::Mat_<cv::Vec3f> colour;  // BGR, 0..255 scale, where `seen`
  cv::Mat_<uint8_t> seen;      // the camera sees the cell: inside the photo, not occluded
  cv::Mat_<uint8_t> inside;    // the cell's direction is inside the photo's frame
  cv::Mat_<uint8_t> area;      // inside the photo and not hidden (no-return cells included)
  cv::Mat_<float> radius;      // distance from the principal point / farthest corner's
  cv::Mat_<float> frame_px;    // distance to the photo's rectangular frame, pixels
  int cells_seen = 0, cells_occluded = 0;
};

// observed = true * gain[channel] * exp(a r^2 + b r^4), in the photo's 8-bit values.
struct Photometric {
  std::vector<cv::Vec3d> gain;  // per layer, BGR
  double a = 0, b = 0;
  int samples = 0;  // overlap cells the estimate used
};

struct PhotoReport {
  std::string name;
  bool used = false;
  std::string note;  // why it was left out, or a warning
  int cells_seen = 0, cells_occluded = 0;
  cv::Vec3d gain{1, 1, 1};
};

struct TextureTimes {
  double grid_s = 0, zbuffer_s = 0, reprojection_s = 0, compensation_s = 0, blending_s = 0;
};

struct TextureResult {
  cv::Mat_<cv::Vec3b> texture;  // grid size, BGR; uncovered returns show the reflectance in grey
  cv::Mat_<uint8_t> covered;    // 1 where a photo gave the colour
  cv::Mat_<uint8_t> coverage;   // how many photos see the cell
  cv::Mat_<uint8_t> dominant;   // index of the heaviest layer, 255 where none
  std::vector<PhotoLayer> layers;
  std::vector<PhotoReport> photos;
  Photometric photometric;
  TextureTimes times;
};

// Builds a texture photo by photo: each add_photo re-projects one photo (so
// the photos need not all be in memory at once); finish() compensates and
// blends. Registration failures are the caller's to leave out (see `skip`).
class TextureBuilder {
 public:
  TextureBuilder(const Scan& scan, const TextureOptions& options);
  // Errors: an empty photo or one whose size is not the camera's. A camera
  // that sees none of the scan is not an error: the report says so.
  Result<void> add_photo(const std::string& name, const cv::Mat& bgr, const OpenCvCamera& camera);
  // Records a photo left out before re-projection (e.g. failed registration).
  void skip(const std::string& name, const std::string& why);
  TextureResult finish();

  const TextureGrid& grid() const { return grid_; }
  const std::vector<PhotoLayer>& layers() const { return layers_; }
  const std::vector<PhotoReport>& reports() const { return reports_; }
  const TextureTimes& times() const { return times_; }
  const std::vector<std::array<int, 3>>& triangles() const { return triangles_; }

 private:
  const Scan& scan_;
  TextureOptions options_;
  Scan occluder_scan_;  // scan_ with enclosed gaps filled (fill_occluder_gaps): the Z-buffer's
  TextureGrid grid_;
  std::vector<std::array<int, 3>> triangles_;  // the surface: mesh, zoom
  std::vector<std::array<int, 3>> occluders_;  // with depth jumps: the Z-buffer
  std::vector<float> outline_;   // cells on a surface's outline: farthest neighbour's range
  std::vector<uint8_t> shadow_;  // edges under the stricter shadow test (shadow_edges)
  double beam_spacing_ = 0;      // radians between neighbouring beams
  std::vector<PhotoLayer> layers_;
  std::vector<PhotoReport> reports_;
  TextureTimes times_;
};

// The columns of `scan` a photo can take colour into, or hide cells of:
// those whose cells (directions 100 m away where there is no return) fall
// inside the camera's view, widened by `margin` columns on both sides and
// clamped to the grid. Empty when the camera sees none of the scan. A
// TextureBuilder over just these columns (Scan::columns) re-projects the
// photo as one over the whole scan does, for a fraction of the per-scan
// cost (the daemon's preview).
cv::Range columns_in_view(const Scan& scan, const OpenCvCamera& camera, int margin);

// Compensation and blending of re-projected layers (what finish() does),
// for callers that blend one set of layers in several ways.
TextureResult compose_texture(const TextureGrid& grid, std::vector<PhotoLayer> layers,
                              std::vector<PhotoReport> reports, const TextureOptions& options,
                              TextureTimes times = {});

// Cells on the outline of a surface (a neighbour is missing or across a
// depth jump): the largest range among the cell and its neighbours across a
// jump; 0 inside a surface.
std::vector<float> surface_outline(const Scan& scan, const SurfaceOptions& options);

struct ZbufferOptions {
  int scale = 1;    // photo pixels per buffer pixel
  int grow_px = 0;  // outline discs' radius, buffer pixels
  // Shadow beams are sampled at least this often in depth (the visibility
  // tolerance: relative to the range, plus metres).
  float depth_step_rel = 0.005f, depth_step_m = 0.03f;
  float shadow_depth_m = 1.0f;  // how far an unscanned occluder may reach behind its edge
  int beam_px = 1;              // shadow beams' radius, buffer pixels
};

// The Z-buffer of the scan seen by `camera`: per pixel of the photo reduced
// by `scale`, the smallest camera depth (metres) of the triangles covering
// it, +inf where none. Returns are splatted too, and `outline` cells as
// discs of `grow_px` pixels (triangles end at the outermost returns, short
// of an object's true outline). At each edge of a `shadow` cell (see
// shadow_edges) the surface is drawn on for half a cell, and from there a
// beam towards the far neighbour's range, at most `shadow_depth_m` deep:
// the shadow the scanner could not see into.
cv::Mat_<float> surface_zbuffer(const Scan& scan, const std::vector<std::array<int, 3>>& triangles,
                                const std::vector<float>& outline,
                                const std::vector<uint8_t>& shadow, const OpenCvCamera& camera,
                                const ZbufferOptions& options);

// Per cell, a bit for each of its 8 neighbours (row-major from the top left)
// that is farther away across a depth jump under `options`, where the range
// also bends there: the step exceeds the step from the neighbour on the
// other side by more than `bend_rel` x range + `bend_m` (a plane seen
// obliquely has steady steps; an occluding edge does not).
std::vector<uint8_t> shadow_edges(const Scan& scan, const SurfaceOptions& options, double bend_rel,
                                  double bend_m);

// The scan as the Z-buffer sees it, with the gaps of missing returns that
// an occluder's lost returns may have left filled:
// - each missing return whose (2 radius + 1) square window holds, in each
//   of its four quadrants, returns of the nearest surface there (ranges
//   within what a surface at 85 degrees' incidence spans over the window)
//   that fit one plane (rms within 5 cm + 0.3 % of the range) gets that
//   plane's point on its beam;
// - then runs of up to `radius` missing returns along a row or a column
//   between two returns get the nearer one's range.
// Returns are kept as they are; only xyz_m, range_m and valid are copies.
Scan fill_occluder_gaps(const Scan& scan, int radius);

Photometric estimate_photometric(const std::vector<PhotoLayer>& layers, bool exposure,
                                 bool vignetting);

// Blends layers into a grid-sized image; `weight_sum` (optional) gets the
// total weight per cell and `dominant` the heaviest layer's index.
cv::Mat_<cv::Vec3f> blend_layers(const std::vector<PhotoLayer>& layers, cv::Size grid,
                                 BlendMode mode, int bands, cv::Mat_<float>* weight_sum,
                                 cv::Mat_<uint8_t>* dominant);

// Covered cells near a place where one photo's frame ends inside another
// photo's coverage: where seams would show (within `radius` cells). Edges
// of occlusion holes are not counted: they are depth edges, not seams.
cv::Mat_<uint8_t> seam_band(const TextureResult& result, int radius);

// Pictures: the texture with each photo's area outlined and named (the
// paper's Fig. 8b), and a map of how many photos cover each cell.
cv::Mat draw_photo_borders(const TextureResult& result);
cv::Mat draw_coverage(const TextureResult& result);

}  // namespace scanrig
