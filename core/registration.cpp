#include "core/registration.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <map>
#include <numbers>
#include <opencv2/imgproc.hpp>
#include <optional>

#include "core/least_squares.hpp"

namespace scanrig {

namespace {

// The reflectance edges' threshold is at least this many times the median
// of the non-zero gradients (canny_high_threshold, core/rescale.hpp): over
// a window of grass and sky the strongest tenth of the gradients is the
// near-infrared speckle, whose edges no photo edge matches
// (docs/registration.md, "Known limits").
constexpr double kReflectanceSpeckleFactor = 3;

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

// The largest undistorted sensor radius whose image lies within `margin_px`
// of the photo: no point beyond it lands in the photo. The undistorted
// radius rd (1 + kappa1 rd^2) grows with the distorted one up to the fold
// of the cubic (kappa1 < 0), and no radius beyond the fold has an image.
double max_undistorted_radius(const TsaiCamera& cam, double margin_px) {
  double rd = 0;
  for (double u : {-margin_px, cam.width - 1 + margin_px})
    for (double v : {-margin_px, cam.height - 1 + margin_px})
      rd = std::max(rd, std::hypot((u - cam.cx) / cam.sx, v - cam.cy));
  if (cam.kappa1 < 0) rd = std::min(rd, 1.0 / std::sqrt(-3 * cam.kappa1));
  return rd * (1 + cam.kappa1 * rd * rd);
}

// Beam angles of the grid's columns and rows, for placing directions in it.
// The steps are measured over `from` (all columns by default): a placement
// measured over the columns around a photo depends on nothing beyond them,
// as the registration on its window does not (predict_placement).
struct GridAngles {
  double az0 = 0, az_step = 0;  // column c at az0 - c * az_step (clockwise)
  double el0 = 0, el_step = 0;  // row r at el0 - r * el_step

  int cols = 1;
  explicit GridAngles(const Scan& s, cv::Range from = cv::Range::all()) {
    cols = s.cols;
    if (from == cv::Range::all()) from = cv::Range(0, s.cols);
    from.start = std::clamp(from.start, 0, std::max(0, s.cols - 1));
    from.end = std::clamp(from.end, from.start + 1, s.cols);
    const int mid = s.rows / 2;
    double total = 0;
    for (int c = from.start + 1; c < from.end; ++c)
      total += -std::remainder(double(s.azimuth_rad(mid, c)) - s.azimuth_rad(mid, c - 1),
                               2 * std::numbers::pi);
    az_step = from.size() > 1 ? total / (from.size() - 1) : 1;
    az0 = s.azimuth_rad(mid, from.start) + from.start * az_step;
    const int ref = (from.start + from.end) / 2;
    el0 = s.elevation_rad(0, ref);
    el_step = s.rows > 1 ? (el0 - s.elevation_rad(s.rows - 1, ref)) / (s.rows - 1) : 1;
  }
  Eigen::Vector3d direction(const cv::Point2d& cell) const {
    const double az = az0 - cell.x * az_step, el = el0 - cell.y * el_step;
    return {std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
  }
  // The cell a direction falls in. Columns are counted clockwise from the
  // first; a direction in the frame's gap (the part of the turn it did not
  // scan) goes to the nearer end. With `near_col`, the column is the one of
  // its whole-turn repeats closest to that column (the far edge of a photo
  // that straddles the gap or a full turn's seam stays beside its centre).
  cv::Point2d cell(const Eigen::Vector3d& dir, std::optional<double> near_col = {}) const {
    const double az = std::atan2(dir.y(), dir.x()),
                 el = std::atan2(dir.z(), std::hypot(dir.x(), dir.y()));
    const double turn = 2 * std::numbers::pi;
    double d = std::fmod(az0 - az + 2 * turn, turn);  // clockwise from the first column
    const double span = std::min(turn, az_step * std::max(1, cols - 1));
    if (d > span / 2 + std::numbers::pi) d -= turn;
    double col = d / az_step;
    if (near_col) {
      const double period = turn / az_step;
      col -= period * std::round((col - *near_col) / period);
    }
    return {col, (el0 - el) / el_step};
  }
};

cv::Mat channel_of(const cv::Mat& bgr, int ch) {
  if (bgr.channels() == 1) return bgr;
  cv::Mat out;
  cv::extractChannel(bgr, out, ch);
  return out;
}

// The photo's channel warped into the reflectance grid by the planar transform.

// Sobel derivatives of the image smoothed by a Gaussian of `sigma`, and
// their magnitude (CV_32F).
void smoothed_gradient(const cv::Mat& img8, double sigma, cv::Mat& gx, cv::Mat& gy, cv::Mat& mag) {
  cv::Mat f;
  img8.convertTo(f, CV_32F);
  cv::GaussianBlur(f, f, cv::Size(0, 0), sigma);
  cv::Sobel(f, gx, CV_32F, 1, 0);
  cv::Sobel(f, gy, CV_32F, 0, 1);
  cv::magnitude(gx, gy, mag);
}

// A CV_32F image at (x, y), bilinearly; the caller keeps (x, y) at least a
// pixel inside the right and bottom borders.
double bilinear(const cv::Mat& m, double x, double y) {
  const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
  const double fx = x - x0, fy = y - y0;
  return (1 - fy) * ((1 - fx) * m.at<float>(y0, x0) + fx * m.at<float>(y0, x0 + 1)) +
         fy * ((1 - fx) * m.at<float>(y0 + 1, x0) + fx * m.at<float>(y0 + 1, x0 + 1));
}

// The derivatives of bilinear(m, x, y) by x and by y.
Eigen::Vector2d bilinear_gradient(const cv::Mat& m, double x, double y) {
  const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
  const double fx = x - x0, fy = y - y0;
  const double m00 = m.at<float>(y0, x0), m01 = m.at<float>(y0, x0 + 1),
               m10 = m.at<float>(y0 + 1, x0), m11 = m.at<float>(y0 + 1, x0 + 1);
  return {(1 - fy) * (m01 - m00) + fy * (m11 - m10), (1 - fx) * (m10 - m00) + fx * (m11 - m01)};
}

// Gradient magnitude scaled by its 95th percentile inside the mask, clamped to 1.
cv::Mat gradient_image(const cv::Mat& img8, const cv::Mat& mask) {
  cv::Mat gx, gy, mag;
  smoothed_gradient(img8, 1.0, gx, gy, mag);
  std::vector<float> v;
  for (int r = 0; r < mag.rows; r += 2)
    for (int c = 0; c < mag.cols; c += 2)
      if (mask.at<uint8_t>(r, c)) v.push_back(mag.at<float>(r, c));
  float scale = 1;
  if (!v.empty()) {
    const size_t k = v.size() * 95 / 100;
    std::nth_element(v.begin(), v.begin() + k, v.end());
    scale = std::max(v[k], 1e-3f);
  }
  mag = cv::min(mag / scale, 1.0);
  return mag;
}

// Harris (paper eq. 1): Sobel derivatives, Gaussian-smoothed products,
// R = AB - C^2 - k (A + B)^2; local maxima inside the mask, strongest first.
std::vector<cv::Point> harris_corners(const cv::Mat& img8, const cv::Mat& mask,
                                      const MatchOptions& o) {
  cv::Mat f, ix, iy;
  img8.convertTo(f, CV_32F, 1 / 255.0);
  // Speckle would give corners everywhere: derivatives of a smoothed image.
  cv::GaussianBlur(f, f, cv::Size(0, 0), o.harris_presmooth);
  cv::Sobel(f, ix, CV_32F, 1, 0, 3);
  cv::Sobel(f, iy, CV_32F, 0, 1, 3);
  cv::Mat A = ix.mul(ix), B = iy.mul(iy), C = ix.mul(iy);
  cv::GaussianBlur(A, A, cv::Size(0, 0), o.harris_sigma);
  cv::GaussianBlur(B, B, cv::Size(0, 0), o.harris_sigma);
  cv::GaussianBlur(C, C, cv::Size(0, 0), o.harris_sigma);
  cv::Mat R = A.mul(B) - C.mul(C) - o.harris_k * (A + B).mul(A + B);
  cv::Mat dil;
  const int k = 2 * o.corner_spacing + 1;
  cv::dilate(R, dil, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(k, k)));
  double rmax = 0;
  cv::minMaxLoc(R, nullptr, &rmax, nullptr, nullptr, mask);
  std::vector<std::pair<float, cv::Point>> cand;
  const int b = o.template_size / 2 + o.search_radius + 1;
  for (int r = b; r < R.rows - b; ++r)
    for (int c = b; c < R.cols - b; ++c) {
      const float v = R.at<float>(r, c);
      if (v > 0 && v >= dil.at<float>(r, c) && v > o.harris_relative_threshold * rmax &&
          mask.at<uint8_t>(r, c))
        cand.push_back({v, {c, r}});
    }
  std::sort(cand.begin(), cand.end(),
            [](const auto& a, const auto& b2) { return a.first > b2.first; });
  // Spread the corners over the image (buckets of a grid over the mask's
  // bounding box), so that the calibration sees the whole field of view.
  const cv::Rect box = cv::boundingRect(mask);
  const int gx = std::max(1, o.corner_grid_cols), gy = std::max(1, o.corner_grid_rows);
  const int per_bucket = std::max(1, o.max_corners / (gx * gy));
  std::vector<int> count(gx * gy, 0);
  std::vector<cv::Point> out;
  for (const auto& [v, p] : cand) {
    if (static_cast<int>(out.size()) >= o.max_corners) break;
    const int bx = std::clamp((p.x - box.x) * gx / std::max(1, box.width), 0, gx - 1);
    const int by = std::clamp((p.y - box.y) * gy / std::max(1, box.height), 0, gy - 1);
    if (count[by * gx + bx] >= per_bucket) continue;
    ++count[by * gx + bx];
    out.push_back(p);
  }
  return out;
}

// Paper eq. 2 on gradient images: mean absolute difference between the
// template around p in `a` and the window around q in `b`; -1 when too
// little of the window is valid in both.
double dfd(const cv::Mat& a, const cv::Mat& ma, cv::Point p, const cv::Mat& b, const cv::Mat& mb,
           cv::Point q, int half) {
  double s = 0;
  int n = 0, total = 0;
  for (int dy = -half; dy <= half; ++dy) {
    const int ya = p.y + dy, yb = q.y + dy;
    if (ya < 0 || yb < 0 || ya >= a.rows || yb >= b.rows) continue;
    const float* ra = a.ptr<float>(ya);
    const float* rb = b.ptr<float>(yb);
    const uint8_t* va = ma.ptr<uint8_t>(ya);
    const uint8_t* vb = mb.ptr<uint8_t>(yb);
    for (int dx = -half; dx <= half; ++dx) {
      ++total;
      const int xa = p.x + dx, xb = q.x + dx;
      if (xa < 0 || xb < 0 || xa >= a.cols || xb >= b.cols || !va[xa] || !vb[xb]) continue;
      s += std::abs(ra[xa] - rb[xb]);
      ++n;
    }
  }
  return n < total * 0.6 ? -1 : s / n;
}

// Sub-cell position of a dfd minimum: a parabola through the minimum and its
// two neighbours on each axis (unchanged where a neighbour is missing).
cv::Point2d refine_minimum(const cv::Point& q, double d0,
                           const std::function<double(cv::Point)>& f) {
  cv::Point2d out(q);
  const double l = f({q.x - 1, q.y}), r = f({q.x + 1, q.y});
  if (l >= 0 && r >= 0 && l + r - 2 * d0 > 1e-9)
    out.x += std::clamp(0.5 * (l - r) / (l + r - 2 * d0), -0.5, 0.5);
  const double u = f({q.x, q.y - 1}), d = f({q.x, q.y + 1});
  if (u >= 0 && d >= 0 && u + d - 2 * d0 > 1e-9)
    out.y += std::clamp(0.5 * (u - d) / (u + d - 2 * d0), -0.5, 0.5);
  return out;
}

Eigen::Vector3d point_of(const Scan& s, int r, int c) {
  const cv::Vec3f v = s.xyz_m(r, c);
  return {v[0], v[1], v[2]};
}

bool valid_cell(const Scan& s, int r, int c) {
  return r >= 0 && c >= 0 && r < s.rows && c < s.cols && s.valid(r, c);
}

// Three neighbouring cells along a line of the grid lie on one surface:
// their ranges agree (within the noise of a surface facing the scanner), or
// their points are nearly evenly spaced along a nearly straight line. The
// second is a surface seen at a grazing angle, as the ground is by a
// scanner with few, widely spaced rows, where neighbouring ranges differ by
// tens of percent; at a depth jump one interval is far longer than the
// other, and a thin object in front of a background leaves its middle point
// far off the chord.
bool one_surface(const Scan& s, cv::Point a, cv::Point b, cv::Point c) {
  const float ra = s.range_m(a.y, a.x), rb = s.range_m(b.y, b.x), rc = s.range_m(c.y, c.x);
  const float lo = std::min({ra, rb, rc}), hi = std::max({ra, rb, rc});
  if (hi - lo <= 0.03f * lo + 0.05f) return true;
  const Eigen::Vector3d A = point_of(s, a.y, a.x), B = point_of(s, b.y, b.x),
                        C = point_of(s, c.y, c.x);
  const double noise = 0.05 + 0.005 * lo;
  const double d1 = (B - A).norm(), d2 = (C - B).norm(), chord = (C - A).norm();
  if (std::max(d1, d2) > 3 * std::min(d1, d2) + noise) return false;
  const double off = (B - A).cross(C - A).norm() / std::max(chord, 1e-9);
  return off <= 0.25 * chord + noise;
}

// Two neighbouring cells lie on one surface: judged with the cell before or
// after them along their line, whichever is valid.
bool one_surface(const Scan& s, cv::Point a, cv::Point b) {
  const cv::Point d = b - a;
  if (valid_cell(s, b.y + d.y, b.x + d.x) && one_surface(s, a, b, b + d)) return true;
  return valid_cell(s, a.y - d.y, a.x - d.x) && one_surface(s, a - d, a, b);
}

// The 3D point at a fractional cell, interpolated from its four cells when
// they lie on one surface (no depth jump); else the nearest cell's.
bool cell_point_at(const Scan& s, const cv::Point2d& p, Eigen::Vector3d& X) {
  const int x0 = static_cast<int>(std::floor(p.x)), y0 = static_cast<int>(std::floor(p.y));
  const double fx = p.x - x0, fy = p.y - y0;
  if (x0 >= 0 && y0 >= 0 && x0 + 1 < s.cols && y0 + 1 < s.rows && s.valid(y0, x0) &&
      s.valid(y0, x0 + 1) && s.valid(y0 + 1, x0) && s.valid(y0 + 1, x0 + 1)) {
    const float r00 = s.range_m(y0, x0), r01 = s.range_m(y0, x0 + 1), r10 = s.range_m(y0 + 1, x0),
                r11 = s.range_m(y0 + 1, x0 + 1);
    const float lo = std::min({r00, r01, r10, r11}), hi = std::max({r00, r01, r10, r11});
    const cv::Point c00(x0, y0), c01(x0 + 1, y0), c10(x0, y0 + 1), c11(x0 + 1, y0 + 1);
    if (hi - lo < 0.05f * lo + 0.05f || (one_surface(s, c00, c01) && one_surface(s, c10, c11) &&
                                         one_surface(s, c00, c10) && one_surface(s, c01, c11))) {
      X = (1 - fy) * ((1 - fx) * point_of(s, y0, x0) + fx * point_of(s, y0, x0 + 1)) +
          fy * ((1 - fx) * point_of(s, y0 + 1, x0) + fx * point_of(s, y0 + 1, x0 + 1));
      return true;
    }
  }
  const int cx = static_cast<int>(std::lround(p.x)), cy = static_cast<int>(std::lround(p.y));
  if (cx < 0 || cy < 0 || cx >= s.cols || cy >= s.rows || !s.valid(cy, cx)) return false;
  const cv::Vec3f v = s.xyz_m(cy, cx);
  X = {v[0], v[1], v[2]};
  return true;
}

bool cell_point(const Scan& s, cv::Point p, Eigen::Vector3d& X) {
  if (p.x < 0 || p.y < 0 || p.x >= s.cols || p.y >= s.rows || !s.valid(p.y, p.x)) return false;
  const cv::Vec3f v = s.xyz_m(p.y, p.x);
  X = {v[0], v[1], v[2]};
  return true;
}

cv::Mat valid_mask(const Scan& s) { return s.valid * 255; }

// The reflectance image for feature work: isolated lost returns (a cell or
// two) take the mean of their valid neighbours, so they do not become
// corners; large gaps (sky, glass) stay black.
cv::Mat feature_image(const Scan& s) {
  cv::Mat out = s.reflectance_image();
  for (int r = 1; r + 1 < s.rows; ++r)
    for (int c = 1; c + 1 < s.cols; ++c) {
      if (s.valid(r, c)) continue;
      int n = 0, sum = 0;
      for (int dr = -1; dr <= 1; ++dr)
        for (int dc = -1; dc <= 1; ++dc)
          if (s.valid(r + dr, c + dc)) {
            ++n;
            sum += out.at<uint8_t>(r + dr, c + dc);
          }
      if (n >= 5) out.at<uint8_t>(r, c) = static_cast<uint8_t>(sum / n);
    }
  return out;
}

// Valid cells, with the isolated holes feature_image() filled counted as valid.
cv::Mat feature_mask(const Scan& s) {
  cv::Mat m = valid_mask(s), closed;
  cv::morphologyEx(m, closed, cv::MORPH_CLOSE,
                   cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3)));
  return closed;
}

