#include "simulators/worlds.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numbers>

namespace scanrig::sim {

namespace {

constexpr float kPi = std::numbers::pi_v<float>;

struct Rand {
  std::mt19937 gen;
  explicit Rand(uint32_t seed) : gen(seed) {}
  float uni(float a, float b) { return std::uniform_real_distribution<float>(a, b)(gen); }
  int pick(int n) { return std::uniform_int_distribution<int>(0, n - 1)(gen); }
  bool chance(float p) { return uni(0, 1) < p; }
  uint32_t seed() { return gen(); }
};

float U(std::mt19937& g, float a, float b) {
  return std::uniform_real_distribution<float>(a, b)(g);
}

// Infrared behaviour of an ordinary paint or finish: mostly the red channel,
// partly green, barely blue, plus a per-material offset the eye cannot see.
void random_ir(std::mt19937& g, Material& m) {
  m.ir_wr = U(g, 0.7f, 1.0f);
  m.ir_wg = U(g, -0.05f, 0.15f);
  m.ir_wb = U(g, -0.25f, -0.05f);
  m.ir_bias = U(g, -0.05f, 0.22f);
  m.ir_noise = U(g, 0.02f, 0.1f);
}

Vec3 hsv(float h, float s, float v) {
  const float c = v * s, x = c * (1 - std::abs(std::fmod(h / 60.f, 2.f) - 1)), m = v - c;
  Vec3 r;
  if (h < 60)
    r = {c, x, 0};
  else if (h < 120)
    r = {x, c, 0};
  else if (h < 180)
    r = {0, c, x};
  else if (h < 240)
    r = {0, x, c};
  else if (h < 300)
    r = {x, 0, c};
  else
    r = {c, 0, x};
  return r + Vec3::Constant(m);
}

Vec3 random_colour(Rand& r, float smin = 0.2f, float smax = 0.9f, float vmin = 0.2f,
                   float vmax = 0.9f) {
  return hsv(r.uni(0, 359.9f), r.uni(smin, smax), r.uni(vmin, vmax));
}

// A vertical wall's frame: origin at floor level, `along` the wall, `in`
// pointing into the room.
struct WallFrame {
  Vec3 o, along, in;
  float length;
  Vec3 at(float s, float z, float d) const { return o + along * s + Vec3(0, 0, z) + in * d; }
};

class Builder {
 public:
  Builder(Scene& s, uint32_t seed) : scene(s), r(seed) {}
  Scene& scene;
  Rand r;

  int mat(Pattern p, const Vec3& base, const Vec3& alt, float scale) {
    Material m = paint(r.gen, base);
    m.pattern = p;
    m.alt = alt;
    m.scale = scale;
    return scene.add_material(m);
  }

  // Box between two points given in a wall frame (frames are axis-aligned).
  void box_in(const WallFrame& w, float s0, float s1, float z0, float z1, float d0, float d1,
              int m) {
    const Vec3 a = w.at(s0, z0, d0), b = w.at(s1, z1, d1);
    scene.add_box(a.cwiseMin(b), a.cwiseMax(b), m);
  }

  void quad_on(const WallFrame& w, float s0, float z0, float sw, float h, float d, int m) {
    scene.add_quad(w.at(s0, z0, d), w.along * sw, Vec3(0, 0, h), m);
  }

  int poster_material(float w, float h) {
    Material m = paint(r.gen, Vec3(0.85f, 0.84f, 0.8f) * r.uni(0.85f, 1.05f));
    m.pattern = Pattern::kPoster;
    m.ir_wr = 0.55f;
    m.ir_bias = 0.3f;
    const int n = 4 + r.pick(8);
    for (int i = 0; i < n; ++i) {
      PosterShape sh;
      sh.half = Vec2(r.uni(0.04f, 0.3f) * w, r.uni(0.04f, 0.3f) * h);
      sh.centre = Vec2(r.uni(sh.half.x(), w - sh.half.x()), r.uni(sh.half.y(), h - sh.half.y()));
      sh.ellipse = r.chance(0.35f);
      sh.colour = random_colour(r, 0.4f, 1.f, 0.2f, 0.95f);
      m.shapes.push_back(sh);
    }
    if (r.chance(0.6f)) {  // a photograph on the poster
      PosterShape sh;
      sh.photo = true;
      sh.half = Vec2(r.uni(0.3f, 0.42f) * w, r.uni(0.2f, 0.3f) * h);
      sh.centre = Vec2(w / 2, h * r.uni(0.35f, 0.6f));
      sh.colour = random_colour(r, 0.3f, 0.7f, 0.3f, 0.7f);
      m.shapes.push_back(sh);
    }
    // Title and lines of text.
    const int lines = 2 + r.pick(6);
    for (int i = 0; i < lines; ++i) {
      PosterShape sh;
      sh.text = true;
      sh.half = Vec2(r.uni(0.2f, 0.42f) * w, (i == 0 ? 0.035f : 0.012f) * h * 2);
      sh.centre = Vec2(w / 2 + r.uni(-0.05f, 0.05f) * w, h * (0.92f - 0.07f * i));
      sh.colour = Vec3(0.03f, 0.03f, 0.04f);
      m.shapes.push_back(sh);
    }
    return scene.add_material(m);
  }

