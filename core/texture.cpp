#include "core/texture.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <mutex>
#include <numbers>
#include <opencv2/imgproc.hpp>

#include "core/parallel.hpp"

namespace scanrig {

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

constexpr float kInf = std::numeric_limits<float>::infinity();

// Pixel of a laser point for rasterising: like project_in_view, but points
// somewhat beyond the frame still project (triangles straddle the frame).
struct Projector {
  const OpenCvCamera& cam;
  double max_radius;
  bool operator()(const cv::Vec3f& x, double& u, double& v, double& z) const {
    const Eigen::Vector3d xc = cam.to_camera(Eigen::Vector3d(x[0], x[1], x[2]));
    if (xc.z() <= 0.05) return false;
    const Eigen::Vector2d xn(xc.x() / xc.z(), xc.y() / xc.z());
    if (xn.norm() > max_radius) return false;
    const Eigen::Vector2d d = cam.distort(xn);
    u = cam.K(0, 0) * d.x() + cam.K(0, 1) * d.y() + cam.K(0, 2);
    v = cam.K(1, 1) * d.y() + cam.K(1, 2);
    z = xc.z();
    return true;
  }
};

cv::Vec3f bilinear(const cv::Mat_<cv::Vec3f>& img, double u, double v) {
  const double x = std::clamp(u, 0.0, img.cols - 1.0), y = std::clamp(v, 0.0, img.rows - 1.0);
  const int x0 = std::min(static_cast<int>(x), img.cols - 2 < 0 ? 0 : img.cols - 2);
  const int y0 = std::min(static_cast<int>(y), img.rows - 2 < 0 ? 0 : img.rows - 2);
  const int x1 = std::min(x0 + 1, img.cols - 1), y1 = std::min(y0 + 1, img.rows - 1);
  const float fx = static_cast<float>(x - x0), fy = static_cast<float>(y - y0);
  return (img(y0, x0) * (1 - fx) + img(y0, x1) * fx) * (1 - fy) +
         (img(y1, x0) * (1 - fx) + img(y1, x1) * fx) * fy;
}

// Fills the cells outside `mask` from the nearest ones inside (push-pull over
// a pyramid), so a Laplacian pyramid does not bleed black into the blend.
void fill_holes(cv::Mat_<cv::Vec3f>& img, const cv::Mat_<float>& mask) {
  if (img.rows < 2 || img.cols < 2 || cv::countNonZero(mask < 0.5) == 0) return;
  cv::Mat_<cv::Vec3f> premult;
  cv::Mat m3;
  cv::merge(std::vector<cv::Mat>{mask, mask, mask}, m3);
  cv::multiply(img, m3, premult);
  cv::Mat_<cv::Vec3f> acc;
  cv::Mat_<float> w;
  cv::pyrDown(premult, acc);
  cv::pyrDown(mask, w);
  cv::Mat_<cv::Vec3f> coarse(acc.size(), cv::Vec3f(0, 0, 0));
  cv::Mat_<float> cmask(acc.size(), 0.f);
  for (int r = 0; r < acc.rows; ++r)
    for (int c = 0; c < acc.cols; ++c)
      if (w(r, c) > 1e-4f) {
        coarse(r, c) = acc(r, c) / w(r, c);
        cmask(r, c) = 1;
      }
  if (cv::countNonZero(cmask) == 0) return;
  fill_holes(coarse, cmask);
  cv::Mat_<cv::Vec3f> up;
  cv::pyrUp(coarse, up, img.size());
  for (int r = 0; r < img.rows; ++r)
    for (int c = 0; c < img.cols; ++c)
      if (mask(r, c) < 0.5f) img(r, c) = up(r, c);
}

// The Z-buffer's depth at a sub-pixel position: bilinear where the four
// pixels around it hold a surface (exact on a plane, however oblique), else
// the nearest of those that do.
float depth_at(const cv::Mat_<float>& zb, double x, double y) {
  const int x0 = std::clamp(static_cast<int>(std::floor(x)), 0, std::max(0, zb.cols - 2));
  const int y0 = std::clamp(static_cast<int>(std::floor(y)), 0, std::max(0, zb.rows - 2));
  const int x1 = std::min(x0 + 1, zb.cols - 1), y1 = std::min(y0 + 1, zb.rows - 1);
  const float fx = static_cast<float>(std::clamp(x - x0, 0.0, 1.0));
  const float fy = static_cast<float>(std::clamp(y - y0, 0.0, 1.0));
  const float a = zb(y0, x0), b = zb(y0, x1), c = zb(y1, x0), d = zb(y1, x1);
  if (std::isfinite(a) && std::isfinite(b) && std::isfinite(c) && std::isfinite(d))
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy;
  return std::min({a, b, c, d});
}

cv::Mat_<float> layer_weights(const PhotoLayer& l, BlendMode mode) {
  cv::Mat_<float> w(l.box.size(), 0.f);
  if (mode == BlendMode::kAverage) {
    l.seen.convertTo(w, CV_32F);
  } else if (mode == BlendMode::kRectangular) {
    for (int r = 0; r < w.rows; ++r)
      for (int c = 0; c < w.cols; ++c)
        if (l.seen(r, c)) w(r, c) = l.frame_px(r, c) + 0.5f;
  } else {
    // Eq. 5: distance to the closest border of the photo's area; the area's
    // box edge counts as a border.
    cv::Mat padded;
    cv::copyMakeBorder(l.area, padded, 1, 1, 1, 1, cv::BORDER_CONSTANT, 0);
    cv::Mat dist;
    cv::distanceTransform(padded, dist, cv::DIST_L2, cv::DIST_MASK_5);
    const cv::Mat_<float> d = dist(cv::Rect(1, 1, w.cols, w.rows));
    for (int r = 0; r < w.rows; ++r)
      for (int c = 0; c < w.cols; ++c)
        if (l.seen(r, c)) w(r, c) = d(r, c);
  }
  return w;
}

}  // namespace

std::optional<BlendMode> parse_blend_mode(std::string_view name) {
  if (name == "average") return BlendMode::kAverage;
  if (name == "rectangular") return BlendMode::kRectangular;
  if (name == "weighted") return BlendMode::kWeighted;
  if (name == "multiband") return BlendMode::kMultiband;
  return std::nullopt;
}

const char* blend_mode_name(BlendMode mode) {
  switch (mode) {
    case BlendMode::kAverage:
      return "average";
    case BlendMode::kRectangular:
      return "rectangular";
    case BlendMode::kWeighted:
      return "weighted";
    case BlendMode::kMultiband:
      return "multiband";
  }
  return "?";
}