// Filters of paper eqs. 3 and 4 over matches given in a common frame
// (reflectance coordinates `at`, displacement from `from`).
std::vector<int> filter_matches(const std::vector<cv::Point2d>& from,
                                const std::vector<cv::Point2d>& at,
                                const std::vector<double>& score, const MatchOptions& o,
                                int* after_cluster) {
  const int n = static_cast<int>(at.size());
  std::vector<int> keep;
  for (int i = 0; i < n; ++i) {
    bool best = true;
    for (int j = 0; j < n && best; ++j)
      if (j != i && cv::norm(at[i] - at[j]) <= o.cluster_radius &&
          (score[j] < score[i] || (score[j] == score[i] && j < i)))
        best = false;
    if (best) keep.push_back(i);
  }
  *after_cluster = static_cast<int>(keep.size());
  double mean = 0;
  for (int i : keep) mean += cv::norm(at[i] - from[i]);
  if (!keep.empty()) mean /= keep.size();
  const double limit = std::max(o.displacement_floor, o.displacement_factor * mean);
  std::vector<int> out;
  for (int i : keep)
    if (cv::norm(at[i] - from[i]) < limit) out.push_back(i);
  return out;
}

struct Calibration {
  std::optional<TsaiCamera> camera;
  std::vector<uint8_t> inliers;
  int num_inliers = 0;
  RansacStop stop = RansacStop::kNoModel;
  int trials = 0;
  std::string message;
};

Calibration calibrate(const std::vector<Correspondence>& pts, cv::Size photo,
                      const RegistrationOptions& opt, const std::optional<TsaiCamera>& intrinsics) {
  Calibration out;
  const TsaiEstimator est = intrinsics ? TsaiEstimator(pts, *intrinsics, opt.tsai)
                                       : TsaiEstimator(pts, photo.width, photo.height, opt.tsai);
  const auto rep = ransac(est, opt.ransac);
  out.stop = rep.stop;
  out.trials = rep.trials;
  out.message = rep.message;
  if (!rep.model) return out;
  // Final fit with full refinement on the inliers.
  std::vector<Correspondence> in;
  for (size_t i = 0; i < pts.size(); ++i)
    if (rep.inliers[i]) in.push_back(pts[i]);
  auto fit = intrinsics ? calibrate_extrinsics(in, *intrinsics, opt.tsai)
                        : calibrate_tsai(in, photo.width, photo.height, opt.tsai);
  out.camera = fit ? fit->camera : *rep.model;
  out.inliers.assign(pts.size(), 0);
  for (size_t i = 0; i < pts.size(); ++i) {
    out.inliers[i] = reprojection_error(*out.camera, pts[i]) < opt.ransac.threshold;
    out.num_inliers += out.inliers[i];
  }
  return out;
}

}  // namespace