  void poster(const WallFrame& w, float s0, float z0, float pw, float ph) {
    quad_on(w, s0, z0, pw, ph, 0.004f, poster_material(pw, ph));
  }

  void door(const WallFrame& w, float s0, float floor_z) {
    const float dw = r.uni(0.8f, 1.0f), dh = r.uni(2.0f, 2.15f);
    const int leaf =
        r.chance(0.5f)
            ? mat(Pattern::kWood, Vec3(0.45f, 0.28f, 0.15f), Vec3(0.3f, 0.17f, 0.08f), 0.05f)
            : mat(Pattern::kPlain, random_colour(r, 0.1f, 0.6f, 0.3f, 0.8f), Vec3::Zero(), 0.3f);
    const int frame =
        mat(Pattern::kPlain, random_colour(r, 0.0f, 0.3f, 0.5f, 0.95f), Vec3::Zero(), 0.2f);
    const int metal = mat(Pattern::kMetal, Vec3(0.7f, 0.7f, 0.72f), Vec3::Zero(), 0.05f);
    box_in(w, s0, s0 + dw, floor_z, floor_z + dh, 0.0f, 0.035f, leaf);
    box_in(w, s0 - 0.07f, s0, floor_z, floor_z + dh + 0.07f, 0.0f, 0.05f, frame);
    box_in(w, s0 + dw, s0 + dw + 0.07f, floor_z, floor_z + dh + 0.07f, 0.0f, 0.05f, frame);
    box_in(w, s0, s0 + dw, floor_z + dh, floor_z + dh + 0.07f, 0.0f, 0.05f, frame);
    box_in(w, s0 + dw - 0.16f, s0 + dw - 0.06f, floor_z + 1.0f, floor_z + 1.04f, 0.035f, 0.09f,
           metal);
  }

  void shelf(const WallFrame& w, float s0, float floor_z) {
    const float sw = r.uni(0.8f, 1.6f), sh = r.uni(1.6f, 2.2f), dp = r.uni(0.3f, 0.45f);
    const int wood =
        r.chance(0.5f)
            ? mat(Pattern::kWood, Vec3(0.6f, 0.45f, 0.3f), Vec3(0.45f, 0.32f, 0.2f), 0.04f)
            : mat(Pattern::kMetal, random_colour(r, 0.0f, 0.3f, 0.3f, 0.8f), Vec3::Zero(), 0.1f);
    box_in(w, s0, s0 + 0.02f, floor_z, floor_z + sh, 0, dp, wood);
    box_in(w, s0 + sw - 0.02f, s0 + sw, floor_z, floor_z + sh, 0, dp, wood);
    box_in(w, s0, s0 + sw, floor_z, floor_z + sh, 0, 0.01f, wood);
    const int levels = 4 + r.pick(2);
    for (int i = 0; i < levels; ++i) {
      const float z = floor_z + 0.05f + i * (sh - 0.1f) / (levels - 1);
      box_in(w, s0 + 0.02f, s0 + sw - 0.02f, z - 0.02f, z, 0.01f, dp, wood);
      if (i == levels - 1) break;
      // Books and boxes on this level.
      float s = s0 + 0.03f;
      const float room = (sh - 0.1f) / (levels - 1) - 0.04f;
      while (s < s0 + sw - 0.08f) {
        if (r.chance(0.12f)) {
          s += r.uni(0.05f, 0.2f);
          continue;
        }
        const float bw = r.chance(0.15f) ? r.uni(0.15f, 0.3f) : r.uni(0.02f, 0.06f);
        const float bh = std::min(room, r.uni(0.15f, 0.32f));
        const float bd = r.uni(0.15f, dp - 0.03f);
        if (s + bw > s0 + sw - 0.03f) break;
        const int m = mat(r.chance(0.2f) ? Pattern::kStripes : Pattern::kPlain,
                          random_colour(r, 0.3f, 0.9f, 0.15f, 0.85f), random_colour(r), 0.02f);
        box_in(w, s, s + bw, z, z + bh, dp - bd, dp - 0.005f, m);
        s += bw + 0.002f;
      }
    }
  }

