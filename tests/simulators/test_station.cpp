#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <numeric>
#include <opencv2/imgcodecs.hpp>

#include "config/rig_config.hpp"
#include "core/camera_io.hpp"
#include "core/ptx.hpp"
#include "simulators/station.hpp"

namespace scanrig::sim {
namespace {

StationOptions small(uint32_t seed, SceneKind kind = SceneKind::kLaboratory) {
  StationOptions o;
  o.seed = seed;
  o.scene = kind;
  o.scanner.rows = 148;
  o.scanner.columns = 616;
  o.photos = 3;
  return o;
}

double spearman(const std::vector<double>& a, const std::vector<double>& b) {
  auto ranks = [](const std::vector<double>& v) {
    std::vector<int> idx(v.size());
    std::iota(idx.begin(), idx.end(), 0);
    std::sort(idx.begin(), idx.end(), [&](int i, int j) { return v[i] < v[j]; });
    std::vector<double> r(v.size());
    for (size_t k = 0; k < idx.size(); ++k) r[idx[k]] = double(k);
    return r;
  };
  const auto ra = ranks(a), rb = ranks(b);
  const double n = double(a.size()), mean = (n - 1) / 2;
  double num = 0, da = 0, db = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    num += (ra[i] - mean) * (rb[i] - mean);
    da += (ra[i] - mean) * (ra[i] - mean);
    db += (rb[i] - mean) * (rb[i] - mean);
  }
  return num / std::sqrt(da * db);
}

double angle_deg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a * b.transpose()).angle() * 180 / std::numbers::pi;
}