// The photo's channel warped into the reflectance grid by the planar transform.
cv::Mat warp_to_reflectance(const cv::Mat& photo1, const PlanarTransform& t, cv::Size grid,
                            cv::Mat* mask) {
  cv::Mat mx(grid, CV_32F), my(grid, CV_32F);
  *mask = cv::Mat::zeros(grid, CV_8U);
  for (int r = 0; r < grid.height; ++r)
    for (int c = 0; c < grid.width; ++c) {
      const cv::Point2d q = t.to_photo({double(c), double(r)});
      mx.at<float>(r, c) = float(q.x);
      my.at<float>(r, c) = float(q.y);
      if (q.x >= 0 && q.y >= 0 && q.x <= photo1.cols - 1 && q.y <= photo1.rows - 1)
        mask->at<uint8_t>(r, c) = 255;
    }
  cv::Mat out;
  // Photo pixels are far smaller than cells: average before sampling.
  cv::Mat smooth;
  // Beyond a quarter of the photo it is one colour anyway, and a placement
  // a few cells wide (a nonsense rectangle) asked for a kernel of millions.
  const double sigma = 0.5 * std::sqrt(t.sx * t.sy);
  const double widest = 0.25 * std::max(photo1.cols, photo1.rows);
  cv::GaussianBlur(photo1, smooth, cv::Size(0, 0), std::clamp(sigma, 0.5, std::max(0.5, widest)));
  cv::remap(smooth, out, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  return out;
}

namespace {

// The reflectance image's edges and gradient, which every edge fit of a
// registration starts from.
struct ReflectanceEdgeMaps {
  cv::Mat edges, gx, gy, mag;  // Canny and the smoothed gradient
  // Cells of the large regions with no return (the sky, mostly; also
  // glass): the outlines of what stands against them are edges too. The
  // ground's far edge is left out (edge_points_3d); another outline that is
  // no edge in the photo (a dark patch that lost its returns) costs the
  // edge fit's cap, like any edge the photo lacks.
  cv::Mat open;
};
// The reflectance image's Canny edges at `high`
// (RegistrationOptions::reflectance_edge_high); not positive, at the
// image's own threshold: its strongest tenth of gradients, and above the
// speckle (kReflectanceSpeckleFactor).
cv::Mat reflectance_canny(const cv::Mat& refl8, double high) {
  return high > 0 ? canny_at(refl8, high, 0.5)
                  : auto_canny(refl8, 0.10, 0.5, kReflectanceSpeckleFactor);
}

ReflectanceEdgeMaps reflectance_edge_maps(const cv::Mat& refl8, double high) {
  ReflectanceEdgeMaps m;
  m.edges = reflectance_canny(refl8, high);
  smoothed_gradient(refl8, 1.2, m.gx, m.gy, m.mag);
  // feature_image leaves only the gaps of more than a cell or two black.
  cv::Mat labels, stats, centroids;
  const cv::Mat black = refl8 == 0;
  cv::connectedComponentsWithStats(black, labels, stats, centroids, 4, CV_32S);
  m.open = cv::Mat::zeros(refl8.size(), CV_8U);
  for (int r = 0; r < labels.rows; ++r)
    for (int c = 0; c < labels.cols; ++c) {
      const int l = labels.at<int>(r, c);
      if (l > 0 && stats.at<int>(l, cv::CC_STAT_AREA) >= 200) m.open.at<uint8_t>(r, c) = 255;
    }
  return m;
}

// Reflectance edges as 3D points, each placed at its sub-cell position
// across the edge (a parabola through the gradient magnitude at -1, 0, +1
// cell along the gradient). Reflectance edges on depth jumps are left out:
// there the photo sees the silhouette from another centre than the
// scanner's. Outlines take their place: against open regions (the sky) and
// on the near side of depth jumps (occluding contours), below.
// With `along`, also the point a cell further along each edge (NaN where the
// surface does not reach it), which gives the edge's direction in a photo.
std::vector<Eigen::Vector3d> edge_points_3d(const Scan& scan, const ReflectanceEdgeMaps& maps,
                                            const cv::Mat& mask,
                                            std::vector<Eigen::Vector3d>* along = nullptr) {
  const cv::Mat &er = maps.edges, &gx = maps.gx, &gy = maps.gy, &mag = maps.mag;
  auto at = [&](double x, double y) {
    const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
    if (x0 < 0 || y0 < 0 || x0 + 1 >= mag.cols || y0 + 1 >= mag.rows) return -1.0;
    return bilinear(mag, x, y);
  };
  std::vector<Eigen::Vector3d> out;
  for (int r = 1; r + 1 < er.rows; ++r)
    for (int c = 1; c + 1 < er.cols; ++c) {
      if (!er.at<uint8_t>(r, c) || !mask.at<uint8_t>(r, c)) continue;
      bool on_surface = true;
      for (int dr = -1; dr <= 1 && on_surface; ++dr)
        for (int dc = -1; dc <= 1; ++dc) on_surface &= scan.valid(r + dr, c + dc);
      // Each of the four lines through the cell (row, column, diagonals).
      const cv::Point mid(c, r);
      for (const cv::Point d :
           {cv::Point(1, 0), cv::Point(0, 1), cv::Point(1, 1), cv::Point(1, -1)})
        on_surface = on_surface && one_surface(scan, mid - d, mid, mid + d);
      if (!on_surface) continue;
      const double m0 = mag.at<float>(r, c);
      const double n = std::hypot(gx.at<float>(r, c), gy.at<float>(r, c));
      if (n < 1e-6) continue;
      const double nx = gx.at<float>(r, c) / n, ny = gy.at<float>(r, c) / n;
      const double mp = at(c + nx, r + ny), mm = at(c - nx, r - ny);
      double t = 0;
      if (mp >= 0 && mm >= 0 && mp + mm - 2 * m0 < -1e-9)
        t = std::clamp(0.5 * (mm - mp) / (mp + mm - 2 * m0), -0.5, 0.5);
      Eigen::Vector3d X;
      if (!cell_point_at(scan, {c + t * nx, r + t * ny}, X)) continue;
      out.push_back(X);
      if (along) {
        Eigen::Vector3d Y;
        if (!cell_point_at(scan, {c + t * nx - ny, r + t * ny + nx}, Y))
          Y.setConstant(std::numeric_limits<double>::quiet_NaN());
        along->push_back(Y);
      }
    }
  // An outline at valid cell (r, c), the surface running on `inward` (a
  // unit step in the grid): its point is the surface extrapolated half a
  // cell outward, and with `along`, that point moved by the surface's step
  // `side` (a unit step along the outline).
  auto add_outline = [&](int r, int c, cv::Point2d inward, cv::Point2d side, bool open_side) {
    Eigen::Vector3d X_in;
    if (!cell_point_at(scan, {c + inward.x, r + inward.y}, X_in)) return;
    const Eigen::Vector3d X0 = point_of(scan, r, c);
    const Eigen::Vector3d step = X0 - X_in;             // one cell outward on the surface
    if (step.norm() > 0.05 * X0.norm() + 0.05) return;  // not one surface
    // The far edge of the ground: a surface below the scanner running away
    // from it about level, whose returns ended at grazing incidence. The
    // ground goes on beyond it in the photo, to the horizon: where the
    // scan lost it is no edge (z is up, docs/architecture.md).
    if (open_side && X0.z() < 0 && step.dot(X0.normalized()) > 0.9 * step.norm() &&
        std::abs(step.z()) < 0.25 * step.norm())
      return;
    out.push_back(X0 + 0.5 * step);
    if (along) {
      Eigen::Vector3d Y_in;
      if (cell_point_at(scan, {c + inward.x + side.x, r + inward.y + side.y}, Y_in))
        along->push_back(out.back() + (Y_in - X_in));
      else
        along->push_back(Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN()));
    }
  };
  // Outlines against open regions: a valid cell beside one. The outline
  // lies between its beam and the next, which missed: half a cell out on
  // average, along the reflectance gradient (which points away from the
  // black of the open region). Its point is the surface extrapolated there.
  const cv::Mat& open = maps.open;
  if (!open.empty())
    for (int r = 1; r + 1 < open.rows; ++r)
      for (int c = 1; c + 1 < open.cols; ++c) {
        if (!mask.at<uint8_t>(r, c) || !scan.valid(r, c)) continue;
        auto gap = [&](int rr, int cc) { return open.at<uint8_t>(rr, cc) && !scan.valid(rr, cc); };
        if (!gap(r - 1, c) && !gap(r + 1, c) && !gap(r, c - 1) && !gap(r, c + 1)) continue;
        const double n = std::hypot(gx.at<float>(r, c), gy.at<float>(r, c));
        if (n < 1e-6) continue;
        const double nx = gx.at<float>(r, c) / n, ny = gy.at<float>(r, c) / n;
        add_outline(r, c, {nx, ny}, {-ny, nx}, true);
      }
  // Occluding contours: a valid cell whose neighbour lies well behind it
  // (a depth jump, not one surface). Its near side is the outline of a
  // solid edge, which the camera sees where the scanner does (the far side
  // is where the occluded background reappears, which moves with the
  // centre: left out). The outward normal is the way to the farther cells.
  for (int r = 1; r + 1 < mask.rows; ++r)
    for (int c = 1; c + 1 < mask.cols; ++c) {
      if (!mask.at<uint8_t>(r, c) || !scan.valid(r, c)) continue;
      const float r0 = scan.range_m(r, c);
      double ox = 0, oy = 0;
      for (int dr = -1; dr <= 1; ++dr)
        for (int dc = -1; dc <= 1; ++dc) {
          if ((dr == 0 && dc == 0) || !scan.valid(r + dr, c + dc)) continue;
          const float rn = scan.range_m(r + dr, c + dc);
          // Behind by more than one surface's tolerance (one_surface).
          if (rn <= 1.03f * r0 + 0.05f || one_surface(scan, {c, r}, {c + dc, r + dr})) continue;
          const double k = 1 / std::hypot(double(dr), double(dc));
          ox += dc * k;
          oy += dr * k;
        }
      const double n = std::hypot(ox, oy);
      if (n < 0.5) continue;
      const double nx = ox / n, ny = oy / n;
      add_outline(r, c, {-nx, -ny}, {-ny, nx}, false);
    }
  return out;
}

// Photo pixels per scan cell for a camera of this focal length.
double photo_pixels_per_cell(const Scan& scan, const TsaiCamera& cam) {
  const GridAngles ga(scan);
  return cam.f * std::sqrt(std::abs(ga.az_step * ga.el_step));
}

// The photo's red channel at `scale` of its size, smoothed to about the
// scan's cell, so that its edges are the ones a scan of that resolution can
// show.
cv::Mat red_at_cell_scale(const cv::Mat& photo_bgr, double pixels_per_cell, double scale) {
  cv::Mat red = channel_of(photo_bgr, 2), small, smooth;
  if (scale < 1)
    cv::resize(red, small, cv::Size(), scale, scale, cv::INTER_AREA);
  else
    small = red;
  cv::GaussianBlur(small, smooth, cv::Size(0, 0), std::max(0.5, 0.5 * pixels_per_cell * scale));
  return smooth;
}

// The distance from any photo pixel to the photo's nearest edge
// (red_at_cell_scale), kept at `scale` of the photo's size.
struct PhotoEdgeMap {
  cv::Mat dist;  // CV_32F, in map pixels
  double scale = 1, ppc = 1;
  PhotoEdgeMap(const cv::Mat& photo_bgr, double pixels_per_cell, double map_scale)
      : scale(map_scale), ppc(pixels_per_cell) {
    cv::distanceTransform(auto_canny(red_at_cell_scale(photo_bgr, ppc, scale), 0.10, 0.5) == 0,
                          dist, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  }
  // In photo pixels, capped; a point outside the photo costs the cap.
  double distance(const Eigen::Vector2d& photo_px, double cap) const {
    const double x = photo_px.x() * scale, y = photo_px.y() * scale;
    if (!(x >= 0 && y >= 0 && x < dist.cols - 1 && y < dist.rows - 1)) return cap;
    return std::min(bilinear(dist, x, y) / scale, cap);
  }
};

// The same, one distance map per edge orientation: four maps, centred on
// normals at 0, 45, 90 and 135 degrees (modulo 180), each holding the edges
// within 45 degrees of its centre. A reflectance edge is looked up in the
// map nearest its normal, so it is measured to the nearest photo edge that
// runs within at least 22.5 degrees of its own way. Texture (grass, cloud,
// brickwork) has edges every way and no longer attracts an edge from
// anywhere (oriented chamfer matching). Four full-size maps, not finer
// ones: each distance transform costs about 25 ms on a 1536 x 1024 photo.
struct OrientedPhotoEdgeMap {
  static constexpr int kBins = 4;
  std::array<cv::Mat, kBins> dist;  // CV_32F, in map pixels
  double scale = 1;
  OrientedPhotoEdgeMap(const cv::Mat& photo_bgr, double pixels_per_cell, double map_scale)
      : scale(map_scale) {
    const cv::Mat smooth = red_at_cell_scale(photo_bgr, pixels_per_cell, scale);
    const cv::Mat edges = auto_canny(smooth, 0.10, 0.5);
    cv::Mat gx, gy, mag;
    smoothed_gradient(smooth, 1.2, gx, gy, mag);
    std::array<cv::Mat, kBins> in_bin;
    for (auto& m : in_bin) m = cv::Mat(edges.size(), CV_8U, cv::Scalar(255));
    for (int r = 0; r < edges.rows; ++r)
      for (int c = 0; c < edges.cols; ++c) {
        if (!edges.at<uint8_t>(r, c)) continue;
        // In eighths of 180 degrees; map m holds eighths 2m - 2 ... 2m + 1.
        const int f =
            std::min(7, int(half_turn(std::atan2(gy.at<float>(r, c), gx.at<float>(r, c))) /
                            std::numbers::pi * 8));
        for (int m = 0; m < kBins; ++m)
          if ((f - (2 * m - 2) + 8) % 8 < 4) in_bin[m].at<uint8_t>(r, c) = 0;
      }
    for (int m = 0; m < kBins; ++m)
      cv::distanceTransform(in_bin[m], dist[m], cv::DIST_L2, cv::DIST_MASK_PRECISE);
  }
  static double half_turn(double angle_rad) {  // modulo 180 degrees, in [0, pi)
    const double a = std::fmod(angle_rad, std::numbers::pi);
    return a < 0 ? a + std::numbers::pi : a;
  }
  // The map for a normal direction: the nearest centre.
  static int bin_of(double angle_rad) {
    return int(std::lround(half_turn(angle_rad) / std::numbers::pi * kBins)) % kBins;
  }
  // In photo pixels, capped; a point outside the photo costs the cap.
  double distance(const Eigen::Vector2d& photo_px, int bin, double cap) const {
    const double x = photo_px.x() * scale, y = photo_px.y() * scale;
    const cv::Mat& d = dist[bin];
    if (!(x >= 0 && y >= 0 && x < d.cols - 1 && y < d.rows - 1)) return cap;
    return std::min(bilinear(d, x, y) / scale, cap);
  }
  // The derivatives of distance() by the pixel: zero where it is the cap.
  Eigen::Vector2d distance_gradient(const Eigen::Vector2d& photo_px, int bin, double cap) const {
    const double x = photo_px.x() * scale, y = photo_px.y() * scale;
    const cv::Mat& d = dist[bin];
    if (!(x >= 0 && y >= 0 && x < d.cols - 1 && y < d.rows - 1) || bilinear(d, x, y) / scale >= cap)
      return Eigen::Vector2d::Zero();
    return bilinear_gradient(d, x, y);  // the map's scale cancels
  }
};

// One registration's edge maps, built on first use and shared by every
// refinement, search and comparison in it. The photo's full-size oriented
// maps (four distance transforms of the whole photo, most of a
// refinement's cost) are built for the first camera's scale (the photo
// smoothed to its scan cell) and kept for cameras within 15 % of it. The
// reflectance edges and gradient (about 20 ms on the paper's grid) are
// those of the one feature image the registration works on, rebuilt if
// another is passed.
class PhotoEdgeCache {
 public:
  // `reflectance_high`: the reflectance edges' Canny threshold, as
  // reflectance_edge_maps takes it.
  explicit PhotoEdgeCache(const cv::Mat& photo_bgr, double reflectance_high = -1)
      : photo_(photo_bgr), refl_high_(reflectance_high) {}
  double reflectance_high() const { return refl_high_; }
  const OrientedPhotoEdgeMap& full(double pixels_per_cell) {
    // A camera whose scale is far from the one the maps were built for (a
    // wrong planar camera before the pose search's) gets its own.
    if (!full_ || std::abs(pixels_per_cell / full_ppc_ - 1) > 0.15) {
      full_.reset();
      full_.emplace(photo_, pixels_per_cell, 1.0);
      full_ppc_ = pixels_per_cell;
    }
    return *full_;
  }
  // The scan's feature image and mask (the registration has one scan).
  const cv::Mat& feature(const Scan& scan) {
    if (feature_.empty()) feature_ = feature_image(scan);
    return feature_;
  }
  const cv::Mat& valid(const Scan& scan) {
    if (valid_.empty()) valid_ = feature_mask(scan);
    return valid_;
  }
  const ReflectanceEdgeMaps& reflectance(const cv::Mat& refl8) {
    if (!refl_ || refl_key_ != refl8.data || refl_size_ != refl8.size()) {
      refl_ = reflectance_edge_maps(refl8, refl_high_);
      refl_key_ = refl8.data;
      refl_size_ = refl8.size();
    }
    return *refl_;
  }

 private:
  const cv::Mat& photo_;
  double refl_high_;
  std::optional<OrientedPhotoEdgeMap> full_;
  double full_ppc_ = 1;
  cv::Mat feature_, valid_;
  std::optional<ReflectanceEdgeMaps> refl_;
  const uint8_t* refl_key_ = nullptr;
  cv::Size refl_size_;
};

// Reflectance edge points inside `mask` (edge_points_3d), at most about
// `max_points` of them evenly, each with the bin of its normal in the photo
// as `cam` sees it; edges whose direction is unknown are left out.
struct OrientedEdges {
  std::vector<Eigen::Vector3d> X;
  std::vector<int> bin;
};
OrientedEdges oriented_edge_points(const Scan& scan, const ReflectanceEdgeMaps& maps,
                                   const cv::Mat& mask, const TsaiCamera& cam, size_t max_points) {
  std::vector<Eigen::Vector3d> along;
  const std::vector<Eigen::Vector3d> all = edge_points_3d(scan, maps, mask, &along);
  OrientedEdges out;
  const double every = std::max(1.0, double(all.size()) / double(max_points));
  for (double i = 0; i < all.size(); i += every) {
    const size_t k = size_t(i);
    const auto p = cam.project(all[k]);
    const auto q = along[k].allFinite() ? cam.project(along[k]) : std::nullopt;
    if (!p || !q || (*q - *p).norm() < 1e-6) continue;
    const Eigen::Vector2d t = *q - *p;
    out.X.push_back(all[k]);
    out.bin.push_back(OrientedPhotoEdgeMap::bin_of(std::atan2(t.x(), -t.y())));  // the normal
  }
  return out;
}

// The valid cells a camera sees, away from the photo's border.
cv::Mat cells_in_view(const Scan& scan, const cv::Mat& valid, const cv::Mat& photo_bgr,
                      const TsaiCamera& cam, const cv::Mat& open = {}) {
  cv::Mat seen;
  reproject_channel(scan, photo_bgr, cam, 2, &seen);
  // Open regions have no points to see; they must not wear away the valid
  // cells beside them, whose outlines are edges.
  if (!open.empty()) seen |= open;
  cv::erode(seen, seen, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(5, 5)));
  return seen & valid;
}

// The reflectance edges a camera sees, away from the photo's border.
OrientedEdges edges_in_view(const Scan& scan, const ReflectanceEdgeMaps& maps, const cv::Mat& valid,
                            const cv::Mat& photo_bgr, const TsaiCamera& cam) {
  return oriented_edge_points(scan, maps, cells_in_view(scan, valid, photo_bgr, cam, maps.open),
                              cam, std::numeric_limits<size_t>::max());
}

double mean_oriented_distance(const OrientedEdges& oe, const OrientedPhotoEdgeMap& edges,
                              const TsaiCamera& cam, double cap) {
  if (oe.X.empty()) return -1;
  double s = 0;
  for (size_t i = 0; i < oe.X.size(); ++i) {
    const auto p = cam.project(oe.X[i]);
    s += p ? edges.distance(*p, oe.bin[i], cap) : cap;
  }
  return s / oe.X.size();
}

// How well a camera lays the reflectance edges it sees on the photo's edges
// that run their way: the mean oriented distance, capped at two cells, in
// photo pixels (what refine_on_edges minimises). Comparable between cameras
// of one photo; -1 when the camera sees too few edges.
double edge_fit(const Scan& scan, const cv::Mat& refl8, const cv::Mat& valid,
                const cv::Mat& photo_bgr, const TsaiCamera& cam, PhotoEdgeCache& cache) {
  const OrientedEdges oe = edges_in_view(scan, cache.reflectance(refl8), valid, photo_bgr, cam);
  if (oe.X.size() < 100) return -1;
  const double ppc = photo_pixels_per_cell(scan, cam);
  return mean_oriented_distance(oe, cache.full(ppc), cam, 2 * ppc);
}

EdgeRefinement refine_on_edges(const Scan& scan, const cv::Mat& refl8, const cv::Mat& valid,
                               const cv::Mat& photo_bgr, const TsaiCamera& cam, bool refine_focal,
                               bool refine_kappa, PhotoEdgeCache& cache,
                               const CameraPrior* prior = nullptr, double prior_weight = 0) {
  EdgeRefinement out;
  out.camera = cam;
  const OrientedEdges oe = edges_in_view(scan, cache.reflectance(refl8), valid, photo_bgr, cam);
  const auto& X = oe.X;
  const auto& bin = oe.bin;
  out.edges = static_cast<int>(X.size());
  if (X.size() < 100) {
    out.message = "too few reflectance edges in view";
    return out;
  }
  const double ppc = photo_pixels_per_cell(scan, cam);
  const OrientedPhotoEdgeMap& edges = cache.full(ppc);
  const double r2 =
      0.25 * (double(photo_bgr.cols) * photo_bgr.cols + double(photo_bgr.rows) * photo_bgr.rows);
  // Parameters: a rotation vector applied before R, a change of T, the log
  // of the focal length's change, the change of kappa1 and, last, the
  // principal point's shift. The principal point moves where the focal
  // length does and a prior holds it: Tsai's full calibration puts it 20 px
  // off on a few noisy matches, and the rotation cannot make up for it over
  // a scene of several depths. Its prior is the photo's centre within this
  // fraction of the photo's width (docs/registration.md, step 6).
  const double pp_sigma = refine_focal && prior && prior_weight > 0 ? 0.015 : 0;
  const bool refine_pp = pp_sigma > 0;
  auto camera_at = [&](const Eigen::VectorXd& x) {
    TsaiCamera c = cam;
    c.R = so3_exp(x.head<3>()) * cam.R;
    c.T = cam.T + x.segment<3>(3);
    if (refine_focal) c.f = cam.f * std::exp(x(6));
    // kappa1 as the relative change of the radius at the photo's half
    // diagonal (kappa1 r^2), which is of the order of the other parameters.
    if (refine_kappa) c.kappa1 = cam.kappa1 + x(refine_focal ? 7 : 6) / r2;
    if (refine_pp) {
      c.cx = cam.cx + x(x.size() - 2);
      c.cy = cam.cy + x(x.size() - 1);
    }
    return c;
  };
  auto cost_of = [&](const TsaiCamera& c, double cap) {
    return mean_oriented_distance(oe, edges, c, cap);
  };
  Eigen::VectorXd x = Eigen::VectorXd::Zero(6 + refine_focal + refine_kappa + 2 * refine_pp);
  out.mean_before_px = cost_of(cam, 2 * ppc);
  // Coarse to fine: a wide cap pulls from further, a narrow one ignores
  // edges that only one of the two images has.
  // The prior (RegistrationOptions::edge_prior_weight) as residuals: a
  // centre or focal length one sigma from it costs as much as every edge's
  // distance growing by prior_weight cells in quadrature.
  const double pw = prior ? prior_weight * ppc * std::sqrt(double(X.size())) : 0;
  const bool centre_prior = pw > 0 && prior->centre_laser && prior->centre_sigma_m > 0;
  const bool focal_prior = pw > 0 && refine_focal && prior->focal_px && prior->focal_sigma_rel > 0;
  const bool pp_prior = pw > 0 && refine_pp;
  const Eigen::Index n_prior = 3 * centre_prior + focal_prior + 2 * pp_prior;
  auto prior_residuals = [&](const TsaiCamera& c) {
    Eigen::VectorXd r(n_prior);
    Eigen::Index k = 0;
    if (centre_prior) {
      const Eigen::Vector3d off = -c.R.transpose() * c.T - *prior->centre_laser;
      r.segment<3>(k) = pw * off / prior->centre_sigma_m;
      k += 3;
    }
    if (focal_prior) r(k++) = pw * std::log(c.f / *prior->focal_px) / prior->focal_sigma_rel;
    if (pp_prior) {
      r.segment<2>(k) = pw * c.principal_offset() / (pp_sigma * photo_bgr.cols);
      k += 2;
    }
    return r;
  };
  const Eigen::Index n_edges = Eigen::Index(X.size());
  for (const double cap : {3.0 * ppc, 1.5 * ppc, 0.8 * ppc}) {
    auto res = [&](const Eigen::VectorXd& xx) {
      const TsaiCamera c = camera_at(xx);
      Eigen::VectorXd r(n_edges + n_prior);
      for (size_t i = 0; i < X.size(); ++i) {
        const auto p = c.project(X[i]);
        r(i) = p ? edges.distance(*p, bin[i], cap) : cap;
      }
      r.tail(n_prior) = prior_residuals(c);
      return r;
    };
    // The edge rows analytically (a distance's gradient in the photo times
    // the projection's derivatives), the prior's few rows by differences.
    auto jac = [&](const Eigen::VectorXd& xx, const Eigen::VectorXd& r, Eigen::MatrixXd& J) {
      const TsaiCamera c = camera_at(xx);
      J.setZero(r.size(), xx.size());
      const Eigen::Matrix3d Jl = so3_left_jacobian(xx.head<3>());  // the rotation is exp(w) R0
      for (Eigen::Index i = 0; i < n_edges; ++i) {
        const Eigen::Vector3d u = c.R * X[i];
        const auto p = c.project_camera_point(u + c.T);
        if (!p) continue;
        const Eigen::Vector2d grad = edges.distance_gradient(p->px, bin[i], cap);
        if (grad.isZero()) continue;
        const Eigen::Vector3d d_xc = p->d_xc.transpose() * grad;
        J.block<1, 3>(i, 0) = u.cross(d_xc).transpose() * Jl;
        J.block<1, 3>(i, 3) = d_xc.transpose();
        Eigen::Index k = 6;
        if (refine_focal) J(i, k++) = grad.dot(p->d_log_f);
        if (refine_kappa) J(i, k) = grad.dot(p->d_kappa1) / r2;
        if (refine_pp) {  // the pixel moves with the principal point
          J(i, xx.size() - 2) = grad.x();
          J(i, xx.size() - 1) = grad.y();
        }
      }
      forward_differences([&](const Eigen::VectorXd& v) { return prior_residuals(camera_at(v)); },
                          xx, r.tail(n_prior), J, n_edges);
    };
    LmOptions lo;
    lo.max_iterations = 30;
    lo.relative_tolerance = 1e-6;
    levenberg_marquardt(res, jac, x, lo);
  }
  out.camera = camera_at(x);
  out.mean_after_px = cost_of(out.camera, 2 * ppc);
  cv::Mat m1;
  const cv::Mat r1 = reproject_channel(scan, photo_bgr, out.camera, 2, &m1);
  out.agreement_after = edge_agreement(refl8, r1, m1 & valid, cache.reflectance_high());
  out.message = "ok";
  return out;
}

PoseSearch search_pose_on_edges(const Scan& scan, const cv::Mat& refl8, const cv::Mat& valid,
                                const cv::Mat& photo_bgr, const TsaiCamera& initial,
                                const PoseSearchOptions& o, PhotoEdgeCache& cache,
                                const CameraPrior* prior = nullptr, double prior_weight = 0) {
  PoseSearch out;
  out.camera = initial;
  // Reflectance edges the camera may see anywhere in the searched range:
  // those in view of a camera with a wider lens.
  TsaiCamera wide = initial;
  const double widen = std::tan(std::atan(0.5 * photo_bgr.cols / initial.f) +
                                (o.yaw_pitch_deg + o.roll_deg) * std::numbers::pi / 180) /
                       (0.5 * photo_bgr.cols / initial.f);
  wide.f = initial.f / std::max(1.0, widen);
  cv::Mat seen;
  reproject_channel(scan, photo_bgr, wide, 2, &seen);
  // Each edge's direction in the photo from the starting camera (the search
  // turns it by a few degrees at most); an even subset of 3000 is as good a
  // score and faster.
  const OrientedEdges oe =
      oriented_edge_points(scan, cache.reflectance(refl8), seen & valid, initial, 3000);
  const auto& X = oe.X;
  const auto& bin = oe.bin;
  if (X.size() < 100) {
    out.message = "too few reflectance edges near the camera's view";
    return out;
  }
  out.edges = static_cast<int>(X.size());
  const double ppc = photo_pixels_per_cell(scan, initial);
  const OrientedPhotoEdgeMap coarse(photo_bgr, ppc, std::min(1.0, 2.0 / ppc));
  constexpr double kDeg = std::numbers::pi / 180;
  auto camera_at = [&](double yaw, double pitch, double roll, double log_f) {
    TsaiCamera c = initial;
    c.R = (Eigen::AngleAxisd(pitch * kDeg, Eigen::Vector3d::UnitX()) *
           Eigen::AngleAxisd(yaw * kDeg, Eigen::Vector3d::UnitY()) *
           Eigen::AngleAxisd(roll * kDeg, Eigen::Vector3d::UnitZ()))
              .toRotationMatrix() *
          initial.R;
    c.T = c.R * (initial.R.transpose() * initial.T);  // the same centre
    c.f = initial.f * std::exp(log_f);
    return c;
  };
  auto score = [&](const TsaiCamera& c, double cap) {
    double sum = 0;
    for (size_t i = 0; i < X.size(); ++i) {
      const auto p = c.project(X[i]);
      sum += p ? coarse.distance(*p, bin[i], cap) : cap;
    }
    return sum / X.size();
  };
  out.score_before_px = score(initial, 3 * ppc);
  // A grid over where the camera points, then a pattern search from the
  // best few places over all four parameters.
  const int n = std::max(1, int(std::lround(o.yaw_pitch_deg / o.step_deg)));
  struct Cell {
    double cost;
    int i, j;
  };
  std::vector<Cell> grid;
  for (int i = -n; i <= n; ++i)
    for (int j = -n; j <= n; ++j)
      grid.push_back({score(camera_at(i * o.step_deg, j * o.step_deg, 0, 0), 4 * ppc), i, j});
  std::sort(grid.begin(), grid.end(), [](const Cell& a, const Cell& b) { return a.cost < b.cost; });
  std::vector<Cell> starts;
  for (const Cell& c : grid) {
    if (starts.size() >= 6) break;
    bool distinct = true;
    for (const Cell& d : starts) distinct &= std::max(std::abs(c.i - d.i), std::abs(c.j - d.j)) > 2;
    if (distinct) starts.push_back(c);
  }
  double best = 1e18;
  std::array<double, 4> best_x{};
  const std::array<double, 4> lo{-o.yaw_pitch_deg, -o.yaw_pitch_deg, -o.roll_deg,
                                 std::log(1 - o.focal_rel)},
      hi{o.yaw_pitch_deg, o.yaw_pitch_deg, o.roll_deg, std::log(1 + o.focal_rel)};
  for (const Cell& st : starts) {
    std::array<double, 4> x{st.i * o.step_deg, st.j * o.step_deg, 0, 0};
    std::array<double, 4> step{o.step_deg / 2, o.step_deg / 2, o.roll_deg / 3, o.focal_rel / 4};
    const double cap = 2.5 * ppc;
    double cost = score(camera_at(x[0], x[1], x[2], x[3]), cap);
    for (int round = 0; round < 6; ++round) {
      bool moved = true;
      for (int pass = 0; pass < 8 && moved; ++pass) {
        moved = false;
        for (int k = 0; k < 4; ++k)
          for (const double sgn : {-1.0, 1.0}) {
            std::array<double, 4> y = x;
            y[k] = std::clamp(y[k] + sgn * step[k], lo[k], hi[k]);
            const double cy = score(camera_at(y[0], y[1], y[2], y[3]), cap);
            if (cy < cost - 1e-9) {
              cost = cy;
              x = y;
              moved = true;
            }
          }
      }
      for (double& v : step) v /= 2;
    }
    if (cost < best) {
      best = cost;
      best_x = x;
    }
  }
  const TsaiCamera found = camera_at(best_x[0], best_x[1], best_x[2], best_x[3]);
  const EdgeRefinement fine = refine_on_edges(scan, refl8, valid, photo_bgr, found, o.refine_focal,
                                              o.refine_focal, cache, prior, prior_weight);
  out.camera = fine.message == "ok" ? fine.camera : found;
  out.score_after_px = score(out.camera, 3 * ppc);
  out.message = "ok";
  return out;
}

// The camera turned about its centre by three cells (at the scan's cell
// in photo pixels) in eight directions around its optical axis: the
// neighbours the gate's contrasts weigh a camera against.
std::array<TsaiCamera, 8> turned_three_cells(const Scan& scan, const TsaiCamera& cam) {
  const double a = 3 * photo_pixels_per_cell(scan, cam) / cam.f;  // radians
  std::array<TsaiCamera, 8> out;
  for (int k = 0; k < 8; ++k) {
    const double t = k * std::numbers::pi / 4;
    TsaiCamera& c = out[size_t(k)] = cam;
    const Eigen::Vector3d axis(std::cos(t), std::sin(t), 0);
    c.R = Eigen::AngleAxisd(a, axis).toRotationMatrix() * cam.R;
    c.T = c.R * (cam.R.transpose() * cam.T);
  }
  return out;
}

// The mutual information, in bits, of two 8-bit samples over a 32 x 32
// joint histogram; -1 with under 100 pairs.
double mutual_information(const std::vector<std::pair<uint8_t, uint8_t>>& ab) {
  if (ab.size() < 100) return -1;
  constexpr int kBins = 32;
  std::array<double, kBins * kBins> joint{};
  std::array<double, kBins> pa{}, pb{};
  const double w = 1.0 / ab.size();
  for (const auto& [a, b] : ab) {
    joint[(a >> 3) * kBins + (b >> 3)] += w;
    pa[a >> 3] += w;
    pb[b >> 3] += w;
  }
  double mi = 0;
  for (int i = 0; i < kBins; ++i)
    for (int j = 0; j < kBins; ++j)
      if (const double p = joint[i * kBins + j]; p > 0) mi += p * std::log2(p / (pa[i] * pb[j]));
  return mi;
}

// How much more the scan's reflectance tells of the photo's red channel
// (smoothed to the cell, as the re-projection sees it) at the camera than
// at the camera turned by three cells: the mutual information at the camera
// over the largest of the eight turned ones'. A wrong camera has a turned
// neighbour at least as good; a right one stands above all of them. Blind
// to how the near-infrared and red edges differ, which the edge measures
// are not. -1 when the camera sees too few cells.
double intensity_contrast(const Scan& scan, const cv::Mat& refl8, const cv::Mat& valid,
                          const cv::Mat& photo_bgr, const TsaiCamera& cam) {
  const cv::Mat seen = cells_in_view(scan, valid, photo_bgr, cam);
  std::vector<Eigen::Vector3d> X;
  std::vector<uint8_t> refl;
  for (int r = 0; r < scan.rows; ++r)
    for (int c = 0; c < scan.cols; ++c)
      if (seen.at<uint8_t>(r, c) && scan.valid(r, c)) {
        X.push_back(point_of(scan, r, c));
        refl.push_back(refl8.at<uint8_t>(r, c));
      }
  if (X.size() < 200) return -1;
  const double ppc = photo_pixels_per_cell(scan, cam);
  const double scale = std::min(1.0, 2.0 / ppc);
  cv::Mat red;
  red_at_cell_scale(photo_bgr, ppc, scale).convertTo(red, CV_32F);
  std::vector<std::pair<uint8_t, uint8_t>> ab;
  ab.reserve(X.size());
  auto information = [&](const TsaiCamera& c) {
    ab.clear();
    for (size_t i = 0; i < X.size(); ++i) {
      const auto p = c.project(X[i]);
      if (!p) continue;
      const double x = p->x() * scale, y = p->y() * scale;
      if (x >= 0 && y >= 0 && x <= red.cols - 1.001 && y <= red.rows - 1.001)
        ab.emplace_back(refl[i], cv::saturate_cast<uint8_t>(bilinear(red, x, y)));
    }
    return mutual_information(ab);
  };
  const double own = information(cam);
  if (own <= 0) return -1;
  double best_turned = 0;
  for (const TsaiCamera& c : turned_three_cells(scan, cam))
    best_turned = std::max(best_turned, information(c));
  return best_turned > 0 ? own / best_turned : -1;
}

}  // namespace

