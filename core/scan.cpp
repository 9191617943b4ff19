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

Scan Scan::upsampled(int factor) const {
  if (factor <= 1 || rows < 1 || cols < 1) return *this;
  Scan s = *this;
  s.rows = rows * factor;
  s.cols = cols * factor;
  s.xyz_m.create(s.rows, s.cols);
  s.range_m.create(s.rows, s.cols);
  s.reflectance.create(s.rows, s.cols);
  s.valid.create(s.rows, s.cols);
  s.azimuth_rad.create(s.rows, s.cols);
  s.elevation_rad.create(s.rows, s.cols);
  if (rgb) s.rgb = cv::Mat_<cv::Vec3b>(s.rows, s.cols);
  // Where fine index i lies on the coarse grid: the cell below, the next
  // one and the weight of the next.
  struct Tap {
    int i0, i1;
    float w;
  };
  auto taps = [factor](int n_fine, int n) {
    std::vector<Tap> t(static_cast<size_t>(n_fine));
    for (int i = 0; i < n_fine; ++i) {
      const double f = std::clamp((i + 0.5) / factor - 0.5, 0.0, double(n - 1));
      const int i0 = int(std::floor(f));
      t[size_t(i)] = {i0, std::min(i0 + 1, n - 1), float(f - i0)};
    }
    return t;
  };
  const std::vector<Tap> tr = taps(s.rows, rows), tc = taps(s.cols, cols);
  for (int r = 0; r < s.rows; ++r) {
    const Tap& a = tr[size_t(r)];
    for (int c = 0; c < s.cols; ++c) {
      const Tap& b = tc[size_t(c)];
      const int rr[4] = {a.i0, a.i0, a.i1, a.i1}, cc[4] = {b.i0, b.i1, b.i0, b.i1};
      const float w[4] = {(1 - a.w) * (1 - b.w), (1 - a.w) * b.w, a.w * (1 - b.w), a.w * b.w};
      bool surface = true;
      float lo = 1e30f, hi = 0;
      for (int k = 0; k < 4; ++k) {
        surface = surface && valid(rr[k], cc[k]);
        lo = std::min(lo, range_m(rr[k], cc[k]));
        hi = std::max(hi, range_m(rr[k], cc[k]));
      }
      surface = surface && hi - lo < 0.05f * hi;
      const int nr = a.w < 0.5f ? a.i0 : a.i1, nc = b.w < 0.5f ? b.i0 : b.i1;  // the nearest
      if (!surface) {
        s.xyz_m(r, c) = xyz_m(nr, nc);
        s.range_m(r, c) = range_m(nr, nc);
        s.reflectance(r, c) = reflectance(nr, nc);
        s.valid(r, c) = valid(nr, nc);
        s.azimuth_rad(r, c) = azimuth_rad(nr, nc);
        s.elevation_rad(r, c) = elevation_rad(nr, nc);
        if (rgb) (*s.rgb)(r, c) = (*rgb)(nr, nc);
        continue;
      }
      cv::Vec3f p(0, 0, 0);
      float refl = 0, el = 0, daz = 0;
      const float az0 = azimuth_rad(rr[0], cc[0]);
      for (int k = 0; k < 4; ++k) {
        p += w[k] * xyz_m(rr[k], cc[k]);
        refl += w[k] * reflectance(rr[k], cc[k]);
        el += w[k] * elevation_rad(rr[k], cc[k]);
        // Azimuths near +-pi are averaged the short way round.
        daz += w[k] *
               float(std::remainder(double(azimuth_rad(rr[k], cc[k]) - az0), 2 * std::numbers::pi));
      }
      s.xyz_m(r, c) = p;
      s.range_m(r, c) = float(cv::norm(p));
      s.reflectance(r, c) = refl;
      s.valid(r, c) = 1;
      s.azimuth_rad(r, c) = float(std::remainder(double(az0 + daz), 2 * std::numbers::pi));
      s.elevation_rad(r, c) = el;
      if (rgb) (*s.rgb)(r, c) = (*rgb)(nr, nc);
    }
  }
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
