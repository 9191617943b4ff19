#include "core/rescale.hpp"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

namespace scanrig {

cv::Point2d PlanarTransform::to_photo(const cv::Point2d& p) const {
  const double dx = p.x - rect_centre.x, dy = p.y - rect_centre.y;
  const double c = std::cos(angle_rad), s = std::sin(angle_rad);
  return {photo_size.width / 2.0 + tx + sx * (c * dx - s * dy),
          photo_size.height / 2.0 + ty + sy * (s * dx + c * dy)};
}

cv::Point2d PlanarTransform::to_reflectance(const cv::Point2d& q) const {
  const double a = (q.x - photo_size.width / 2.0 - tx) / sx,
               b = (q.y - photo_size.height / 2.0 - ty) / sy;
  const double c = std::cos(angle_rad), s = std::sin(angle_rad);
  return {rect_centre.x + c * a + s * b, rect_centre.y - s * a + c * b};
}

PlanarTransform PlanarTransform::from_rect(const cv::Rect2d& rect, cv::Size photo_size,
                                           double angle_rad) {
  PlanarTransform t;
  t.rect_centre = {rect.x + rect.width / 2, rect.y + rect.height / 2};
  t.photo_size = photo_size;
  t.angle_rad = angle_rad;
  // A turned photo (portrait mounted on its side) spans the rect with its
  // other side.
  const bool swap = std::abs(std::sin(angle_rad)) > 0.7;
  t.sx = photo_size.width / (swap ? rect.height : rect.width);
  t.sy = photo_size.height / (swap ? rect.width : rect.height);
  return t;
}

std::vector<cv::Point2d> PlanarTransform::photo_outline_in_reflectance() const {
  const double w = photo_size.width, h = photo_size.height;
  return {to_reflectance({0, 0}), to_reflectance({w, 0}), to_reflectance({w, h}),
          to_reflectance({0, h})};
}

namespace {

struct Gradients {
  cv::Mat gx, gy;
};

Gradients smoothed_gradients(const cv::Mat& grey8) {
  cv::Mat blurred;
  Gradients g;
  cv::GaussianBlur(grey8, blurred, cv::Size(0, 0), 1.2);
  cv::Sobel(blurred, g.gx, CV_16S, 1, 0);
  cv::Sobel(blurred, g.gy, CV_16S, 0, 1);
  return g;
}

// The floor of the high threshold: a step of about one grey level per pixel.
constexpr double kCannyFloor = 8.0;

// The strongest `edge_fraction` of the pixels seed edges, so speckle and
// fine texture do not; -1 for an image too small to tell.
double high_threshold(const Gradients& g, double edge_fraction, double noise_factor) {
  cv::Mat fx, fy, mag;
  g.gx.convertTo(fx, CV_32F);
  g.gy.convertTo(fy, CV_32F);
  cv::magnitude(fx, fy, mag);
  std::vector<float> v;
  v.reserve(mag.total() / 4 + 1);
  for (int r = 0; r < mag.rows; r += 2)
    for (int c = 0; c < mag.cols; c += 2) v.push_back(mag.at<float>(r, c));
  if (v.size() < 20) return -1;
  const size_t k = std::min(v.size() - 1, static_cast<size_t>((1 - edge_fraction) * v.size()));
  std::nth_element(v.begin(), v.begin() + k, v.end());
  double high = std::max(kCannyFloor, double(v[k]));
  if (noise_factor > 0) {
    // (canny_high_threshold in rescale.hpp says why.)
    std::erase(v, 0.f);
    if (v.size() >= 20) {
      std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
      high = std::max(high, noise_factor * double(v[v.size() / 2]));
    }
  }
  return high;
}

cv::Mat canny_of(const Gradients& g, double high, double low_ratio) {
  if (high <= 0) return cv::Mat::zeros(g.gx.size(), CV_8U);
  cv::Mat edges;
  cv::Canny(g.gx, g.gy, edges, low_ratio * high, high, true);
  return edges;
}

}  // namespace

double canny_high_threshold(const cv::Mat& grey8, double edge_fraction, double noise_factor) {
  return high_threshold(smoothed_gradients(grey8), edge_fraction, noise_factor);
}

cv::Mat canny_at(const cv::Mat& grey8, double high, double low_ratio) {
  return canny_of(smoothed_gradients(grey8), high, low_ratio);
}

cv::Mat auto_canny(const cv::Mat& grey8, double edge_fraction, double low_ratio,
                   double noise_factor) {
  // Thresholds from the image's own gradients.
  const Gradients g = smoothed_gradients(grey8);
  return canny_of(g, high_threshold(g, edge_fraction, noise_factor), low_ratio);
}

cv::Mat floor_canny(const cv::Mat& grey8, double low_ratio) {
  const Gradients g = smoothed_gradients(grey8);
  cv::Mat edges;
  cv::Canny(g.gx, g.gy, edges, low_ratio * kCannyFloor, kCannyFloor, true);
  return edges;
}

double chamfer_cost(const std::vector<cv::Point2f>& refl_edges, const cv::Mat& dist,
                    const PlanarTransform& t, double photo_scale, double cap, double min_inside) {
  double sum = 0;
  int inside = 0;
  for (const cv::Point2f& p : refl_edges) {
    const cv::Point2d q = t.to_photo(p) * photo_scale;
    const int u = static_cast<int>(std::lround(q.x)), v = static_cast<int>(std::lround(q.y));
    if (u < 0 || v < 0 || u >= dist.cols || v >= dist.rows) continue;
    sum += std::min<double>(dist.at<float>(v, u), cap);
    ++inside;
  }
  if (refl_edges.empty() || inside < min_inside * refl_edges.size() || inside < 20) return -1;
  return sum / inside;
}

double backward_chamfer_cost(const std::vector<cv::Point2f>& photo_edges, const cv::Mat& refl_dist,
                             cv::Point origin, const PlanarTransform& t, double cap,
                             bool outside_costs_cap) {
  double sum = 0;
  int n = 0;
  for (const cv::Point2f& q : photo_edges) {
    const cv::Point2d p = t.to_reflectance(q);
    const int c = int(std::lround(p.x)) - origin.x, r = int(std::lround(p.y)) - origin.y;
    if (c < 0 || r < 0 || c >= refl_dist.cols || r >= refl_dist.rows) {
      if (outside_costs_cap) {
        sum += cap;
        ++n;
      }
      continue;
    }
    sum += std::min<double>(refl_dist.at<float>(r, c), cap);
    ++n;
  }
  return n < 20 ? -1 : sum / n;
}

namespace {

struct Level {
  std::vector<cv::Point2f> edges;        // reflectance edge points at this level
  cv::Mat dist;                          // photo distance transform at this level's photo scale
  std::vector<cv::Point2f> photo_edges;  // photo edge points, full-resolution photo pixels
  cv::Mat refl_dist;                     // reflectance distance transform at this level
  cv::Point refl_origin;                 // level coordinates of refl_dist's (0, 0)
  double photo_scale = 1;                // photo pixels (full) -> dist pixels
  double refl_scale = 1;                 // reflectance pixels (full) -> level pixels
};

PlanarTransform at_level(const PlanarTransform& t, double refl_scale) {
  // Same mapping with reflectance coordinates scaled by refl_scale.
  PlanarTransform o = t;
  o.rect_centre = t.rect_centre * refl_scale;
  o.sx = t.sx / refl_scale;
  o.sy = t.sy / refl_scale;
  return o;
}

}  // namespace

cv::Size resized_size(cv::Size size, double scale) {
  return {cv::saturate_cast<int>(size.width * scale), cv::saturate_cast<int>(size.height * scale)};
}

bool resizes_to_nothing(cv::Size size, double scale) {
  const cv::Size s = resized_size(size, scale);
  return s.width < 1 || s.height < 1;
}

RescaleResult rescale(const cv::Mat& reflectance8, const cv::Mat& photo_bgr,
                      const PlanarTransform& initial, const RescaleOptions& opt) {
  RescaleResult res;
  res.transform = initial;
  cv::Mat photo_grey;
  if (photo_bgr.channels() == 3)
    cv::cvtColor(photo_bgr, photo_grey, cv::COLOR_BGR2GRAY);
  else
    photo_grey = photo_bgr;
  // The region of the reflectance image the photo may cover: the initial
  // outline's bounding box, grown by the margin.
  const auto outline = initial.photo_outline_in_reflectance();
  cv::Rect2d box = cv::boundingRect(std::vector<cv::Point2f>(outline.begin(), outline.end()));
  box.x -= box.width * opt.margin / 2;
  box.y -= box.height * opt.margin / 2;
  box.width *= 1 + opt.margin;
  box.height *= 1 + opt.margin;
  const cv::Rect roi = cv::Rect(box) & cv::Rect(0, 0, reflectance8.cols, reflectance8.rows);
  if (roi.area() < 100) {
    res.message = "the photo's predicted area lies outside the scan";
    return res;
  }
  // Photo pixels per reflectance pixel, to bring the photo to the
  // reflectance's resolution first.
  const double base_scale = 1.0 / std::sqrt(initial.sx * initial.sy);
  std::vector<Level> levels;
  for (int L = std::max(1, opt.pyramid_levels) - 1; L >= 0; --L) {
    Level lv;
    lv.refl_scale = 1.0 / (1 << L);
    lv.photo_scale = base_scale * lv.refl_scale;
    cv::Mat refl_l, photo_l;
    // A photo of a few pixels (or one placed over a few thousand cells)
    // has nothing left at the scan's resolution.
    if (resizes_to_nothing(photo_grey.size(), lv.photo_scale)) {
      const cv::Size photo_size = resized_size(photo_grey.size(), lv.photo_scale);
      res.message = "the photo is " + std::to_string(photo_size.width) + " x " +
                    std::to_string(photo_size.height) +
                    " pixels at the scan's resolution: too small to rescale";
      return res;
    }
    cv::resize(reflectance8(roi), refl_l, cv::Size(), lv.refl_scale, lv.refl_scale, cv::INTER_AREA);
    cv::resize(photo_grey, photo_l, cv::Size(), lv.photo_scale, lv.photo_scale, cv::INTER_AREA);
    const cv::Mat e_refl = auto_canny(refl_l, opt.edge_fraction, opt.canny_low_ratio);
    const cv::Mat e_photo = auto_canny(photo_l, opt.edge_fraction, opt.canny_low_ratio);
    cv::Mat inv = e_photo == 0;
    cv::distanceTransform(inv, lv.dist, cv::DIST_L2, 3);
    cv::distanceTransform(e_refl == 0, lv.refl_dist, cv::DIST_L2, 3);
    lv.refl_origin =
        cv::Point(int(std::lround(roi.x * lv.refl_scale)), int(std::lround(roi.y * lv.refl_scale)));
    // Photo edges, thinned to a few thousand for the backward term.
    const int step = std::max(1, cv::countNonZero(e_photo) / 4000);
    int k = 0;
    for (int r = 0; r < e_photo.rows; ++r)
      for (int c = 0; c < e_photo.cols; ++c)
        if (e_photo.at<uint8_t>(r, c) && k++ % step == 0)
          lv.photo_edges.emplace_back(float(c / lv.photo_scale), float(r / lv.photo_scale));
    for (int r = 0; r < e_refl.rows; ++r)
      for (int c = 0; c < e_refl.cols; ++c)
        if (e_refl.at<uint8_t>(r, c))
          lv.edges.emplace_back(float(c + roi.x * lv.refl_scale), float(r + roi.y * lv.refl_scale));
    if (L == 0) {
      res.reflectance_edges = static_cast<int>(lv.edges.size());
      res.photo_edges = cv::countNonZero(e_photo);
    }
    levels.push_back(std::move(lv));
  }
  const double cap = opt.distance_cap_px;
  // The scale may drift from the prediction only so far: with dense photo
  // texture a squeezed mapping would otherwise find edges everywhere.
  const double sx0 = initial.sx, sy0 = initial.sy;
  auto plausible = [&](const PlanarTransform& t) {
    const double ax = t.sx / sx0, ay = t.sy / sy0;
    return ax > 1 / opt.max_scale_change && ax < opt.max_scale_change &&
           ay > 1 / opt.max_scale_change && ay < opt.max_scale_change &&
           std::abs(std::log(ax / ay)) < std::log(1 + opt.max_aspect_change);
  };
  auto cost_at = [&](const Level& lv, const PlanarTransform& t) {
    if (!plausible(t)) return -1.0;
    // Forward: reflectance edges in the photo's distance map. Backward: photo
    // edges in the reflectance's, so that neither side can cheat. Distances
    // come in level pixels; report full-resolution reflectance pixels.
    const PlanarTransform tl = at_level(t, lv.refl_scale);
    const double fwd = chamfer_cost(lv.edges, lv.dist, tl, lv.photo_scale, cap * lv.refl_scale,
                                    opt.min_inside_fraction);
    if (fwd < 0) return -1.0;
    const double bwd = backward_chamfer_cost(lv.photo_edges, lv.refl_dist, lv.refl_origin, tl,
                                             cap * lv.refl_scale, false);
    if (bwd < 0) return -1.0;
    return 0.5 * (fwd + bwd) / lv.refl_scale;
  };
  if (res.reflectance_edges < 30 || res.photo_edges < 30) {
    res.message = "too few edges to rescale (reflectance " + std::to_string(res.reflectance_edges) +
                  ", photo " + std::to_string(res.photo_edges) + ")";
    return res;
  }
  res.mean_distance_before_px = cost_at(levels.back(), initial);
  PlanarTransform t = initial;
  int iterations = 0;
  for (const Level& lv : levels) {
    double best = cost_at(lv, t);
    if (best < 0) best = 1e9;
    // Pattern search: translation in level pixels, scale and angle relative.
    double step_t = 6 / lv.refl_scale, step_s = 0.06, step_a = 0.05;
    const double min_step_t = 0.3 / lv.refl_scale;
    while (step_t >= min_step_t && iterations < opt.max_iterations) {
      ++iterations;
      PlanarTransform best_t = t;
      double best_c = best;
      auto try_one = [&](PlanarTransform cand) {
        const double c = cost_at(lv, cand);
        if (c >= 0 && c < best_c - 1e-9) {
          best_c = c;
          best_t = cand;
        }
      };
      for (int sgn : {-1, 1}) {
        PlanarTransform c = t;
        c.tx += sgn * step_t * t.sx;
        try_one(c);
        c = t;
        c.ty += sgn * step_t * t.sy;
        try_one(c);
        c = t;
        c.sx *= 1 + sgn * step_s;
        try_one(c);
        c = t;
        c.sy *= 1 + sgn * step_s;
        try_one(c);
        c = t;
        c.sx *= 1 + sgn * step_s;
        c.sy *= 1 + sgn * step_s;
        try_one(c);
        c = t;
        c.angle_rad += sgn * step_a;
        try_one(c);
      }
      if (best_c < best) {
        best = best_c;
        t = best_t;
        res.history.push_back(best);
      } else {
        step_t /= 2;
        step_s /= 2;
        step_a /= 2;
      }
    }
  }
  res.transform = t;
  res.mean_distance_after_px = cost_at(levels.back(), t);
  res.message = "rescaled in " + std::to_string(iterations) + " steps: mean edge distance " +
                std::to_string(res.mean_distance_before_px) + " -> " +
                std::to_string(res.mean_distance_after_px) + " px";
  return res;
}

}  // namespace scanrig