TextureGrid make_texture_grid(const Scan& scan, int zoom, const SurfaceOptions& options) {
  TextureGrid g;
  g.zoom = std::max(1, zoom);
  if (g.zoom == 1) {
    g.xyz = scan.xyz_m.clone();
    g.valid = scan.valid.clone();
    g.reflectance = scan.reflectance.clone();
    return g;
  }
  const SurfaceTest surface(scan, options);
  const int R = scan.rows * g.zoom, C = scan.cols * g.zoom;
  g.xyz.create(R, C);
  g.valid.create(R, C);
  g.reflectance.create(R, C);
  parallel_for(R, 0, [&](int rr) {
    const double v = (rr + 0.5) / g.zoom - 0.5;
    const int y0 = std::clamp(static_cast<int>(std::floor(v)), 0, std::max(0, scan.rows - 2));
    const int y1 = std::min(y0 + 1, scan.rows - 1);
    const double fy = std::clamp(v - y0, 0.0, 1.0);
    const int ny = std::clamp(static_cast<int>(std::lround(v)), 0, scan.rows - 1);
    for (int cc = 0; cc < C; ++cc) {
      const double u = (cc + 0.5) / g.zoom - 0.5;
      const int x0 = std::clamp(static_cast<int>(std::floor(u)), 0, std::max(0, scan.cols - 2));
      const int x1 = std::min(x0 + 1, scan.cols - 1);
      const double fx = std::clamp(u - x0, 0.0, 1.0);
      const int nx = std::clamp(static_cast<int>(std::lround(u)), 0, scan.cols - 1);
      g.xyz(rr, cc) = cv::Vec3f(0, 0, 0);
      g.reflectance(rr, cc) = 0;
      g.valid(rr, cc) = 0;
      // The nearest cell decides: a missing return stays missing, and only
      // neighbours on the nearest cell's surface are interpolated.
      if (!scan.valid(ny, nx)) continue;
      const float ref = scan.range_m(ny, nx);
      const int ys[2] = {y0, y1}, xs[2] = {x0, x1};
      const double wy[2] = {1 - fy, fy}, wx[2] = {1 - fx, fx};
      cv::Vec3d p(0, 0, 0);
      double refl = 0, wsum = 0;
      for (int a = 0; a < 2; ++a)
        for (int b = 0; b < 2; ++b) {
          const int y = ys[a], x = xs[b];
          const double w = wy[a] * wx[b];
          if (w <= 0 || !scan.valid(y, x) || !surface.joined(ref, scan.range_m(y, x))) continue;
          const cv::Vec3f q = scan.xyz_m(y, x);
          p += cv::Vec3d(q[0], q[1], q[2]) * w;
          refl += w * scan.reflectance(y, x);
          wsum += w;
        }
      if (wsum <= 0) {
        g.xyz(rr, cc) = scan.xyz_m(ny, nx);
        g.reflectance(rr, cc) = scan.reflectance(ny, nx);
      } else {
        g.xyz(rr, cc) = cv::Vec3f(p / wsum);
        g.reflectance(rr, cc) = static_cast<float>(refl / wsum);
      }
      g.valid(rr, cc) = 1;
    }
  });
  return g;
}