PoseSearch search_pose_on_edges(const Scan& scan, const cv::Mat& photo_bgr,
                                const TsaiCamera& initial, const PoseSearchOptions& options) {
  PhotoEdgeCache cache(photo_bgr);
  return search_pose_on_edges(scan, feature_image(scan), feature_mask(scan), photo_bgr, initial,
                              options, cache);
}

EdgeRefinement refine_on_edges(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& cam,
                               bool refine_focal, const std::optional<CameraPrior>& prior,
                               double prior_weight) {
  const cv::Mat refl8 = feature_image(scan), valid = feature_mask(scan);
  PhotoEdgeCache cache(photo_bgr);
  EdgeRefinement out = refine_on_edges(scan, refl8, valid, photo_bgr, cam, refine_focal, false,
                                       cache, prior ? &*prior : nullptr, prior_weight);
  cv::Mat m0;
  const cv::Mat r0 = reproject_channel(scan, photo_bgr, cam, 2, &m0);
  out.agreement_before = edge_agreement(refl8, r0, m0 & valid);
  return out;
}

double edge_fit(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& cam) {
  PhotoEdgeCache cache(photo_bgr);
  return edge_fit(scan, cache.feature(scan), cache.valid(scan), photo_bgr, cam, cache);
}

double intensity_contrast(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& cam) {
  return intensity_contrast(scan, feature_image(scan), feature_mask(scan), photo_bgr, cam);
}

cv::Mat reproject_channel(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& cam,
                          int channel, cv::Mat* mask) {
  const cv::Mat ch = channel_of(photo_bgr, channel);
  cv::Mat out = cv::Mat::zeros(scan.rows, scan.cols, CV_8U);
  if (mask) *mask = cv::Mat::zeros(scan.rows, scan.cols, CV_8U);
  // Most of a frame is outside the photo: cells whose undistorted radius is
  // beyond the image's are skipped before the distortion (exact: the
  // radius is monotonic in the distorted one up to the fold).
  const double ru_max = max_undistorted_radius(cam, 2.0);
  for (int r = 0; r < scan.rows; ++r)
    for (int c = 0; c < scan.cols; ++c) {
      if (!scan.valid(r, c)) continue;
      const cv::Vec3f v = scan.xyz_m(r, c);
      const Eigen::Vector3d X(v[0], v[1], v[2]);
      const Eigen::Vector3d xc = cam.R * X + cam.T;
      if (xc.z() <= 1e-9) continue;
      const double xu = cam.f * xc.x() / xc.z(), yu = cam.f * xc.y() / xc.z();
      if (xu * xu + yu * yu > ru_max * ru_max) continue;
      const auto p = cam.project(X);
      // Written to be false for a nan as well: int(nan) indexes anywhere.
      if (!p ||
          !(p->x() >= 0 && p->y() >= 0 && p->x() <= ch.cols - 1.001 && p->y() <= ch.rows - 1.001))
        continue;
      const int x0 = int(p->x()), y0 = int(p->y());
      const double fx = p->x() - x0, fy = p->y() - y0;
      const double val =
          (1 - fy) * ((1 - fx) * ch.at<uint8_t>(y0, x0) + fx * ch.at<uint8_t>(y0, x0 + 1)) +
          fy * ((1 - fx) * ch.at<uint8_t>(y0 + 1, x0) + fx * ch.at<uint8_t>(y0 + 1, x0 + 1));
      out.at<uint8_t>(r, c) = cv::saturate_cast<uint8_t>(val);
      if (mask) mask->at<uint8_t>(r, c) = 255;
    }
  return out;
}

EdgeAgreement edge_agreement(const cv::Mat& refl8, const cv::Mat& other8, const cv::Mat& mask,
                             double reflectance_high) {
  EdgeAgreement out;
  cv::Mat inner;
  cv::erode(mask, inner, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(7, 7)));
  if (cv::countNonZero(inner) < 200) return out;
  const cv::Mat er = reflectance_canny(refl8, reflectance_high), eo = floor_canny(other8, 0.5);
  cv::Mat eo_in = eo & inner, dist;
  if (cv::countNonZero(eo_in) < 20) return out;
  cv::distanceTransform(eo_in == 0, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  std::vector<float> d;
  for (int r = 0; r < er.rows; ++r)
    for (int c = 0; c < er.cols; ++c)
      if (er.at<uint8_t>(r, c) && inner.at<uint8_t>(r, c)) d.push_back(dist.at<float>(r, c));
  if (d.size() < 20) return out;
  out.edges = static_cast<int>(d.size());
  double s = 0;
  for (float v : d) s += std::min(v, 5.f);
  out.mean_capped = s / d.size();
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  out.median = d[d.size() / 2];
  return out;
}

double median_edge_distance(const cv::Mat& refl8, const cv::Mat& other8, const cv::Mat& mask,
                            double reflectance_high) {
  return edge_agreement(refl8, other8, mask, reflectance_high).median;
}

std::optional<Placement> predict_placement(const Scan& scan, cv::Size photo, double focal_px,
                                           const CameraMount& mount, double pan_deg) {
  return placement_of_camera(scan, photo, focal_px, camera_from_laser(pan_deg, mount).linear());
}