  void table(float x, float y, float yaw, float floor_z) {
    const float tw = r.uni(1.0f, 1.8f), td = r.uni(0.6f, 0.9f), th = r.uni(0.72f, 0.78f);
    const int top =
        r.chance(0.5f)
            ? mat(Pattern::kWood, Vec3(0.7f, 0.55f, 0.38f), Vec3(0.55f, 0.4f, 0.26f), 0.06f)
            : mat(Pattern::kPlain, random_colour(r, 0.0f, 0.3f, 0.4f, 0.9f), Vec3::Zero(), 0.2f);
    const int leg = mat(Pattern::kMetal, Vec3(0.3f, 0.3f, 0.32f), Vec3::Zero(), 0.05f);
    const float c = std::cos(yaw), s = std::sin(yaw);
    auto P = [&](float a, float b) { return Vec3(x + a * c - b * s, y + a * s + b * c, 0); };
    const Vec3 ctr = P(0, 0);
    scene.add_box(Vec3(ctr.x() - tw / 2, ctr.y() - td / 2, floor_z + th - 0.03f),
                  Vec3(ctr.x() + tw / 2, ctr.y() + td / 2, floor_z + th), top, 0);
    scene.prims.back().ax = Eigen::AngleAxisf(yaw, Vec3::UnitZ()).toRotationMatrix();
    for (float a : {-tw / 2 + 0.05f, tw / 2 - 0.05f})
      for (float b : {-td / 2 + 0.05f, td / 2 - 0.05f}) {
        const Vec3 p = P(a, b);
        scene.add_cylinder(Vec3(p.x(), p.y(), floor_z), 0.022f, th - 0.03f, leg);
      }
    // Things on the table: a monitor, a box, a lamp.
    const int n = r.pick(4);
    for (int i = 0; i < n; ++i) {
      const Vec3 p =
          P(r.uni(-tw / 2 + 0.25f, tw / 2 - 0.25f), r.uni(-td / 2 + 0.2f, td / 2 - 0.2f));
      if (r.chance(0.5f)) {
        const int screen = mat(Pattern::kPlain, Vec3(0.04f, 0.04f, 0.05f), Vec3::Zero(), 0.3f);
        const float mw = r.uni(0.45f, 0.6f);
        scene.add_box(Vec3(p.x() - mw / 2, p.y() - 0.03f, floor_z + th + 0.12f),
                      Vec3(p.x() + mw / 2, p.y() + 0.03f, floor_z + th + 0.12f + mw * 0.62f),
                      screen, 0);
        scene.prims.back().ax =
            Eigen::AngleAxisf(yaw + r.uni(-0.5f, 0.5f), Vec3::UnitZ()).toRotationMatrix();
        scene.add_box(Vec3(p.x() - 0.1f, p.y() - 0.08f, floor_z + th),
                      Vec3(p.x() + 0.1f, p.y() + 0.08f, floor_z + th + 0.13f), leg, 0);
      } else {
        const Vec3 sz(r.uni(0.1f, 0.4f), r.uni(0.1f, 0.3f), r.uni(0.05f, 0.35f));
        scene.add_box(Vec3(p.x() - sz.x() / 2, p.y() - sz.y() / 2, floor_z + th),
                      Vec3(p.x() + sz.x() / 2, p.y() + sz.y() / 2, floor_z + th + sz.z()),
                      mat(Pattern::kPlain, random_colour(r), Vec3::Zero(), 0.1f), r.uni(0, kPi));
      }
    }
  }