namespace {

// The Z-buffer with `margin` extra pixels on every side.
// The 8 neighbours of a cell, as (row, column) steps; bit k of an edge mask.
constexpr int kNeighbour[8][2] = {{-1, -1}, {-1, 0}, {-1, 1}, {0, -1},
                                  {0, 1},   {1, -1}, {1, 0},  {1, 1}};

cv::Mat_<float> rasterise_depth(const Scan& scan, const std::vector<std::array<int, 3>>& triangles,
                                const std::vector<float>& outline,
                                const std::vector<uint8_t>& shadow, const OpenCvCamera& camera,
                                const ZbufferOptions& o, int margin) {
  const int scale = std::max(1, o.scale), grow_px = o.grow_px;
  const int W0 = (camera.width + scale - 1) / scale, H0 = (camera.height + scale - 1) / scale;
  const int W = W0 + 2 * margin, H = H0 + 2 * margin;
  const Projector proj{camera, 1.3 * camera.max_ideal_radius()};
  const int n = scan.rows * scan.cols;
  // Each cell's position in Z-buffer pixels and its camera depth (NaN: none).
  std::vector<cv::Vec3f> px(n, cv::Vec3f(NAN, NAN, NAN));
  parallel_for(scan.rows, 0, [&](int r) {
    for (int c = 0; c < scan.cols; ++c) {
      if (!scan.valid(r, c)) continue;
      double u, v, z;
      if (!proj(scan.xyz_m(r, c), u, v, z)) continue;
      px[r * scan.cols + c] =
          cv::Vec3f(static_cast<float>((u + 0.5) / scale - 0.5 + margin),
                    static_cast<float>((v + 0.5) / scale - 0.5 + margin), static_cast<float>(z));
    }
  });
  const int threads = worker_count(0, 64);
  std::vector<cv::Mat_<float>> bufs(threads);
  const int chunks = threads * 8;
  std::atomic<int> next{0};
  auto work = [&](int t) {
    cv::Mat_<float>& zb = bufs[t];
    zb.create(H, W);
    zb.setTo(kInf);
    for (int k = next++; k < chunks; k = next++) {
      const size_t lo = triangles.size() * k / chunks, hi = triangles.size() * (k + 1) / chunks;
      for (size_t i = lo; i < hi; ++i) {
        const cv::Vec3f& a = px[triangles[i][0]];
        const cv::Vec3f& b = px[triangles[i][1]];
        const cv::Vec3f& c = px[triangles[i][2]];
        if (std::isnan(a[2]) || std::isnan(b[2]) || std::isnan(c[2])) continue;
        const float x0 = std::min({a[0], b[0], c[0]}), x1 = std::max({a[0], b[0], c[0]});
        const float y0 = std::min({a[1], b[1], c[1]}), y1 = std::max({a[1], b[1], c[1]});
        const int ix0 = std::max(0, static_cast<int>(std::ceil(x0)));
        const int ix1 = std::min(W - 1, static_cast<int>(std::floor(x1)));
        const int iy0 = std::max(0, static_cast<int>(std::ceil(y0)));
        const int iy1 = std::min(H - 1, static_cast<int>(std::floor(y1)));
        if (ix0 > ix1 || iy0 > iy1) continue;
        const float area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if (std::abs(area) < 1e-9f) continue;
        const float inv = 1.f / area;
        for (int y = iy0; y <= iy1; ++y)
          for (int x = ix0; x <= ix1; ++x) {
            const float wa = ((b[0] - x) * (c[1] - y) - (b[1] - y) * (c[0] - x)) * inv;
            const float wb = ((c[0] - x) * (a[1] - y) - (c[1] - y) * (a[0] - x)) * inv;
            const float wc = 1 - wa - wb;
            if (wa < -1e-4f || wb < -1e-4f || wc < -1e-4f) continue;
            const float z = wa * a[2] + wb * b[2] + wc * c[2];
            float& d = zb(y, x);
            if (z < d) d = z;
          }
      }
    }
  };
  {
    std::vector<std::jthread> pool;
    for (int t = 1; t < threads; ++t) pool.emplace_back(work, t);
    work(0);
  }
  cv::Mat_<float> zb = bufs[0];
  for (int t = 1; t < threads; ++t) zb = cv::min(zb, bufs[t]);
  // Returns no triangle holds (isolated points) still hide what is behind them.
  for (const cv::Vec3f& p : px) {
    if (std::isnan(p[2])) continue;
    const int x = static_cast<int>(std::lround(p[0])), y = static_cast<int>(std::lround(p[1]));
    if (x >= 0 && y >= 0 && x < W && y < H) zb(y, x) = std::min(zb(y, x), p[2]);
  }
  // Triangles stop at the outermost returns, up to half a cell short of an
  // object's outline: the returns on a surface's outline are drawn as discs
  // that reach that far, so what is just behind an occluder's edge is not
  // taken for visible. (Widening every surface instead would make sloping
  // ones hide themselves.)
  const int g = std::max(0, grow_px);
  auto disc = [&](float xf, float yf, float z, int rad) {
    const int x0 = static_cast<int>(std::lround(xf)), y0 = static_cast<int>(std::lround(yf));
    for (int dy = -rad; dy <= rad; ++dy)
      for (int dx = -rad; dx <= rad; ++dx) {
        const int x = x0 + dx, y = y0 + dy;
        if (dx * dx + dy * dy > rad * rad + rad || x < 0 || y < 0 || x >= W || y >= H) continue;
        zb(y, x) = std::min(zb(y, x), z);
      }
  };
  if (outline.size() == px.size() && g > 0)
    for (size_t i = 0; i < px.size(); ++i)
      if (outline[i] > 0 && !std::isnan(px[i][2])) disc(px[i][0], px[i][1], px[i][2], g);
  // The scanner saw nothing past a near edge: what is there is unknown, and
  // may be the occluder's unscanned side (a ledge's underside). Per edge of
  // a `shadow` cell the surface may go on as far as the far neighbour's
  // ray; and a beam from the return out to that neighbour's range bounds
  // the shadow. Drawn, both hide from the camera what lies behind them. They
  // are thin (one pixel: wider ones would hide the cells beside an oblique
  // surface) and sampled no farther apart than that in the image, and than
  // the visibility tolerance in depth, since a beam seen end-on (from a
  // camera just above the scanner) hides by its near part.
  const int br = std::min(std::max(g, 1), o.beam_px);
  auto to_px = [&](const Eigen::Vector3d& P, float& x, float& y, float& z) {
    double u, v, d;
    if (!proj(cv::Vec3f(float(P.x()), float(P.y()), float(P.z())), u, v, d)) return false;
    x = float((u + 0.5) / scale - 0.5 + margin);
    y = float((v + 0.5) / scale - 0.5 + margin);
    z = float(d);
    return true;
  };
  // A thin line from P0 to P1 (points in the laser frame).
  auto line = [&](const Eigen::Vector3d& P0, const Eigen::Vector3d& P1, double step_m) {
    float x0, y0, z0, x1, y1, z1;
    if (!to_px(P0, x0, y0, z0) || !to_px(P1, x1, y1, z1)) return;
    const double len = std::hypot(x1 - x0, y1 - y0), depth = (P1 - P0).norm();
    const int steps = std::clamp(
        static_cast<int>(std::ceil(std::max(len / std::max(br, 1), depth / step_m))), 1, 64);
    for (int k = 0; k <= steps; ++k) {
      float x, y, z;
      if (to_px(P0 + (P1 - P0) * (double(k) / steps), x, y, z)) disc(x, y, z, br);
    }
  };
  auto direction = [&](int r, int c) {
    if (scan.valid(r, c)) {
      const cv::Vec3f v = scan.xyz_m(r, c);
      return Eigen::Vector3d(v[0], v[1], v[2]).normalized();
    }
    const double az = scan.azimuth_rad(r, c), el = scan.elevation_rad(r, c);
    return Eigen::Vector3d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
  };
  if (shadow.size() == px.size())
    for (size_t i = 0; i < px.size(); ++i) {
      if (!shadow[i] || std::isnan(px[i][2])) continue;
      const int r = static_cast<int>(i / scan.cols), c = static_cast<int>(i % scan.cols);
      const double near = scan.range_m(r, c);
      const double step_m = o.depth_step_rel * near + o.depth_step_m;
      const Eigen::Vector3d dA = direction(r, c), A = near * dA;
      double far = near;
      for (int k = 0; k < 8; ++k) {
        if (!(shadow[i] & (1 << k))) continue;
        const int rr = r + kNeighbour[k][0], cc = c + kNeighbour[k][1];
        // The near surface ends somewhere before the far neighbour's ray:
        // taken on as far as that ray, at its own range.
        line(A, near * direction(rr, cc), step_m);
        // Along the return's own ray: behind the surface if it goes on
        // (so it hides nothing of it), in the shadow if it ends.
        far = std::max<double>(far, scan.range_m(rr, cc));
      }
      far = std::min(far, near + o.shadow_depth_m);
      if (far - near > step_m) line(A + dA * step_m, far * dA, step_m);
    }
  return zb;
}

}  // namespace

std::vector<float> surface_outline(const Scan& scan, const SurfaceOptions& options) {
  const SurfaceTest surface(scan, options);
  std::vector<float> out(static_cast<size_t>(scan.rows) * scan.cols, 0.f);
  for (int r = 0; r < scan.rows; ++r)
    for (int c = 0; c < scan.cols; ++c) {
      if (!scan.valid(r, c)) continue;
      const float own = scan.range_m(r, c);
      float mark = 0;
      for (int dr = -1; dr <= 1; ++dr)
        for (int dc = -1; dc <= 1; ++dc) {
          const int rr = r + dr, cc = c + dc;
          if (rr < 0 || cc < 0 || rr >= scan.rows || cc >= scan.cols) continue;
          if (!scan.valid(rr, cc)) {
            mark = std::max(mark, own);
          } else if (!surface.joined(own, scan.range_m(rr, cc))) {
            mark = std::max(mark, std::max(own, scan.range_m(rr, cc)));
          }
        }
      out[static_cast<size_t>(r) * scan.cols + c] = mark;
    }
  return out;
}

std::vector<uint8_t> shadow_edges(const Scan& scan, const SurfaceOptions& options, double bend_rel,
                                  double bend_m) {
  const SurfaceTest surface(scan, options);
  std::vector<uint8_t> out(static_cast<size_t>(scan.rows) * scan.cols, 0);
  auto range = [&](int r, int c) {
    return r < 0 || c < 0 || r >= scan.rows || c >= scan.cols || !scan.valid(r, c)
               ? -1.f
               : scan.range_m(r, c);
  };
  for (int r = 0; r < scan.rows; ++r)
    for (int c = 0; c < scan.cols; ++c) {
      const float own = range(r, c);
      if (own < 0) continue;
      uint8_t bits = 0;
      for (int k = 0; k < 8; ++k) {
        const float far = range(r + kNeighbour[k][0], c + kNeighbour[k][1]);
        if (far <= own || surface.joined(own, far)) continue;
        // A plane seen obliquely makes ranges grow steadily; an edge bends
        // them. Where the cell on the other side is known, the step must
        // exceed that side's by more than the noise allows.
        const float back = range(r - kNeighbour[k][0], c - kNeighbour[k][1]);
        if (back >= 0 && (far - own) - (own - back) <= bend_rel * own + bend_m) continue;
        bits |= uint8_t(1 << k);
      }
      out[static_cast<size_t>(r) * scan.cols + c] = bits;
    }
  return out;
}