std::optional<Placement> placement_of_camera(const Scan& scan, cv::Size photo, double focal_px,
                                             const Eigen::Matrix3d& camera_from_laser_rotation) {
  // A pan angle that is no number (a nan from a command line) turns no
  // camera anywhere.
  if (scan.rows < 2 || scan.cols < 2 || !(focal_px > 0) || !std::isfinite(focal_px) ||
      !camera_from_laser_rotation.allFinite())
    return std::nullopt;
  const Eigen::Matrix3d laser_from_cam = camera_from_laser_rotation.transpose();
  auto ray = [&](double u, double v) {
    const Eigen::Vector3d d((u - (photo.width - 1) / 2.0) / focal_px,
                            (v - (photo.height - 1) / 2.0) / focal_px, 1);
    return Eigen::Vector3d(laser_from_cam * d);
  };
  // Measured first over the whole grid, then over the columns the photo
  // covers (the ends on multiples of 16 columns, inside the registration's
  // window, which the daemon waits for), so that the lines beyond them (the
  // daemon has fewer than the finished scan) do not move the placement by
  // the last bits of a mean, which the registration after it would
  // amplify. A photo with under 16 of its columns in the grid keeps the
  // whole grid's measure.
  cv::Point2d centre, top_l, top_r, left_t, left_b;
  auto place_in = [&](const GridAngles& grid) {
    centre = grid.cell(ray(photo.width / 2.0, photo.height / 2.0));
    auto cell_of = [&](double u, double v) { return grid.cell(ray(u, v), centre.x); };
    top_l = cell_of(0, photo.height / 2.0);
    top_r = cell_of(photo.width, photo.height / 2.0);
    left_t = cell_of(photo.width / 2.0, 0);
    left_b = cell_of(photo.width / 2.0, photo.height);
  };
  place_in(GridAngles(scan));
  {
    const double lo = std::min({top_l.x, top_r.x, left_t.x, left_b.x}),
                 hi = std::max({top_l.x, top_r.x, left_t.x, left_b.x});
    const int a = std::max(0, int(std::floor(lo / 16)) * 16),
              b = std::min(scan.cols, int(std::ceil(hi / 16)) * 16);
    if (b - a >= 16) place_in(GridAngles(scan, cv::Range(a, b)));
  }
  Placement p;
  p.source = "pan";
  PlanarTransform& t = p.transform;
  t.photo_size = photo;
  t.rect_centre = centre;
  const cv::Point2d ex = top_r - top_l, ey = left_b - left_t;
  t.angle_rad = std::atan2(-ex.y, ex.x);  // the photo's x axis runs along (cos a, -sin a)
  t.sx = photo.width / std::max(1e-6, cv::norm(ex));
  t.sy = photo.height / std::max(1e-6, cv::norm(ey));
  return p;
}

std::vector<Placement> search_placements(const Scan& scan, const cv::Mat& photo_bgr, int candidates,
                                         const RescaleOptions& ropt,
                                         std::optional<double> known_focal_px) {
  const cv::Mat refl8 = scan.reflectance_image();
  const GridAngles grid(scan);
  const double scale = 0.25;  // coarse level
  // A scan or photo with no pixel left at the coarse level has no place to
  // give.
  if (refl8.empty() || photo_bgr.empty() || resizes_to_nothing(refl8.size(), scale)) return {};
  cv::Mat refl_small, photo_grey;
  cv::resize(refl8, refl_small, cv::Size(), scale, scale, cv::INTER_AREA);
  const cv::Mat e_refl = auto_canny(refl_small, ropt.edge_fraction, ropt.canny_low_ratio);
  cv::Mat refl_dist;
  cv::distanceTransform(e_refl == 0, refl_dist, cv::DIST_L2, 3);
  cv::cvtColor(photo_bgr, photo_grey, cv::COLOR_BGR2GRAY);
  const cv::Size ps = photo_bgr.size();
  struct Cand {
    double cost;
    PlanarTransform t;
  };
  std::vector<Cand> cands;
  std::vector<double> fovs{40.0, 55.0, 70.0};
  if (known_focal_px)
    fovs = {2 * std::atan(ps.width / (2 * *known_focal_px)) * 180 / std::numbers::pi};
  for (double hfov_deg : fovs) {
    for (double angle : {0.0, std::numbers::pi / 2, -std::numbers::pi / 2}) {
      const bool turned = angle != 0;
      const double f = ps.width / 2.0 / std::tan(hfov_deg * std::numbers::pi / 360);
      // The photo's extent in the panorama, in cells (cells need not be square).
      const double w_rad = 2 * std::atan((turned ? ps.height : ps.width) / (2 * f));
      const double h_rad = 2 * std::atan((turned ? ps.width : ps.height) / (2 * f));
      const double across = w_rad / grid.az_step;
      const double along_cells = h_rad / grid.el_step;
      // Photo pixels per cell near the centre, along the photo's own axes.
      const double sx_cell = f * (turned ? grid.el_step : grid.az_step);
      const double sy_cell = f * (turned ? grid.az_step : grid.el_step);
      const double sxy = std::sqrt(sx_cell * sy_cell);
      cv::Mat small, dist;
      if (resizes_to_nothing(photo_grey.size(), scale / sxy)) continue;
      cv::resize(photo_grey, small, cv::Size(), scale / sxy, scale / sxy, cv::INTER_AREA);
      const cv::Mat e_small = auto_canny(small, ropt.edge_fraction, ropt.canny_low_ratio);
      cv::distanceTransform(e_small == 0, dist, cv::DIST_L2, 3);
      // Photo edges in full photo pixels, for the backward term.
      std::vector<cv::Point2f> photo_edges;
      for (int r = 0; r < e_small.rows; ++r)
        for (int c = 0; c < e_small.cols; ++c)
          if (e_small.at<uint8_t>(r, c))
            photo_edges.emplace_back(float(c * sxy / scale), float(r * sxy / scale));
      // Edges within the photo's possible band, at the coarse level.
      const double along = along_cells;
      for (double cc = across / 2; cc < scan.cols - across / 4; cc += across / 6)
        for (double rr = std::min(along / 2 - 0.15 * along, scan.rows / 2.0);
             rr <= std::max(scan.rows - along / 2 + 0.15 * along, scan.rows / 2.0);
             rr += std::max(1.0, along / 6)) {
          PlanarTransform t;
          t.photo_size = ps;
          t.rect_centre = {cc * scale, rr * scale};
          t.angle_rad = angle;
          t.sx = sx_cell / scale;
          t.sy = sy_cell / scale;
          std::vector<cv::Point2f> pts;
          const cv::Rect box(int((cc - across * 0.6) * scale), int((rr - along * 0.6) * scale),
                             int(across * 1.2 * scale), int(along * 1.2 * scale));
          const cv::Rect roi = box & cv::Rect(0, 0, e_refl.cols, e_refl.rows);
          for (int r = roi.y; r < roi.y + roi.height; ++r)
            for (int c = roi.x; c < roi.x + roi.width; ++c)
              if (e_refl.at<uint8_t>(r, c)) pts.emplace_back(float(c), float(r));
          const double cap = ropt.distance_cap_px * scale;
          const double fwd = chamfer_cost(pts, dist, t, scale / sxy, cap, 0.3);
          if (fwd < 0) continue;
          // Photo edges beyond the scan's ends cost the cap: no evidence there.
          const double bwd = backward_chamfer_cost(photo_edges, refl_dist, {0, 0}, t, cap, true);
          if (bwd < 0) continue;
          const double cost = 0.5 * (fwd + bwd);
          PlanarTransform full = t;
          full.rect_centre = {cc, rr};
          full.sx = sx_cell;
          full.sy = sy_cell;
          cands.push_back({cost, full});
        }
    }
  }
  std::vector<Placement> out;
  if (cands.empty()) return out;
  std::sort(cands.begin(), cands.end(),
            [](const Cand& a, const Cand& b) { return a.cost < b.cost; });
  // The best few distinct places (repeated structure makes neighbours of a
  // good place score well too), each refined by the rescaling.
  std::vector<Cand> picked;
  for (const Cand& c : cands) {
    if (static_cast<int>(picked.size()) >= candidates) break;
    bool distinct = true;
    for (const Cand& p : picked)
      if (cv::norm(c.t.rect_centre - p.t.rect_centre) < 0.25 * ps.width / c.t.sx) distinct = false;
    if (distinct) picked.push_back(c);
  }
  for (const Cand& c : picked) {
    const RescaleResult rr = rescale(refl8, photo_bgr, c.t, ropt);
    if (rr.mean_distance_after_px > 0) out.push_back(Placement{rr.transform, "search"});
  }
  return out;
}

std::vector<Eigen::Matrix3d> search_rotations(const Scan& scan, const cv::Mat& photo_bgr,
                                              double focal_px, int candidates,
                                              const std::optional<CameraMount>& mount,
                                              const std::optional<PanWindow>& near,
                                              double reflectance_high) {
  std::vector<Eigen::Matrix3d> out;
  if (scan.rows < 2 || scan.cols < 2 || focal_px <= 0 || photo_bgr.empty()) return out;
  const cv::Mat refl8 = feature_image(scan), valid = feature_mask(scan);
  const ReflectanceEdgeMaps maps = reflectance_edge_maps(refl8, reflectance_high);
  std::vector<Eigen::Vector3d> along;
  const std::vector<Eigen::Vector3d> all = edge_points_3d(scan, maps, valid, &along);
  // An even subset of the edges with a direction, each with its unit ray and
  // its direction along the edge, in buckets of a degree of azimuth.
  constexpr int kBuckets = 360;
  struct Edge {
    Eigen::Vector3d X, ray, along;
  };
  std::array<std::vector<Edge>, kBuckets> buckets;
  const double every = std::max(1.0, double(all.size()) / 20000.0);
  for (double i = 0; i < all.size(); i += every) {
    const size_t k = size_t(i);
    if (!along[k].allFinite() || all[k].norm() < 1e-6) continue;
    const Eigen::Vector3d ray = all[k].normalized();
    const double az = std::atan2(ray.y(), ray.x()) * 180 / std::numbers::pi + 180;
    buckets[std::clamp(int(az), 0, kBuckets - 1)].push_back({all[k], ray, along[k] - all[k]});
  }
  TsaiCamera cam;
  cam.width = photo_bgr.cols;
  cam.height = photo_bgr.rows;
  cam.f = focal_px;
  cam.cx = (cam.width - 1) / 2.0;
  cam.cy = (cam.height - 1) / 2.0;
  const double ppc = photo_pixels_per_cell(scan, cam);
  const OrientedPhotoEdgeMap coarse(photo_bgr, ppc, std::min(1.0, 2.0 / ppc));
  const double half_diag = std::atan(std::hypot(cam.width, cam.height) / (2 * focal_px));
  const double cos_half_diag = std::cos(half_diag);
  const double deg = 180 / std::numbers::pi;
  struct Score {
    double cost = 1e18;
    int count = 0;
  };
  // What an edge laid at random on the photo scores in each orientation's
  // map: the mean capped distance over the photo.
  auto random_level = [&](double cap) {
    std::array<double, OrientedPhotoEdgeMap::kBins> mu{};
    for (int b = 0; b < OrientedPhotoEdgeMap::kBins; ++b) {
      double sum = 0;
      int n = 0;
      for (int y = 0; y < cam.height; y += 8)
        for (int x = 0; x < cam.width; x += 8, ++n) sum += coarse.distance({x, y}, b, cap);
      mu[b] = n ? sum / n : cap;
    }
    return mu;
  };
  std::map<double, std::array<double, OrientedPhotoEdgeMap::kBins>> level_cache;  // by cap
  auto levels = [&](double cap) -> const std::array<double, OrientedPhotoEdgeMap::kBins>& {
    auto it = level_cache.find(cap);
    if (it == level_cache.end()) it = level_cache.emplace(cap, random_level(cap)).first;
    return it->second;
  };
  // How far the edges a camera at the scanner's centre with rotation R sees
  // lie closer to the photo's than at random: the capped oriented distances'
  // shortfall from the random level over the square root of their number,
  // negated (lower is better). A view whose few edges fit by chance does not
  // outscore one whose many edges fit.
  auto score = [&](const Eigen::Matrix3d& R, double cap) {
    const std::array<double, OrientedPhotoEdgeMap::kBins>& mu = levels(cap);
    const Eigen::Vector3d axis = R.row(2).transpose();
    // The azimuths a ray within the half diagonal of the axis can have.
    const double el_axis = std::asin(std::clamp(axis.z(), -1.0, 1.0));
    const double c = std::cos(std::abs(el_axis) + half_diag);
    const double reach =
        c > 1e-3 ? std::asin(std::min(1.0, std::sin(half_diag) / c)) * deg + 1 : 180;
    const double az_axis = std::atan2(axis.y(), axis.x()) * deg + 180;
    double sum = 0;
    int count = 0;
    const int b0 = int(std::floor(az_axis - reach)), b1 = int(std::floor(az_axis + reach));
    for (int b = b0; b <= std::min(b1, b0 + kBuckets - 1); ++b)
      for (const Edge& e : buckets[((b % kBuckets) + kBuckets) % kBuckets]) {
        if (e.ray.dot(axis) < cos_half_diag) continue;
        const Eigen::Vector3d xc = R * e.X, tc = R * e.along;
        const double u = focal_px * xc.x() / xc.z() + cam.cx,
                     v = focal_px * xc.y() / xc.z() + cam.cy;
        if (u < 0 || v < 0 || u > cam.width - 1 || v > cam.height - 1) continue;
        // The edge's direction in the photo, and the bin of its normal.
        const double tx = tc.x() * xc.z() - xc.x() * tc.z(), ty = tc.y() * xc.z() - xc.y() * tc.z();
        if (tx * tx + ty * ty < 1e-18) continue;
        const int bin = OrientedPhotoEdgeMap::bin_of(std::atan2(tx, -ty));
        sum += mu[bin] - coarse.distance({u, v}, bin, cap);
        ++count;
      }
    return count >= 50 ? Score{-sum / std::sqrt(double(count)), count} : Score{};
  };
  // The elevations the scan covers, less a quarter of the photo's height.
  const GridAngles grid(scan);
  const double el_hi = grid.el0 * deg, el_lo = (grid.el0 - (scan.rows - 1) * grid.el_step) * deg;
  const double v_quarter = 0.5 * std::atan(0.5 * std::min(cam.width, cam.height) / focal_px) * deg;
  struct Cand {
    Score s;
    Eigen::Matrix3d R;
  };
  std::vector<Cand> cands;
  // Degrees between pans: 3 over the whole turn, 1 in a window about a
  // given pan (places that close apart are then distinct).
  const bool windowed = near && mount;
  const double kStep = windowed ? 1 : 3;
  // The grid's cap reaches half a step: a right view is up to that far off.
  const double grid_cap = std::max(4 * ppc, focal_px * std::tan(0.5 * kStep / deg));
  auto add_turn = [&](const CameraMount& m) {
    const double from = windowed ? near->pan_deg - near->half_width_deg : 0;
    const double to = windowed ? near->pan_deg + near->half_width_deg + 1e-9 : 360 - 1e-9;
    for (double pan = from; pan < to; pan += kStep) {
      const Eigen::Matrix3d R = camera_from_laser(pan, m).linear();
      cands.push_back({score(R, grid_cap), R});
    }
  };
  if (mount) {
    // The mount's tilt and a few steps either way: seen from the scanner's
    // centre, the camera's offset (26 cm up on the simulated head) tilts
    // the best rotation by up to about 10 degrees when the scene is near.
    for (const double d : {0.0, -3.0, 3.0, -6.0, 6.0, -9.0, 9.0}) {
      CameraMount m = *mount;
      m.offset_m = Eigen::Vector3d::Zero();
      m.pitch_deg += d;
      add_turn(m);
    }
  } else {
    for (const double roll : {0.0, 90.0, -90.0})
      for (double pitch = el_lo + v_quarter; pitch <= el_hi - v_quarter + 1e-9; pitch += kStep) {
        CameraMount m;
        m.pitch_deg = pitch;
        m.roll_deg = roll;
        add_turn(m);
      }
  }
  std::erase_if(cands, [&](const Cand& c) { return c.s.count == 0; });
  auto by_cost = [](const Cand& a, const Cand& b) { return a.s.cost < b.s.cost; };
  std::sort(cands.begin(), cands.end(), by_cost);
  auto distinct_best = [&](const std::vector<Cand>& from, size_t n) {
    std::vector<Cand> picked;
    for (const Cand& c : from) {
      if (picked.size() >= n) break;
      bool distinct = true;
      for (const Cand& d : picked)
        distinct &= Eigen::AngleAxisd(c.R * d.R.transpose()).angle() * deg > 2.5 * kStep;
      if (distinct) picked.push_back(c);
    }
    return picked;
  };
  // The best distinct cells, each refined by a pattern search over where it
  // points and its roll, with a cap that narrows as the steps do. The grid's
  // rank of the right view is rough (its cap is half a step wide): twenty
  // cells at least are refined to rank the `candidates` kept.
  std::vector<Cand> refined;
  for (Cand c : distinct_best(cands, size_t(std::max(2 * candidates, 20)))) {
    double step = kStep / 2;
    for (int round = 0; round < 4; ++round, step /= 2) {
      const double cap = std::max(4 * ppc, focal_px * std::tan(step / deg));
      c.s = score(c.R, cap);
      bool moved = true;
      for (int pass = 0; pass < 6 && moved; ++pass) {
        moved = false;
        for (int k = 0; k < 3; ++k)
          for (const double sgn : {-1.0, 1.0}) {
            const Eigen::Matrix3d R =
                Eigen::AngleAxisd(sgn * step / deg, Eigen::Vector3d::Unit(k)).toRotationMatrix() *
                c.R;
            const Score s = score(R, cap);
            if (s.cost < c.s.cost - 1e-9) {
              c = {s, R};
              moved = true;
            }
          }
      }
    }
    refined.push_back(c);
  }
  std::sort(refined.begin(), refined.end(), by_cost);
  for (const Cand& c : distinct_best(refined, size_t(candidates))) out.push_back(c.R);
  return out;
}

