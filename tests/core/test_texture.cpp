// Texture map and mesh: zoomed grids that do not bridge depth jumps, the
// Z-buffer against occlusions (paper Fig. 6), blending and compensation
// against the simulator's true texture, bad input, and the model files read
// back (the .glb by a real glTF loader).
#include <gtest/gtest.h>
#include <tiny_gltf.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <sstream>

#include "core/mesh.hpp"
#include "core/texture.hpp"
#include "simulators/station.hpp"
#include "simulators/worlds.hpp"

namespace scanrig {
namespace {

// Two vertical planes facing the scanner: the left half at 2 m, the right
// half at 4 m, one column of missing returns at the far right.
Scan step_scan(int rows = 20, int cols = 40) {
  Scan s = Scan::allocate(rows, cols);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      const double az = 0.2 - 0.4 * (c + 0.5) / cols, el = 0.1 - 0.2 * (r + 0.5) / rows;
      s.azimuth_rad(r, c) = static_cast<float>(az);
      s.elevation_rad(r, c) = static_cast<float>(el);
      if (c == cols - 1) continue;
      const double d = c < cols / 2 ? 2.0 : 4.0;  // distance of the plane x = d
      const Eigen::Vector3d dir(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                                std::sin(el));
      const Eigen::Vector3d p = dir * (d / dir.x());
      s.xyz_m(r, c) = cv::Vec3f(float(p.x()), float(p.y()), float(p.z()));
      s.range_m(r, c) = static_cast<float>(p.norm());
      s.reflectance(r, c) = 0.5f;
      s.valid(r, c) = 1;
    }
  return s;
}

TEST(Mesh, TrianglesNeverCrossDepthJumpsOrMissingReturnsAndFaceTheScanner) {
  const Scan s = step_scan();
  const auto tris = triangulate_grid(s, {});
  ASSERT_GT(tris.size(), 0u);
  const SurfaceTest surface(s, {});
  int expected = 0;
  for (int r = 0; r + 1 < s.rows; ++r)
    for (int c = 0; c + 1 < s.cols - 1; ++c)
      expected += (c + 1 < s.cols / 2 || c >= s.cols / 2) * 2;
  EXPECT_EQ(static_cast<int>(tris.size()), expected);
  for (const auto& t : tris) {
    float lo = 1e9f, hi = 0;
    for (int v : t) {
      ASSERT_TRUE(s.valid(v / s.cols, v % s.cols));
      lo = std::min(lo, s.range_m(v / s.cols, v % s.cols));
      hi = std::max(hi, s.range_m(v / s.cols, v % s.cols));
    }
    EXPECT_LT(hi - lo, 0.5f);  // never 2 m to 4 m
    auto P = [&](int v) {
      const cv::Vec3f x = s.xyz_m(v / s.cols, v % s.cols);
      return Eigen::Vector3d(x[0], x[1], x[2]);
    };
    const Eigen::Vector3d n = (P(t[1]) - P(t[0])).cross(P(t[2]) - P(t[0]));
    EXPECT_LT(n.dot(P(t[0])), 0) << "wound away from the scanner";
  }
}

TEST(Texture, ZoomInterpolatesWithinSurfacesAndNeverBridgesAJump) {
  const Scan s = step_scan();
  const TextureGrid g = make_texture_grid(s, 3, {});
  ASSERT_EQ(g.rows(), s.rows * 3);
  ASSERT_EQ(g.cols(), s.cols * 3);
  int on_near = 0, on_far = 0;
  for (int r = 0; r < g.rows(); ++r)
    for (int c = 0; c < g.cols(); ++c) {
      if (!g.valid(r, c)) {
        EXPECT_EQ(c / 3, s.cols - 1) << "only the missing column stays missing";
        continue;
      }
      const float x = g.xyz(r, c)[0];
      // On one of the two planes, never in between.
      const bool near = std::abs(x - 2.0f) < 1e-3f, far = std::abs(x - 4.0f) < 1e-3f;
      EXPECT_TRUE(near || far) << r << "," << c << " x " << x;
      on_near += near;
      on_far += far;
    }
  EXPECT_GT(on_near, 1000);
  EXPECT_GT(on_far, 1000);
  // Within a plane the extra positions lie between the cells' (linear).
  const cv::Vec3f a = s.xyz_m(5, 3), b = s.xyz_m(5, 4);
  const cv::Vec3f m = g.xyz(5 * 3 + 1, 3 * 3 + 2);  // a third of the way from a to b
  EXPECT_GT(m[1], std::min(a[1], b[1]));
  EXPECT_LT(m[1], std::max(a[1], b[1]));
}

sim::StationOptions small_station(uint32_t seed) {
  sim::StationOptions o;
  o.seed = seed;
  o.photos = 6;
  o.scanner.rows = 222;
  o.scanner.columns = 925;
  return o;
}

// Seen cells that the true camera cannot see: something more than 15 cm
// nearer on its ray.
int occluded_but_seen(const sim::Scene& scene, const Scan& scan, const std::vector<PhotoLayer>& l,
                      const std::vector<OpenCvCamera>& cams, int* seen) {
  int bad = 0;
  *seen = 0;
  for (size_t i = 0; i < l.size(); ++i) {
    const Eigen::Vector3f centre = cams[i].centre_laser().cast<float>();
    for (int y = 0; y < l[i].box.height; ++y)
      for (int x = 0; x < l[i].box.width; ++x) {
        if (!l[i].seen(y, x)) continue;
        ++*seen;
        const cv::Vec3f v = scan.xyz_m(l[i].box.y + y, l[i].box.x + x);
        const Eigen::Vector3f X(v[0], v[1], v[2]);
        const float d = (X - centre).norm();
        const auto hit = scene.intersect(centre, (X - centre) / d);
        bad += hit && hit->t < d - 0.15f;
      }
  }
  return bad;
}

TEST(Texture, ZBufferKeepsOccludersColourOffWhatTheyHide) {
  sim::StationOptions so = small_station(4);
  so.only_photos = {0, 2, 4};
  const sim::Station st = sim::simulate_station(so);
  const sim::Scene scene = sim::make_world(so.scene, so.seed);
  std::vector<OpenCvCamera> cams;
  for (int i : so.only_photos) cams.push_back(st.shots[i].truth);
  auto run = [&](double tolerance_m) {
    TextureOptions o;
    o.occlusion_tolerance_m = tolerance_m;
    TextureBuilder b(st.scan, o);
    for (size_t k = 0; k < cams.size(); ++k) {
      const int i = so.only_photos[k];
      EXPECT_TRUE(b.add_photo(std::to_string(i), st.shots[i].image, cams[k]));
    }
    int seen = 0;
    const int bad = occluded_but_seen(scene, st.scan, b.layers(), cams, &seen);
    return std::pair{bad, seen};
  };
  const auto [bad_direct, seen_direct] = run(1e9);  // no occlusion test: paper Fig. 6a
  const auto [bad, seen] = run(0.05);               // the Z-buffer: Fig. 6b
  EXPECT_GT(bad_direct, 200) << "the scene must have occlusions for this test to mean anything";
  EXPECT_GT(seen, seen_direct * 9 / 10);
  EXPECT_LE(bad, seen / 20000) << bad << " of " << seen;
}

// The daemon's preview re-projects a photo on the columns it sees only:
// that must give the layer the whole scan gives, cell for cell.
TEST(Texture, APhotoReprojectedOnTheColumnsItSeesGivesTheWholeScansLayer) {
  sim::StationOptions so = small_station(4);
  so.only_photos = {0, 3, 5};
  const sim::Station st = sim::simulate_station(so);
  TextureBuilder whole(st.scan, {});
  for (int i : so.only_photos) {
    const OpenCvCamera& cam = st.shots[i].truth;
    ASSERT_TRUE(whole.add_photo(std::to_string(i), st.shots[i].image, cam));
    const cv::Range cols = columns_in_view(st.scan, cam, 8);
    ASSERT_GT(cols.size(), 0);
    EXPECT_LT(cols.size(), st.scan.cols / 2) << "photo " << i << " must see part of the frame";
    const Scan part = st.scan.columns(cols.start, cols.size());
    TextureBuilder b(part, {});
    ASSERT_TRUE(b.add_photo(std::to_string(i), st.shots[i].image, cam));
    ASSERT_EQ(b.layers().size(), 1u);
    const PhotoLayer& a = whole.layers().back();
    const PhotoLayer& c = b.layers().back();
    EXPECT_EQ(c.box + cv::Point(cols.start, 0), a.box) << "photo " << i;
    if (c.box.size() != a.box.size()) continue;
    EXPECT_EQ(cv::countNonZero(a.seen != c.seen), 0) << "photo " << i;
    EXPECT_EQ(cv::countNonZero(a.area != c.area), 0) << "photo " << i;
    EXPECT_EQ(a.cells_seen, c.cells_seen);
    EXPECT_EQ(a.cells_occluded, c.cells_occluded);
    // The same samples (floating-point rounding aside, of 0..255 values).
    EXPECT_LT(cv::norm(a.colour, c.colour, cv::NORM_INF), 0.01) << "photo " << i;
  }
  EXPECT_EQ(columns_in_view(st.scan.columns(0, 0), st.shots[0].truth, 8).size(), 0);
}

// A wall 10 m away with a ledge 0.25 m proud of it, scanned at the
// LMS-Z210's beam spacing, and a camera 0.5 m above the scanner: the step
// is within what one oblique surface could make (the mesh joins it), yet
// the camera looks under the ledge at wall the scanner saw, a band about
// 0.5 x 0.25 / 10 m tall. The ledge's underside slopes along the wall so
// that some columns have a cell in that band. Those cells must not take
// the ledge's colour. (Here the mesh and the outline already hide them; the
// farmhouse cases that needed the shadow edges are in bench/texture.)
struct LedgeCount {
  int wrong = 0, hidden = 0, visible = 0, visible_seen = 0;
};

// The ledge scene below, textured from the camera above; a share of the
// ledge's returns lost (`ledge_dropout`, as at grazing incidence or on dark
// paint). Counts the wall cells the camera cannot see that took colour
// (`wrong`), against the truth by ray casting.
LedgeCount ledge_case(double ledge_dropout, const TextureOptions& options) {
  const int rows = 40, cols = 20;
  const double spacing = 0.0031;  // rad, 333 deg over 1850 lines
  const double x_wall = 10, x_ledge = 9.75, z_lo = -0.62, z_hi = -0.50;
  // The first hit along a ray from `o` in direction `d` (unit): wall or ledge.
  auto bottom = [&](double y) { return z_lo + 0.1 * y; };
  auto hit = [&](const Eigen::Vector3d& o, const Eigen::Vector3d& d) {
    double t = (x_wall - o.x()) / d.x();
    const double t_front = (x_ledge - o.x()) / d.x();
    const Eigen::Vector3d f = o + t_front * d;
    if (f.z() >= bottom(f.y()) && f.z() <= z_hi) return t_front;  // the ledge's face
    // Its underside (a plane z = bottom(y)), between the face and the wall.
    const double tz = (z_lo + 0.1 * o.y() - o.z()) / (d.z() - 0.1 * d.y());
    const Eigen::Vector3d u = o + tz * d;
    if (tz > 0 && u.x() >= x_ledge && u.x() <= x_wall) t = std::min(t, tz);
    return t;
  };
  Scan s = Scan::allocate(rows, cols);
  std::mt19937 g(7);
  std::normal_distribution<double> noise(0, 0.025);  // the LMS-Z210's range noise
  std::uniform_real_distribution<double> u01(0, 1);
  cv::Mat_<cv::Vec3d> truth(rows, cols);  // the surface without the noise
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      const double az = spacing * (cols / 2 - c), el = -0.01 - spacing * r;
      s.azimuth_rad(r, c) = float(az);
      s.elevation_rad(r, c) = float(el);
      const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                              std::sin(el));
      const double t0 = hit(Eigen::Vector3d::Zero(), d);
      const Eigen::Vector3d q = d * t0;
      truth(r, c) = cv::Vec3d(q.x(), q.y(), q.z());
      const double t = t0 + noise(g);
      const bool ledge = q.x() < x_wall - 0.01;
      if (u01(g) < (ledge ? ledge_dropout : 0.0)) continue;
      const Eigen::Vector3d p = d * t;
      s.xyz_m(r, c) = cv::Vec3f(float(p.x()), float(p.y()), float(p.z()));
      s.range_m(r, c) = float(t);
      s.reflectance(r, c) = 0.5f;
      s.valid(r, c) = 1;
    }
  OpenCvCamera cam;
  cam.width = 120;
  cam.height = 220;
  const double f = 4.4 / spacing;  // a cell is 4.4 pixels, as the paper's photos
  cam.K << f, 0, 60, 0, f, -100, 0, 0, 1;
  cam.R << 0, -1, 0, 0, 0, -1, 1, 0, 0;  // looking along +x, image y down
  const Eigen::Vector3d centre(0, 0, 0.5);
  cam.t = -cam.R * centre;
  TextureBuilder b(s, options);
  EXPECT_TRUE(
      b.add_photo("above", cv::Mat(cam.height, cam.width, CV_8UC3, cv::Scalar::all(128)), cam));
  LedgeCount n;
  if (b.layers().size() != 1) return n;
  const PhotoLayer& l = b.layers()[0];
  for (int y = 0; y < l.box.height; ++y)
    for (int x = 0; x < l.box.width; ++x) {
      if (!l.inside(y, x)) continue;
      const cv::Vec3d v = truth(l.box.y + y, l.box.x + x);
      const Eigen::Vector3d X(v[0], v[1], v[2]);
      const double d = (X - centre).norm();
      const bool covered = hit(centre, (X - centre) / d) < d - 0.05;
      n.hidden += covered;
      n.visible += !covered;
      n.visible_seen += !covered && l.seen(y, x);
      n.wrong += covered && l.seen(y, x);
    }
  return n;
}