Scan fill_occluder_gaps(const Scan& scan, int radius) {
  Scan out = scan;
  out.xyz_m = scan.xyz_m.clone();
  out.range_m = scan.range_m.clone();
  out.valid = scan.valid.clone();
  if (radius <= 0 || scan.rows == 0) return out;
  const double span_per_cell = beam_spacing_rad(scan) * std::tan(85.0 * std::numbers::pi / 180);
  parallel_for(scan.rows, 0, [&](int r) {
    struct Near {
      Eigen::Vector3d p;
      float range;
      int quadrant;
    };
    std::vector<Near> near;
    for (int c = 0; c < scan.cols; ++c) {
      if (scan.valid(r, c)) continue;
      near.clear();
      float rmin = kInf;
      for (int dr = -radius; dr <= radius; ++dr)
        for (int dc = -radius; dc <= radius; ++dc) {
          const int rr = r + dr, cc = c + dc;
          if (rr < 0 || cc < 0 || rr >= scan.rows || cc >= scan.cols || !scan.valid(rr, cc))
            continue;
          // Quadrants that together hold every other cell of the window.
          const int q = dr < 0 && dc <= 0 ? 0 : dr <= 0 && dc > 0 ? 1 : dr > 0 && dc >= 0 ? 2 : 3;
          const cv::Vec3f x = scan.xyz_m(rr, cc);
          near.push_back({Eigen::Vector3d(x[0], x[1], x[2]), scan.range_m(rr, cc), q});
          rmin = std::min(rmin, scan.range_m(rr, cc));
        }
      if (near.size() < 5) continue;
      const double reach = rmin + 2 * radius * rmin * span_per_cell + 0.1;
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      int n = 0, quadrants = 0;
      double rmax = 0;
      for (const Near& q : near)
        if (q.range <= reach) {
          mean += q.p;
          ++n;
          quadrants |= 1 << q.quadrant;
          rmax = std::max<double>(rmax, q.range);
        }
      if (n < 5 || quadrants != 0xF) continue;
      mean /= n;
      Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
      for (const Near& q : near)
        if (q.range <= reach) cov += (q.p - mean) * (q.p - mean).transpose();
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov / n);
      if (std::sqrt(std::max(0.0, eig.eigenvalues()(0))) > 0.05 + 0.003 * rmin) continue;
      const Eigen::Vector3d normal = eig.eigenvectors().col(0);
      const double az = scan.azimuth_rad(r, c), el = scan.elevation_rad(r, c);
      const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                              std::sin(el));
      const double along = normal.dot(d);
      if (std::abs(along) < 0.02) continue;
      const double t = normal.dot(mean) / along;
      if (!(t > rmin - 0.3 && t < rmax + 0.3)) continue;
      const Eigen::Vector3d p = t * d;
      out.xyz_m(r, c) = cv::Vec3f(float(p.x()), float(p.y()), float(p.z()));
      out.range_m(r, c) = float(t);
      out.valid(r, c) = 1;
    }
  });
  // Runs of up to `radius` missing returns along a column or a row between
  // two returns are taken for the nearer of the two, at its range, as far as
  // the other's beam: where they are one surface that is within its step,
  // and where they are a near and a far one, the near one's returns are the
  // ones most often lost (grazing incidence at an eave, a dark edge). Taking
  // the nearer one is the side that never lets a camera beside the scanner
  // see through.
  auto beam = [&](int r, int c) {
    const double az = scan.azimuth_rad(r, c), el = scan.elevation_rad(r, c);
    return Eigen::Vector3d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
  };
  const cv::Mat_<uint8_t> before = out.valid.clone();
  const cv::Mat_<float> range = out.range_m.clone();
  auto bridge = [&](int r0, int c0, int dr, int dc, int length) {
    // Cells r0 + k dr, c0 + k dc for k = 1 .. length are missing; 0 and
    // length + 1 hold returns.
    const float a = range(r0, c0), b = range(r0 + (length + 1) * dr, c0 + (length + 1) * dc);
    for (int k = 1; k <= length; ++k) {
      const int r = r0 + k * dr, c = c0 + k * dc;
      const double t = std::min(a, b);
      if (out.valid(r, c) && out.range_m(r, c) <= t) continue;
      const Eigen::Vector3d p = t * beam(r, c);
      out.xyz_m(r, c) = cv::Vec3f(float(p.x()), float(p.y()), float(p.z()));
      out.range_m(r, c) = float(t);
      out.valid(r, c) = 1;
    }
  };
  for (int pass = 0; pass < 2; ++pass) {
    const int lines = pass == 0 ? scan.cols : scan.rows, len = pass == 0 ? scan.rows : scan.cols;
    for (int i = 0; i < lines; ++i) {
      int last = -1;  // index of the previous return along the line
      for (int j = 0; j < len; ++j) {
        const int r = pass == 0 ? j : i, c = pass == 0 ? i : j;
        if (!before(r, c)) continue;
        const int gap = j - last - 1;
        if (last >= 0 && gap > 0 && gap <= radius)
          bridge(pass == 0 ? last : i, pass == 0 ? i : last, pass == 0 ? 1 : 0, pass == 0 ? 0 : 1,
                 gap);
        last = j;
      }
    }
  }
  return out;
}

cv::Mat_<float> surface_zbuffer(const Scan& scan, const std::vector<std::array<int, 3>>& triangles,
                                const std::vector<float>& outline,
                                const std::vector<uint8_t>& shadow, const OpenCvCamera& camera,
                                const ZbufferOptions& options) {
  // The buffer reaches beyond the frame: an occluder just outside the photo
  // still hides what is just inside it.
  const int margin = std::max(0, options.grow_px) + 2;
  const cv::Mat_<float> raw =
      rasterise_depth(scan, triangles, outline, shadow, camera, options, margin);
  return raw(cv::Rect(margin, margin, raw.cols - 2 * margin, raw.rows - 2 * margin)).clone();
}

TextureBuilder::TextureBuilder(const Scan& scan, const TextureOptions& options)
    : scan_(scan), options_(options) {
  const auto t0 = Clock::now();
  options_.zoom = std::clamp(options_.zoom, 1, 16);
  grid_ = make_texture_grid(scan, options_.zoom, options_.surface);
  triangles_ = triangulate_grid(scan, options_.surface);
  // For visibility every neighbour is joined, depth jumps included: a jump
  // stands for the unscanned side of an occluder (a lamp's edge, a table
  // leg's flank), which a camera beside the scanner can see.
  SurfaceOptions all;
  all.max_incidence_deg = 0;
  all.noise_margin_m = 1e30;
  occluder_scan_ = fill_occluder_gaps(scan, options_.occluder_fill_cells);
  occluders_ = triangulate_grid(occluder_scan_, all);
  // Outlines of the filled surfaces, and of the returns beside the holes
  // that were filled: what is filled is a guess, and the returns there keep
  // their discs.
  outline_ = surface_outline(occluder_scan_, options_.surface);
  const std::vector<float> holes = surface_outline(scan, options_.surface);
  for (size_t i = 0; i < outline_.size(); ++i) outline_[i] = std::max(outline_[i], holes[i]);
  shadow_ = shadow_edges(occluder_scan_, options_.shadow, options_.shadow_bend_rel,
                         options_.shadow_bend_m);
  beam_spacing_ = beam_spacing_rad(scan);
  times_.grid_s = since(t0);
}