namespace {
RegistrationReport::Candidate candidate_of(const RegistrationReport& r, std::string source);
}  // namespace

namespace {
// A report made on one grid (a window of the scan's columns, a finer grid)
// put on another: the cameras are in the laser frame and need no change;
// what is in reflectance pixels goes through `to`, and the photo pixels a
// reflectance pixel spans are multiplied by `scale`. The one list of a
// report's grid positions.
template <class To>
void move_grid(RegistrationReport& r, To to, double scale) {
  for (PlanarTransform* t : {&r.placement.transform, &r.rescale.transform}) {
    t->rect_centre = to(t->rect_centre);
    t->sx *= scale;
    t->sy *= scale;
  }
  for (Match& m : r.matches) m.reflectance = to(m.reflectance);
}
// A report made on the scan's columns from `col0`, moved to the whole
// scan's.
void move_columns(RegistrationReport& r, int col0) {
  move_grid(
      r, [col0](const cv::Point2d& p) { return cv::Point2d(p.x + col0, p.y); }, 1);
}
// The pan angle, to a tenth of a degree, at which the mount turns the
// camera closest to rotation R.
double pan_of_rotation(const Eigen::Matrix3d& R, const CameraMount& mount) {
  double pan = 0, off = 1e9;
  for (double a = 0; a < 360; a += 0.1)
    if (const double d =
            Eigen::AngleAxisd(R * camera_from_laser(a, mount).linear().transpose()).angle();
        d < off) {
      off = d;
      pan = a;
    }
  return pan;
}
// Degrees between two pan angles, either way round.
double pan_apart(double a, double b) { return std::abs(std::remainder(a - b, 360.0)); }
}  // namespace

bool better_placed(const RegistrationReport& a, const RegistrationReport& b) {
  return std::make_tuple(a.success ? 0 : 1, -a.edge_contrast) <
         std::make_tuple(b.success ? 0 : 1, -b.edge_contrast);
}

RegistrationReport register_photo_anywhere(const Scan& scan, const cv::Mat& photo_bgr,
                                           const RegistrationOptions& given,
                                           const std::optional<TsaiCamera>& intrinsics,
                                           int candidates) {
  // Each candidate place through the whole pipeline; the gate, then the
  // sharpness of the edges' fit, pick the winner.
  const auto t0 = Clock::now();
  // The search is over the whole panorama, so its result depends on the
  // whole scan already: the reflectance edges take the whole scan's
  // threshold, unless one is given, and an open field's window no longer
  // lets its grass in (docs/registration.md, Known limits).
  RegistrationOptions options = given;
  if (!options.reflectance_edge_high)
    options.reflectance_edge_high = reflectance_edge_threshold(scan);
  if (options.gate_confirm_intensity_contrast > 0)
    options.gate_confirm_intensity_contrast = std::max(
        options.gate_confirm_intensity_contrast, options.gate_confirm_intensity_contrast_anywhere);
  std::optional<RegistrationReport> best;
  const std::optional<double> focal = intrinsics           ? std::optional<double>(intrinsics->f)
                                      : options.tsai.prior ? options.tsai.prior->focal_px
                                                           : std::nullopt;
  // Each candidate place's registration, as the report's candidates.
  std::vector<RegistrationReport::Candidate> weighed;
  // True when a registration is good enough to stop looking.
  auto weigh = [&](RegistrationReport r, const std::string& source) {
    weighed.push_back(candidate_of(r, source));
    if (!best || better_placed(r, *best)) best = std::move(r);
    return best->success && best->mean_edge_after_px >= 0 && best->mean_edge_after_px < 0.5;
  };
  if (focal) {
    // With the focal length known: the rotations that lay the panorama's
    // edges on the photo's, each registered as from a pan angle (with the
    // mount known, the rig's camera at the rotation's pan as the prior;
    // else the rotation and the scanner's centre).
    std::vector<double> pans;
    for (const Eigen::Matrix3d& R :
         search_rotations(scan, photo_bgr, *focal, candidates, options.mount, std::nullopt,
                          options.reflectance_edge_high.value_or(-1))) {
      if (options.mount) {
        // The rig's mount known: the pan angle the rotation implies, and
        // then the camera as the rig puts it there, exactly as a pan angle
        // given would (its centre the mount's offset turned with the head).
        // Two rotations a tilt apart can give one pan: it is registered once.
        const double pan = pan_of_rotation(R, *options.mount);
        if (std::ranges::any_of(pans, [&](double p) { return pan_apart(p, pan) < 0.5; })) continue;
        pans.push_back(pan);
        RegistrationOptions o = options;
        o.pan_fallback_candidates = 0;
        RegistrationReport r =
            register_photo_at_pan(scan, photo_bgr, pan, *options.mount, *focal, o, intrinsics);
        r.placement.source = "rotation search";
        char at[48];
        std::snprintf(at, sizeof at, "rotation search, pan %.1f deg", pan);
        if (weigh(std::move(r), at)) break;
        continue;
      }
      RegistrationOptions o = options;
      CameraPrior prior = o.tsai.prior.value_or(CameraPrior{});
      if (!prior.focal_px) prior.focal_px = focal;
      prior.rotation = R;
      if (!prior.centre_laser) {
        prior.centre_laser = Eigen::Vector3d::Zero();
        prior.centre_sigma_m = o.default_centre_sigma_m;
      }
      std::optional<Placement> place = placement_of_camera(scan, photo_bgr.size(), *focal, R);
      // The rotation is the search's from the scanner's centre, not the
      // rig's: the camera's offset from that centre turns the best one by
      // up to about 10 degrees (0.26 m at 2-3 m), and the right camera lies
      // that far from it.
      o.gate_max_turn_from_rig_deg = std::max(o.gate_max_turn_from_rig_deg, 20.0);
      if (!place) continue;
      o.tsai.prior = prior;
      Placement p = *place;
      p.source = "rotation search";
      if (weigh(register_photo(scan, photo_bgr, p, o, intrinsics), "rotation search")) break;
    }
  } else {
    for (const Placement& p :
         search_placements(scan, photo_bgr, candidates, options.rescale, focal))
      if (weigh(register_photo(scan, photo_bgr, p, options, intrinsics), "placement search")) break;
  }
  if (!best) {
    RegistrationReport r;
    r.reason = "no place in the panorama matches the photo's edges";
    r.times.total_s = since(t0);
    return r;
  }
  best->times.total_s = since(t0);  // the search and every candidate's registration
  best->candidates = std::move(weighed);
  return *best;
}

CameraPrior prior_at_pan(CameraPrior prior, double pan_deg, const CameraMount& mount,
                         double centre_sigma_m) {
  const Eigen::Isometry3d pose = camera_from_laser(pan_deg, mount);
  prior.rotation = pose.linear();
  prior.centre_laser = -pose.linear().transpose() * pose.translation();
  prior.centre_sigma_m = centre_sigma_m;
  return prior;
}

RegistrationReport register_photo_at_pan(const Scan& scan, const cv::Mat& photo_bgr, double pan_deg,
                                         const CameraMount& mount, double focal_px,
                                         const RegistrationOptions& options,
                                         const std::optional<TsaiCamera>& intrinsics) {
  const auto t0 = Clock::now();
  // The photo registered from the rig's camera at `pan`: its placement, and
  // the camera as the prior (its centre the mount's offset turned with the
  // head, within mount_centre_sigma_m); on `on`, the scan's columns from
  // `col0` (the report in the whole scan's columns).
  auto from_pan = [&](double pan, const RegistrationOptions& base, const Scan& on,
                      int col0) -> std::optional<RegistrationReport> {
    std::optional<Placement> place =
        predict_placement(scan, photo_bgr.size(), focal_px, mount, pan);
    if (!place) return std::nullopt;
    RegistrationOptions o = base;
    CameraPrior prior = o.tsai.prior.value_or(CameraPrior{});
    if (!prior.focal_px) prior.focal_px = focal_px;
    o.tsai.prior = prior_at_pan(prior, pan, mount, o.mount_centre_sigma_m);
    place->transform.rect_centre.x -= col0;
    RegistrationReport r = register_photo(on, photo_bgr, *place, o, intrinsics);
    move_columns(r, col0);
    return r;
  };
  std::optional<RegistrationReport> first = from_pan(pan_deg, options, scan, 0);
  if (!first) {
    RegistrationReport r;
    r.reason = "cannot predict the photo's area from the pan angle";
    r.times.total_s = since(t0);
    return r;
  }
  if (first->success || options.pan_fallback_candidates <= 0 || photo_bgr.empty()) return *first;
  // The fallback: the best places of the rotation search within a few
  // degrees of the pan angle, each registered as if its pan had been
  // given, and the best placed of all kept (better_placed), with the gate's
  // rig trusted about the pan angle given, not the one found.
  auto label = [](const char* what, double pan) {
    char s[64];
    std::snprintf(s, sizeof s, "%s, pan %.1f deg", what, pan);
    return std::string(s);
  };
  std::vector<RegistrationReport::Candidate> weighed{candidate_of(*first, label("given", pan_deg))};
  // All on the columns the registrations from the window's two ends work
  // on (each place's own lies between): the result depends on what those
  // hold alone, as the first's on its window (the daemon registers a photo
  // once the lines cover the reach, docs/daemon.md).
  cv::Range cols(0, scan.cols);
  if (options.window_margin >= 0) {
    cols = placement_columns(scan, first->placement.transform, options.window_margin);
    for (const double end : {-1.0, 1.0})
      if (const auto p = predict_placement(scan, photo_bgr.size(), focal_px, mount,
                                           pan_deg + end * options.pan_fallback_window_deg)) {
        const cv::Range c = placement_columns(scan, p->transform, options.window_margin);
        cols = cv::Range(std::min(cols.start, c.start), std::max(cols.end, c.end));
      }
  }
  const Scan window = scan.columns(cols.start, cols.size());
  RegistrationReport best = std::move(*first);
  const Eigen::Matrix3d given = camera_from_laser(pan_deg, mount).linear();
  RegistrationOptions o = options;
  o.pan_fallback_candidates = 0;
  // Rotations a tilt apart give one pan, and a pan tried twice gives the
  // same registration: the places kept are half a degree apart at least.
  std::vector<double> tried{pan_deg};
  for (const Eigen::Matrix3d& R :
       search_rotations(window, photo_bgr, focal_px, 3 * options.pan_fallback_candidates + 3, mount,
                        PanWindow{pan_deg, options.pan_fallback_window_deg},
                        options.reflectance_edge_high.value_or(-1))) {
    if (int(tried.size()) > options.pan_fallback_candidates) break;
    const double pan = pan_of_rotation(R, mount);
    if (std::ranges::any_of(tried, [&](double t) { return pan_apart(t, pan) < 0.5; })) continue;
    tried.push_back(pan);
    std::optional<RegistrationReport> r = from_pan(pan, o, window, cols.start);
    if (!r) continue;
    if (r->camera) {
      r->turn_from_rig_deg = view_turn_deg(*r->camera, given);
      if (r->success && r->turn_from_rig_deg > o.gate_max_turn_from_rig_deg) {
        r->success = false;
        r->reason = "the camera is turned " + std::to_string(r->turn_from_rig_deg) +
                    " deg from where the rig's mount points it at the pan angle given (gate " +
                    std::to_string(o.gate_max_turn_from_rig_deg) + " deg)";
      }
    }
    weighed.push_back(candidate_of(*r, label("rotation search", pan)));
    if (better_placed(*r, best)) {
      best = std::move(*r);
      if (best.success && best.mean_edge_after_px >= 0 && best.mean_edge_after_px < 0.5) break;
    }
  }
  best.candidates = std::move(weighed);
  best.times.total_s = since(t0);  // every registration's
  return best;
}

namespace {

// How much better the camera lays the reflectance edges on the photo's than
// the same camera turned by a few cells would: the mean truncated distance
// of the turned cameras over the camera's own. A right camera sits in a
// sharp minimum; one in a wrong place, or over a photo of texture, does not.
double edge_contrast(const Scan& scan, const ReflectanceEdgeMaps& maps, const cv::Mat& valid,
                     const cv::Mat& photo_bgr, const TsaiCamera& cam) {
  const std::vector<Eigen::Vector3d> X =
      edge_points_3d(scan, maps, cells_in_view(scan, valid, photo_bgr, cam, maps.open));
  if (X.size() < 100) return -1;
  const double ppc = photo_pixels_per_cell(scan, cam);
  const PhotoEdgeMap map(photo_bgr, ppc, std::min(1.0, 2.0 / ppc));
  const double cap = 2 * ppc;
  auto score = [&](const TsaiCamera& c) {
    double sum = 0;
    for (const auto& P : X) {
      const auto p = c.project(P);
      sum += p ? map.distance(*p, cap) : cap;
    }
    return sum / X.size();
  };
  const double s0 = score(cam);
  double turned = 0;
  for (const TsaiCamera& c : turned_three_cells(scan, cam)) turned += score(c);
  return s0 > 1e-9 ? turned / 8 / s0 : -1;
}

}  // namespace

// The part of the grid that a matching inside `mask` reads: the mask's
// bounding box grown by more than the reach of the Harris filters, the
// non-maximum suppression, and the dfd windows with their search, so that
// every cell of the mask sees in the window what it sees in the whole grid.
// The window's corner is on an even cell, as gradient_image samples every
// second cell from the corner. The matching on it is then the matching on
// the whole grid (test MatchingOnTheWindowIsMatchingOnTheGrid).
cv::Rect matching_window(const cv::Mat& mask, const MatchOptions& m) {
  const cv::Rect box = cv::boundingRect(mask);
  if (box.empty()) return {0, 0, mask.cols, mask.rows};
  auto gauss = [](double sigma) { return int(std::ceil(4 * sigma)) + 1; };
  const int reach = gauss(m.harris_presmooth) + 1 + gauss(m.harris_sigma) + m.corner_spacing +
                    m.template_size + std::max(m.search_radius, m.iterative_radius) + 8;
  const int x0 = std::max(0, box.x - reach) & ~1, y0 = std::max(0, box.y - reach) & ~1;
  const int x1 = std::min(mask.cols, box.br().x + reach),
            y1 = std::min(mask.rows, box.br().y + reach);
  return {x0, y0, x1 - x0, y1 - y0};
}

