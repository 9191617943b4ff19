// The simulated world: primitives with materials, a BVH for ray casting, and
// lighting. The laser and the camera render this same world, so every ground
// truth (camera poses, cell colours) agrees with what both sensors saw.
// Coordinates are the laser frame: scanner at the origin, z up, metres.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <vector>

namespace scanrig::sim {

using Vec3 = Eigen::Vector3f;
using Vec2 = Eigen::Vector2f;

enum class Pattern : uint8_t {
  kPlain,     // paint with gentle mottling
  kWood,      // grain along u
  kBrick,     // running bond with mortar
  kTiles,     // square tiles with grout
  kPoster,    // printed shapes and text lines on paper
  kGrass,     // green, bright in near-infrared
  kGravel,    // fine grey speckle
  kRoof,      // clay tile rows
  kMetal,     // brushed metal
  kBark,      // vertical streaks
  kFoliage,   // dark green blotches, bright in near-infrared
  kGlass,     // windows: the laser seldom returns
  kMarker,    // black disc on white (calibration targets, tests)
  kCarpet,    // fine coloured noise
  kStripes,   // painted stripes
  kConcrete,  // grey with stains
};

struct PosterShape {
  Vec2 centre, half;  // metres on the poster
  bool ellipse = false;
  bool text = false;   // carbon-black ink: dark in the infrared too
  bool photo = false;  // a printed photograph: a natural-looking colour field
  Vec3 colour{0, 0, 0};
};

struct Material {
  Pattern pattern = Pattern::kPlain;
  Vec3 base{0.6f, 0.6f, 0.6f};  // linear RGB albedo
  Vec3 alt{0.3f, 0.3f, 0.3f};   // second colour of the pattern
  float scale = 0.1f;           // pattern period, metres
  uint32_t seed = 1;
  // Near-infrared albedo: ir = wr R + wg G + wb B + bias + noise. The weights
  // differ per material: IR follows the red channel most, never exactly.
  float ir_wr = 0.6f, ir_wg = 0.2f, ir_wb = 0.05f, ir_bias = 0.1f, ir_noise = 0.05f;
  // Fall-off of the laser's backscatter with incidence, cos^k: about
  // Lambertian for smooth paint, much flatter for rough natural surfaces.
  float ir_incidence = 0.8f;
  float marker_radius = 0.05f;      // kMarker
  std::vector<PosterShape> shapes;  // kPoster
};

enum class Shape : uint8_t { kQuad, kTriangle, kBox, kCylinder, kSphere };

struct Primitive {
  Shape shape = Shape::kQuad;
  int material = 0;
  // Quad / triangle: corner o and edges u, v (triangle: o, o+u, o+v).
  // Box: centre o, half extents u, orthonormal axes in ax.
  // Cylinder: axis along z through o, radius r, height v.z() from o.z().
  // Sphere: centre o, radius r.
  Vec3 o{0, 0, 0}, u{1, 0, 0}, v{0, 1, 0};
  Eigen::Matrix3f ax = Eigen::Matrix3f::Identity();
  float r = 1;
  Vec3 lo{0, 0, 0}, hi{0, 0, 0};  // bounds, filled by Scene::build()
};

struct Hit {
  float t = 0;
  Vec3 p, n;  // point and geometric normal (not yet facing the ray)
  Vec2 uv;    // texture coordinates in metres
  int prim = -1;
  int material = -1;
};

struct Light {
  Vec3 position{0, 0, 2};  // point light; for the sun a far-away point
  Vec3 colour{1, 1, 1};
  float reach_m = 3;  // irradiance ~ reach^2 / (reach^2 + d^2)
  bool shadows = true;
  bool sun = false;  // directional: no fall-off
};

class Scene {
 public:
  std::vector<Material> materials;
  std::vector<Primitive> prims;
  std::vector<Light> lights;
  Vec3 ambient{0.25f, 0.25f, 0.25f};
  bool outdoor = false;  // a sky behind everything

  int add_material(Material m);
  void add_quad(const Vec3& o, const Vec3& u, const Vec3& v, int material);
  void add_triangle(const Vec3& o, const Vec3& u, const Vec3& v, int material);
  // Axis-aligned box from min to max corner, optionally turned about z.
  void add_box(const Vec3& lo, const Vec3& hi, int material, float yaw_rad = 0);
  void add_cylinder(const Vec3& base, float radius, float height, int material);
  void add_sphere(const Vec3& centre, float radius, int material);

  void build();  // must be called after the last add_*
  std::optional<Hit> intersect(const Vec3& origin, const Vec3& dir, float tmax = 1e30f) const;
  bool occluded(const Vec3& origin, const Vec3& dir, float tmax) const;

  Vec3 albedo(const Hit& h) const;
  float ir_albedo(const Hit& h, const Vec3& rgb) const;
  // Linear radiance leaving the hit point towards a viewer along -dir
  // (Lambertian: the same from every viewpoint on the same side).
  Vec3 radiance(const Hit& h, const Vec3& dir) const;
  Vec3 sky(const Vec3& dir) const;

 private:
  struct Node {
    Vec3 lo, hi;
    int left = -1, right = -1;  // children; -1 for a leaf
    int first = 0, count = 0;   // leaf range in order_
    int axis = 0;               // the split's axis: rays visit the nearer child first
  };
  int build_node(int first, int count);
  template <bool kAnyHit>
  bool traverse(const Vec3& o, const Vec3& d, float tmax, Hit* hit) const;
  bool hit_prim(const Primitive& p, const Vec3& o, const Vec3& d, float tmax, Hit* hit) const;

  std::vector<Node> nodes_;
  std::vector<int> order_;
};

// Procedural value noise in [0, 1], smooth, deterministic per seed.
float value_noise(float x, float y, uint32_t seed);
float fbm(float x, float y, uint32_t seed, int octaves = 4);

}  // namespace scanrig::sim