namespace {

// A cell's beam direction 100 m away: where a photo sees past the scan.
Eigen::Vector3d far_point(const Scan& scan, int r, int c) {
  const double az = scan.azimuth_rad(r, c), el = scan.elevation_rad(r, c);
  return 100.0 *
         Eigen::Vector3d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
}

// The cell's point, or its far point where there is no return.
Eigen::Vector3d point_or_far(const Scan& scan, int r, int c) {
  if (!scan.valid(r, c)) return far_point(scan, r, c);
  const cv::Vec3f x = scan.xyz_m(r, c);
  return {x[0], x[1], x[2]};
}

// The bounding box, in scan cells, of the cells whose point_or_far falls
// inside the camera's view; empty when there are none.
cv::Rect cells_in_view(const Scan& scan, const OpenCvCamera& camera, int threads) {
  const double rmax = camera.max_ideal_radius();
  std::vector<int> row_lo(scan.rows, scan.cols), row_hi(scan.rows, -1);
  parallel_for(scan.rows, threads, [&](int r) {
    for (int c = 0; c < scan.cols; ++c) {
      if (!camera.project_in_view(point_or_far(scan, r, c), rmax)) continue;
      row_lo[r] = std::min(row_lo[r], c);
      row_hi[r] = std::max(row_hi[r], c);
    }
  });
  int c0 = scan.cols, c1 = -1, r0 = scan.rows, r1 = -1;
  for (int r = 0; r < scan.rows; ++r)
    if (row_hi[r] >= 0) {
      c0 = std::min(c0, row_lo[r]);
      c1 = std::max(c1, row_hi[r]);
      r0 = std::min(r0, r);
      r1 = std::max(r1, r);
    }
  return c1 < 0 ? cv::Rect() : cv::Rect(c0, r0, c1 - c0 + 1, r1 - r0 + 1);
}

}  // namespace

cv::Range columns_in_view(const Scan& scan, const OpenCvCamera& camera, int margin) {
  const cv::Rect in = cells_in_view(scan, camera, 0);
  if (in.empty()) return cv::Range(0, 0);
  return cv::Range(std::max(0, in.x - margin), std::min(scan.cols, in.x + in.width + margin));
}

void TextureBuilder::skip(const std::string& name, const std::string& why) {
  PhotoReport r;
  r.name = name;
  r.note = why;
  reports_.push_back(r);
}

Result<void> TextureBuilder::add_photo(const std::string& name, const cv::Mat& bgr,
                                       const OpenCvCamera& camera) {
  if (bgr.empty() || bgr.type() != CV_8UC3)
    return fail(ErrorCode::kInvalidInput, name + ": not an 8-bit colour image");
  if (bgr.cols != camera.width || bgr.rows != camera.height)
    return fail(ErrorCode::kInvalidInput, name + ": the photo is " + std::to_string(bgr.cols) +
                                              " x " + std::to_string(bgr.rows) +
                                              " but its camera is for " +
                                              std::to_string(camera.width) + " x " +
                                              std::to_string(camera.height) + " images");
  if (!(camera.K(0, 0) > 0 && camera.K(1, 1) > 0) || !camera.K.allFinite() ||
      !camera.R.allFinite() || !camera.t.allFinite())
    return fail(ErrorCode::kInvalidInput, name + ": its camera has no valid focal length or pose");
  PhotoReport rep;
  rep.name = name;

  // Texture cell footprint on the photo, and the Z-buffer's reduction.
  const double footprint = camera.K(0, 0) * beam_spacing_;  // photo pixels per scan cell
  const int zscale = std::clamp(static_cast<int>(footprint / 2), 1, 8);
  auto t0 = Clock::now();
  // Surfaces widened by half a cell plus a pixel of rounding.
  const int grow = static_cast<int>(std::ceil(0.5 * footprint / zscale + 1.0));
  ZbufferOptions zo;
  zo.scale = zscale;
  zo.grow_px = grow;
  zo.depth_step_rel = float(options_.occlusion_tolerance_rel);
  zo.depth_step_m = float(options_.occlusion_tolerance_m);
  zo.shadow_depth_m = float(options_.shadow_depth_m);
  const cv::Mat_<float> zb =
      surface_zbuffer(occluder_scan_, occluders_, outline_, shadow_, camera, zo);
  times_.zbuffer_s += since(t0);

  t0 = Clock::now();
  const double rmax = camera.max_ideal_radius();
  // Where the photo lands in the grid: scan cells that project into it
  // (directions of missing returns taken far away).
  const int zoom = grid_.zoom;
  const cv::Rect in = cells_in_view(scan_, camera, options_.threads);
  if (in.empty()) {
    rep.note = "its camera sees none of the scan";
    reports_.push_back(rep);
    times_.reprojection_s += since(t0);
    return {};
  }
  const cv::Rect box = cv::Rect((in.x - 1) * zoom, (in.y - 1) * zoom, (in.width + 2) * zoom,
                                (in.height + 2) * zoom) &
                       cv::Rect(0, 0, grid_.cols(), grid_.rows());

  // The photo smoothed to the texture cell's footprint (no aliasing).
  cv::Mat_<cv::Vec3f> img;
  bgr.convertTo(img, CV_32FC3);
  const double sigma = 0.3 * footprint / zoom;
  if (options_.prefilter && sigma > 0.6) cv::GaussianBlur(img, img, cv::Size(0, 0), sigma);

  PhotoLayer L;
  L.name = name;
  L.box = box;
  L.colour.create(box.size());
  L.colour.setTo(cv::Vec3f(0, 0, 0));
  L.seen = cv::Mat_<uint8_t>::zeros(box.size());
  L.area = cv::Mat_<uint8_t>::zeros(box.size());
  L.inside = cv::Mat_<uint8_t>::zeros(box.size());
  L.radius = cv::Mat_<float>::zeros(box.size());
  L.frame_px = cv::Mat_<float>::zeros(box.size());
  const double cx = camera.K(0, 2), cy = camera.K(1, 2);
  const double W = camera.width, H = camera.height;
  const double rcorner =
      std::hypot(std::max(cx + 0.5, W - 0.5 - cx), std::max(cy + 0.5, H - 0.5 - cy));
  std::atomic<int> seen{0}, hidden{0};
  parallel_for(box.height, options_.threads, [&](int y) {
    int s = 0, h = 0;
    const int rr = box.y + y;
    for (int x = 0; x < box.width; ++x) {
      const int cc = box.x + x;
      Eigen::Vector3d X;
      const bool valid = grid_.valid(rr, cc);
      if (valid) {
        const cv::Vec3f v = grid_.xyz(rr, cc);
        X = {v[0], v[1], v[2]};
      } else {
        X = far_point(scan_, std::min(rr / zoom, scan_.rows - 1),
                      std::min(cc / zoom, scan_.cols - 1));
      }
      const auto p = camera.project_in_view(X, rmax);
      if (!p) continue;
      L.inside(y, x) = 1;
      if (valid) {
        const double z = camera.to_camera(X).z();
        const float nearest =
            depth_at(zb, (p->x() + 0.5) / zscale - 0.5, (p->y() + 0.5) / zscale - 0.5);
        if (std::isfinite(nearest) &&
            z > nearest * (1 + options_.occlusion_tolerance_rel) + options_.occlusion_tolerance_m) {
          ++h;
          continue;  // something nearer hides the cell from this camera
        }
        L.seen(y, x) = 1;
        L.colour(y, x) = bilinear(img, p->x(), p->y());
        ++s;
      }
      L.area(y, x) = 1;
      L.radius(y, x) = static_cast<float>(std::hypot(p->x() - cx, p->y() - cy) / rcorner);
      L.frame_px(y, x) = static_cast<float>(
          std::min({p->x() + 0.5, W - 0.5 - p->x(), p->y() + 0.5, H - 0.5 - p->y()}));
    }
    seen += s;
    hidden += h;
  });
  L.cells_seen = seen;
  L.cells_occluded = hidden;
  rep.cells_seen = seen;
  rep.cells_occluded = hidden;
  times_.reprojection_s += since(t0);
  if (L.cells_seen == 0) {
    rep.note = "its camera sees none of the scan's returns";
    reports_.push_back(rep);
    return {};
  }
  rep.used = true;
  reports_.push_back(rep);
  layers_.push_back(std::move(L));
  return {};
}