// Section 5's matching (registration.hpp), on `window` of the grid: the
// corners and pairs are found in window cells and turned into grid cells
// for their 3D points.
std::vector<Correspondence> match_around(const Scan& scan, const cv::Mat& refl8_full,
                                         const cv::Mat& valid, const cv::Mat& rr_full,
                                         const cv::Mat& rr_mask, const TsaiCamera& cam,
                                         const MatchOptions& m, cv::Rect window) {
  const int half = m.template_size / 2;
  const cv::Mat mv_full = rr_mask & valid;
  const cv::Rect win = window.empty() ? matching_window(mv_full, m) : window;
  const cv::Point at = win.tl();  // window cell -> grid cell
  const cv::Mat refl8 = refl8_full(win), rr = rr_full(win), mv = mv_full(win);
  const cv::Mat g_r = gradient_image(refl8, mv), g_rr = gradient_image(rr, mv);
  const auto c_refl = harris_corners(refl8, mv, m);
  const auto c_rr =
      m.iterative_corner_to_corner ? harris_corners(rr, mv, m) : std::vector<cv::Point>{};
  std::vector<Correspondence> next;
  const double rad = m.iterative_radius;
  for (const cv::Point& p : c_refl) {
    double best = 1e9;
    cv::Point bq(-1, -1);
    auto consider = [&](cv::Point q) {
      const double d = dfd(g_r, mv, p, g_rr, mv, q, half);
      if (d >= 0 && d < best) {
        best = d;
        bq = q;
      }
    };
    if (m.iterative_corner_to_corner) {
      for (const cv::Point& q : c_rr)
        if (std::abs(q.x - p.x) <= rad && std::abs(q.y - p.y) <= rad) consider(q);
    } else {
      for (int dy = -int(rad); dy <= int(rad); ++dy)
        for (int dx = -int(rad); dx <= int(rad); ++dx) consider({p.x + dx, p.y + dy});
    }
    Eigen::Vector3d Xp, Xq;
    if (bq.x < 0 || !cell_point(scan, p + at, Xp)) continue;
    // In grid cells, so that the sub-cell position is rounded as on the grid.
    const cv::Point2d qs = refine_minimum(
        bq + at, best, [&](cv::Point q) { return dfd(g_r, mv, p, g_rr, mv, q - at, half); });
    if (!cell_point_at(scan, qs, Xq)) continue;
    const auto px = cam.project(Xq);
    if (!px) continue;
    next.push_back({Xp, *px});
  }
  return next;
}

namespace {

// Section 5 onward from a first camera and its control points: iterative
// re-matching on the re-projected red channel, the edge refinement, the
// report's figures and the quality gate.
// `rig_rotation` is the rotation the caller's prior gave, if any.
void finish_from_camera(const Scan& scan, const cv::Mat& refl8, const cv::Mat& valid,
                        const cv::Mat& photo_bgr, const RegistrationOptions& o,
                        const std::optional<TsaiCamera>& intrinsics,
                        const std::optional<Eigen::Matrix3d>& rig_rotation, TsaiCamera cam,
                        std::vector<Correspondence> final_pts, std::vector<uint8_t> final_mask,
                        PhotoEdgeCache& cache, RegistrationReport& rep) {
  cv::Mat rmask;
  const cv::Mat first = reproject_channel(scan, photo_bgr, cam, 2, &rmask);
  EdgeAgreement agree = edge_agreement(refl8, first, rmask & valid, cache.reflectance_high());
  double med = agree.median;
  rep.iterations.push_back({static_cast<int>(final_pts.size()), rep.inliers, med, true});

  // 4. Iterative calibration (section 5): corners in the reflectance and in
  // the re-projected red channel, matched to their best neighbour by dfd.
  auto t0 = Clock::now();
  cv::Mat rr = first, rr_mask = rmask;  // the current camera's re-projection
  for (int it = 0; it < o.max_iterations; ++it) {
    const std::vector<Correspondence> next =
        match_around(scan, refl8, valid, rr, rr_mask, cam, o.match);
    Calibration c2 = calibrate(next, photo_bgr.size(), o, intrinsics);
    if (!c2.camera) break;
    cv::Mat m2;
    const cv::Mat again = reproject_channel(scan, photo_bgr, *c2.camera, 2, &m2);
    const EdgeAgreement agree2 = edge_agreement(refl8, again, m2 & valid, cache.reflectance_high());
    const double med2 = agree2.median;
    // The median is coarse (distances between pixels); decide on the capped mean.
    const bool better = agree2.mean_capped >= 0 &&
                        (agree.mean_capped < 0 || agree2.mean_capped < agree.mean_capped - 1e-3);
    rep.iterations.push_back({static_cast<int>(next.size()), c2.num_inliers, med2, better});
    if (!better) break;
    cam = *c2.camera;
    rr = again;
    rr_mask = m2;
    med = med2;
    agree = agree2;
    final_pts = next;
    final_mask = c2.inliers;
    rep.inliers = c2.num_inliers;
  }
  rep.times.iterative_s = since(t0);
  if (o.edge_refinement) {
    t0 = Clock::now();
    const EdgeRefinement er =
        refine_on_edges(scan, refl8, valid, photo_bgr, cam, !intrinsics.has_value(), false, cache,
                        o.tsai.prior ? &*o.tsai.prior : nullptr, o.edge_prior_weight);
    auto& e = rep.edge_refinement;
    e.run = true;
    e.edges = er.edges;
    e.mean_before_px = er.mean_before_px;
    e.mean_after_px = er.mean_after_px;
    e.agreement_before = agree.mean_capped;
    e.agreement_after = er.agreement_after.mean_capped;
    e.accepted = er.message == "ok" && er.agreement_after.mean_capped >= 0 &&
                 (agree.mean_capped < 0 || er.agreement_after.mean_capped <=
                                               agree.mean_capped + o.edge_refinement_tolerance);
    if (e.accepted) {
      cam = er.camera;
      agree = er.agreement_after;
      med = agree.median;
      // The control points that agree with the refined camera are its
      // inliers: the gate's counts and rms are about the camera it passes.
      int n = 0;
      for (size_t i = 0; i < final_pts.size(); ++i) {
        final_mask[i] = reprojection_error(cam, final_pts[i]) <= o.ransac.threshold;
        n += final_mask[i];
      }
      rep.inliers = n;
    }
    rep.times.edge_refine_s = since(t0);
  }
  rep.camera = cam;
  rep.edge_contrast = edge_contrast(scan, cache.reflectance(refl8), valid, photo_bgr, cam);
  rep.exported = to_opencv(cam);
  rep.median_edge_after_px = med;
  rep.mean_edge_after_px = agree.mean_capped;
  if (rig_rotation) rep.turn_from_rig_deg = view_turn_deg(cam, *rig_rotation);
  {
    std::vector<Correspondence> in;
    for (size_t i = 0; i < final_pts.size(); ++i)
      if (final_mask[i]) in.push_back(final_pts[i]);
    double s = 0;
    std::vector<cv::Point2f> hull_pts;
    for (const auto& c : in) {
      s += std::pow(reprojection_error(cam, c), 2);
      hull_pts.emplace_back(float(c.pixel.x()), float(c.pixel.y()));
    }
    rep.rms_px = in.empty() ? 0 : std::sqrt(s / in.size());
    if (hull_pts.size() >= 3) {
      std::vector<cv::Point2f> hull;
      cv::convexHull(hull_pts, hull);
      rep.inlier_coverage = cv::contourArea(hull) / (double(photo_bgr.cols) * photo_bgr.rows);
    }
  }
  // 5. Quality gate.
  const double side = std::max(photo_bgr.cols, photo_bgr.rows);
  const double pp_offset = cam.principal_offset().norm();
  // The corner matches' and the edge distance's limits are waived for a
  // camera the intensities confirm (RegistrationOptions).
  const bool few_inliers = rep.inliers < o.gate_min_inliers;
  const bool small_cover = rep.inlier_coverage < o.gate_min_coverage;
  const bool high_rms = rep.rms_px > o.gate_max_rms_px;
  const bool far_edges =
      agree.mean_capped > o.gate_mean_edge_px && !(agree.mean_capped <= o.gate_mean_edge_sharp_px &&
                                                   rep.edge_contrast >= o.gate_sharp_edge_contrast);
  bool confirmed = false;
  if ((few_inliers || small_cover || high_rms || far_edges) &&
      o.gate_confirm_intensity_contrast > 0 && rep.edge_contrast >= o.gate_confirm_edge_contrast &&
      rep.inliers >= o.gate_confirm_inlier_fraction * o.gate_min_inliers) {
    rep.intensity_contrast = intensity_contrast(scan, refl8, valid, photo_bgr, cam);
    confirmed = rep.intensity_contrast >= o.gate_confirm_intensity_contrast;
  }
  if (med < 0) {
    rep.reason = "no edges to compare after calibration";
  } else if (rep.turn_from_rig_deg > o.gate_max_turn_from_rig_deg) {
    rep.reason = "the camera is turned " + std::to_string(rep.turn_from_rig_deg) +
                 " deg from where the rig's mount points it (gate " +
                 std::to_string(o.gate_max_turn_from_rig_deg) + " deg)";
  } else if (!intrinsics && pp_offset > o.gate_max_principal_offset * side) {
    rep.reason = "the principal point is " + std::to_string(pp_offset) +
                 " px from the photo's centre (gate " +
                 std::to_string(o.gate_max_principal_offset * side) + " px)";
  } else if (!confirmed && few_inliers) {
    rep.reason = "too few inliers (" + std::to_string(rep.inliers) + " < " +
                 std::to_string(o.gate_min_inliers) + ")";
  } else if (!confirmed && small_cover) {
    rep.reason = "control points cover only " + std::to_string(int(100 * rep.inlier_coverage)) +
                 "% of the photo (gate " + std::to_string(int(100 * o.gate_min_coverage)) + "%)";
  } else if (!confirmed && high_rms) {
    rep.reason = "reprojection rms " + std::to_string(rep.rms_px) + " px above the gate of " +
                 std::to_string(o.gate_max_rms_px) + " px";
  } else if (rep.edge_contrast >= 0 && rep.edge_contrast < o.gate_min_edge_contrast) {
    rep.reason = "the camera is no better than itself turned by three cells (edge contrast " +
                 std::to_string(rep.edge_contrast) + " < " +
                 std::to_string(o.gate_min_edge_contrast) + "): a photo of another place?";
  } else if (!confirmed && far_edges) {
    rep.reason = "mean edge distance " + std::to_string(agree.mean_capped) +
                 " px above the gate of " + std::to_string(o.gate_mean_edge_px) + " px";
  } else if (med > o.gate_median_edge_px) {
    rep.reason = "median edge distance " + std::to_string(med) + " px above the gate of " +
                 std::to_string(o.gate_median_edge_px) + " px (photo of another place?)";
  } else {
    rep.success = true;
    rep.reason = "registered: median edge distance " + std::to_string(med) + " px, " +
                 std::to_string(rep.inliers) + " inliers";
    if (confirmed)
      rep.reason += " (below the corner or edge limits, confirmed by the intensities: contrast " +
                    std::to_string(rep.intensity_contrast) + ")";
  }
}

// The paper's way: rescaling, matching, calibration, then section 5 on.
// `used` is the prior the calibration had (what the rig says, or what the
// rescaling implies).
RegistrationReport register_planar(const Scan& scan, const cv::Mat& photo_bgr,
                                   const Placement& placement, const RegistrationOptions& opt,
                                   const std::optional<TsaiCamera>& intrinsics,
                                   std::optional<CameraPrior>& used, PhotoEdgeCache& cache) {
  used = opt.tsai.prior;
  RegistrationReport rep;
  rep.placement = placement;
  const auto t_all = Clock::now();
  if (photo_bgr.empty() || scan.rows < 8 || scan.cols < 8) {
    rep.reason = "empty photo or scan";
    return rep;
  }
  const cv::Mat& refl8 = cache.feature(scan);
  const cv::Mat& valid = cache.valid(scan);
  const cv::Size grid(scan.cols, scan.rows);

  // 1. Rescaling.
  auto t0 = Clock::now();
  rep.rescale = rescale(refl8, photo_bgr, placement.transform, opt.rescale);
  rep.times.rescale_s = since(t0);
  if (rep.rescale.mean_distance_after_px <= 0) {
    rep.reason = "rescaling failed: " + rep.rescale.message;
    rep.times.total_s = since(t_all);
    return rep;
  }
  const PlanarTransform& T = rep.rescale.transform;

  // 2. Point matching on gradient images, photo warped into the scan grid.
  t0 = Clock::now();
  const cv::Mat red = channel_of(photo_bgr, 2);
  cv::Mat wmask;
  const cv::Mat warped = warp_to_reflectance(red, T, grid, &wmask);
  cv::Mat both = wmask & valid;
  rep.median_edge_before_px = median_edge_distance(refl8, warped, both, cache.reflectance_high());
  const cv::Mat g_refl = gradient_image(refl8, both), g_photo = gradient_image(warped, both);
  const auto corners = harris_corners(refl8, both, opt.match);
  rep.corners = static_cast<int>(corners.size());
  const int half = opt.match.template_size / 2;
  std::vector<cv::Point2d> from, at;
  std::vector<double> score;
  for (const cv::Point& p : corners) {
    double best = 1e9;
    cv::Point bq;
    for (int dy = -opt.match.search_radius; dy <= opt.match.search_radius; ++dy)
      for (int dx = -opt.match.search_radius; dx <= opt.match.search_radius; ++dx) {
        const cv::Point q(p.x + dx, p.y + dy);
        const double d = dfd(g_refl, both, p, g_photo, wmask, q, half);
        if (d >= 0 && d < best) {
          best = d;
          bq = q;
        }
      }
    if (best > 1) continue;
    from.emplace_back(p);
    at.push_back(refine_minimum(
        bq, best, [&](cv::Point q) { return dfd(g_refl, both, p, g_photo, wmask, q, half); }));
    score.push_back(best);
  }
  rep.matches_raw = static_cast<int>(at.size());
  const auto kept = filter_matches(from, at, score, opt.match, &rep.matches_after_cluster_filter);
  rep.matches_after_displacement_filter = static_cast<int>(kept.size());
  std::vector<Correspondence> pts;
  for (int i : kept) {
    Match m;
    m.reflectance = from[i];
    // The feature sits at `at` in the warped photo; its photo pixel follows.
    m.photo = T.to_photo(at[i]);
    m.dfd = score[i];
    if (!cell_point(scan, cv::Point(from[i]), m.laser)) continue;
    rep.matches.push_back(m);
    pts.push_back({m.laser, {m.photo.x, m.photo.y}});
  }
  rep.times.matching_s = since(t0);

  // 3. Calibration in RANSAC.
  t0 = Clock::now();
  RegistrationOptions o = opt;
  if (o.assume_camera_on_scanner && !intrinsics) {
    CameraPrior prior = o.tsai.prior.value_or(CameraPrior{});
    if (!prior.centre_laser) {
      prior.centre_laser = Eigen::Vector3d::Zero();
      prior.centre_sigma_m = o.default_centre_sigma_m;
    }
    const GridAngles ga(scan);
    if (!prior.focal_px) {
      // Photo pixels per cell over the cell's angle.
      prior.focal_px = std::sqrt(T.sx * T.sy / (ga.az_step * ga.el_step));
      prior.focal_sigma_rel = o.rescaled_focal_sigma_rel;
    }
    if (!prior.rotation) {
      // The rescaled transform says where the photo looks: its centre's
      // direction and which way its x axis runs in the panorama.
      const double w = photo_bgr.cols, h = photo_bgr.rows;
      const Eigen::Vector3d z = ga.direction(T.to_reflectance({w / 2, h / 2})).normalized();
      Eigen::Vector3d x = ga.direction(T.to_reflectance({w / 2 + w / 8, h / 2})) - z;
      x = (x - x.dot(z) * z).normalized();
      Eigen::Matrix3d R;
      R.row(0) = x.transpose();
      R.row(1) = z.cross(x).transpose();
      R.row(2) = z.transpose();
      if (R.allFinite()) prior.rotation = R;
    }
    o.tsai.prior = prior;
  }
  used = o.tsai.prior;
  Calibration cal = calibrate(pts, photo_bgr.size(), o, intrinsics);
  rep.times.calibration_s = since(t0);
  rep.ransac_stop = cal.stop;
  rep.ransac_trials = cal.trials;
  if (!cal.camera) {
    rep.reason = "calibration failed: " + std::to_string(pts.size()) + " matches; " + cal.message;
    rep.times.total_s = since(t_all);
    return rep;
  }
  rep.inlier_mask = cal.inliers;
  rep.inliers = cal.num_inliers;
  finish_from_camera(scan, refl8, valid, photo_bgr, o, intrinsics,
                     opt.tsai.prior ? opt.tsai.prior->rotation : std::nullopt, *cal.camera, pts,
                     cal.inliers, cache, rep);
  rep.times.total_s = since(t_all);
  return rep;
}

// The rig's rough camera from a prior that says where it looks.
std::optional<TsaiCamera> rough_camera(const std::optional<CameraPrior>& prior, cv::Size photo,
                                       const std::optional<TsaiCamera>& intrinsics) {
  if (!prior || !prior->rotation || !(prior->focal_px || intrinsics)) return std::nullopt;
  TsaiCamera c;
  if (intrinsics) {
    c = *intrinsics;
  } else {
    c.f = *prior->focal_px;
    c.cx = (photo.width - 1) / 2.0;
    c.cy = (photo.height - 1) / 2.0;
  }
  c.width = photo.width;
  c.height = photo.height;
  c.R = *prior->rotation;
  c.T = -c.R * prior->centre_laser.value_or(Eigen::Vector3d::Zero());
  return c;
}

RegistrationReport::Candidate candidate_of(const RegistrationReport& r, std::string source) {
  RegistrationReport::Candidate c;
  c.source = std::move(source);
  c.success = r.success;
  c.reason = r.reason;
  c.camera = r.camera;
  c.inliers = r.inliers;
  c.inlier_coverage = r.inlier_coverage;
  c.rms_px = r.rms_px;
  c.edge_contrast = r.edge_contrast;
  c.intensity_contrast = r.intensity_contrast;
  c.mean_edge_px = r.mean_edge_after_px;
  c.edge_fit_px = r.edge_fit_px;
  c.turn_from_rig_deg = r.turn_from_rig_deg;
  return c;
}

}  // namespace