TEST(Station, DeterministicPerSeed) {
  StationOptions o = small(7);
  o.photos = 1;
  const Station a = simulate_station(o), b = simulate_station(o);
  EXPECT_EQ(cv::norm(a.scan.reflectance, b.scan.reflectance, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(a.shots[0].image, b.shots[0].image, cv::NORM_INF), 0);
  o.seed = 8;
  const Station c = simulate_station(o);
  EXPECT_GT(cv::norm(a.shots[0].image, c.shots[0].image, cv::NORM_L1), 0);
}

TEST(Station, ReflectanceIsRelatedToRedButIsNotThePhoto) {
  // Over several worlds of each kind: rank correlation of the reflectance
  // with the true red channel is partial, and red is the closest channel in
  // the laboratory (the paper's observation); outdoors vegetation breaks it.
  for (SceneKind kind : {SceneKind::kLaboratory, SceneKind::kFarmhouse}) {
    std::vector<double> reds, blues;
    for (uint32_t seed = 1; seed <= 5; ++seed) {
      StationOptions o = small(seed, kind);
      o.render_photos = false;
      const Station st = simulate_station(o);
      std::vector<double> ir, red, blue;
      for (int r = 0; r < st.scan.rows; ++r)
        for (int c = 0; c < st.scan.cols; ++c)
          if (st.scan.valid(r, c)) {
            const cv::Vec3b t = st.truth_texture.at<cv::Vec3b>(r, c);
            ir.push_back(st.scan.reflectance(r, c));
            red.push_back(t[2]);
            blue.push_back(t[0]);
          }
      reds.push_back(spearman(ir, red));
      blues.push_back(spearman(ir, blue));
      std::printf("%s seed %u: rho(ir, red) %.3f rho(ir, blue) %.3f\n",
                  kind == SceneKind::kLaboratory ? "laboratory" : "farmhouse", seed, reds.back(),
                  blues.back());
    }
    SCOPED_TRACE(kind == SceneKind::kLaboratory ? "laboratory" : "farmhouse");
    // Every world: related, never a copy. Typical world: clearly related
    // (outdoors, sun shadows and vegetation push single worlds lower).
    for (double rho : reds) {
      EXPECT_GT(rho, 0.05);
      EXPECT_LT(rho, 0.95);
    }
    std::sort(reds.begin(), reds.end());
    std::sort(blues.begin(), blues.end());
    EXPECT_GT(reds[2], 0.2);
    if (kind == SceneKind::kLaboratory) {
      EXPECT_GT(reds[2], blues[2]);
    }
  }
}

TEST(Station, TruthDiffersFromTheNominalRigByRealisticAmounts) {
  for (uint32_t seed = 1; seed <= 6; ++seed) {
    StationOptions o = small(seed);
    o.render_photos = false;
    const Station st = simulate_station(o);
    for (const Shot& s : st.shots) {
      const Eigen::Isometry3d nominal = camera_from_laser(s.pan_deg, st.nominal.mount);
      const double rot = angle_deg(s.truth.R, nominal.linear());
      EXPECT_GT(rot, 0.05);
      EXPECT_LT(rot, 5);
      const Eigen::Vector3d c_nom = -nominal.linear().transpose() * nominal.translation();
      EXPECT_LT((s.truth.centre_laser() - c_nom).norm(), 0.06);
      EXPECT_LT(std::abs(s.truth.K(1, 1) / st.nominal.camera.focal_px - 1), 0.07);
      EXPECT_LT(s.truth.dist[0], 0);  // some barrel distortion
    }
  }
}

TEST(Station, OcclusionsDifferBetweenLaserAndCamera) {
  // The paper's Fig. 6: cells the laser sees that the camera sees something else at.
  StationOptions o = small(4);
  o.photos = 12;
  o.render_photos = false;
  const Station st = simulate_station(o);
  const Scene scene = make_world(o.scene, o.seed);
  int visible = 0, hidden = 0;
  for (const Shot& s : st.shots) {
    const Eigen::Vector3f centre = s.truth.centre_laser().cast<float>();
    for (int r = 0; r < st.scan.rows; r += 2)
      for (int c = 0; c < st.scan.cols; c += 2) {
        if (!st.scan.valid(r, c)) continue;
        const cv::Vec3f x = st.scan.xyz_m(r, c);
        const Eigen::Vector3f X(x[0], x[1], x[2]);
        const auto p = s.truth.project(X.cast<double>());
        if (!p || p->x() < 0 || p->y() < 0 || p->x() >= s.truth.width || p->y() >= s.truth.height)
          continue;
        const Eigen::Vector3f d = (X - centre).normalized();
        const auto hit = scene.intersect(centre, d);
        ++visible;
        if (hit && hit->t < (X - centre).norm() - 0.15f) ++hidden;
      }
  }
  EXPECT_GT(visible, 10000);
  EXPECT_GT(hidden, visible / 1000);
}

TEST(Station, NeighbouringPhotosOverlap) {
  for (MountKind mount : {MountKind::kLandscape, MountKind::kPortrait, MountKind::kSideways}) {
    StationOptions o = small(5);
    o.photos = 12;
    o.mount = mount;
    o.render_photos = false;
    const Station st = simulate_station(o);
    std::vector<cv::Mat> seen;
    for (const Shot& s : st.shots) {
      cv::Mat m(st.scan.rows, st.scan.cols, CV_8U, cv::Scalar(0));
      for (int r = 0; r < st.scan.rows; ++r)
        for (int c = 0; c < st.scan.cols; ++c) {
          if (!st.scan.valid(r, c)) continue;
          const cv::Vec3f x = st.scan.xyz_m(r, c);
          const auto p = s.truth.project({x[0], x[1], x[2]});
          if (p && p->x() >= 0 && p->y() >= 0 && p->x() < s.truth.width && p->y() < s.truth.height)
            m.at<uint8_t>(r, c) = 1;
        }
      seen.push_back(m);
    }
    for (size_t k = 0; k + 1 < seen.size(); ++k) {
      const double both = cv::countNonZero(seen[k] & seen[k + 1]);
      EXPECT_GT(both, 0.03 * cv::countNonZero(seen[k])) << "photos " << k << " and " << k + 1;
    }
  }
}

TEST(Station, FarmhouseHasSkyWithoutReturns) {
  StationOptions o = small(2, SceneKind::kFarmhouse);
  o.render_photos = false;
  const Station st = simulate_station(o);
  const double valid = st.scan.valid_count() / double(st.scan.rows * st.scan.cols);
  EXPECT_GT(valid, 0.5);
  EXPECT_LT(valid, 0.9);
  // The top rows look at the sky.
  EXPECT_LT(cv::countNonZero(st.scan.valid.row(0)), st.scan.cols / 4);
}

TEST(Station, AMultibeamLidarHasFewRowsOverTheWholeTurnAndAGainPerBeam) {
  StationOptions o;
  o.seed = 11;
  o.photos = 4;
  o.scene = SceneKind::kFarmhouse;
  o.scanner = multibeam_scanner();
  o.laser = multibeam_laser();
  o.multibeam_camera = true;
  o.render_photos = false;
  const Station st = simulate_station(o);
  EXPECT_EQ(st.scan.rows, 64);
  EXPECT_EQ(st.scan.cols, 2000);
  EXPECT_EQ(st.nominal.camera.width, 1920);
  EXPECT_EQ(st.nominal.camera.height, 1200);
  EXPECT_GT(st.scan.valid_count(), st.scan.rows * st.scan.cols / 3);
  // The same scan without the per-beam gains: the ratio of the two is one
  // value per row (up to the additive noise, which comes after the gain),
  // and the rows differ.
  o.laser.row_gain_sigma = 0;
  const Station flat = simulate_station(o);
  std::vector<double> row_ratio;
  for (int r = 0; r < st.scan.rows; ++r) {
    std::vector<double> q;
    for (int c = 0; c < st.scan.cols; ++c)
      if (st.scan.valid(r, c) && flat.scan.valid(r, c) && flat.scan.reflectance(r, c) > 0.05f &&
          st.scan.reflectance(r, c) < 0.99f)
        q.push_back(st.scan.reflectance(r, c) / flat.scan.reflectance(r, c));
    if (q.size() < 50) continue;
    std::sort(q.begin(), q.end());
    const double q10 = q[q.size() / 10], q90 = q[q.size() * 9 / 10];
    EXPECT_NEAR(q10, q90, 0.04 * q90) << "row " << r;
    row_ratio.push_back(q[q.size() / 2]);
  }
  ASSERT_GT(row_ratio.size(), 20u);
  const auto [lo, hi] = std::minmax_element(row_ratio.begin(), row_ratio.end());
  EXPECT_GT(*hi / *lo, 1.15);
}

TEST(Station, WritesTheDocumentedLayout) {
  StationOptions o = small(9);
  o.photos = 2;
  const Station st = simulate_station(o);
  const std::string dir =
      (std::filesystem::temp_directory_path() / "scanrig_test_station").string();
  std::filesystem::remove_all(dir);
  ASSERT_TRUE(write_station(st, dir));
  auto rig = load_rig_config(dir + "/rig.toml");
  ASSERT_TRUE(rig) << rig.error().message;
  EXPECT_EQ(rig->plan.pan_deg.size(), 2u);
  auto scans = read_ptx(dir + "/scan.ptx");
  ASSERT_TRUE(scans) << scans.error().message;
  EXPECT_EQ(cv::norm(scans->front().reflectance, st.scan.reflectance, cv::NORM_INF), 0);
  for (const char* n : {"00", "01"}) {
    const cv::Mat img = cv::imread(dir + "/photos/" + n + ".png");
    EXPECT_EQ(img.cols, 1536);
    EXPECT_EQ(img.rows, 1024);
    EXPECT_TRUE(std::filesystem::exists(dir + "/photos/" + n + ".json"));
    auto t = read_truth_json(dir + "/truth/" + n + ".json");
    ASSERT_TRUE(t) << t.error().message;
    EXPECT_EQ(t->width, 1536);
  }
  const cv::Mat tex = cv::imread(dir + "/truth/texture.png");
  EXPECT_EQ(tex.rows, st.scan.rows);
  EXPECT_EQ(tex.cols, st.scan.cols);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace scanrig::sim