  void chair(float x, float y, float floor_z) {
    const int m =
        mat(Pattern::kCarpet, random_colour(r, 0.3f, 0.8f, 0.15f, 0.6f), random_colour(r), 0.05f);
    const int leg = mat(Pattern::kMetal, Vec3(0.2f, 0.2f, 0.22f), Vec3::Zero(), 0.05f);
    const float yaw = r.uni(0, 2 * kPi);
    scene.add_box(Vec3(x - 0.22f, y - 0.22f, floor_z + 0.42f),
                  Vec3(x + 0.22f, y + 0.22f, floor_z + 0.48f), m, yaw);
    const Vec3 back(x - 0.2f * std::cos(yaw), y - 0.2f * std::sin(yaw), 0);
    scene.add_box(Vec3(back.x() - 0.03f, back.y() - 0.21f, floor_z + 0.5f),
                  Vec3(back.x() + 0.03f, back.y() + 0.21f, floor_z + 0.9f), m, 0);
    scene.prims.back().ax = Eigen::AngleAxisf(yaw, Vec3::UnitZ()).toRotationMatrix();
    scene.prims.back().o = Vec3(back.x(), back.y(), floor_z + 0.7f);
    scene.add_cylinder(Vec3(x, y, floor_z), 0.03f, 0.42f, leg);
  }