namespace {

RegistrationReport register_photo_on(const Scan& scan, const cv::Mat& photo_bgr,
                                     const Placement& placement, const RegistrationOptions& opt,
                                     const std::optional<TsaiCamera>& intrinsics) {
  const auto t_all = Clock::now();
  std::optional<CameraPrior> used;
  PhotoEdgeCache cache(photo_bgr, opt.reflectance_edge_high.value_or(-1));
  RegistrationReport rep =
      register_planar(scan, photo_bgr, placement, opt, intrinsics, used, cache);
  if (photo_bgr.empty()) return rep;
  // Beyond the paper: the rig's camera (or the one the rescaling implies),
  // turned to where the reflectance edges fit the photo's. Always with a
  // prior that gives where the camera points, and as a fallback otherwise.
  if (rep.camera) {
    rep.edge_fit_px =
        edge_fit(scan, cache.feature(scan), cache.valid(scan), photo_bgr, *rep.camera, cache);
    rep.times.total_s = since(t_all);
  }
  // The rotation may be the rig's or the one the rescaling implies (a
  // rectangle, a place found in the panorama).
  const bool compare = opt.pose_search_compare && used && used->rotation;
  if (rep.success ? !compare : !opt.pose_search_fallback) return rep;
  const auto rough = rough_camera(used, photo_bgr.size(), intrinsics);
  if (!rough) return rep;
  const auto t0 = Clock::now();
  const cv::Mat &refl8 = cache.feature(scan), &valid = cache.valid(scan);
  PoseSearchOptions po = opt.pose_search;
  if (intrinsics) {
    po.focal_rel = 0;
    po.refine_focal = false;
  }
  const PoseSearch ps = search_pose_on_edges(scan, refl8, valid, photo_bgr, *rough, po, cache,
                                             used ? &*used : nullptr, opt.edge_prior_weight);
  rep.pose_search.run = true;
  rep.pose_search.score_before_px = ps.score_before_px;
  rep.pose_search.score_after_px = ps.score_after_px;
  auto finish_times = [&](RegistrationReport& r) {
    r.times.pose_search_s = since(t0);
    r.times.total_s = since(t_all);
  };
  if (ps.message != "ok") {
    if (!rep.success) rep.reason += "; pose search from the rig's camera: " + ps.message;
    finish_times(rep);
    return rep;
  }
  // The pose search's camera is final: it is refined on the photo's edges
  // already, and a section-5 recalibration from a few dozen matches a few
  // pixels apart moved it away from the truth more often than towards it
  // (bench, stations 1000-1011). Its matches only feed the gate.
  RegistrationOptions o = opt;
  o.tsai.prior = used;
  o.max_iterations = 0;
  o.edge_refinement = false;
  RegistrationReport alt = rep;  // the placement, rescaling and first matching stay on record
  alt.iterations.clear();
  alt.edge_refinement = {};
  alt.success = false;
  cv::Mat rmask;
  const cv::Mat rr = reproject_channel(scan, photo_bgr, ps.camera, 2, &rmask);
  const std::vector<Correspondence> pts =
      match_around(scan, refl8, valid, rr, rmask, ps.camera, o.match);
  std::vector<uint8_t> mask(pts.size());
  alt.inliers = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    mask[i] = reprojection_error(ps.camera, pts[i]) <= o.ransac.threshold;
    alt.inliers += mask[i];
  }
  finish_from_camera(scan, refl8, valid, photo_bgr, o, intrinsics,
                     opt.tsai.prior ? opt.tsai.prior->rotation : std::nullopt, ps.camera, pts, mask,
                     cache, alt);
  // The stages before it are the planar path's; its own gate counts in
  // the pose search's time.
  alt.times.iterative_s = rep.times.iterative_s;
  alt.times.edge_refine_s = rep.times.edge_refine_s;
  alt.pose_search.used = true;
  // Of two that pass (or two that fail), the one whose reflectance edges
  // lie closer to the photo's edges of their own direction wins.
  alt.edge_fit_px = edge_fit(scan, refl8, valid, photo_bgr, *alt.camera, cache);
  const double fit_planar = rep.edge_fit_px, fit_search = alt.edge_fit_px;
  const std::vector<RegistrationReport::Candidate> weighed{candidate_of(rep, "planar"),
                                                           candidate_of(alt, "pose search")};
  rep.candidates = alt.candidates = weighed;
  const bool closer = fit_search >= 0 && (fit_planar < 0 || fit_search < fit_planar);
  // Of two that fail, one turned further from the rig's rotation than the
  // gate trusts it loses to one within it, whatever their fits: the rig is
  // right that far, and outside it the edges have found another place.
  auto within_turn = [&](const RegistrationReport& r) {
    return r.turn_from_rig_deg < 0 || r.turn_from_rig_deg <= opt.gate_max_turn_from_rig_deg;
  };
  const bool by_turn = within_turn(alt) != within_turn(rep);
  const bool take_search = alt.success   ? !rep.success || closer
                           : rep.success ? false
                           : by_turn     ? within_turn(alt)
                                         : closer;
  if (take_search) {
    if (!alt.success)
      alt.reason = std::string("pose search from the rig's camera (") +
                   (by_turn ? "the planar camera is turned further than the gate trusts"
                            : "its edges fit closer") +
                   "): " + alt.reason + "; the planar camera: " + rep.reason;
    else
      alt.reason =
          (rep.success
               ? "from the pose search (edge fit " + std::to_string(fit_search) +
                     " px against the planar camera's " + std::to_string(fit_planar) + " px); "
               : "from the pose search (the planar rescaling's camera failed: " + rep.reason +
                     "); ") +
          alt.reason;
    finish_times(alt);
    return alt;
  }
  if (!rep.success) rep.reason += "; pose search from the rig's camera: " + alt.reason;
  finish_times(rep);
  return rep;
}

}  // namespace

double reflectance_edge_threshold(const Scan& scan) {
  // Without the speckle's floor: measured with it, the none modes (which
  // take this threshold) did no better (docs/registration.md, Known limits).
  return canny_high_threshold(feature_image(scan), 0.10);
}

cv::Range placement_columns(const Scan& scan, const PlanarTransform& t, double margin) {
  double lo = 1e18, hi = -1e18;
  for (const cv::Point2d& q : t.photo_outline_in_reflectance()) {
    lo = std::min(lo, q.x);
    hi = std::max(hi, q.x);
  }
  if (!(hi > lo)) return {0, scan.cols};
  const double w = hi - lo;
  const int a = std::clamp(int(std::floor(lo - margin * w)), 0, scan.cols);
  const int b = std::clamp(int(std::ceil(hi + margin * w)) + 1, 0, scan.cols);
  return b - a >= 16 ? cv::Range(a, b) : cv::Range(0, scan.cols);
}

namespace {

// The finer grid's factor for a placement: photo pixels per cell over the
// target, to the nearest whole number, 1 to 4. Cells far from square (a
// multi-beam lidar's rows are three times its columns' step) stay as they
// are: a grid finer both ways does not make them square, and measured it
// moved such photos further off (docs/registration.md).
int grid_factor(const Placement& placement, const RegistrationOptions& opt) {
  if (!(opt.target_cell_px > 0)) return 1;
  const double sx = std::abs(placement.transform.sx), sy = std::abs(placement.transform.sy);
  const double cell_px = std::sqrt(sx * sy);
  if (!std::isfinite(cell_px) || std::max(sx, sy) > 1.5 * std::min(sx, sy)) return 1;
  return int(std::clamp(std::lround(cell_px / opt.target_cell_px), 1L, 4L));
}

// A grid position (col, row) on a grid `k` times finer, and back.
cv::Point2d to_finer(const cv::Point2d& p, int k) {
  return {(p.x + 0.5) * k - 0.5, (p.y + 0.5) * k - 0.5};
}
cv::Point2d to_coarser(const cv::Point2d& p, int k) {
  return {(p.x + 0.5) / k - 0.5, (p.y + 0.5) / k - 0.5};
}

// register_photo_on, on the scan's grid made finer where the scan is
// coarse for the photo; what is in reflectance pixels comes back on the
// scan's own grid (the cameras are in the laser frame and need no change).
RegistrationReport register_on_grid(const Scan& scan, const cv::Mat& photo_bgr,
                                    const Placement& placement, const RegistrationOptions& opt,
                                    const std::optional<TsaiCamera>& intrinsics) {
  const int k = grid_factor(placement, opt);
  if (k == 1) return register_photo_on(scan, photo_bgr, placement, opt, intrinsics);
  Placement fine = placement;
  fine.transform.rect_centre = to_finer(placement.transform.rect_centre, k);
  fine.transform.sx /= k;
  fine.transform.sy /= k;
  RegistrationReport rep = register_photo_on(scan.upsampled(k), photo_bgr, fine, opt, intrinsics);
  rep.grid_upsampling = k;
  move_grid(
      rep, [k](const cv::Point2d& p) { return to_coarser(p, k); }, k);
  return rep;
}

}  // namespace

RegistrationReport register_photo(const Scan& scan, const cv::Mat& photo_bgr,
                                  const Placement& placement, const RegistrationOptions& opt,
                                  const std::optional<TsaiCamera>& intrinsics) {
  const cv::Range cols = opt.window_margin < 0
                             ? cv::Range(0, scan.cols)
                             : placement_columns(scan, placement.transform, opt.window_margin);
  if (cols.start == 0 && cols.end == scan.cols)
    return register_on_grid(scan, photo_bgr, placement, opt, intrinsics);
  // What is in reflectance pixels is moved back to the whole scan's columns.
  Placement local = placement;
  local.transform.rect_centre.x -= cols.start;
  RegistrationReport rep =
      register_on_grid(scan.columns(cols.start, cols.size()), photo_bgr, local, opt, intrinsics);
  move_columns(rep, cols.start);
  return rep;
}

struct EdgeFitObjective::Impl {
  cv::Mat photo;  // owned: the cache refers to it
  mutable PhotoEdgeCache cache;
  OrientedEdges oe;
  double ppc = 1;
  explicit Impl(const cv::Mat& p) : photo(p), cache(photo) {}
};

EdgeFitObjective::EdgeFitObjective(const Scan& scan, const cv::Mat& photo_bgr,
                                   const TsaiCamera& cam)
    : impl_(std::make_unique<Impl>(photo_bgr)) {
  if (photo_bgr.empty() || scan.rows < 8 || scan.cols < 8) return;
  Impl& m = *impl_;
  const cv::Mat &refl8 = m.cache.feature(scan), &valid = m.cache.valid(scan);
  m.oe = edges_in_view(scan, m.cache.reflectance(refl8), valid, m.photo, cam);
  m.ppc = photo_pixels_per_cell(scan, cam);
  if (!m.oe.X.empty()) m.cache.full(m.ppc);
}
EdgeFitObjective::~EdgeFitObjective() = default;
EdgeFitObjective::EdgeFitObjective(EdgeFitObjective&&) noexcept = default;

int EdgeFitObjective::edges() const { return static_cast<int>(impl_->oe.X.size()); }
const std::vector<Eigen::Vector3d>& EdgeFitObjective::points() const { return impl_->oe.X; }
double EdgeFitObjective::pixels_per_cell() const { return impl_->ppc; }

void EdgeFitObjective::distances(const TsaiCamera& cam, double cap, double* out) const {
  const Impl& m = *impl_;
  if (m.oe.X.empty()) return;
  const OrientedPhotoEdgeMap& edges = m.cache.full(m.ppc);
  for (size_t i = 0; i < m.oe.X.size(); ++i) {
    const auto p = cam.project(m.oe.X[i]);
    out[i] = p ? edges.distance(*p, m.oe.bin[i], cap) : cap;
  }
}

CameraCheck check_camera(const Scan& scan, const cv::Mat& photo_bgr, const TsaiCamera& cam) {
  CameraCheck out;
  if (photo_bgr.empty() || scan.rows < 8 || scan.cols < 8) return out;
  PhotoEdgeCache cache(photo_bgr);
  const cv::Mat &refl8 = cache.feature(scan), &valid = cache.valid(scan);
  cv::Mat mask;
  const cv::Mat red = reproject_channel(scan, photo_bgr, cam, 2, &mask);
  const EdgeAgreement a = edge_agreement(refl8, red, mask & valid);
  out.median_edge_px = a.median;
  out.mean_edge_px = a.mean_capped;
  out.edge_contrast = edge_contrast(scan, cache.reflectance(refl8), valid, photo_bgr, cam);
  out.edge_fit_px = edge_fit(scan, refl8, valid, photo_bgr, cam, cache);
  return out;
}

cv::Mat draw_edge_overlay(const cv::Mat& refl8, const cv::Mat& other8, const cv::Mat& mask) {
  cv::Mat out(refl8.size(), CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Mat er = auto_canny(refl8, 0.10, 0.5), eo = floor_canny(other8, 0.5);
  out.setTo(cv::Scalar(235, 235, 235), mask == 0);
  out.setTo(cv::Scalar(0, 140, 255), eo & mask);  // photo edges: orange
  out.setTo(cv::Scalar(0, 0, 0), er);             // reflectance edges: black
  return out;
}

cv::Mat draw_matches(const cv::Mat& refl8, const cv::Mat& photo_bgr, const std::vector<Match>& ms,
                     const std::vector<uint8_t>& inl) {
  // Reflectance area around the matches, scaled to the photo's height.
  cv::Rect box(0, 0, refl8.cols, refl8.rows);
  if (!ms.empty()) {
    std::vector<cv::Point2f> p;
    for (const auto& m : ms) p.emplace_back(m.reflectance);
    box = cv::boundingRect(p);
    box.x -= 20;
    box.y -= 20;
    box.width += 40;
    box.height += 40;
    box &= cv::Rect(0, 0, refl8.cols, refl8.rows);
  }
  const double s = double(photo_bgr.rows) / box.height;
  cv::Mat left, left3;
  cv::resize(refl8(box), left, cv::Size(), s, s, cv::INTER_NEAREST);
  cv::cvtColor(left, left3, cv::COLOR_GRAY2BGR);
  cv::Mat out;
  cv::Mat right = photo_bgr.channels() == 3 ? photo_bgr : cv::Mat();
  if (right.empty()) cv::cvtColor(photo_bgr, right, cv::COLOR_GRAY2BGR);
  cv::hconcat(left3, right, out);
  for (size_t i = 0; i < ms.size(); ++i) {
    const cv::Point a((ms[i].reflectance.x - box.x) * s, (ms[i].reflectance.y - box.y) * s);
    const cv::Point b(int(ms[i].photo.x) + left3.cols, int(ms[i].photo.y));
    const cv::Scalar col = i < inl.size() && inl[i] ? cv::Scalar(0, 200, 0) : cv::Scalar(0, 0, 255);
    cv::line(out, a, b, col, 1, cv::LINE_AA);
    cv::circle(out, a, 4, col, 1, cv::LINE_AA);
    cv::circle(out, b, 4, col, 1, cv::LINE_AA);
  }
  return out;
}

}  // namespace scanrig
