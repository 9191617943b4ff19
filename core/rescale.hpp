// Rescaling (paper section 2.1): the planar transform that lays the
// reflectance image's edges over the photo's edges. Canny edges and a
// distance transform of the photo; the reflectance edges are moved by five
// parameters (translation x/y, scale x/y, rotation) until their mean distance
// to the nearest photo edge is smallest. Coarse to fine over a pyramid.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace scanrig {

// Reflectance pixel (col, row) -> photo pixel (u, v):
//   d = p - rect_centre
//   u = W/2 + tx + sx (cos a * d.x - sin a * d.y)
//   v = H/2 + ty + sy (sin a * d.x + cos a * d.y)
struct PlanarTransform {
  cv::Point2d rect_centre;  // reflectance pixels
  cv::Size photo_size;
  double tx = 0, ty = 0;  // photo pixels
  double sx = 1, sy = 1;  // photo pixels per reflectance pixel
  double angle_rad = 0;

  cv::Point2d to_photo(const cv::Point2d& refl) const;
  cv::Point2d to_reflectance(const cv::Point2d& photo) const;
  // The transform that maps `rect` (reflectance pixels) onto the whole photo,
  // turned by angle_rad.
  static PlanarTransform from_rect(const cv::Rect2d& rect, cv::Size photo_size,
                                   double angle_rad = 0);
  // The reflectance-image quadrilateral the photo covers.
  std::vector<cv::Point2d> photo_outline_in_reflectance() const;
};

struct RescaleOptions {
  // Canny thresholds from each image's gradient distribution (ours; the
  // paper does not give them): the strongest fraction of pixels seeds edges,
  // the low threshold is a ratio of the high one.
  double edge_fraction = 0.10;
  double canny_low_ratio = 0.5;
  double distance_cap_px = 25;  // truncated chamfer: far edges cost the same
  int pyramid_levels = 3;       // coarse to fine
  double margin = 0.25;         // reflectance edges taken from the rect grown by this fraction
  int max_iterations = 400;
  double min_inside_fraction = 0.5;  // of the rect's edges must land inside the photo
  double max_scale_change = 1.4;     // sx, sy within [1/x, x] of the initial transform's
  double max_aspect_change = 0.15;   // sx/sy within 15% of the initial ratio
};

struct RescaleResult {
  PlanarTransform transform;
  double mean_distance_before_px = 0;  // reflectance pixels, at full resolution
  double mean_distance_after_px = 0;
  std::vector<double> history;  // mean distance per accepted step (the paper's Fig. 3c)
  int reflectance_edges = 0;
  int photo_edges = 0;
  std::string message;
};

// Canny with thresholds from the image's own gradient statistics: the
// strongest `edge_fraction` of its gradients seed edges, and with a
// `noise_factor`, nothing weaker than that many times the median of its
// non-zero gradients (below).
cv::Mat auto_canny(const cv::Mat& grey8, double edge_fraction, double low_ratio,
                   double noise_factor = 0);
// The size cv::resize gives `size` scaled by `scale` (rounded as it rounds),
// and whether nothing is left of it: cv::resize throws on an empty size.
cv::Size resized_size(cv::Size size, double scale);
bool resizes_to_nothing(cv::Size size, double scale);
// auto_canny's high threshold for an image (its strongest `edge_fraction`
// of gradients, at least the floor), and Canny at a given high threshold:
// auto_canny(g, f, l, n) is canny_at(g, canny_high_threshold(g, f, n), l).
// The noise factor is for an image that may be mostly noise, such as a
// laser's reflectance over grass (speckle): there the strongest tenth of
// the gradients is noise too. The median of the non-zero gradient
// magnitudes (zero inside regions with no return) is the noise's where
// noise covers most of the image; for noise alone (a Rayleigh magnitude)
// the strongest tenth starts at 1.8 times it, and 3 times it is passed by
// about 0.2 % of the noise's pixels. Where edges and smooth surfaces fill
// the image the median is low and the factor changes nothing.
double canny_high_threshold(const cv::Mat& grey8, double edge_fraction, double noise_factor = 0);
cv::Mat canny_at(const cv::Mat& grey8, double high, double low_ratio);
// Canny at auto_canny's floor (a gradient of about one grey level per
// pixel), whatever the image holds: every edge of a smooth, resampled image.
cv::Mat floor_canny(const cv::Mat& grey8, double low_ratio);

// `valid` masks the reflectance cells that had a return (edges at no-return
// borders are kept: the sky line is a real feature).
RescaleResult rescale(const cv::Mat& reflectance8, const cv::Mat& photo_bgr,
                      const PlanarTransform& initial, const RescaleOptions& options = {});

// Mean truncated distance from the reflectance edges to the photo's edges
// under `t`, measured in reflectance pixels; <0 when too few edges land inside.
double chamfer_cost(const std::vector<cv::Point2f>& refl_edges, const cv::Mat& photo_distance,
                    const PlanarTransform& t, double photo_scale, double cap, double min_inside);

// The other direction: mean truncated distance from photo edge points (full
// photo pixels) to the reflectance edges (distance map `refl_dist`, whose
// (0, 0) is reflectance pixel `origin`) under `t`. Points that land outside
// the map cost `cap` when `outside_costs_cap`, else are skipped; -1 when
// fewer than 20 points count.
double backward_chamfer_cost(const std::vector<cv::Point2f>& photo_edges, const cv::Mat& refl_dist,
                             cv::Point origin, const PlanarTransform& t, double cap,
                             bool outside_costs_cap);

}  // namespace scanrig