Photometric estimate_photometric(const std::vector<PhotoLayer>& layers, bool exposure,
                                 bool vignetting) {
  const int n = static_cast<int>(layers.size());
  Photometric out;
  out.gain.assign(n, cv::Vec3d(1, 1, 1));
  if (n == 0 || (!exposure && !vignetting)) return out;
  // Overlap samples: the same cell seen by photos i and j.
  struct Sample {
    int i, j;
    float ri2, rj2;
    cv::Vec3f d;  // log(I_i) - log(I_j) per channel
  };
  std::vector<Sample> samples;
  std::vector<int> per_photo(n, 0);
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) {
      const cv::Rect inter = layers[i].box & layers[j].box;
      if (inter.area() == 0) continue;
      const int step = std::max(1, static_cast<int>(std::sqrt(inter.area() / 20000.0)));
      for (int r = inter.y; r < inter.y + inter.height; r += step)
        for (int c = inter.x; c < inter.x + inter.width; c += step) {
          const int yi = r - layers[i].box.y, xi = c - layers[i].box.x;
          const int yj = r - layers[j].box.y, xj = c - layers[j].box.x;
          if (!layers[i].seen(yi, xi) || !layers[j].seen(yj, xj)) continue;
          const cv::Vec3f a = layers[i].colour(yi, xi), b = layers[j].colour(yj, xj);
          bool ok = true;
          for (int k = 0; k < 3; ++k) ok = ok && a[k] > 8 && a[k] < 247 && b[k] > 8 && b[k] < 247;
          if (!ok) continue;
          Sample s{i,
                   j,
                   layers[i].radius(yi, xi) * layers[i].radius(yi, xi),
                   layers[j].radius(yj, xj) * layers[j].radius(yj, xj),
                   {}};
          for (int k = 0; k < 3; ++k) s.d[k] = std::log(a[k]) - std::log(b[k]);
          samples.push_back(s);
          ++per_photo[i];
          ++per_photo[j];
        }
    }
  out.samples = static_cast<int>(samples.size());
  if (samples.empty()) return out;
  // Unknowns: log gain per photo and channel, then a and b of the fall-off.
  const int m = 3 * n + 2;
  Eigen::VectorXd x = Eigen::VectorXd::Zero(m);
  std::vector<float> weight(samples.size() * 3, 1.f);
  for (int round = 0; round < 4; ++round) {
    Eigen::MatrixXd A = Eigen::MatrixXd::Zero(m, m);
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(m);
    for (size_t s = 0; s < samples.size(); ++s) {
      const Sample& e = samples[s];
      const double dv = e.ri2 - e.rj2, dv2 = e.ri2 * e.ri2 - e.rj2 * e.rj2;
      for (int k = 0; k < 3; ++k) {
        const double w = weight[s * 3 + k];
        const int gi = 3 * e.i + k, gj = 3 * e.j + k;
        // Row: x_gi - x_gj + a dv + b dv2 = d
        const int idx[4] = {gi, gj, 3 * n, 3 * n + 1};
        const double coef[4] = {1, -1, dv, dv2};
        for (int p = 0; p < 4; ++p) {
          rhs(idx[p]) += w * coef[p] * e.d[k];
          for (int q = 0; q < 4; ++q) A(idx[p], idx[q]) += w * coef[p] * coef[q];
        }
      }
    }
    // Priors: gains near 1 (weakly: it sets the overall level only), no
    // fall-off unless the overlaps show it; disabled terms held at zero.
    for (int i = 0; i < n; ++i)
      for (int k = 0; k < 3; ++k)
        A(3 * i + k, 3 * i + k) += exposure ? 0.01 * per_photo[i] + 1 : 1e12;
    for (int p = 3 * n; p < m; ++p) A(p, p) += vignetting ? 1.0 : 1e12;
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(A);
    if (ldlt.info() != Eigen::Success) return out;
    x = ldlt.solve(rhs);
    if (!x.allFinite()) return Photometric{std::vector<cv::Vec3d>(n, cv::Vec3d(1, 1, 1)), 0, 0, 0};
    // Huber weights against occlusion edges and registration errors.
    std::vector<float> res(samples.size() * 3);
    for (size_t s = 0; s < samples.size(); ++s) {
      const Sample& e = samples[s];
      for (int k = 0; k < 3; ++k)
        res[s * 3 + k] = static_cast<float>(
            std::abs(x(3 * e.i + k) - x(3 * e.j + k) + x(3 * n) * (e.ri2 - e.rj2) +
                     x(3 * n + 1) * (e.ri2 * e.ri2 - e.rj2 * e.rj2) - e.d[k]));
    }
    std::vector<float> sorted = res;
    std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
    const float delta = std::max(0.02f, 1.5f * 1.4826f * sorted[sorted.size() / 2]);
    for (size_t q = 0; q < res.size(); ++q) weight[q] = res[q] <= delta ? 1.f : delta / res[q];
  }
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < 3; ++k) out.gain[i][k] = std::clamp(std::exp(x(3 * i + k)), 0.25, 4.0);
  out.a = x(3 * n);
  out.b = x(3 * n + 1);
  return out;
}