  void cabinet(const WallFrame& w, float s0, float floor_z) {
    const float cw = r.uni(0.5f, 1.0f), ch = r.uni(0.7f, 1.9f), cd = r.uni(0.4f, 0.6f);
    const int body =
        mat(Pattern::kMetal, random_colour(r, 0.0f, 0.4f, 0.35f, 0.85f), Vec3::Zero(), 0.1f);
    const int dark = mat(Pattern::kPlain, Vec3(0.08f, 0.08f, 0.09f), Vec3::Zero(), 0.1f);
    box_in(w, s0, s0 + cw, floor_z, floor_z + ch, 0, cd, body);
    const int drawers = 2 + r.pick(3);
    for (int i = 1; i < drawers; ++i) {
      const float z = floor_z + ch * i / drawers;
      box_in(w, s0 + 0.01f, s0 + cw - 0.01f, z - 0.006f, z + 0.006f, cd, cd + 0.004f, dark);
      box_in(w, s0 + cw / 2 - 0.08f, s0 + cw / 2 + 0.08f, z - 0.07f, z - 0.05f, cd, cd + 0.025f,
             dark);
    }
  }
};

void laboratory(Scene& s, uint32_t seed) {
  Builder b(s, seed);
  Rand& r = b.r;
  const float W = r.uni(7.f, 11.f), D = r.uni(5.f, 8.f), H = r.uni(2.7f, 3.4f);
  const float hs = r.uni(1.1f, 1.5f);  // scanner height above the floor
  const float x0 = -W * r.uni(0.35f, 0.65f), y0 = -D * r.uni(0.35f, 0.65f);
  const float x1 = x0 + W, y1 = y0 + D, zf = -hs, zc = H - hs;
  s.ambient = Vec3(0.28f, 0.28f, 0.27f);

  const int floor_m = r.chance(0.5f)
                          ? b.mat(Pattern::kTiles, random_colour(r, 0.0f, 0.25f, 0.5f, 0.85f),
                                  random_colour(r, 0.0f, 0.3f, 0.2f, 0.6f), r.uni(0.3f, 0.6f))
                          : b.mat(r.chance(0.5f) ? Pattern::kCarpet : Pattern::kConcrete,
                                  random_colour(r, 0.1f, 0.5f, 0.25f, 0.6f),
                                  random_colour(r, 0.1f, 0.5f, 0.2f, 0.5f), r.uni(0.3f, 1.f));
  s.add_quad(Vec3(x0, y0, zf), Vec3(W, 0, 0), Vec3(0, D, 0), floor_m);
  const int ceil_m =
      b.mat(Pattern::kTiles, Vec3(0.85f, 0.85f, 0.83f), Vec3(0.7f, 0.7f, 0.68f), 0.6f);
  s.add_quad(Vec3(x0, y0, zc), Vec3(W, 0, 0), Vec3(0, D, 0), ceil_m);

  // Walls, counter-clockwise seen from above, each with its inward normal.
  const WallFrame walls[4] = {
      {Vec3(x0, y0, zf), Vec3(1, 0, 0), Vec3(0, 1, 0), W},
      {Vec3(x1, y0, zf), Vec3(0, 1, 0), Vec3(-1, 0, 0), D},
      {Vec3(x1, y1, zf), Vec3(-1, 0, 0), Vec3(0, -1, 0), W},
      {Vec3(x0, y1, zf), Vec3(0, -1, 0), Vec3(1, 0, 0), D},
  };
  const Vec3 wall_colour = random_colour(r, 0.1f, 0.5f, 0.55f, 0.92f);
  for (int i = 0; i < 4; ++i) {
    const Vec3 c = r.chance(0.3f) ? random_colour(r, 0.1f, 0.5f, 0.4f, 0.9f) : wall_colour;
    const int m = r.chance(0.15f) ? b.mat(Pattern::kBrick, Vec3(0.55f, 0.25f, 0.18f),
                                          Vec3(0.7f, 0.68f, 0.62f), 0.1f)
                                  : b.mat(Pattern::kPlain, c, Vec3::Zero(), 0.5f);
    s.add_quad(walls[i].o, walls[i].along * walls[i].length, Vec3(0, 0, H), m);
    // Skirting board.
    b.box_in(walls[i], 0, walls[i].length, 0, 0.1f, 0, 0.015f,
             b.mat(Pattern::kPlain, random_colour(r, 0, 0.3f, 0.1f, 0.6f), Vec3::Zero(), 0.3f));
  }

  // Furnish each wall from left to right, leaving gaps.
  for (int i = 0; i < 4; ++i) {
    const WallFrame& w = walls[i];
    float pos = r.uni(0.2f, 0.8f);
    while (pos < w.length - 1.0f) {
      const int what = r.pick(7);
      if (what == 0) {
        b.door(w, pos, 0);
        pos += 1.2f;
      } else if (what == 1) {
        b.shelf(w, pos, 0);
        pos += 1.7f;
      } else if (what == 2) {
        b.cabinet(w, pos, 0);
        pos += 1.1f;
      } else if (what == 3) {
        // Whiteboard: white with coloured writing.
        const float ww = r.uni(1.2f, 2.0f);
        if (pos + ww > w.length - 0.2f) break;
        const int frame = b.mat(Pattern::kMetal, Vec3(0.6f, 0.6f, 0.62f), Vec3::Zero(), 0.05f);
        b.box_in(w, pos - 0.03f, pos + ww + 0.03f, 0.87f, 2.03f, 0, 0.012f, frame);
        Material m = paint(r.gen, Vec3(0.9f, 0.9f, 0.9f));
        m.pattern = Pattern::kPoster;
        m.ir_bias = 0.25f;
        for (int k = 0; k < 6 + r.pick(6); ++k) {
          PosterShape sh;
          sh.text = r.chance(0.5f);
          sh.half = Vec2(r.uni(0.1f, 0.5f), r.uni(0.008f, 0.02f));
          sh.centre = Vec2(r.uni(0.5f, ww - 0.5f), r.uni(0.1f, 1.0f));
          sh.colour = sh.text ? Vec3(0.05f, 0.05f, 0.06f) : random_colour(r, 0.6f, 1.f, 0.3f, 0.7f);
          m.shapes.push_back(sh);
        }
        b.quad_on(w, pos, 0.9f, ww, 1.1f, 0.014f, s.add_material(m));
        pos += ww + 0.4f;
      } else {
        const float pw = r.uni(0.45f, 1.0f), ph = r.uni(0.6f, 1.1f);
        if (pos + pw > w.length - 0.2f) break;
        b.poster(w, pos, r.uni(1.0f, std::max(1.05f, H - ph - 0.3f)), pw, ph);
        pos += pw + r.uni(0.2f, 0.8f);
      }
      pos += r.uni(0.1f, 0.8f);
    }
  }

  // Tables and chairs in the room, clear of the scanner.
  const int ntables = 2 + r.pick(3);
  for (int i = 0; i < ntables; ++i) {
    float x, y;
    do {
      x = r.uni(x0 + 1.2f, x1 - 1.2f);
      y = r.uni(y0 + 1.0f, y1 - 1.0f);
    } while (std::hypot(x, y) < 1.6f);
    b.table(x, y, r.chance(0.7f) ? 0.f : r.uni(0, kPi), zf);
    if (r.chance(0.7f))
      b.chair(x + r.uni(-0.6f, 0.6f), y + r.uni(0.5f, 0.8f) * (r.chance(0.5f) ? 1 : -1), zf);
  }
  // Something close to the scanner: its occlusion differs for the camera.
  {
    const float a = r.uni(0, 2 * kPi), d = r.uni(1.0f, 1.6f);
    const int m = b.mat(Pattern::kStripes, random_colour(r), random_colour(r), 0.1f);
    s.add_cylinder(Vec3(d * std::cos(a), d * std::sin(a), zf), r.uni(0.08f, 0.15f), r.uni(1.4f, H),
                   m);
  }
  // Ceiling lights: the main one casts shadows.
  const int lamp = b.mat(Pattern::kPlain, Vec3(0.95f, 0.95f, 0.95f), Vec3::Zero(), 0.2f);
  for (int i = 0; i < 3; ++i) {
    const Vec3 p(r.uni(x0 + 1, x1 - 1), r.uni(y0 + 1, y1 - 1), zc - 0.05f);
    s.add_box(p - Vec3(0.6f, 0.15f, 0.04f), p + Vec3(0.6f, 0.15f, 0.05f), lamp);
    Light L;
    L.position = p - Vec3(0, 0, 0.15f);
    L.colour = Vec3(1.0f, 0.97f, 0.9f) * (i == 0 ? 0.9f : 0.45f);
    L.reach_m = 3.0f;
    L.shadows = i == 0;
    s.lights.push_back(L);
  }
}

void farmhouse(Scene& s, uint32_t seed) {
  Builder b(s, seed);
  Rand& r = b.r;
  s.outdoor = true;
  s.ambient = Vec3(0.55f, 0.57f, 0.62f);  // sky light: shadows stay readable
  const float hs = r.uni(1.4f, 1.7f), zg = -hs;
  Light sun;
  const float sun_az = r.uni(0, 2 * kPi), sun_el = r.uni(0.5f, 1.0f);
  sun.position = Vec3(std::cos(sun_az) * std::cos(sun_el), std::sin(sun_az) * std::cos(sun_el),
                      std::sin(sun_el)) *
                 5000.f;
  sun.colour = Vec3(1.0f, 0.95f, 0.85f) * 0.5f;
  sun.sun = true;
  s.lights.push_back(sun);

  Material grass = paint(r.gen, Vec3(0.18f, 0.32f, 0.08f));
  grass.pattern = Pattern::kGrass;
  grass.alt = Vec3(0.38f, 0.29f, 0.2f);  // worn patches of bare earth
  grass.scale = 2.5f;
  // Short grass over soil: brighter in the NIR than its colour says, but the
  // soil showing through keeps it below bare earth.
  grass.ir_wr = 0.6f, grass.ir_wg = 0.3f, grass.ir_wb = -0.05f, grass.ir_bias = 0.1f;
  grass.ir_incidence = 0.3f;
  s.add_quad(Vec3(-120, -120, zg), Vec3(240, 0, 0), Vec3(0, 240, 0), s.add_material(grass));
  Material yard = paint(r.gen, Vec3(0.4f, 0.37f, 0.33f));
  yard.pattern = Pattern::kGravel;
  yard.alt = Vec3(0.22f, 0.2f, 0.18f);
  yard.scale = 0.5f;
  yard.ir_wr = 0.8f, yard.ir_wg = 0.1f, yard.ir_wb = -0.1f,
  yard.ir_bias = 0.15f;  // mineral: bright in NIR
  yard.ir_incidence = 0.3f;
  const int gravel = s.add_material(yard);
  s.add_quad(Vec3(-9, -7, zg + 0.005f), Vec3(18, 0, 0), Vec3(0, 14, 0), gravel);

  // Buildings around the yard: the farmhouse and one or two barns.
  const int nb = 2 + r.pick(2);
  const float start = r.uni(0, 2 * kPi);
  for (int i = 0; i < nb; ++i) {
    const float a = start + i * 2 * kPi / nb + r.uni(-0.3f, 0.3f);
    const float dist = r.uni(7, 13);
    const float L = r.uni(8, 14), Dp = r.uni(6, 9), Hh = r.uni(4.5f, 7.f);
    const Vec3 c(dist * std::cos(a), dist * std::sin(a), 0);
    // Face the scanner: the long side towards the origin.
    const Vec3 in = -Vec3(std::cos(a), std::sin(a), 0);
    const Vec3 along(in.y(), -in.x(), 0);
    const Vec3 front = c - in * 0.0f;
    const bool house = i == 0;
    const int wall =
        house ? (r.chance(0.5f)
                     ? b.mat(Pattern::kConcrete, Vec3(0.8f, 0.72f, 0.55f), Vec3::Zero(), 1.5f)
                     : b.mat(Pattern::kBrick, Vec3(0.6f, 0.3f, 0.2f), Vec3(0.75f, 0.72f, 0.65f),
                             0.1f))
              : b.mat(Pattern::kStripes, Vec3(0.5f, 0.3f, 0.18f), Vec3(0.42f, 0.24f, 0.14f), 0.15f);
    const Vec3 o = front - along * (L / 2) + Vec3(0, 0, zg);
    const Vec3 back_off = -in * Dp;
    // Four walls as quads: front, back, two ends.
    s.add_quad(o, along * L, Vec3(0, 0, Hh), wall);
    s.add_quad(o + back_off, along * L, Vec3(0, 0, Hh), wall);
    s.add_quad(o, back_off, Vec3(0, 0, Hh), wall);
    s.add_quad(o + along * L, back_off, Vec3(0, 0, Hh), wall);
    // Gable roof along the long side.
    const int roof =
        b.mat(Pattern::kRoof, Vec3(0.55f, 0.22f, 0.12f), Vec3(0.35f, 0.15f, 0.1f), 0.25f);
    const float rh = Dp * r.uni(0.3f, 0.5f);
    const Vec3 eave_f = o + Vec3(0, 0, Hh) + in * 0.4f,
               eave_b = o + back_off + Vec3(0, 0, Hh) - in * 0.4f;
    const Vec3 ridge = o + back_off * 0.5f + Vec3(0, 0, Hh + rh);
    s.add_quad(eave_f - along * 0.3f, along * (L + 0.6f), ridge - eave_f, roof);
    s.add_quad(eave_b - along * 0.3f, along * (L + 0.6f), ridge - eave_b, roof);
    s.add_triangle(o + Vec3(0, 0, Hh), back_off, ridge - (o + Vec3(0, 0, Hh)), wall);
    s.add_triangle(o + along * L + Vec3(0, 0, Hh), back_off,
                   ridge + along * L - (o + along * L + Vec3(0, 0, Hh)), wall);
    // Windows with frames and shutters, a door.
    Material glass = paint(r.gen, Vec3(0.08f, 0.1f, 0.12f));
    glass.pattern = Pattern::kGlass;
    glass.scale = 0.5f;
    const int glass_m = s.add_material(glass);
    const int frame =
        b.mat(Pattern::kPlain, house ? Vec3(0.9f, 0.9f, 0.88f) : Vec3(0.3f, 0.2f, 0.12f),
              Vec3::Zero(), 0.2f);
    const int shutter = b.mat(Pattern::kStripes, random_colour(r, 0.4f, 0.8f, 0.25f, 0.6f),
                              Vec3(0.1f, 0.1f, 0.1f), 0.05f);
    const WallFrame wf{o, along, in, L};
    const int nwin = static_cast<int>(L / 2.2f);
    for (int k = 0; k < nwin; ++k) {
      const float s0 = (k + 0.5f) * L / nwin - 0.5f;
      for (int floor = 0; floor < (Hh > 5.5f ? 2 : 1); ++floor) {
        const float z0 = 1.0f + floor * 2.6f;
        if (house && floor == 0 && k == nwin / 2) {
          b.box_in(
              wf, s0, s0 + 1.0f, 0, 2.1f, -0.05f, 0.03f,
              b.mat(Pattern::kWood, Vec3(0.4f, 0.25f, 0.12f), Vec3(0.28f, 0.16f, 0.08f), 0.05f));
          continue;
        }
        b.quad_on(wf, s0, z0, 1.0f, 1.3f, 0.01f, glass_m);
        b.box_in(wf, s0 - 0.06f, s0 + 1.06f, z0 - 0.08f, z0, 0, 0.08f, frame);
        b.box_in(wf, s0 - 0.06f, s0 + 1.06f, z0 + 1.3f, z0 + 1.36f, 0, 0.05f, frame);
        b.box_in(wf, s0 + 0.48f, s0 + 0.52f, z0, z0 + 1.3f, 0, 0.03f, frame);
        if (house) {
          b.box_in(wf, s0 - 0.55f, s0 - 0.07f, z0, z0 + 1.3f, 0.01f, 0.04f, shutter);
          b.box_in(wf, s0 + 1.07f, s0 + 1.55f, z0, z0 + 1.3f, 0.01f, 0.04f, shutter);
        }
      }
    }
  }
  // Trees: trunk + crown.
  Material bark = paint(r.gen, Vec3(0.3f, 0.22f, 0.15f));
  bark.pattern = Pattern::kBark;
  bark.alt = Vec3(0.18f, 0.13f, 0.09f);
  bark.ir_incidence = 0.4f;
  const int bark_m = s.add_material(bark);
  for (int i = 0; i < 5 + r.pick(6); ++i) {
    const float a = r.uni(0, 2 * kPi), d = r.uni(7, 30);
    const Vec3 base(d * std::cos(a), d * std::sin(a), zg);
    const float th = r.uni(2, 4), cr = r.uni(1.5f, 3.f);
    Material leaves = paint(r.gen, Vec3(0.08f, 0.2f, 0.05f) * r.uni(0.8f, 1.4f));
    leaves.pattern = Pattern::kFoliage;
    leaves.alt = Vec3(0.2f, 0.32f, 0.08f);
    leaves.scale = 0.3f;
    leaves.ir_wr = 0.2f, leaves.ir_wg = 0.5f, leaves.ir_wb = 0, leaves.ir_bias = 0.2f;
    leaves.ir_incidence = 0.2f;
    s.add_cylinder(base, r.uni(0.12f, 0.3f), th + cr * 0.5f, bark_m);
    s.add_sphere(base + Vec3(0, 0, th + cr * 0.8f), cr, s.add_material(leaves));
  }
  // A fence and a low stone wall.
  const int post = b.mat(Pattern::kWood, Vec3(0.5f, 0.4f, 0.3f), Vec3(0.35f, 0.28f, 0.2f), 0.05f);
  const float fa = r.uni(0, 2 * kPi), fd = r.uni(4, 7);
  const Vec3 fdir(-std::sin(fa), std::cos(fa), 0), fo = Vec3(std::cos(fa), std::sin(fa), 0) * fd;
  for (int k = -6; k <= 6; ++k) {
    const Vec3 p = fo + fdir * (k * 1.5f);
    s.add_box(Vec3(p.x() - 0.05f, p.y() - 0.05f, zg), Vec3(p.x() + 0.05f, p.y() + 0.05f, zg + 1.1f),
              post);
  }
  for (float z : {0.45f, 0.95f}) {
    const Vec3 a = fo - fdir * 9.f, c = fo + fdir * 9.f;
    s.add_quad(a + Vec3(0, 0, zg + z), c - a, Vec3(0, 0, 0.1f), post);
  }
  const int stone =
      b.mat(Pattern::kBrick, Vec3(0.55f, 0.53f, 0.5f), Vec3(0.35f, 0.34f, 0.32f), 0.14f);
  const float sa = fa + r.uni(2.0f, 4.0f), sd = r.uni(5, 9);
  const Vec3 sc(sd * std::cos(sa), sd * std::sin(sa), 0);
  s.add_box(Vec3(sc.x() - 2.5f, sc.y() - 0.25f, zg), Vec3(sc.x() + 2.5f, sc.y() + 0.25f, zg + 0.8f),
            stone, sa + kPi / 2);
  // A cart close to the scanner: parallax between laser and camera.
  const float ca = r.uni(0, 2 * kPi);
  s.add_box(Vec3(1.8f * std::cos(ca) - 0.5f, 1.8f * std::sin(ca) - 0.3f, zg + 0.3f),
            Vec3(1.8f * std::cos(ca) + 0.5f, 1.8f * std::sin(ca) + 0.3f, zg + 0.9f),
            b.mat(Pattern::kWood, Vec3(0.5f, 0.35f, 0.2f), Vec3(0.35f, 0.22f, 0.12f), 0.04f), ca);
}

}  // namespace

Material paint(std::mt19937& rng, const Vec3& colour) {
  Material m;
  m.pattern = Pattern::kPlain;
  m.base = colour;
  m.seed = rng();
  random_ir(rng, m);
  return m;
}

Material marker_material(float half_size_m, float radius_m) {
  Material m;
  m.pattern = Pattern::kMarker;
  m.base = Vec3(0.9f, 0.9f, 0.9f);
  m.alt = Vec3(0.02f, 0.02f, 0.02f);
  m.scale = half_size_m;
  m.marker_radius = radius_m;
  m.ir_noise = 0;
  return m;
}

Scene make_world(SceneKind kind, uint32_t seed) {
  Scene s;
  if (kind == SceneKind::kLaboratory)
    laboratory(s, seed);
  else
    farmhouse(s, seed);
  s.build();
  return s;
}

}  // namespace scanrig::sim