// A wall 10 m away with a ledge 0.25 m proud of it, scanned at the
// LMS-Z210's beam spacing, and a camera 0.5 m above the scanner: the step
// is within what one oblique surface could make (the mesh joins it), yet
// the camera looks under the ledge at wall the scanner saw, a band about
// 0.5 x 0.25 / 10 m tall. The ledge's underside slopes along the wall so
// that some columns have a cell in that band. Those cells must not take
// the ledge's colour. (Here the mesh and the outline already hide them; the
// farmhouse cases that needed the shadow edges are in bench/texture.)
TEST(Texture, ZBufferHidesWhatALedgeCoversFromACameraAboveTheScanner) {
  const LedgeCount n = ledge_case(0, {});
  EXPECT_GT(n.hidden, 4) << "the camera must look under the ledge for this test to mean anything";
  EXPECT_EQ(n.wrong, 0) << "of " << n.hidden << " wall cells under the ledge";
  EXPECT_GT(n.visible_seen, n.visible * 9 / 10);
}

// The same ledge with 60 % of its returns lost: the gaps between the ones
// left are taken for the ledge (fill_occluder_gaps), so it still hides the
// wall beneath it. Without that the camera sees through the holes.
TEST(Texture, ALedgeThatLostMostOfItsReturnsStillHidesTheWallBeneathIt) {
  TextureOptions unfilled;
  unfilled.occluder_fill_cells = 0;
  const LedgeCount without = ledge_case(0.6, unfilled);
  EXPECT_GE(without.wrong, 3) << "the holes must let the camera through for this test to mean "
                                 "anything";
  const LedgeCount n = ledge_case(0.6, {});
  // One cell may remain: where the lost returns ran down to the ledge's
  // bottom edge, the filled ledge ends at the last beam and not at the true
  // edge, up to a cell lower (4 of the 8 cells without the filling).
  EXPECT_LE(n.wrong, 1) << "of " << n.hidden << " wall cells under the ledge";
  EXPECT_GT(n.visible_seen, n.visible * 85 / 100) << n.visible_seen << " of " << n.visible;
}