cv::Mat_<cv::Vec3f> blend_layers(const std::vector<PhotoLayer>& layers, cv::Size grid,
                                 BlendMode mode, int bands, cv::Mat_<float>* weight_sum,
                                 cv::Mat_<uint8_t>* dominant) {
  const int n = static_cast<int>(layers.size());
  const BlendMode wmode = mode == BlendMode::kMultiband ? BlendMode::kWeighted : mode;
  std::vector<cv::Mat_<float>> w(n);
  parallel_for(n, 0, [&](int i) { w[i] = layer_weights(layers[i], wmode); });
  cv::Mat_<cv::Vec3f> acc(grid, cv::Vec3f(0, 0, 0));
  cv::Mat_<float> wsum(grid, 0.f), wmax(grid, 0.f);
  cv::Mat_<uint8_t> dom(grid, uint8_t{255});
  for (int i = 0; i < n; ++i) {
    const PhotoLayer& l = layers[i];
    for (int y = 0; y < l.box.height; ++y)
      for (int x = 0; x < l.box.width; ++x) {
        const float wi = w[i](y, x);
        if (wi <= 0) continue;
        const int r = l.box.y + y, c = l.box.x + x;
        acc(r, c) += l.colour(y, x) * wi;
        wsum(r, c) += wi;
        if (wi > wmax(r, c)) {
          wmax(r, c) = wi;
          dom(r, c) = static_cast<uint8_t>(std::min(i, 254));
        }
      }
  }
  if (weight_sum) *weight_sum = wsum;
  if (dominant) *dominant = dom;
  cv::Mat_<cv::Vec3f> out(grid, cv::Vec3f(0, 0, 0));
  if (mode != BlendMode::kMultiband) {
    for (int r = 0; r < grid.height; ++r)
      for (int c = 0; c < grid.width; ++c)
        if (wsum(r, c) > 0) out(r, c) = acc(r, c) / wsum(r, c);
    return out;
  }

  // Multi-band (Burt and Adelson): each photo's Laplacian pyramid, weighted
  // by the blurred pyramid of the cells it wins, summed level by level.
  const int levels = std::clamp(bands, 1, 10);
  const int P = 1 << (levels - 1);
  const cv::Size canvas((grid.width + P - 1) / P * P, (grid.height + P - 1) / P * P);
  std::vector<cv::Mat_<cv::Vec3f>> lap_sum(levels);
  std::vector<cv::Mat_<float>> w_sum(levels);
  for (int l = 0; l < levels; ++l) {
    const cv::Size s(canvas.width >> l, canvas.height >> l);
    lap_sum[l] = cv::Mat_<cv::Vec3f>(s, cv::Vec3f(0, 0, 0));
    w_sum[l] = cv::Mat_<float>(s, 0.f);
  }
  // Pyramids in parallel, summed in the layers' order so that the result
  // does not depend on which thread finishes first.
  struct Pyramid {
    cv::Rect box;
    std::vector<cv::Mat_<cv::Vec3f>> g;
    std::vector<cv::Mat_<float>> m;
  };
  std::vector<Pyramid> pyr(n);
  parallel_for(n, 0, [&](int i) {
    const PhotoLayer& L = layers[i];
    // The layer's box widened by a block and aligned to the coarsest level.
    const int x0 = std::max(0, (L.box.x - P) / P * P), y0 = std::max(0, (L.box.y - P) / P * P);
    const int x1 = std::min(canvas.width, (L.box.br().x + 2 * P - 1) / P * P);
    const int y1 = std::min(canvas.height, (L.box.br().y + 2 * P - 1) / P * P);
    const cv::Rect b(x0, y0, x1 - x0, y1 - y0);
    cv::Mat_<cv::Vec3f> img(b.size(), cv::Vec3f(0, 0, 0));
    cv::Mat_<float> have(b.size(), 0.f), win(b.size(), 0.f);
    for (int y = 0; y < L.box.height; ++y)
      for (int x = 0; x < L.box.width; ++x) {
        if (!L.seen(y, x)) continue;
        const int r = L.box.y + y, c = L.box.x + x;
        img(r - b.y, c - b.x) = L.colour(y, x);
        have(r - b.y, c - b.x) = 1;
        if (dom(r, c) == i) win(r - b.y, c - b.x) = 1;
      }
    fill_holes(img, have);
    std::vector<cv::Mat_<cv::Vec3f>> g(levels);
    std::vector<cv::Mat_<float>> m(levels);
    g[0] = img;
    m[0] = win;
    for (int l = 1; l < levels; ++l) {
      cv::pyrDown(g[l - 1], g[l]);
      cv::pyrDown(m[l - 1], m[l]);
    }
    for (int l = 0; l + 1 < levels; ++l) {
      cv::Mat_<cv::Vec3f> up;
      cv::pyrUp(g[l + 1], up, g[l].size());
      g[l] -= up;  // now the Laplacian level
    }
    pyr[i] = Pyramid{b, std::move(g), std::move(m)};
  });
  for (int i = 0; i < n; ++i) {
    const cv::Rect& b = pyr[i].box;
    const auto& g = pyr[i].g;
    const auto& m = pyr[i].m;
    for (int l = 0; l < levels; ++l) {
      const cv::Rect bl(b.x >> l, b.y >> l, g[l].cols, g[l].rows);
      cv::Mat_<cv::Vec3f> dst = lap_sum[l](bl);
      cv::Mat_<float> wd = w_sum[l](bl);
      for (int y = 0; y < bl.height; ++y)
        for (int x = 0; x < bl.width; ++x) {
          const float mw = m[l](y, x);
          if (mw <= 0) continue;
          dst(y, x) += g[l](y, x) * mw;
          wd(y, x) += mw;
        }
    }
  }
  cv::Mat_<cv::Vec3f> res;
  for (int l = levels - 1; l >= 0; --l) {
    cv::Mat_<cv::Vec3f>& s = lap_sum[l];
    for (int y = 0; y < s.rows; ++y)
      for (int x = 0; x < s.cols; ++x)
        if (w_sum[l](y, x) > 1e-6f) s(y, x) /= w_sum[l](y, x);
    if (l == levels - 1) {
      res = s.clone();
    } else {
      cv::Mat_<cv::Vec3f> up;
      cv::pyrUp(res, up, s.size());
      res = up + s;
    }
  }
  for (int r = 0; r < grid.height; ++r)
    for (int c = 0; c < grid.width; ++c)
      if (dom(r, c) != 255) out(r, c) = res(r, c);
  return out;
}

TextureResult TextureBuilder::finish() {
  TextureResult out =
      compose_texture(grid_, std::move(layers_), std::move(reports_), options_, times_);
  layers_.clear();
  reports_.clear();
  return out;
}

