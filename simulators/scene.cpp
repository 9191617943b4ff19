#include "simulators/scene.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numbers>

namespace scanrig::sim {

namespace {

constexpr float kPi = std::numbers::pi_v<float>;

uint32_t hash3(int32_t x, int32_t y, uint32_t seed) {
  uint32_t h = seed * 0x9E3779B9u ^ static_cast<uint32_t>(x) * 0x85EBCA6Bu ^
               static_cast<uint32_t>(y) * 0xC2B2AE35u;
  h ^= h >> 16;
  h *= 0x7FEB352Du;
  h ^= h >> 15;
  h *= 0x846CA68Bu;
  h ^= h >> 16;
  return h;
}

float hashf(int32_t x, int32_t y, uint32_t seed) {
  return (hash3(x, y, seed) & 0xFFFFFF) / 16777215.f;
}

float smooth(float t) { return t * t * (3 - 2 * t); }

Vec3 mix(const Vec3& a, const Vec3& b, float t) { return a + (b - a) * t; }

float clamp01(float v) { return std::clamp(v, 0.f, 1.f); }

}  // namespace

float value_noise(float x, float y, uint32_t seed) {
  const float fx = std::floor(x), fy = std::floor(y);
  const int32_t ix = static_cast<int32_t>(fx), iy = static_cast<int32_t>(fy);
  const float tx = smooth(x - fx), ty = smooth(y - fy);
  const float a = hashf(ix, iy, seed), b = hashf(ix + 1, iy, seed);
  const float c = hashf(ix, iy + 1, seed), d = hashf(ix + 1, iy + 1, seed);
  return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}

float fbm(float x, float y, uint32_t seed, int octaves) {
  float sum = 0, amp = 0.5f, norm = 0;
  for (int i = 0; i < octaves; ++i) {
    sum += amp * value_noise(x, y, seed + 17 * i);
    norm += amp;
    x = x * 2.03f + 11.1f;
    y = y * 2.03f + 7.3f;
    amp *= 0.5f;
  }
  return sum / norm;
}

int Scene::add_material(Material m) {
  materials.push_back(std::move(m));
  return static_cast<int>(materials.size()) - 1;
}

void Scene::add_quad(const Vec3& o, const Vec3& u, const Vec3& v, int material) {
  Primitive p;
  p.shape = Shape::kQuad;
  p.o = o;
  p.u = u;
  p.v = v;
  p.material = material;
  prims.push_back(p);
}

void Scene::add_triangle(const Vec3& o, const Vec3& u, const Vec3& v, int material) {
  add_quad(o, u, v, material);
  prims.back().shape = Shape::kTriangle;
}

void Scene::add_box(const Vec3& lo, const Vec3& hi, int material, float yaw_rad) {
  Primitive p;
  p.shape = Shape::kBox;
  p.o = (lo + hi) / 2;
  p.u = (hi - lo) / 2;
  p.ax = Eigen::AngleAxisf(yaw_rad, Vec3::UnitZ()).toRotationMatrix();
  p.material = material;
  prims.push_back(p);
}

void Scene::add_cylinder(const Vec3& base, float radius, float height, int material) {
  Primitive p;
  p.shape = Shape::kCylinder;
  p.o = base;
  p.r = radius;
  p.v = Vec3(0, 0, height);
  p.material = material;
  prims.push_back(p);
}

void Scene::add_sphere(const Vec3& centre, float radius, int material) {
  Primitive p;
  p.shape = Shape::kSphere;
  p.o = centre;
  p.r = radius;
  p.material = material;
  prims.push_back(p);
}

void Scene::build() {
  for (Primitive& p : prims) {
    switch (p.shape) {
      case Shape::kQuad:
        p.lo = p.o.cwiseMin(p.o + p.u).cwiseMin(p.o + p.v).cwiseMin(p.o + p.u + p.v);
        p.hi = p.o.cwiseMax(p.o + p.u).cwiseMax(p.o + p.v).cwiseMax(p.o + p.u + p.v);
        break;
      case Shape::kTriangle:
        p.lo = p.o.cwiseMin(p.o + p.u).cwiseMin(p.o + p.v);
        p.hi = p.o.cwiseMax(p.o + p.u).cwiseMax(p.o + p.v);
        break;
      case Shape::kBox: {
        const Vec3 ext = p.ax.cwiseAbs() * p.u;
        p.lo = p.o - ext;
        p.hi = p.o + ext;
        break;
      }
      case Shape::kCylinder:
        p.lo = p.o - Vec3(p.r, p.r, 0);
        p.hi = p.o + Vec3(p.r, p.r, p.v.z());
        break;
      case Shape::kSphere:
        p.lo = p.o - Vec3::Constant(p.r);
        p.hi = p.o + Vec3::Constant(p.r);
        break;
    }
    p.lo -= Vec3::Constant(1e-4f);
    p.hi += Vec3::Constant(1e-4f);
  }
  order_.resize(prims.size());
  for (size_t i = 0; i < prims.size(); ++i) order_[i] = static_cast<int>(i);
  nodes_.clear();
  nodes_.reserve(2 * prims.size() + 1);
  if (!prims.empty()) build_node(0, static_cast<int>(prims.size()));
}

int Scene::build_node(int first, int count) {
  Node node;
  node.lo = Vec3::Constant(1e30f);
  node.hi = Vec3::Constant(-1e30f);
  Vec3 clo = node.lo, chi = node.hi;
  for (int i = first; i < first + count; ++i) {
    const Primitive& p = prims[order_[i]];
    node.lo = node.lo.cwiseMin(p.lo);
    node.hi = node.hi.cwiseMax(p.hi);
    const Vec3 c = (p.lo + p.hi) / 2;
    clo = clo.cwiseMin(c);
    chi = chi.cwiseMax(c);
  }
  const int index = static_cast<int>(nodes_.size());
  nodes_.push_back(node);
  if (count <= 4) {
    nodes_[index].first = first;
    nodes_[index].count = count;
    return index;
  }
  int axis = 0;
  (chi - clo).maxCoeff(&axis);
  const int mid = first + count / 2;
  std::nth_element(order_.begin() + first, order_.begin() + mid, order_.begin() + first + count,
                   [&](int a, int b) {
                     return prims[a].lo[axis] + prims[a].hi[axis] <
                            prims[b].lo[axis] + prims[b].hi[axis];
                   });
  const int left = build_node(first, mid - first);
  const int right = build_node(mid, first + count - mid);
  nodes_[index].left = left;
  nodes_[index].right = right;
  nodes_[index].axis = axis;
  return index;
}

namespace {

bool slab(const Vec3& lo, const Vec3& hi, const Vec3& o, const Vec3& inv, float tmax) {
  float t0 = 0, t1 = tmax;
  for (int k = 0; k < 3; ++k) {
    float a = (lo[k] - o[k]) * inv[k], b = (hi[k] - o[k]) * inv[k];
    if (a > b) std::swap(a, b);
    t0 = std::max(t0, a);
    t1 = std::min(t1, b);
    if (t0 > t1) return false;
  }
  return true;
}

constexpr float kEps = 1e-5f;

}  // namespace

bool Scene::hit_prim(const Primitive& p, const Vec3& o, const Vec3& d, float tmax, Hit* hit) const {
  switch (p.shape) {
    case Shape::kQuad:
    case Shape::kTriangle: {
      const Vec3 n = p.u.cross(p.v);
      const float dn = d.dot(n);
      if (std::abs(dn) < 1e-12f) return false;
      const float t = (p.o - o).dot(n) / dn;
      if (t <= kEps || t >= tmax) return false;
      const Vec3 q = o + d * t - p.o;
      // Barycentric-style coordinates along u and v.
      const float uu = p.u.dot(p.u), uv = p.u.dot(p.v), vv = p.v.dot(p.v);
      const float qu = q.dot(p.u), qv = q.dot(p.v);
      const float det = uu * vv - uv * uv;
      const float a = (qu * vv - qv * uv) / det, b = (qv * uu - qu * uv) / det;
      if (a < 0 || b < 0 || a > 1 || b > 1) return false;
      if (p.shape == Shape::kTriangle && a + b > 1) return false;
      if (hit) {
        hit->t = t;
        hit->p = o + d * t;
        hit->n = n.normalized();
        hit->uv = Vec2(a * std::sqrt(uu), b * std::sqrt(vv));
      }
      return true;
    }
    case Shape::kBox: {
      // The ray in the box's own frame. The dot products with its axes are
      // written out: an Eigen product here is a function call per ray in a
      // sanitiser build, where it was a third of every rendering.
      const Vec3 rel = o - p.o;
      Vec3 lo_o, lo_d;
      for (int k = 0; k < 3; ++k) {
        const float a0 = p.ax(0, k), a1 = p.ax(1, k), a2 = p.ax(2, k);
        lo_o[k] = a0 * rel[0] + a1 * rel[1] + a2 * rel[2];
        lo_d[k] = a0 * d[0] + a1 * d[1] + a2 * d[2];
      }
      float t0 = -1e30f, t1 = 1e30f;
      int axis0 = 0, axis1 = 0;
      for (int k = 0; k < 3; ++k) {
        if (std::abs(lo_d[k]) < 1e-12f) {
          if (std::abs(lo_o[k]) > p.u[k]) return false;
          continue;
        }
        float a = (-p.u[k] - lo_o[k]) / lo_d[k], b = (p.u[k] - lo_o[k]) / lo_d[k];
        if (a > b) std::swap(a, b);
        if (a > t0) {
          t0 = a;
          axis0 = k;
        }
        if (b < t1) {
          t1 = b;
          axis1 = k;
        }
      }
      if (t0 > t1) return false;
      float t = t0;
      int axis = axis0;
      if (t <= kEps) {  // starting inside
        t = t1;
        axis = axis1;
      }
      if (t <= kEps || t >= tmax) return false;
      if (hit) {
        const Vec3 lp = lo_o + lo_d * t;
        Vec3 ln = Vec3::Zero();
        ln[axis] = lp[axis] > 0 ? 1.f : -1.f;
        hit->t = t;
        hit->p = o + d * t;
        hit->n = p.ax * ln;
        // Vertical faces keep z as their second coordinate.
        if (axis == 2)
          hit->uv = Vec2(lp[0] + p.u[0], lp[1] + p.u[1]);
        else
          hit->uv = Vec2(lp[axis == 0 ? 1 : 0] + p.u[axis == 0 ? 1 : 0], lp[2] + p.u[2]);
      }
      return true;
    }
    case Shape::kCylinder: {
      const float ox = o.x() - p.o.x(), oy = o.y() - p.o.y();
      const float a = d.x() * d.x() + d.y() * d.y();
      const float z0 = p.o.z(), z1 = p.o.z() + p.v.z();
      float best = tmax;
      Vec3 bn;
      bool found = false;
      if (a > 1e-12f) {
        const float b = ox * d.x() + oy * d.y();
        const float c = ox * ox + oy * oy - p.r * p.r;
        const float disc = b * b - a * c;
        if (disc >= 0) {
          const float s = std::sqrt(disc);
          for (float t : {(-b - s) / a, (-b + s) / a}) {
            if (t <= kEps || t >= best) continue;
            const float z = o.z() + d.z() * t;
            if (z < z0 || z > z1) continue;
            best = t;
            bn = Vec3(ox + d.x() * t, oy + d.y() * t, 0) / p.r;
            found = true;
            break;
          }
        }
      }
      if (std::abs(d.z()) > 1e-12f) {
        for (float zc : {z0, z1}) {
          const float t = (zc - o.z()) / d.z();
          if (t <= kEps || t >= best) continue;
          const float x = ox + d.x() * t, y = oy + d.y() * t;
          if (x * x + y * y > p.r * p.r) continue;
          best = t;
          bn = Vec3(0, 0, zc == z1 ? 1.f : -1.f);
          found = true;
        }
      }
      if (!found) return false;
      if (hit) {
        hit->t = best;
        hit->p = o + d * best;
        hit->n = bn;
        const float ang = std::atan2(hit->p.y() - p.o.y(), hit->p.x() - p.o.x());
        hit->uv = Vec2((ang + kPi) * p.r, hit->p.z() - z0);
      }
      return true;
    }
    case Shape::kSphere: {
      const Vec3 oc = o - p.o;
      const float b = oc.dot(d), c = oc.dot(oc) - p.r * p.r;
      const float disc = b * b - c;
      if (disc < 0) return false;
      const float s = std::sqrt(disc);
      float t = -b - s;
      if (t <= kEps) t = -b + s;
      if (t <= kEps || t >= tmax) return false;
      if (hit) {
        hit->t = t;
        hit->p = o + d * t;
        hit->n = (hit->p - p.o) / p.r;
        hit->uv = Vec2((std::atan2(hit->n.y(), hit->n.x()) + kPi) * p.r,
                       std::asin(std::clamp(hit->n.z(), -1.f, 1.f)) * p.r);
      }
      return true;
    }
  }
  return false;
}

template <bool kAnyHit>
bool Scene::traverse(const Vec3& o, const Vec3& d, float tmax, Hit* hit) const {
  if (nodes_.empty()) return false;
  const Vec3 inv(1.f / (d.x() == 0 ? 1e-20f : d.x()), 1.f / (d.y() == 0 ? 1e-20f : d.y()),
                 1.f / (d.z() == 0 ? 1e-20f : d.z()));
  int stack[64];
  int top = 0;
  stack[top++] = 0;
  bool any = false;
  float best = tmax;
  while (top > 0) {
    const Node& n = nodes_[stack[--top]];
    if (!slab(n.lo, n.hi, o, inv, best)) continue;
    if (n.left < 0) {
      for (int i = n.first; i < n.first + n.count; ++i) {
        const Primitive& p = prims[order_[i]];
        if (!slab(p.lo, p.hi, o, inv, best)) continue;  // cheap: most of a leaf is missed
        if (kAnyHit) {
          if (hit_prim(p, o, d, best, nullptr)) return true;
        } else if (hit_prim(p, o, d, best, hit)) {
          best = hit->t;
          hit->prim = order_[i];
          hit->material = p.material;
          any = true;
        }
      }
    } else if (top + 2 <= 64) {
      // The left child holds the lower centres along the axis: a ray going up
      // that axis meets it first, so it is popped first and its hit prunes
      // the other side.
      const bool up = d[n.axis] > 0;
      stack[top++] = up ? n.right : n.left;
      stack[top++] = up ? n.left : n.right;
    }
  }
  return any;
}

std::optional<Hit> Scene::intersect(const Vec3& origin, const Vec3& dir, float tmax) const {
  Hit h;
  if (traverse<false>(origin, dir, tmax, &h)) return h;
  return std::nullopt;
}

bool Scene::occluded(const Vec3& origin, const Vec3& dir, float tmax) const {
  return traverse<true>(origin, dir, tmax, nullptr);
}

Vec3 Scene::albedo(const Hit& h) const {
  const Material& m = materials[h.material];
  const float s = m.scale;
  const float u = h.uv.x(), v = h.uv.y();
  const uint32_t sd = m.seed;
  switch (m.pattern) {
    case Pattern::kPlain:
      return m.base * (0.9f + 0.2f * fbm(u / s, v / s, sd));
    case Pattern::kWood: {
      const float g = std::sin(2 * kPi * (v / s + 2.5f * fbm(u * 0.6f / s, v * 3 / s, sd)));
      return mix(m.base, m.alt, 0.5f + 0.5f * g) * (0.9f + 0.2f * value_noise(u * 40, v * 4, sd));
    }
    case Pattern::kBrick: {
      const float bw = s * 2.2f, bh = s * 0.7f, mortar = 0.012f;
      const int row = static_cast<int>(std::floor(v / bh));
      const float uo = u + ((row & 1) ? bw / 2 : 0);
      const int col = static_cast<int>(std::floor(uo / bw));
      const float fu = uo - col * bw, fv = v - row * bh;
      if (fu < mortar || fv < mortar)
        return m.alt * (0.9f + 0.2f * value_noise(u * 80, v * 80, sd));
      const float k = 0.75f + 0.5f * hashf(row, col, sd);
      return m.base * k * (0.85f + 0.3f * fbm(u * 12, v * 12, sd + 5));
    }
    case Pattern::kTiles: {
      const int i = static_cast<int>(std::floor(u / s)), j = static_cast<int>(std::floor(v / s));
      const float fu = u - i * s, fv = v - j * s;
      if (fu < 0.005f || fv < 0.005f) return m.alt * 0.5f;
      const Vec3 c = ((i + j) & 1) ? m.alt : m.base;
      return c * (0.85f + 0.15f * hashf(i, j, sd)) * (0.9f + 0.2f * fbm(u * 8, v * 8, sd));
    }
    case Pattern::kPoster: {
      Vec3 c = m.base * (0.95f + 0.05f * value_noise(u * 30, v * 30, sd));
      for (const PosterShape& sh : m.shapes) {
        const Vec2 q = (h.uv - sh.centre).cwiseAbs();
        bool in = q.x() < sh.half.x() && q.y() < sh.half.y();
        if (in && sh.ellipse) {
          const Vec2 e = q.cwiseQuotient(sh.half);
          in = e.squaredNorm() < 1;
        }
        if (in && sh.text) in = value_noise(u * 90, v * 10, sd) > 0.35f;  // word gaps
        if (in && sh.photo) {
          // Sky over hills over foreground, with fine detail: reads as a photograph.
          const Vec2 q2 = (h.uv - sh.centre + sh.half).cwiseQuotient(2 * sh.half);
          const float horizon = 0.55f + 0.15f * (fbm(q2.x() * 3, 0.5f, sd + 7) - 0.5f);
          const float detail = fbm(q2.x() * 12, q2.y() * 12, sd + 11, 5);
          if (1 - q2.y() > horizon) {
            c = mix(Vec3(0.55f, 0.7f, 0.9f), Vec3(0.9f, 0.9f, 0.92f),
                    smooth(clamp01((detail - 0.45f) * 3)));
          } else {
            c = mix(sh.colour, Vec3(0.25f, 0.3f, 0.12f), detail) *
                (0.6f + 0.8f * fbm(q2.x() * 40, q2.y() * 40, sd + 13));
          }
          continue;
        }
        if (in) c = sh.colour;
      }
      return c;
    }
    case Pattern::kGrass: {
      const float blades = value_noise(u * 60, v * 15, sd);
      const float earth = smooth(clamp01((fbm(u / s, v / s, sd) - 0.55f) * 5));
      return mix(m.base, m.alt, earth) * (0.7f + 0.6f * blades);
    }
    case Pattern::kGravel: {
      const float g =
          hashf(static_cast<int>(std::floor(u * 70)), static_cast<int>(std::floor(v * 70)), sd);
      // Stones at centimetre scale over stains and wheel ruts at metre scale.
      return mix(m.base, m.alt, 0.3f * g + 0.7f * smooth(fbm(u / s, v / s, sd + 3)));
    }
    case Pattern::kRoof: {
      const float row = v / s;
      const float fr = row - std::floor(row);
      const int ri = static_cast<int>(std::floor(row));
      const int ci = static_cast<int>(std::floor(u / (s * 0.8f) + (ri & 1) * 0.5f));
      const float k = 0.6f + 0.5f * fr;
      return mix(m.base, m.alt, hashf(ri, ci, sd) * 0.6f) * k;
    }
    case Pattern::kMetal:
      return m.base * (0.9f + 0.1f * value_noise(u * 3 / s, v * 300, sd)) *
             (0.95f + 0.1f * fbm(u / s, v / s, sd));
    case Pattern::kBark:
      return mix(m.base, m.alt, fbm(u * 25, v * 2, sd)) *
             (0.8f + 0.3f * value_noise(u * 60, v * 6, sd));
    case Pattern::kFoliage: {
      const float f = fbm(u / s, v / s, sd, 5);
      return mix(m.base, m.alt, smooth(clamp01((f - 0.35f) * 3))) *
             (0.75f + 0.5f * value_noise(u * 40, v * 40, sd));
    }
    case Pattern::kGlass:
      return m.base * (0.7f + 0.6f * fbm(u * 2 / s, v * 0.5f / s, sd));
    case Pattern::kMarker: {
      const Vec2 c(s, s);
      return (h.uv - c).norm() < m.marker_radius ? m.alt : m.base;
    }
    case Pattern::kCarpet: {
      const float g =
          hashf(static_cast<int>(std::floor(u * 250)), static_cast<int>(std::floor(v * 250)), sd);
      return mix(m.base, m.alt, 0.3f * g + 0.5f * fbm(u / s, v / s, sd));
    }
    case Pattern::kStripes: {
      const int i = static_cast<int>(std::floor(u / s));
      return ((i & 1) ? m.alt : m.base) * (0.9f + 0.2f * fbm(u * 5, v * 5, sd));
    }
    case Pattern::kConcrete: {
      const float stains = fbm(u / s, v / s, sd, 5);
      return m.base * (0.7f + 0.5f * stains) * (0.92f + 0.16f * value_noise(u * 120, v * 120, sd));
    }
  }
  return m.base;
}

float Scene::ir_albedo(const Hit& h, const Vec3& rgb) const {
  const Material& m = materials[h.material];
  float ir = m.ir_wr * rgb.x() + m.ir_wg * rgb.y() + m.ir_wb * rgb.z() + m.ir_bias;
  if (m.pattern == Pattern::kPoster) {
    // Most printing inks are transparent in the near infrared: the poster
    // shows as paper, except carbon-black text.
    const float paper =
        m.ir_wr * m.base.x() + m.ir_wg * m.base.y() + m.ir_wb * m.base.z() + m.ir_bias;
    ir = 0.75f * paper + 0.25f * ir;
    for (const PosterShape& sh : m.shapes)
      if (sh.text) {
        const Vec2 q = (h.uv - sh.centre).cwiseAbs();
        if (q.x() < sh.half.x() && q.y() < sh.half.y() &&
            value_noise(h.uv.x() * 90, h.uv.y() * 10, m.seed) > 0.35f)
          ir = 0.06f;
      }
  }
  // Pigments and finishes whose infrared differs from their colour.
  ir += m.ir_noise * 2 *
        (fbm(h.uv.x() * 1.7f / m.scale, h.uv.y() * 1.7f / m.scale, m.seed + 991) - 0.5f);
  return std::clamp(ir, 0.02f, 0.98f);
}

Vec3 Scene::sky(const Vec3& dir) const {
  const float e = std::clamp(dir.z(), -1.f, 1.f);
  const Vec3 horizon(0.78f, 0.83f, 0.9f), zenith(0.25f, 0.42f, 0.8f);
  if (e <= 0) return horizon * 0.9f;
  Vec3 c = mix(horizon, zenith, std::pow(e, 0.6f));
  const float cloud = fbm(dir.x() / (e + 0.1f) * 1.5f, dir.y() / (e + 0.1f) * 1.5f, 4242, 5);
  return mix(c, Vec3(0.95f, 0.95f, 0.97f), smooth(clamp01((cloud - 0.5f) * 3)));
}

Vec3 Scene::radiance(const Hit& h, const Vec3& dir) const {
  Vec3 n = h.n;
  if (n.dot(dir) > 0) n = -n;
  Vec3 irr = ambient;
  const Vec3 p = h.p + n * 2e-3f;
  for (const Light& L : lights) {
    Vec3 l = L.position - h.p;
    const float dist = l.norm();
    l /= dist;
    const float ndotl = n.dot(l);
    if (ndotl <= 0) continue;
    if (L.shadows && occluded(p, l, dist - 4e-3f)) continue;
    const float fall = L.sun ? 1.f : L.reach_m * L.reach_m / (L.reach_m * L.reach_m + dist * dist);
    irr += L.colour * (ndotl * fall);
  }
  return albedo(h).cwiseProduct(irr);
}

}  // namespace scanrig::sim