double mae_covered(const Scan& scan, const cv::Mat& truth, const TextureResult& r,
                   const cv::Mat_<uint8_t>* only = nullptr, bool inside = true) {
  double e = 0;
  long n = 0;
  for (int y = 0; y < scan.rows; ++y)
    for (int x = 0; x < scan.cols; ++x) {
      if (!scan.valid(y, x) || !r.covered(y, x)) continue;
      if (only && ((*only)(y, x) != 0) != inside) continue;
      const cv::Vec3b a = r.texture(y, x), b = truth.at<cv::Vec3b>(y, x);
      e += (std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) + std::abs(a[2] - b[2])) / 3.0;
      ++n;
    }
  return n ? e / n : 1e9;
}

TEST(Texture, CompensatedBlendsMatchTheTruthAndHideTheSeams) {
  // The paper's resolution, four neighbouring photos of a 12-photo plan.
  sim::StationOptions so;
  so.seed = 5;
  so.only_photos = {3, 4, 5, 6};
  const sim::Station st = sim::simulate_station(so);
  TextureBuilder b(st.scan, {});
  for (int i : so.only_photos)
    ASSERT_TRUE(b.add_photo(std::to_string(i), st.shots[i].image, st.shots[i].truth));
  const cv::Size grid(st.scan.cols, st.scan.rows);
  for (BlendMode mode : {BlendMode::kAverage, BlendMode::kRectangular, BlendMode::kWeighted,
                         BlendMode::kMultiband}) {
    TextureOptions raw, comp;
    raw.blend = comp.blend = mode;
    raw.compensate_exposure = raw.compensate_vignetting = false;
    const TextureResult r0 = compose_texture(b.grid(), b.layers(), b.reports(), raw);
    const TextureResult r1 = compose_texture(b.grid(), b.layers(), b.reports(), comp);
    ASSERT_EQ(r1.texture.size(), grid);
    const double e0 = mae_covered(st.scan, st.truth_texture, r0);
    const double e1 = mae_covered(st.scan, st.truth_texture, r1);
    EXPECT_LT(e1, 0.8 * e0) << blend_mode_name(mode) << ": compensation must help";
    EXPECT_LT(e1, 8.0) << blend_mode_name(mode);
    const cv::Mat_<uint8_t> band = seam_band(r1, 3);
    ASSERT_GT(cv::countNonZero(band), 500);
    const double seam = mae_covered(st.scan, st.truth_texture, r1, &band, true);
    const double away = mae_covered(st.scan, st.truth_texture, r1, &band, false);
    EXPECT_LT(seam, 1.2 * away) << blend_mode_name(mode);
    if (std::getenv("SCANRIG_TEST_DUMP")) {
      cv::imwrite(std::string("/tmp/tex_") + blend_mode_name(mode) + ".png", r1.texture);
      cv::imwrite(std::string("/tmp/band_") + blend_mode_name(mode) + ".png", band * 255);
      cv::imwrite("/tmp/truth.png", st.truth_texture);
    }
    // The inputs were not changed by compensating a copy.
    const TextureResult again = compose_texture(b.grid(), b.layers(), b.reports(), raw);
    EXPECT_EQ(cv::norm(again.texture, r0.texture, cv::NORM_INF), 0);
  }
}

