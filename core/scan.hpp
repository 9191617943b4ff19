// The structured scan: a rows x columns grid of laser measurements, stored as
// an upright panorama seen from the scanner (row 0 is the top, columns run
// clockwise seen from above), with each cell's 3D point in the laser frame.
#pragma once

#include <opencv2/core.hpp>
#include <optional>
#include <string>

namespace scanrig {

struct Scan {
  int rows = 0;
  int cols = 0;
  // The laser frame is the scan's own (the PTX points as written, before the
  // header's transform): cameras are calibrated in it.
  cv::Mat_<cv::Vec3f> xyz_m;               // laser frame, metres; (0,0,0) where no return
  cv::Mat_<float> range_m;                 // distance from the scanner origin; 0 where no return
  cv::Mat_<float> reflectance;             // 0..1
  cv::Mat_<uint8_t> valid;                 // 1 where the laser returned
  cv::Mat_<float> azimuth_rad;             // atan2(y, x) of the cell's beam, counter-clockwise
  cv::Mat_<float> elevation_rad;           // angle above the horizontal plane
  std::optional<cv::Mat_<cv::Vec3b>> rgb;  // RGB per cell, if the file carried it

  // PTX header: scanner pose in the registered frame; kept for round trips.
  cv::Vec3d scanner_position{0, 0, 0};
  cv::Matx33d scanner_axes = cv::Matx33d::eye();
  cv::Matx44d transform =
      cv::Matx44d::eye();  // to the project frame, p' = p * M (kept, not applied)

  static Scan allocate(int rows, int cols);
  int valid_count() const;
  // Reflectance as an 8-bit image (0 where no return): the paper's reflectance image.
  cv::Mat reflectance_image() const;
  // Fill azimuth/elevation of no-return cells from the grid's structure
  // (column median azimuth, row median elevation, interpolated over gaps).
  void fill_beam_angles();
  // Columns [first, first + count) as a scan of their own (copies; the
  // header is kept).
  Scan columns(int first, int count) const;
  // The grid `factor` times finer each way (cell centres kept: fine cell i
  // lies at coarse (i + 0.5) / factor - 0.5). Within a surface (the four
  // cells around a fine one returned, their ranges within 5 %) points,
  // reflectance and beam angles are interpolated bilinearly; across a depth
  // jump or beside no return the nearest cell is copied, so no point is
  // made between two surfaces.
  Scan upsampled(int factor) const;
};

}  // namespace scanrig
