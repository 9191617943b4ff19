#include "core/scan.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

namespace scanrig {

Scan Scan::allocate(int rows, int cols) {
  Scan s;
  s.rows = rows;
  s.cols = cols;
  s.xyz_m = cv::Mat_<cv::Vec3f>(rows, cols, cv::Vec3f(0, 0, 0));
  s.range_m = cv::Mat_<float>(rows, cols, 0.f);
  s.reflectance = cv::Mat_<float>(rows, cols, 0.f);
  s.valid = cv::Mat_<uint8_t>(rows, cols, uint8_t{0});
  s.azimuth_rad = cv::Mat_<float>(rows, cols, 0.f);
  s.elevation_rad = cv::Mat_<float>(rows, cols, 0.f);
  return s;
}

Scan Scan::columns(int first, int count) const {
  first = std::clamp(first, 0, cols);
  count = std::clamp(count, 0, cols - first);
  Scan s = *this;
  s.cols = count;
  const cv::Range cr(first, first + count), rr(0, rows);
  s.xyz_m = xyz_m(rr, cr).clone();
  s.range_m = range_m(rr, cr).clone();
  s.reflectance = reflectance(rr, cr).clone();
  s.valid = valid(rr, cr).clone();
  s.azimuth_rad = azimuth_rad(rr, cr).clone();
  s.elevation_rad = elevation_rad(rr, cr).clone();
  if (rgb) s.rgb = (*rgb)(rr, cr).clone();
  return s;
}

int Scan::valid_count() const { return valid.empty() ? 0 : cv::countNonZero(valid); }

cv::Mat Scan::reflectance_image() const {
  cv::Mat out(rows, cols, CV_8UC1, cv::Scalar(0));
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c)
      if (valid(r, c))
        out.at<uint8_t>(r, c) =
            static_cast<uint8_t>(std::clamp(reflectance(r, c) * 255.f + 0.5f, 0.f, 255.f));
  return out;
}

namespace {

// Median of angles that may wrap at +-pi: unwrap around the first sample.
std::optional<double> angle_median(std::vector<double>& a) {
  if (a.empty()) return std::nullopt;
  const double ref = a.front();
  for (double& v : a) v = ref + std::remainder(v - ref, 2 * std::numbers::pi);
  std::nth_element(a.begin(), a.begin() + a.size() / 2, a.end());
  return a[a.size() / 2];
}

// Linear interpolation over missing entries (nearest value beyond the ends).
void fill_gaps(std::vector<std::optional<double>>& v, bool wrap) {
  const int n = static_cast<int>(v.size());
  std::vector<int> known;
  for (int i = 0; i < n; ++i)
    if (v[i]) known.push_back(i);
  if (known.empty()) {
    for (auto& x : v) x = 0.0;
    return;
  }
  std::vector<std::optional<double>> out = v;
  for (int i = 0; i < n; ++i) {
    if (v[i]) continue;
    auto hi = std::lower_bound(known.begin(), known.end(), i);
    if (hi == known.begin()) {
      out[i] = v[*hi];
    } else if (hi == known.end()) {
      out[i] = v[known.back()];
    } else {
      const int b = *hi, a = *(hi - 1);
      const double va = *v[a];
      double vb = *v[b];
      if (wrap) vb = va + std::remainder(vb - va, 2 * std::numbers::pi);
      out[i] = va + (vb - va) * (i - a) / double(b - a);
    }
  }
  v = out;
}

}  // namespace

void Scan::fill_beam_angles() {
  std::vector<std::optional<double>> col_az(cols), row_el(rows);
  std::vector<double> tmp;
  for (int c = 0; c < cols; ++c) {
    tmp.clear();
    for (int r = 0; r < rows; ++r)
      if (valid(r, c)) tmp.push_back(azimuth_rad(r, c));
    col_az[c] = angle_median(tmp);
  }
  for (int r = 0; r < rows; ++r) {
    tmp.clear();
    for (int c = 0; c < cols; ++c)
      if (valid(r, c)) tmp.push_back(elevation_rad(r, c));
    if (!tmp.empty()) {
      std::nth_element(tmp.begin(), tmp.begin() + tmp.size() / 2, tmp.end());
      row_el[r] = tmp[tmp.size() / 2];
    }
  }
  fill_gaps(col_az, true);
  fill_gaps(row_el, false);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c)
      if (!valid(r, c)) {
        azimuth_rad(r, c) = static_cast<float>(std::remainder(*col_az[c], 2 * std::numbers::pi));
        elevation_rad(r, c) = static_cast<float>(*row_el[r]);
      }
}

}  // namespace scanrig