TEST(Texture, PhotometricEstimateRecoversAGainAndTheFallOff) {
  // Two photos of one flat grey surface; the second is 1.3x brighter and
  // both lose 20% towards their corners.
  std::vector<PhotoLayer> layers(2);
  for (int k = 0; k < 2; ++k) {
    PhotoLayer& l = layers[k];
    l.box = cv::Rect(k * 50, 0, 100, 60);
    l.colour.create(60, 100);
    l.seen = cv::Mat_<uint8_t>::ones(60, 100);
    l.area = l.seen.clone();
    l.radius.create(60, 100);
    l.frame_px.create(60, 100);
    for (int y = 0; y < 60; ++y)
      for (int x = 0; x < 100; ++x) {
        const float r = std::hypot(x - 49.5f, y - 29.5f) / std::hypot(50.f, 30.f);
        l.radius(y, x) = r;
        const float texture = 100 + 40 * std::sin(0.3f * (x + k * 50)) * std::cos(0.2f * y);
        const float v = texture * (k ? 1.3f : 1.0f) * std::exp(-0.22f * r * r);
        l.colour(y, x) = cv::Vec3f(v, v, v);
      }
  }
  const Photometric p = estimate_photometric(layers, true, true);
  EXPECT_NEAR(p.gain[1][1] / p.gain[0][1], 1.3, 0.02);
  EXPECT_NEAR(p.a + p.b, -0.22, 0.03);
  const Photometric none = estimate_photometric(layers, false, false);
  EXPECT_EQ(none.gain[1][1], 1.0);
}