TextureResult compose_texture(const TextureGrid& grid_, std::vector<PhotoLayer> layers_,
                              std::vector<PhotoReport> reports_, const TextureOptions& options_,
                              TextureTimes times_) {
  TextureResult out;
  const cv::Size size(grid_.cols(), grid_.rows());
  auto t0 = Clock::now();
  out.photometric =
      estimate_photometric(layers_, options_.compensate_exposure, options_.compensate_vignetting);
  for (size_t i = 0; i < layers_.size(); ++i) {
    PhotoLayer& l = layers_[i];
    l.colour = l.colour.clone();  // the caller's layers share the pixels: leave them be
    const cv::Vec3d g = out.photometric.gain[i];
    for (int y = 0; y < l.box.height; ++y)
      for (int x = 0; x < l.box.width; ++x) {
        if (!l.seen(y, x)) continue;
        const double r2 = double(l.radius(y, x)) * l.radius(y, x);
        const double v = std::exp(out.photometric.a * r2 + out.photometric.b * r2 * r2);
        cv::Vec3f& c = l.colour(y, x);
        for (int k = 0; k < 3; ++k) c[k] = static_cast<float>(c[k] / (g[k] * v));
      }
  }
  size_t li = 0;
  for (PhotoReport& r : reports_)
    if (r.used) r.gain = out.photometric.gain[li++];
  times_.compensation_s = since(t0);

  t0 = Clock::now();
  cv::Mat_<float> wsum;
  const cv::Mat_<cv::Vec3f> blended =
      blend_layers(layers_, size, options_.blend, options_.bands, &wsum, &out.dominant);
  times_.blending_s = since(t0);

  out.texture.create(size);
  out.covered = cv::Mat_<uint8_t>::zeros(size);
  out.coverage = cv::Mat_<uint8_t>::zeros(size);
  for (const PhotoLayer& l : layers_) {
    cv::Mat_<uint8_t> roi = out.coverage(l.box);
    roi += l.seen;
  }
  for (int r = 0; r < size.height; ++r)
    for (int c = 0; c < size.width; ++c) {
      if (wsum(r, c) > 0) {
        const cv::Vec3f v = blended(r, c);
        out.texture(r, c) =
            cv::Vec3b(cv::saturate_cast<uint8_t>(v[0]), cv::saturate_cast<uint8_t>(v[1]),
                      cv::saturate_cast<uint8_t>(v[2]));
        out.covered(r, c) = 1;
      } else if (grid_.valid(r, c)) {
        const uint8_t g = cv::saturate_cast<uint8_t>(255 * grid_.reflectance(r, c));
        out.texture(r, c) = cv::Vec3b(g, g, g);
      } else {
        out.texture(r, c) = cv::Vec3b(0, 0, 0);
      }
    }
  out.layers = std::move(layers_);
  out.photos = std::move(reports_);
  out.times = times_;
  return out;
}

cv::Mat_<uint8_t> seam_band(const TextureResult& result, int radius) {
  const cv::Size size = result.covered.size();
  cv::Mat_<uint8_t> edges = cv::Mat_<uint8_t>::zeros(size);
  for (const PhotoLayer& l : result.layers)
    for (int y = 0; y < l.box.height; ++y)
      for (int x = 0; x < l.box.width; ++x) {
        if (!l.seen(y, x)) continue;
        const int r = l.box.y + y, c = l.box.x + x;
        // A seen cell next to a covered cell outside this photo's frame.
        const int dr[4] = {-1, 1, 0, 0}, dc[4] = {0, 0, -1, 1};
        for (int k = 0; k < 4; ++k) {
          const int rr = r + dr[k], cc = c + dc[k];
          if (rr < 0 || cc < 0 || rr >= size.height || cc >= size.width) continue;
          if (!result.covered(rr, cc)) continue;
          const int ly = rr - l.box.y, lx = cc - l.box.x;
          const bool inside = ly >= 0 && lx >= 0 && ly < l.box.height && lx < l.box.width;
          if (!inside || !l.inside(ly, lx)) {
            edges(r, c) = 1;
            break;
          }
        }
      }
  cv::Mat band;
  cv::dilate(edges, band,
             cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * radius + 1, 2 * radius + 1)));
  cv::Mat_<uint8_t> out = band & result.covered;
  return out;
}

namespace {
cv::Scalar layer_colour(size_t i) {
  static const cv::Scalar k[] = {{0, 0, 255},   {0, 255, 0},   {255, 0, 0},   {0, 255, 255},
                                 {255, 0, 255}, {255, 255, 0}, {0, 128, 255}, {255, 128, 0},
                                 {128, 0, 255}, {0, 255, 128}, {128, 255, 0}, {255, 0, 128}};
  return k[i % 12];
}
}  // namespace

cv::Mat draw_photo_borders(const TextureResult& result) {
  cv::Mat out = result.texture.clone();
  for (size_t i = 0; i < result.layers.size(); ++i) {
    const PhotoLayer& l = result.layers[i];
    std::vector<std::vector<cv::Point>> contours;
    cv::Mat seen = l.seen.clone();
    cv::morphologyEx(seen, seen, cv::MORPH_CLOSE, cv::Mat::ones(5, 5, CV_8U));
    cv::findContours(seen, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_SIMPLE, l.box.tl());
    std::vector<std::vector<cv::Point>> keep;
    for (auto& c : contours)
      if (cv::contourArea(c) > 0.01 * l.box.area()) keep.push_back(std::move(c));
    cv::drawContours(out, keep, -1, layer_colour(i), 1, cv::LINE_8);
    const cv::Moments mo = cv::moments(seen, true);
    if (mo.m00 > 0) {
      const cv::Point at(l.box.x + static_cast<int>(mo.m10 / mo.m00) - 8,
                         l.box.y + static_cast<int>(mo.m01 / mo.m00) + 5);
      const double scale = std::max(0.4, result.texture.rows / 900.0);
      cv::putText(out, l.name, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(0, 0, 0), 3);
      cv::putText(out, l.name, at, cv::FONT_HERSHEY_SIMPLEX, scale, layer_colour(i), 1);
    }
  }
  return out;
}

cv::Mat draw_coverage(const TextureResult& result) {
  static const cv::Vec3b k[] = {
      {60, 60, 60}, {200, 90, 30}, {60, 180, 60}, {40, 200, 230}, {40, 40, 230}};
  cv::Mat out(result.coverage.size(), CV_8UC3);
  for (int r = 0; r < out.rows; ++r)
    for (int c = 0; c < out.cols; ++c) {
      const int n = std::min<int>(result.coverage(r, c), 4);
      const cv::Vec3b t = result.texture(r, c);
      const float shade = 0.55f + 0.45f * (t[0] + t[1] + t[2]) / (3 * 255.f);
      const bool lit = t != cv::Vec3b(0, 0, 0);
      out.at<cv::Vec3b>(r, c) = lit ? cv::Vec3b(k[n] * shade) : cv::Vec3b(0, 0, 0);
    }
  const char* labels[] = {"0 photos", "1", "2", "3", "4+"};
  for (int i = 0; i < 5; ++i) {
    const cv::Point at(8 + 90 * i, out.rows - 8);
    cv::rectangle(out, at + cv::Point(0, -14), at + cv::Point(14, 0), cv::Scalar(k[i]), cv::FILLED);
    cv::putText(out, labels[i], at + cv::Point(18, 0), cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(255, 255, 255), 1);
  }
  return out;
}

}  // namespace scanrig