TEST(Texture, BadPhotosAreErrorsAndBlindCamerasAreReported) {
  sim::StationOptions so = small_station(6);
  so.only_photos = {0};
  const sim::Station st = sim::simulate_station(so);
  TextureBuilder b(st.scan, {});
  const OpenCvCamera& cam = st.shots[0].truth;
  auto r = b.add_photo("small", cv::Mat(100, 100, CV_8UC3, cv::Scalar::all(0)), cam);
  ASSERT_FALSE(r);
  EXPECT_NE(r.error().message.find("small: the photo is 100 x 100"), std::string::npos)
      << r.error().message;
  EXPECT_FALSE(b.add_photo("empty", cv::Mat(), cam));
  OpenCvCamera up = cam;  // optical axis along the laser's z: above the scan's field of view
  up.R.setIdentity();
  up.t.setZero();
  ASSERT_TRUE(b.add_photo("sky", st.shots[0].image, up));
  ASSERT_TRUE(b.add_photo("ok", st.shots[0].image, cam));
  b.skip("failed", "registration failed");
  const TextureResult t = b.finish();
  ASSERT_EQ(t.photos.size(), 3u);
  EXPECT_FALSE(t.photos[0].used);
  EXPECT_NE(t.photos[0].note.find("sees none"), std::string::npos) << t.photos[0].note;
  EXPECT_TRUE(t.photos[1].used);
  EXPECT_FALSE(t.photos[2].used);
  EXPECT_EQ(t.layers.size(), 1u);
  EXPECT_GT(cv::countNonZero(t.covered), 1000);
}

const std::string kDir = (std::filesystem::temp_directory_path() / "scanrig_mesh").string();

TEST(Mesh, ModelFilesReadBackAndTheGlbLoadsInARealGltfLoader) {
  std::filesystem::create_directories(kDir);
  const Scan s = step_scan(30, 50);
  const auto tris = triangulate_grid(s, {});
  cv::Mat tex(s.rows * 2, s.cols * 2, CV_8UC3, cv::Scalar(10, 200, 30));
  auto glb = write_glb(kDir + "/m.glb", s, tris, tex);
  ASSERT_TRUE(glb) << glb.error().message;
  tinygltf::Model model;
  tinygltf::TinyGLTF loader;
  std::string err, warn;
  ASSERT_TRUE(loader.LoadBinaryFromFile(&model, &err, &warn, kDir + "/m.glb")) << err;
  EXPECT_TRUE(err.empty()) << err;
  EXPECT_TRUE(warn.empty()) << warn;
  ASSERT_EQ(model.meshes.size(), 1u);
  const auto& prim = model.meshes[0].primitives[0];
  EXPECT_EQ(model.accessors[prim.indices].count, tris.size() * 3);
  EXPECT_EQ(static_cast<int>(model.accessors[prim.attributes.at("POSITION")].count), glb->vertices);
  ASSERT_EQ(model.images.size(), 1u);
  EXPECT_EQ(model.images[0].width, tex.cols);
  EXPECT_EQ(model.images[0].height, tex.rows);
  EXPECT_EQ(model.images[0].image[1], 200);  // green, as written (RGBA from BGR)
  // glTF is y-up: the laser's up (z) is the model's y.
  const auto& pos = model.accessors[prim.attributes.at("POSITION")];
  double top = -1e9;
  for (const auto& t : tris)
    for (int v : t) top = std::max(top, double(s.xyz_m(v / s.cols, v % s.cols)[2]));
  EXPECT_NEAR(pos.maxValues[1], top, 1e-6);

  auto ply = write_ply(kDir + "/m.ply", s, tris, cv::Mat_<cv::Vec3b>(s.rows, s.cols, {1, 2, 3}));
  ASSERT_TRUE(ply);
  std::ifstream pf(kDir + "/m.ply", std::ios::binary);
  std::string header, line;
  while (std::getline(pf, line) && line != "end_header") header += line + "\n";
  EXPECT_NE(header.find("element vertex " + std::to_string(ply->vertices)), std::string::npos);
  EXPECT_NE(header.find("element face " + std::to_string(tris.size())), std::string::npos);
  EXPECT_EQ(std::filesystem::file_size(kDir + "/m.ply"),
            header.size() + 11 + size_t(ply->vertices) * 15 + tris.size() * 13);

  auto obj = write_obj(kDir + "/m.obj", s, tris, "t.png");
  ASSERT_TRUE(obj);
  std::ifstream of(kDir + "/m.obj");
  int v = 0, vt = 0, f = 0;
  while (std::getline(of, line)) {
    v += line.rfind("v ", 0) == 0;
    vt += line.rfind("vt ", 0) == 0;
    f += line.rfind("f ", 0) == 0;
  }
  EXPECT_EQ(v, obj->vertices);
  EXPECT_EQ(vt, obj->vertices);
  EXPECT_EQ(f, static_cast<int>(tris.size()));
  std::ifstream mtl(kDir + "/m.mtl");
  std::stringstream ms;
  ms << mtl.rdbuf();
  EXPECT_NE(ms.str().find("map_Kd t.png"), std::string::npos);

  // No surface at all: still a valid file.
  Scan empty = Scan::allocate(4, 4);
  ASSERT_TRUE(write_glb(kDir + "/e.glb", empty, {}, tex));
  tinygltf::Model m2;
  EXPECT_TRUE(loader.LoadBinaryFromFile(&m2, &err, &warn, kDir + "/e.glb")) << err;
}

}  // namespace
}  // namespace scanrig
