// The registration pipeline on simulated stations: it must find the camera
// the simulator used, and refuse photos it cannot place.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "core/registration.hpp"
#include "simulators/station.hpp"

namespace scanrig {
namespace {

// Median reprojection error against the truth over the scan points it sees.
double median_error(const Scan& scan, const OpenCvCamera& truth, const TsaiCamera& est) {
  std::vector<double> e;
  const double rmax = truth.max_ideal_radius();
  for (int r = 0; r < scan.rows; r += 4)
    for (int c = 0; c < scan.cols; c += 4) {
      if (!scan.valid(r, c)) continue;
      const cv::Vec3f v = scan.xyz_m(r, c);
      const Eigen::Vector3d X(v[0], v[1], v[2]);
      const auto pt = truth.project_in_view(X, rmax);
      if (!pt) continue;
      const auto pe = est.project(X);
      e.push_back(pe ? (*pe - *pt).norm() : 1e6);
    }
  if (e.empty()) return 1e9;
  std::nth_element(e.begin(), e.begin() + e.size() / 2, e.end());
  return e[e.size() / 2];
}

class Registration : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    sim::StationOptions o;
    o.seed = 1000;  // a laboratory; photos 1 and 2 register in bench/ (pan mode)
    o.photos = 12;
    o.only_photos = {1, 2};
    station_ = new sim::Station(sim::simulate_station(o));
  }
  static void TearDownTestSuite() { delete station_; }
  static RegistrationOptions with_rig_prior(const sim::Station& st, double pan_deg) {
    RegistrationOptions ro;
    CameraPrior prior;
    prior.focal_px = st.nominal.camera.focal_px;
    const Eigen::Isometry3d pose = camera_from_laser(pan_deg, st.nominal.mount);
    prior.rotation = pose.linear();
    prior.centre_laser = -pose.linear().transpose() * pose.translation();
    ro.tsai.prior = prior;
    return ro;
  }
  // What a rig says without a pan angle: the lens, and that the camera
  // rides on the head within the mount's offset of the scanner's centre.
  static RegistrationOptions with_lens_prior(const sim::Station& st) {
    RegistrationOptions ro;
    CameraPrior prior;
    prior.focal_px = st.nominal.camera.focal_px;
    prior.centre_laser = Eigen::Vector3d::Zero();
    prior.centre_sigma_m = std::max(0.1, st.nominal.mount.offset_m.norm());
    ro.tsai.prior = prior;
    return ro;
  }
  // Where the rig's nominal camera puts the photo at its pan angle, in the
  // station's scan or in another grid of its lines.
  static std::optional<Placement> pan_placement(const sim::Station& st, const sim::Shot& shot) {
    return pan_placement(st, shot, st.scan);
  }
  static std::optional<Placement> pan_placement(const sim::Station& st, const sim::Shot& shot,
                                                const Scan& scan) {
    return predict_placement(scan, shot.image.size(), st.nominal.camera.focal_px, st.nominal.mount,
                             shot.pan_deg);
  }
  // How most tests below start: photo k where the rig's nominal camera puts
  // it at its pan angle, with the rig's prior there.
  struct PanStart {
    const sim::Shot& shot;
    std::optional<Placement> place;
    RegistrationOptions ro;
  };
  static PanStart pan_start(int k) {
    const sim::Shot& shot = station_->shots[size_t(k)];
    return {shot, pan_placement(*station_, shot), with_rig_prior(*station_, shot.pan_deg)};
  }
  static sim::Station* station_;
};
sim::Station* Registration::station_ = nullptr;

TEST_F(Registration, FindsTheTrueCameraFromThePanAngle) {
  const sim::Station& st = *station_;
  for (int k : {1, 2}) {
    auto [shot, place, ro] = pan_start(k);
    ASSERT_TRUE(place);
    // The paper's path alone (the pose search weighed against it is tested
    // below).
    ro.pose_search_compare = false;
    const RegistrationReport rep = register_photo(st.scan, shot.image, *place, ro);
    EXPECT_TRUE(rep.success) << rep.reason;
    ASSERT_TRUE(rep.camera) << rep.reason;
    EXPECT_LT(median_error(st.scan, shot.truth, *rep.camera), 2.0) << "photo " << k;
    EXPECT_FALSE(rep.pose_search.run);
    EXPECT_TRUE(rep.edge_refinement.run);
    EXPECT_GT(rep.edge_contrast, 1.3) << "a right camera sits in a sharp minimum";
    // Better than the rescaling alone, and than the paper's 6.15 px.
    EXPECT_GE(rep.median_edge_after_px, 0);
    EXPECT_LT(rep.median_edge_after_px, 6.15);
    EXPECT_GT(rep.inliers, 30);
    EXPECT_GE(rep.iterations.size(), 2u);
    EXPECT_FALSE(rep.rescale.history.empty());
    EXPECT_LE(rep.exported->max_residual_px, 0.05);
    EXPECT_GE(rep.turn_from_rig_deg, 0);
    EXPECT_LT(rep.turn_from_rig_deg, 5) << "the rig's mount is off by a few degrees at most";
  }
}

// The scan with speckle beyond the columns a registration from `place`
// works on: there the strongest gradients of the scan.
Scan with_speckle_beyond(const Scan& scan, const Placement& place, const RegistrationOptions& ro) {
  const cv::Range window = placement_columns(scan, place.transform, ro.window_margin);
  Scan part = scan;
  part.reflectance = scan.reflectance.clone();  // the fixture's scan stays as it is
  cv::Mat far = part.reflectance.colRange(window.end, part.cols);
  cv::randu(far, 0.f, 1.f);
  return part;
}

void expect_same_camera(const RegistrationReport& a, const RegistrationReport& b) {
  ASSERT_TRUE(a.camera && b.camera);
  EXPECT_EQ(a.success, b.success);
  EXPECT_EQ(a.camera->R, b.camera->R);
  EXPECT_EQ(a.camera->T, b.camera->T);
  EXPECT_EQ(a.camera->f, b.camera->f);
}

// What the scan holds away from the photo does not change its
// registration: the same photo on the same scan with other reflectances
// beyond its window (of another place, or none yet: the daemon's partial
// scan) gives the same camera, and the pictures' coordinates are the whole
// scan's.
TEST_F(Registration, APhotosRegistrationSeesOnlyTheColumnsAroundItsView) {
  const sim::Station& st = *station_;
  auto [shot, place, ro] = pan_start(1);
  ASSERT_TRUE(place);
  const cv::Range window = placement_columns(st.scan, place->transform, ro.window_margin);
  EXPECT_GT(window.start, 0);
  EXPECT_LT(window.end, st.scan.cols / 2) << "photo 1 is in the first half";
  const RegistrationReport whole = register_photo(st.scan, shot.image, *place, ro);
  const RegistrationReport cut =
      register_photo(with_speckle_beyond(st.scan, *place, ro), shot.image, *place, ro);
  expect_same_camera(whole, cut);
  ASSERT_TRUE(whole.camera);
  EXPECT_LT(median_error(st.scan, shot.truth, *whole.camera), 2.0);
  // The rescaled placement and the matches are in the whole scan's cells.
  EXPECT_NEAR(whole.rescale.transform.rect_centre.x, place->transform.rect_centre.x, 20);
  ASSERT_FALSE(whole.matches.empty());
  for (const Match& m : whole.matches) {
    EXPECT_GE(m.reflectance.x, window.start);
    EXPECT_LT(m.reflectance.x, window.end);
  }
}

// With the reflectance edges' threshold given (the whole scan's), the
// window still holds everything else the registration reads: the same
// speckle beyond it leaves the camera as it was.
TEST_F(Registration, WithTheWholeScansEdgeThresholdOnlyTheThresholdComesFromBeyondTheWindow) {
  const sim::Station& st = *station_;
  auto [shot, place, ro] = pan_start(1);
  ASSERT_TRUE(place);
  const double high = reflectance_edge_threshold(st.scan);
  ASSERT_GT(high, 0);
  ro.reflectance_edge_high = high;
  const Scan part = with_speckle_beyond(st.scan, *place, ro);
  EXPECT_GT(reflectance_edge_threshold(part), 1.5 * high) << "speckle: the strongest gradients";
  const RegistrationReport whole = register_photo(st.scan, shot.image, *place, ro);
  expect_same_camera(whole, register_photo(part, shot.image, *place, ro));
  ASSERT_TRUE(whole.camera);
  EXPECT_LT(median_error(st.scan, shot.truth, *whole.camera), 2.0);
}

// Nor does it change where the pan angle places the photo: the daemon
// registers on the lines so far, and the finished scan must give the same
// placement to the last bit, since the registration after it amplifies the
// last bits of a failing photo's start into pixels (a photo that failed
// both ways had cameras 12 px apart). With the grid's steps measured over
// all its columns, it did not.
TEST_F(Registration, APhotosPlacementFromThePanAngleSeesOnlyTheColumnsAroundIt) {
  const sim::Station& st = *station_;
  const sim::Shot& shot = st.shots[1];
  const auto whole = pan_placement(st, shot);
  ASSERT_TRUE(whole);
  const cv::Range window =
      placement_columns(st.scan, whole->transform, RegistrationOptions{}.window_margin);
  ASSERT_LT(window.end + 40, st.scan.cols);
  for (int more : {0, 3, 17, 40}) {
    const auto part = pan_placement(st, shot, st.scan.columns(0, window.end + more));
    ASSERT_TRUE(part);
    const PlanarTransform &a = whole->transform, &b = part->transform;
    EXPECT_EQ(a.rect_centre, b.rect_centre) << more << " columns beyond the window";
    EXPECT_EQ(a.sx, b.sx);
    EXPECT_EQ(a.sy, b.sy);
    EXPECT_EQ(a.angle_rad, b.angle_rad);
  }
  // Lines that end before a photo's columns: placed by the grid's steps
  // over all the lines there are, as before any line reached it.
  const sim::Shot& later = st.shots[2];
  const auto full = pan_placement(st, later);
  ASSERT_TRUE(full);
  const int first = placement_columns(st.scan, full->transform, 0).start;
  ASSERT_GT(first, 40);
  const auto early = pan_placement(st, later, st.scan.columns(0, first - 20));
  ASSERT_TRUE(early);
  EXPECT_NEAR(early->transform.sx, full->transform.sx, 0.01 * full->transform.sx);
  EXPECT_NEAR(early->transform.rect_centre.x, full->transform.rect_centre.x, 0.5);
}

TEST_F(Registration, RefusesACameraTurnedFarFromWhereTheRigPointsIt) {
  // The photo placed where it is, but the rig's mount said to point 8
  // degrees to the side: the right camera contradicts the rig, and the gate
  // says so rather than trust either.
  const sim::Station& st = *station_;
  auto [shot, place, ro] = pan_start(1);
  ASSERT_TRUE(place);
  const Eigen::Matrix3d turn =
      Eigen::AngleAxisd(8 * M_PI / 180, Eigen::Vector3d::UnitY()).toRotationMatrix();
  ro.tsai.prior->rotation = turn * *ro.tsai.prior->rotation;
  ro.pose_search_fallback = false;
  const RegistrationReport rep = register_photo(st.scan, shot.image, *place, ro);
  EXPECT_FALSE(rep.success);
  ASSERT_TRUE(rep.camera) << rep.reason;
  EXPECT_LT(median_error(st.scan, shot.truth, *rep.camera), 2.0) << "the camera is right";
  EXPECT_NEAR(rep.turn_from_rig_deg, 8, 3);
  EXPECT_NE(rep.reason.find("from where the rig's mount points it"), std::string::npos)
      << rep.reason;
}

// A principal point found far from the photo's centre is a calibration
// gone wrong (no lens puts it there); one the caller gives is not judged.
TEST_F(Registration, RefusesAPrincipalPointFarFromThePhotosCentreUnlessGiven) {
  const sim::Station& st = *station_;
  auto [shot, place, ro] = pan_start(1);
  ASSERT_TRUE(place);
  ro.pose_search_fallback = false;  // the planar camera alone
  ro.pose_search_compare = false;
  const RegistrationReport ok = register_photo(st.scan, shot.image, *place, ro);
  ASSERT_TRUE(ok.success) << ok.reason;
  ASSERT_TRUE(ok.camera);
  const double side = std::max(shot.image.cols, shot.image.rows);
  const double offset = std::hypot(ok.camera->cx - (shot.image.cols - 1) / 2.0,
                                   ok.camera->cy - (shot.image.rows - 1) / 2.0);
  EXPECT_LT(offset, ro.gate_max_principal_offset * side);
  ASSERT_GT(offset, 1.0) << "the test needs a principal point off the centre";
  ro.gate_max_principal_offset = 0.5 * offset / side;
  const RegistrationReport far = register_photo(st.scan, shot.image, *place, ro);
  EXPECT_FALSE(far.success);
  EXPECT_NE(far.reason.find("principal point"), std::string::npos) << far.reason;
  // The true lens given: its principal point, off the centre by a hundred
  // times the gate, is the caller's.
  const TsaiCamera lens = from_opencv(shot.truth).camera;
  const double lens_offset =
      std::hypot(lens.cx - (lens.width - 1) / 2.0, lens.cy - (lens.height - 1) / 2.0);
  ASSERT_GT(lens_offset, 0.5);
  ro.gate_max_principal_offset = 0.01 * lens_offset / side;
  const RegistrationReport given = register_photo(st.scan, shot.image, *place, ro, lens);
  EXPECT_TRUE(given.success) << given.reason;
}

TEST_F(Registration, EdgeRefinementPullsAnOffCameraBackAtThePhotosResolution) {
  const sim::Station& st = *station_;
  for (int k : {1, 2}) {
    const sim::Shot& shot = st.shots[k];
    TsaiCamera cam = from_opencv(shot.truth).camera;  // the true lens as near as Tsai's model can
    ASSERT_LT(median_error(st.scan, shot.truth, cam), 0.6);
    // About three scan cells off: turned and zoomed a little.
    cam.R = Eigen::AngleAxisd(0.4 * M_PI / 180, Eigen::Vector3d(0.3, 1, 0.2).normalized()) * cam.R;
    cam.f *= 1.01;
    const double before = median_error(st.scan, shot.truth, cam);
    ASSERT_GT(before, 8.0);
    const EdgeRefinement er = refine_on_edges(st.scan, shot.image, cam, true);
    EXPECT_EQ(er.message, "ok");
    EXPECT_GT(er.edges, 500);
    EXPECT_LT(er.mean_after_px, er.mean_before_px);
    EXPECT_LT(median_error(st.scan, shot.truth, er.camera), 2.0) << "photo " << k;
    EXPECT_LE(er.agreement_after.mean_capped, er.agreement_before.mean_capped);
  }
}

// The edge refinement weighs the prior's centre against the edges: on
// walls at about one depth the centre trades against the turn and the
// edges alone let it wander (registration_bench, pan mode: 4.8 cm from the
// truth at the median without the prior, 2.2 cm with it). Here, from the
// true camera with a prior 10 cm aside (two sigmas), the laboratory's
// edges at many depths keep the centre at the default weight; a weight
// twenty times larger takes it most of the way to the prior; weight 0 is
// no prior.
TEST_F(Registration, TheEdgeRefinementWeighsThePriorsCentreAgainstTheEdges) {
  const sim::Station& st = *station_;
  for (int k : {1, 2}) {
    const sim::Shot& shot = st.shots[k];
    const TsaiCamera cam = from_opencv(shot.truth).camera;
    const Eigen::Vector3d centre = -cam.R.transpose() * cam.T;
    CameraPrior prior;
    prior.centre_laser = centre + cam.R.transpose() * Eigen::Vector3d(0.1, 0, 0);
    prior.centre_sigma_m = 0.05;
    auto from = [&](const EdgeRefinement& e, const Eigen::Vector3d& p) {
      return (-e.camera.R.transpose() * e.camera.T - p).norm();
    };
    const double w = RegistrationOptions{}.edge_prior_weight;
    const EdgeRefinement free = refine_on_edges(st.scan, shot.image, cam, true);
    const EdgeRefinement held = refine_on_edges(st.scan, shot.image, cam, true, prior, w);
    const EdgeRefinement strong = refine_on_edges(st.scan, shot.image, cam, true, prior, 20 * w);
    const EdgeRefinement none = refine_on_edges(st.scan, shot.image, cam, true, prior, 0);
    ASSERT_EQ(held.message, "ok");
    EXPECT_LT(from(free, centre), 0.03) << "photo " << k;
    EXPECT_LT(from(held, centre), 0.03) << "photo " << k;
    EXPECT_LT(median_error(st.scan, shot.truth, held.camera), 1.0) << "photo " << k;
    EXPECT_LT(from(strong, *prior.centre_laser), 0.05) << "photo " << k;
    EXPECT_EQ(none.camera.T, free.camera.T) << "weight 0 is no prior";
  }
}

TEST_F(Registration, ThePoseSearchFindsTheCameraFromTheRigsNominalOne) {
  // From the rig's nominal camera, tens of pixels off: on the photo, and on
  // photo 1 under a grating of thick diagonal lines, texture with an edge
  // near every reflectance edge. Each edge is measured to photo edges of its
  // own direction, so the grating reaches only the diagonal ones (measuring
  // to edges of any direction, the search ended 108 px off there; under
  // 3 px before the occluding contours joined the edges, 3.75 px since).
  const sim::Station& st = *station_;
  for (const auto& [k, grating] : {std::pair{1, false}, {2, false}, {1, true}}) {
    const sim::Shot& shot = st.shots[k];
    cv::Mat photo = shot.image.clone();
    if (grating)
      for (int d = -photo.rows; d < photo.cols; d += 12)
        cv::line(photo, {d, 0}, {d + photo.rows, photo.rows}, cv::Scalar(0, 0, 0), 3);
    const Eigen::Isometry3d pose = camera_from_laser(shot.pan_deg, st.nominal.mount);
    TsaiCamera nominal;
    nominal.width = photo.cols;
    nominal.height = photo.rows;
    nominal.f = st.nominal.camera.focal_px;
    nominal.cx = (nominal.width - 1) / 2.0;
    nominal.cy = (nominal.height - 1) / 2.0;
    nominal.R = pose.linear();
    nominal.T = pose.translation();
    ASSERT_GT(median_error(st.scan, shot.truth, nominal), 20) << "photo " << k;
    const PoseSearch ps = search_pose_on_edges(st.scan, photo, nominal);
    EXPECT_EQ(ps.message, "ok");
    EXPECT_LT(ps.score_after_px, ps.score_before_px);
    EXPECT_LT(median_error(st.scan, shot.truth, ps.camera), grating ? 4.0 : 3.0)
        << "photo " << k << (grating ? " with the grating" : "");
  }
}

// Open country: a hill of one even reflectance 30 m away, against the sky
// (which returns nothing) or against a far slope of the same reflectance
// (`background_m` away). The reflectance has no edge of its own; the hill's
// outline is the only thing to place a photo by. The photo shows the hill
// dark against a light background, as the true camera sees it.
struct HillScene {
  Scan scan;
  TsaiCamera truth;
  cv::Mat photo;
};
// A 640 x 480 camera at the scanner's centre looking along the laser's x
// axis; its x runs clockwise.
TsaiCamera looking_along_x() {
  TsaiCamera c;
  c.width = 640;
  c.height = 480;
  c.f = 800;
  c.cx = 319.5;
  c.cy = 239.5;
  c.R << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  return c;
}
HillScene hill_scene(double background_m) {
  constexpr double kDeg = M_PI / 180;
  const int rows = 200, cols = 600;
  auto hill_top = [](double az) {  // elevation of the outline, radians
    return (2 + 4 * std::sin(3 * az) + 2 * std::sin(7 * az + 1)) * M_PI / 180;
  };
  HillScene h{Scan::allocate(rows, cols), {}, {}};
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      const double az = (60 - 0.2 * c) * kDeg, el = (20 - 0.2 * r) * kDeg;
      h.scan.azimuth_rad(r, c) = float(az);
      h.scan.elevation_rad(r, c) = float(el);
      const bool hill = el < hill_top(az);
      if (!hill && background_m <= 0) continue;  // sky
      const double range = hill ? 30 : background_m;
      h.scan.xyz_m(r, c) =
          cv::Vec3f(float(range * std::cos(el) * std::cos(az)),
                    float(range * std::cos(el) * std::sin(az)), float(range * std::sin(el)));
      h.scan.range_m(r, c) = float(range);
      h.scan.reflectance(r, c) = 0.5f;
      h.scan.valid(r, c) = 1;
    }
  h.truth = looking_along_x();
  const TsaiCamera& truth = h.truth;
  h.photo = cv::Mat(truth.height, truth.width, CV_8UC3);
  for (int v = 0; v < h.photo.rows; ++v)
    for (int u = 0; u < h.photo.cols; ++u) {
      const Eigen::Vector3d d = truth.R.transpose() * Eigen::Vector3d((u - truth.cx) / truth.f,
                                                                      (v - truth.cy) / truth.f, 1);
      const double az = std::atan2(d.y(), d.x()), el = std::atan2(d.z(), std::hypot(d.x(), d.y()));
      const uint8_t g = el >= hill_top(az) ? 210 : 70;
      h.photo.at<cv::Vec3b>(v, u) = cv::Vec3b(g, g, g);
    }
  cv::GaussianBlur(h.photo, h.photo, cv::Size(0, 0), 1.0);
  return h;
}

// From 20+ px off, the pose search places the photo by the hill's outline:
// against the sky (the outline of a region with no return) and against the
// far slope (an occluding contour, where the range jumps from 30 to 80 m).
TEST(PoseSearch, PlacesAPhotoByTheHillsOutlineAlone) {
  constexpr double kDeg = M_PI / 180;
  for (const double background_m : {0.0, 80.0}) {
    const HillScene h = hill_scene(background_m);
    const OpenCvCamera truth_cv = to_opencv(h.truth).camera;
    auto error = [&](const TsaiCamera& cam) { return median_error(h.scan, truth_cv, cam); };
    TsaiCamera start = h.truth;
    start.R = (Eigen::AngleAxisd(1.5 * kDeg, Eigen::Vector3d::UnitY()) *
               Eigen::AngleAxisd(-1.0 * kDeg, Eigen::Vector3d::UnitX()))
                  .toRotationMatrix() *
              h.truth.R;
    ASSERT_GT(error(start), 20);
    // The focal length given (a smooth outline says little about the scale).
    PoseSearchOptions po;
    po.focal_rel = 0;
    po.refine_focal = false;
    const PoseSearch ps = search_pose_on_edges(h.scan, h.photo, start, po);
    ASSERT_EQ(ps.message, "ok") << "background " << background_m << " m";
    EXPECT_LT(error(ps.camera), 2.0) << "background " << background_m << " m";
    EXPECT_LT(edge_fit(h.scan, h.photo, ps.camera), edge_fit(h.scan, h.photo, start));
  }
}

// The outline's points lie on the near side of the depth jump: on the hill
// (30 m), never on the far slope, whose edge the camera sees from another
// centre than the scanner's.
TEST(EdgeFitObjective, TakesTheNearSideOfADepthJump) {
  const HillScene h = hill_scene(80);
  const EdgeFitObjective objective(h.scan, h.photo, h.truth);
  ASSERT_GT(objective.edges(), 100);
  for (const Eigen::Vector3d& X : objective.points()) EXPECT_NEAR(X.norm(), 30, 1.0);
}

// Level ground 1.5 m below the scanner whose returns end 13 m out (where a
// real scanner's fade at grazing incidence), and a wall 8 m away rising
// above the scanner, both against the sky. The wall's top is an outline the
// camera sees; the ground's far edge is not (the ground goes on beyond it
// in the photo), and is left out.
TEST(EdgeFitObjective, LeavesOutTheFarEdgeOfTheGround) {
  constexpr double kDeg = M_PI / 180;
  const int rows = 200, cols = 600;
  Scan scan = Scan::allocate(rows, cols);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      const double az = (60 - 0.2 * c) * kDeg, el = (20 - 0.2 * r) * kDeg;
      scan.azimuth_rad(r, c) = float(az);
      scan.elevation_rad(r, c) = float(el);
      const Eigen::Vector3d d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                              std::sin(el));
      double t = -1;
      if (std::abs(az) < 10 * kDeg && 8 / d.x() * d.z() < 1)
        t = 8 / d.x();  // the wall, x = 8 m, up to 1 m above the scanner
      else if (d.z() < 0 && -1.5 / d.z() * std::hypot(d.x(), d.y()) < 13)
        t = -1.5 / d.z();  // the ground
      if (t < 0) continue;
      const Eigen::Vector3d X = t * d;
      scan.xyz_m(r, c) = cv::Vec3f(float(X.x()), float(X.y()), float(X.z()));
      scan.range_m(r, c) = float(t);
      scan.reflectance(r, c) = 0.5f;
      scan.valid(r, c) = 1;
    }
  const TsaiCamera cam = looking_along_x();
  const cv::Mat photo(cam.height, cam.width, CV_8UC3, cv::Scalar(128, 128, 128));
  const EdgeFitObjective objective(scan, photo, cam);
  int far_ground = 0, wall_top = 0;
  for (const Eigen::Vector3d& X : objective.points()) {
    far_ground += X.z() < -1.2 && std::hypot(X.x(), X.y()) > 12;
    wall_top += X.z() > 0.8;
  }
  EXPECT_GT(wall_top, 20);
  EXPECT_EQ(far_ground, 0);
}

TEST_F(Registration, WeighsThePlanarAndThePoseSearchCamerasAndKeepsTheCloserFit) {
  const sim::Station& st = *station_;
  for (int k : {1, 2}) {
    auto [shot, place, ro] = pan_start(k);
    ASSERT_TRUE(place);
    const RegistrationReport rep = register_photo(st.scan, shot.image, *place, ro);
    ASSERT_TRUE(rep.success) << rep.reason;
    EXPECT_TRUE(rep.pose_search.run) << "the pose search runs although the planar camera passed";
    ASSERT_EQ(rep.candidates.size(), 2u);
    EXPECT_EQ(rep.candidates[0].source, "planar");
    EXPECT_EQ(rep.candidates[1].source, "pose search");
    const auto& kept = rep.candidates[rep.pose_search.used ? 1 : 0];
    const auto& other = rep.candidates[rep.pose_search.used ? 0 : 1];
    EXPECT_TRUE(kept.success);
    EXPECT_DOUBLE_EQ(kept.edge_fit_px, rep.edge_fit_px);
    if (other.success) {
      EXPECT_LE(kept.edge_fit_px, other.edge_fit_px) << "photo " << k;
    }
    for (const auto& c : rep.candidates) {
      ASSERT_TRUE(c.camera) << c.source;
      EXPECT_GT(c.edge_fit_px, 0) << c.source;
      if (c.success) {
        EXPECT_LT(median_error(st.scan, shot.truth, *c.camera), 2.0) << c.source << ", photo " << k;
      }
    }
    ASSERT_TRUE(rep.camera);
    EXPECT_LT((rep.camera->T - kept.camera->T).norm(), 1e-12) << "the report is the kept camera's";

    // Without the comparison, a planar camera that passes is the answer.
    ro.pose_search_compare = false;
    const RegistrationReport planar = register_photo(st.scan, shot.image, *place, ro);
    EXPECT_TRUE(planar.success) << planar.reason;
    EXPECT_FALSE(planar.pose_search.run);
    EXPECT_TRUE(planar.candidates.empty());
    EXPECT_GT(planar.edge_fit_px, 0);
  }
}

// Of two cameras that fail the gate, the closer edge fit is kept, unless
// only one of them lies within the turn from the rig's rotation that the
// gate trusts: that one is kept, even with the farther fit. Both fail here
// by an inlier count no photo has. The rig's rotation is then set to where
// the farther camera looks, so that it alone is within a gate between the
// two turns; the candidates do not depend on it.
TEST_F(Registration, OfTwoFailingCamerasTheOneWithinTheRigsTurnIsKept) {
  // On photos whose two cameras look apart by more than 0.2 deg (on the
  // others the rule has nothing to tell apart).
  const sim::Station& st = *station_;
  int tested = 0;
  for (int k : {1, 2}) {
    auto [shot, place, ro] = pan_start(k);
    ASSERT_TRUE(place);
    ro.gate_min_inliers = 1000000;
    const RegistrationReport both = register_photo(st.scan, shot.image, *place, ro);
    ASSERT_FALSE(both.success);
    ASSERT_EQ(both.candidates.size(), 2u);
    const auto &planar = both.candidates[0], &search = both.candidates[1];
    ASSERT_FALSE(planar.success || search.success);
    const bool search_closer = search.edge_fit_px < planar.edge_fit_px;
    EXPECT_EQ(both.pose_search.used, search_closer) << "both within the turn: the closer fit";
    const auto& farther = search_closer ? planar : search;
    ASSERT_TRUE(farther.camera);

    ro.tsai.prior->rotation = view_rotation(*farther.camera);
    const RegistrationReport toward = register_photo(st.scan, shot.image, *place, ro);
    ASSERT_EQ(toward.candidates.size(), 2u);
    const auto &f = toward.candidates[search_closer ? 0 : 1], &c = toward.candidates[search_closer];
    ASSERT_GT(f.edge_fit_px, c.edge_fit_px) << "the same two cameras";
    if (f.turn_from_rig_deg + 0.2 >= c.turn_from_rig_deg) continue;
    ++tested;
    ro.gate_max_turn_from_rig_deg = 0.5 * (f.turn_from_rig_deg + c.turn_from_rig_deg);
    const RegistrationReport turned = register_photo(st.scan, shot.image, *place, ro);
    ASSERT_FALSE(turned.success);
    EXPECT_EQ(turned.pose_search.used, !search_closer) << turned.reason;
  }
  EXPECT_GT(tested, 0) << "no photo had two cameras apart";
}

// With a rectangle the rig gives no rotation, but the rescaling implies one
// (where the photo's centre and x axis lie in the panorama): the pose
// search turns that camera and is weighed against the planar one as with a
// pan angle, not only when the planar camera fails.
TEST_F(Registration, WithARectangleThePoseSearchIsWeighedToo) {
  const sim::Station& st = *station_;
  int planar_passed = 0;
  for (int k : {1, 2}) {
    const sim::Shot& shot = st.shots[k];
    // The rectangle a user would draw: the photo's footprint in the grid.
    const Placement place{PlanarTransform::from_rect(sim::footprint_in_grid(st.scan, shot.truth),
                                                     shot.image.size(), 0),
                          "rect"};
    const RegistrationReport rep = register_photo(st.scan, shot.image, place, with_lens_prior(st));
    EXPECT_TRUE(rep.pose_search.run) << "photo " << k;
    ASSERT_EQ(rep.candidates.size(), 2u) << "photo " << k;
    planar_passed += rep.candidates[0].success;
    EXPECT_LT(rep.turn_from_rig_deg, 0) << "no rig rotation to measure against";
    ASSERT_TRUE(rep.camera);
    EXPECT_TRUE(rep.success) << rep.reason;
    EXPECT_LT(median_error(st.scan, shot.truth, *rep.camera), 2.0) << "photo " << k;
  }
  EXPECT_GT(planar_passed, 0) << "the comparison is tested only where the planar camera passed";
}

// With neither a rectangle nor a pan angle, only the rig's lens and that
// the camera rides on the head: the rotation search over the whole
// panorama finds where the camera looks, and the registration from there
// the camera.
TEST_F(Registration, WithNothingButTheLensTheRotationSearchFindsThePhoto) {
  const sim::Station& st = *station_;
  for (int k : {1, 2}) {
    const sim::Shot& shot = st.shots[k];
    const std::vector<Eigen::Matrix3d> found =
        search_rotations(st.scan, shot.image, st.nominal.camera.focal_px, 6);
    ASSERT_FALSE(found.empty());
    // From the scanner's centre, not the camera's: within the parallax of
    // the mount's 26 cm offset.
    EXPECT_LT(Eigen::AngleAxisd(found[0] * shot.truth.R.transpose()).angle() * 180 / CV_PI, 10)
        << "photo " << k;
    for (size_t i = 1; i < found.size(); ++i)
      EXPECT_GT(Eigen::AngleAxisd(found[i] * found[0].transpose()).angle() * 180 / CV_PI, 7)
          << "the candidates are distinct places";
    const RegistrationReport rep =
        register_photo_anywhere(st.scan, shot.image, with_lens_prior(st));
    EXPECT_TRUE(rep.success) << rep.reason;
    ASSERT_TRUE(rep.camera) << rep.reason;
    EXPECT_LT(median_error(st.scan, shot.truth, *rep.camera), 2.0) << "photo " << k;
  }
}

// The search over the panorama reads the whole scan, and its reflectance
// edges take the whole scan's threshold: the default is that threshold
// given, and not each window's own (a given -1).
TEST_F(Registration, TheSearchOverThePanoramaTakesTheWholeScansEdgeThreshold) {
  const sim::Station& st = *station_;
  const sim::Shot& shot = st.shots[1];
  RegistrationOptions ro = with_lens_prior(st);
  ro.mount = st.nominal.mount;
  const RegistrationReport by_default = register_photo_anywhere(st.scan, shot.image, ro);
  RegistrationOptions scan_high = ro, window_high = ro;
  scan_high.reflectance_edge_high = reflectance_edge_threshold(st.scan);
  window_high.reflectance_edge_high = -1;
  expect_same_camera(by_default, register_photo_anywhere(st.scan, shot.image, scan_high));
  const RegistrationReport by_window = register_photo_anywhere(st.scan, shot.image, window_high);
  ASSERT_TRUE(by_default.camera && by_window.camera);
  EXPECT_FALSE(by_default.camera->R == by_window.camera->R);
  EXPECT_LT(median_error(st.scan, shot.truth, *by_default.camera), 2.0);
}

// With the rig's mount known but no pan angle (`scanrig register --config`
// alone): the camera turns with the head, so the search is over the pan
// angle and a few tilts about the mount's (the search is from the
// scanner's centre, and the camera's offset tilts the view by up to about
// 10 degrees at 2-3 m): every candidate is the mounted camera at some pan,
// tilted by at most that, its roll and yaw as mounted within a few degrees.
TEST_F(Registration, WithTheMountKnownTheSearchTurnsTheCameraWithTheHead) {
  const sim::Station& st = *station_;
  auto from_mounted = [&](const Eigen::Matrix3d& R) {  // degrees, over every pan and tilt
    double best = 360;
    CameraMount m = st.nominal.mount;
    m.offset_m.setZero();
    for (double tilt = -12; tilt <= 12; tilt += 0.5)
      for (double pan = 0; pan < 360; pan += 0.5) {
        m.pitch_deg = st.nominal.mount.pitch_deg + tilt;
        const Eigen::Matrix3d M = camera_from_laser(pan, m).linear();
        best = std::min(best, Eigen::AngleAxisd(R * M.transpose()).angle() * 180 / CV_PI);
      }
    return best;
  };
  RegistrationOptions ro = with_lens_prior(st);
  ro.mount = st.nominal.mount;
  for (int k : {1, 2}) {
    const sim::Shot& shot = st.shots[k];
    const std::vector<Eigen::Matrix3d> found =
        search_rotations(st.scan, shot.image, st.nominal.camera.focal_px, 6, ro.mount);
    ASSERT_FALSE(found.empty());
    EXPECT_LT(Eigen::AngleAxisd(found[0] * shot.truth.R.transpose()).angle() * 180 / CV_PI, 10)
        << "photo " << k;
    for (const Eigen::Matrix3d& R : found) EXPECT_LT(from_mounted(R), 5) << "photo " << k;
    const RegistrationReport rep = register_photo_anywhere(st.scan, shot.image, ro);
    EXPECT_TRUE(rep.success) << rep.reason;
    ASSERT_TRUE(rep.camera) << rep.reason;
    EXPECT_LT(median_error(st.scan, shot.truth, *rep.camera), 2.0) << "photo " << k;
    // The centre where the mount puts it at the pan found, as with a pan
    // angle given (the mount's offset is 26 cm; the true camera is within
    // a few centimetres of the nominal one).
    const Eigen::Vector3d centre = -rep.camera->R.transpose() * rep.camera->T;
    EXPECT_LT((centre - shot.truth.centre_laser()).norm(), 0.06) << "photo " << k;
    // The report lists each pan it registered, in order, the chosen one
    // among them.
    ASSERT_FALSE(rep.candidates.empty());
    EXPECT_LE(rep.candidates.size(), found.size());
    bool listed = false;
    for (const auto& c : rep.candidates) {
      EXPECT_EQ(c.source.rfind("rotation search, pan ", 0), 0u) << c.source;
      listed |= c.camera && c.camera->R.isApprox(rep.camera->R) && c.success == rep.success;
    }
    EXPECT_TRUE(listed) << "photo " << k;
  }
}

// With a pan angle given, a photo that passes from the rig's camera there
// is not registered again; one that fails is, from the rotation search's
// places near the pan, and the best placed of all is kept.
TEST_F(Registration, APhotoThatFailsFromItsPanIsRegisteredAgainFromPlacesNearIt) {
  const sim::Station& st = *station_;
  const sim::Shot& shot = st.shots[1];
  const double f = st.nominal.camera.focal_px;
  RegistrationOptions ro = with_lens_prior(st);
  const RegistrationReport passed =
      register_photo_at_pan(st.scan, shot.image, shot.pan_deg, st.nominal.mount, f, ro);
  EXPECT_TRUE(passed.success) << passed.reason;
  ASSERT_TRUE(passed.camera);
  EXPECT_LT(median_error(st.scan, shot.truth, *passed.camera), 2.0);
  EXPECT_EQ(passed.placement.source, "pan");
  for (const auto& c : passed.candidates)
    EXPECT_TRUE(c.source == "planar" || c.source == "pose search") << c.source;
  // A gate nothing passes: every place is registered and weighed.
  ro.gate_min_inliers = 100000;
  const RegistrationReport failed =
      register_photo_at_pan(st.scan, shot.image, shot.pan_deg, st.nominal.mount, f, ro);
  EXPECT_FALSE(failed.success);
  ASSERT_GE(failed.candidates.size(), 2u);
  EXPECT_LE(failed.candidates.size(), size_t(1 + ro.pan_fallback_candidates));
  char given[64];
  std::snprintf(given, sizeof given, "given, pan %.1f deg", shot.pan_deg);
  EXPECT_EQ(failed.candidates[0].source, given);
  double sharpest = -1;
  for (size_t i = 0; i < failed.candidates.size(); ++i) {
    const auto& c = failed.candidates[i];
    sharpest = std::max(sharpest, c.edge_contrast);
    if (i == 0) continue;
    double pan = 0;
    ASSERT_EQ(std::sscanf(c.source.c_str(), "rotation search, pan %lf deg", &pan), 1) << c.source;
    // Within the window, give or take the search's refinement of a degree
    // or two; the turn is measured from the rig's camera at the pan given.
    EXPECT_LT(std::abs(std::remainder(pan - shot.pan_deg, 360.0)), ro.pan_fallback_window_deg + 3)
        << c.source;
    ASSERT_TRUE(c.camera);
    EXPECT_NEAR(
        c.turn_from_rig_deg,
        view_turn_deg(*c.camera, camera_from_laser(shot.pan_deg, st.nominal.mount).linear()), 1e-9)
        << c.source;
  }
  EXPECT_EQ(failed.edge_contrast, sharpest) << "the sharpest fit of those that failed";
  ASSERT_TRUE(failed.camera);
  EXPECT_LT(median_error(st.scan, shot.truth, *failed.camera), 2.0)
      << "every place near the right pan registers the photo; the gate alone refused it";
  // Without the fallback, the failure is the first registration's.
  ro.pan_fallback_candidates = 0;
  const RegistrationReport alone =
      register_photo_at_pan(st.scan, shot.image, shot.pan_deg, st.nominal.mount, f, ro);
  EXPECT_FALSE(alone.success);
  for (const auto& c : alone.candidates)
    EXPECT_TRUE(c.source == "planar" || c.source == "pose search") << c.source;
}

TEST(BetterPlaced, AGatePassBeatsAFailAndThenTheSharperFitWins) {
  RegistrationReport passed, dense, sharp, none;
  passed.success = true;
  passed.edge_contrast = 1.3;
  passed.mean_edge_after_px = 0.8;
  // Two that failed: a wrong place whose many edges lie close by chance
  // (low mean distance, flat minimum), and the right one (sharp minimum).
  dense.edge_contrast = 1.1;
  dense.mean_edge_after_px = 0.9;
  sharp.edge_contrast = 1.9;
  sharp.mean_edge_after_px = 1.4;
  // No camera at all: the contrast is unknown (-1).
  EXPECT_TRUE(better_placed(passed, sharp));
  EXPECT_FALSE(better_placed(sharp, passed));
  EXPECT_TRUE(better_placed(sharp, dense)) << "the mean edge distance decided";
  EXPECT_FALSE(better_placed(dense, sharp));
  EXPECT_TRUE(better_placed(dense, none));
  EXPECT_FALSE(better_placed(sharp, sharp)) << "not a strict order";
}

TEST_F(Registration, APhotoOverTheFramesGapIsPlacedBesideItsCentre) {
  // A 333-degree frame: the last photo of the plan reaches past the last
  // column into the unscanned gap. Its far edge must stay to the right of
  // the grid, not wrap to the left end.
  const sim::Station& st = *station_;
  const cv::Size size(st.nominal.camera.width, st.nominal.camera.height);
  const auto& plan = st.nominal.plan.pan_deg;
  const auto mid = predict_placement(st.scan, size, st.nominal.camera.focal_px, st.nominal.mount,
                                     plan[plan.size() / 2]);
  const auto last =
      predict_placement(st.scan, size, st.nominal.camera.focal_px, st.nominal.mount, plan.back());
  ASSERT_TRUE(mid && last);
  EXPECT_NEAR(last->transform.sx, mid->transform.sx, 0.1 * mid->transform.sx);
  EXPECT_NEAR(last->transform.sy, mid->transform.sy, 0.1 * mid->transform.sy);
  EXPECT_NEAR(last->transform.angle_rad, mid->transform.angle_rad, 0.05);
  EXPECT_GT(last->transform.rect_centre.x, 0.8 * st.scan.cols);
  const auto outline = last->transform.photo_outline_in_reflectance();
  for (const cv::Point2d& p : outline) EXPECT_GT(p.x, 0.6 * st.scan.cols);
}

// A pan angle that is no number (a nan typed on a command line) places no
// photo and registers none: a clear failure, not a camera of nans whose
// projections index the photo anywhere.
TEST_F(Registration, APanAngleThatIsNoNumberPlacesNothing) {
  const sim::Station& st = *station_;
  const sim::Shot& shot = st.shots[1];
  for (const double pan : {NAN, INFINITY}) {
    EXPECT_FALSE(predict_placement(st.scan, shot.image.size(), st.nominal.camera.focal_px,
                                   st.nominal.mount, pan));
    const RegistrationReport r = register_photo_at_pan(st.scan, shot.image, pan, st.nominal.mount,
                                                       st.nominal.camera.focal_px);
    EXPECT_FALSE(r.success);
    EXPECT_NE(r.reason.find("cannot predict"), std::string::npos) << r.reason;
  }
}

// The intensity contrast: at the true camera the reflectance tells more of
// the photo's red channel than at any camera turned three cells off it; a
// camera three cells off has a neighbour (towards the truth) that does
// better; over a photo of another place nothing stands out.
TEST_F(Registration, TheIntensitiesStandOutAtTheTrueCameraAlone) {
  const sim::Station& st = *station_;
  for (int k : {1, 2}) {
    const sim::Shot& shot = st.shots[size_t(k)];
    const TsaiCamera truth = from_opencv(shot.truth).camera;
    EXPECT_GT(intensity_contrast(st.scan, shot.image, truth), 1.05) << "photo " << k;
    TsaiCamera off = truth;
    const int mid = st.scan.cols / 2;
    const double cell =
        std::abs(st.scan.elevation_rad(0, mid) - st.scan.elevation_rad(st.scan.rows - 1, mid)) /
        (st.scan.rows - 1);  // the scan's cells are about square
    off.R = Eigen::AngleAxisd(3 * cell, Eigen::Vector3d::UnitX()).toRotationMatrix() * truth.R;
    off.T = off.R * (truth.R.transpose() * truth.T);
    const double turned = intensity_contrast(st.scan, shot.image, off);
    EXPECT_GT(turned, 0);
    EXPECT_LT(turned, 1.0) << "photo " << k;
  }
  sim::StationOptions o;
  o.seed = 77;  // another place
  o.photos = 2;
  o.scene = sim::SceneKind::kFarmhouse;
  const sim::Station other = sim::simulate_station(o);
  const double elsewhere =
      intensity_contrast(st.scan, other.shots[0].image, from_opencv(st.shots[1].truth).camera);
  EXPECT_LT(elsewhere, 1.05);
}

// A camera the intensities confirm passes with half the gate's corner
// matches; without the confirmation the same camera is refused for them,
// and with fewer than half it is refused all the same.
TEST_F(Registration, ACameraTheIntensitiesConfirmNeedsHalfTheCornerMatches) {
  const sim::Station& st = *station_;
  auto [shot, place, ro] = pan_start(1);
  ASSERT_TRUE(place);
  ro.pose_search_compare = false;  // one camera, the planar path's
  ro.pose_search_fallback = false;
  const RegistrationReport base = register_photo(st.scan, shot.image, *place, ro);
  ASSERT_TRUE(base.success) << base.reason;
  ASSERT_GE(base.edge_contrast, ro.gate_confirm_edge_contrast);
  EXPECT_LT(base.intensity_contrast, 0) << "measured only where the gate needs it";
  ro.gate_min_inliers = 2 * base.inliers;
  const RegistrationReport confirmed = register_photo(st.scan, shot.image, *place, ro);
  EXPECT_TRUE(confirmed.success) << confirmed.reason;
  EXPECT_GE(confirmed.intensity_contrast, ro.gate_confirm_intensity_contrast);
  EXPECT_NE(confirmed.reason.find("confirmed by the intensities"), std::string::npos)
      << confirmed.reason;
  ASSERT_TRUE(confirmed.camera);
  EXPECT_LT(median_error(st.scan, shot.truth, *confirmed.camera), 2.0);
  RegistrationOptions off = ro;
  off.gate_confirm_intensity_contrast = 0;
  const RegistrationReport unconfirmed = register_photo(st.scan, shot.image, *place, off);
  EXPECT_FALSE(unconfirmed.success);
  EXPECT_NE(unconfirmed.reason.find("too few inliers"), std::string::npos) << unconfirmed.reason;
  ro.gate_min_inliers = 2 * base.inliers + 2;
  const RegistrationReport too_few = register_photo(st.scan, shot.image, *place, ro);
  EXPECT_FALSE(too_few.success);
  EXPECT_NE(too_few.reason.find("too few inliers"), std::string::npos) << too_few.reason;
}

TEST_F(Registration, RefusesABlankPhoto) {
  const sim::Station& st = *station_;
  const sim::Shot& shot = st.shots[1];
  const cv::Mat blank(shot.image.size(), CV_8UC3, cv::Scalar(128, 128, 128));
  const auto place = predict_placement(st.scan, blank.size(), st.nominal.camera.focal_px,
                                       st.nominal.mount, shot.pan_deg);
  ASSERT_TRUE(place);
  const RegistrationReport rep =
      register_photo(st.scan, blank, *place, with_rig_prior(st, shot.pan_deg));
  EXPECT_FALSE(rep.success);
  EXPECT_NE(rep.reason.find("edges"), std::string::npos) << rep.reason;
}

TEST_F(Registration, RefusesAPhotoOfAnotherPlace) {
  const sim::Station& st = *station_;
  sim::StationOptions o;
  o.seed = 77;  // another place
  o.photos = 3;
  o.scene = sim::SceneKind::kFarmhouse;
  const sim::Station other = sim::simulate_station(o);
  int accepted = 0;
  for (int k = 0; k < 3; ++k) {
    const double pan = st.shots[1 + 3 * k].pan_deg;
    const cv::Mat& image = other.shots[k].image;
    const auto place =
        predict_placement(st.scan, image.size(), st.nominal.camera.focal_px, st.nominal.mount, pan);
    ASSERT_TRUE(place);
    const RegistrationReport rep = register_photo(st.scan, image, *place, with_rig_prior(st, pan));
    accepted += rep.success;
    EXPECT_FALSE(rep.reason.empty());
  }
  EXPECT_EQ(accepted, 0);
  // Nor anywhere in the panorama.
  const RegistrationReport rep =
      register_photo_anywhere(st.scan, other.shots[0].image, with_lens_prior(st));
  EXPECT_FALSE(rep.success) << rep.reason;
  EXPECT_FALSE(rep.reason.empty());
}

TEST_F(Registration, MatchingOnTheWindowIsMatchingOnTheGrid) {
  // Section 5's matching runs on the photo's view and the reach of its
  // filters only; pair for pair it must give what the whole grid gives, in
  // both of its modes (a search around each corner, or corner to corner).
  const sim::Station& st = *station_;
  const sim::Shot& shot = st.shots[1];
  TsaiCamera cam = from_opencv(shot.truth).camera;
  cam.R = Eigen::AngleAxisd(0.003, Eigen::Vector3d::UnitY()).toRotationMatrix() * cam.R;
  cv::Mat mask;
  const cv::Mat rr = reproject_channel(st.scan, shot.image, cam, 2, &mask);
  const cv::Mat refl8 = st.scan.reflectance_image();
  const cv::Mat valid = st.scan.valid * 255;
  const cv::Rect whole(0, 0, st.scan.cols, st.scan.rows);
  for (const bool corner_to_corner : {false, true}) {
    SCOPED_TRACE(corner_to_corner ? "corner to corner" : "search around each corner");
    MatchOptions m;
    m.iterative_corner_to_corner = corner_to_corner;
    EXPECT_LT(matching_window(mask & valid, m).area(), whole.area() / 2);
    const auto a = match_around(st.scan, refl8, valid, rr, mask, cam, m);
    const auto b = match_around(st.scan, refl8, valid, rr, mask, cam, m, whole);
    ASSERT_EQ(a.size(), b.size());
    EXPECT_GT(a.size(), 20u);
    for (size_t i = 0; i < a.size(); ++i) {
      EXPECT_EQ(a[i].laser, b[i].laser) << "pair " << i;
      EXPECT_EQ(a[i].pixel, b[i].pixel) << "pair " << i;
    }
  }
}

TEST_F(Registration, ReprojectionSkipsOnlyCellsOutsideThePhoto) {
  // reproject_channel skips cells beyond the image's undistorted radius
  // before distorting them; cell for cell it must give what projecting
  // every cell gives: with no distortion, barrel, and a pincushion strong
  // enough to fold inside the image.
  const sim::Station& st = *station_;
  const sim::Shot& shot = st.shots[1];
  const TsaiCamera base = from_opencv(shot.truth).camera;
  const double half_diag = 0.5 * std::hypot(base.width, base.height);
  for (const double k_r2 : {0.0, 0.08, -0.2, -0.6}) {
    TsaiCamera cam = base;
    cam.kappa1 = k_r2 / (half_diag * half_diag);
    const cv::Mat red = [&] {
      cv::Mat ch[3];
      cv::split(shot.image, ch);
      return ch[2];
    }();
    cv::Mat want = cv::Mat::zeros(st.scan.rows, st.scan.cols, CV_8U), want_mask = want.clone();
    for (int r = 0; r < st.scan.rows; ++r)
      for (int c = 0; c < st.scan.cols; ++c) {
        if (!st.scan.valid(r, c)) continue;
        const cv::Vec3f v = st.scan.xyz_m(r, c);
        const auto p = cam.project({v[0], v[1], v[2]});
        if (!p || p->x() < 0 || p->y() < 0 || p->x() > red.cols - 1.001 ||
            p->y() > red.rows - 1.001)
          continue;
        cv::Mat px;
        cv::getRectSubPix(red, {1, 1}, cv::Point2f(float(p->x()), float(p->y())), px, CV_32F);
        want.at<uint8_t>(r, c) = cv::saturate_cast<uint8_t>(px.at<float>(0, 0));
        want_mask.at<uint8_t>(r, c) = 255;
      }
    cv::Mat mask;
    const cv::Mat got = reproject_channel(st.scan, shot.image, cam, 2, &mask);
    EXPECT_EQ(cv::countNonZero(mask != want_mask), 0) << "kappa1 r^2 " << k_r2;
    EXPECT_GT(cv::countNonZero(mask), 10000) << "kappa1 r^2 " << k_r2;
    cv::Mat diff;
    cv::absdiff(got, want, diff);
    EXPECT_LE(cv::norm(diff, cv::NORM_INF), 1) << "kappa1 r^2 " << k_r2;  // rounding only
  }
}

TEST(Rescale, CannyAtTheImagesOwnThresholdIsAutoCanny) {
  cv::Mat img(120, 160, CV_8U);
  cv::RNG rng(5);
  rng.fill(img, cv::RNG::UNIFORM, 30, 100);
  cv::rectangle(img, {40, 30, 60, 50}, cv::Scalar(230), cv::FILLED);
  const double high = canny_high_threshold(img, 0.10);
  EXPECT_GT(high, 8);  // above the floor: the rectangle's sides are a tenth of the gradients
  EXPECT_EQ(cv::countNonZero(canny_at(img, high, 0.5) != auto_canny(img, 0.10, 0.5)), 0);
  // A higher threshold keeps the rectangle and drops the noise's edges.
  const int n = cv::countNonZero(auto_canny(img, 0.10, 0.5));
  const int n_high = cv::countNonZero(canny_at(img, 4 * high, 0.5));
  EXPECT_LT(n_high, n);
  EXPECT_GT(n_high, 200);  // the rectangle's outline, 220 cells
  // Too small an image to tell has no threshold and no edges.
  const cv::Mat tiny(4, 4, CV_8U, cv::Scalar(10));
  EXPECT_LT(canny_high_threshold(tiny, 0.10), 0);
  EXPECT_EQ(cv::countNonZero(canny_at(tiny, -1, 0.5)), 0);
}

// Speckle over most of an image (a laser's reflectance of grass) and one
// object: the strongest tenth of the gradients is speckle, so edges
// everywhere; with the noise factor only the object's outline is left. On
// an image of smooth surfaces and edges the factor changes nothing.
TEST(Rescale, TheNoiseFactorKeepsCannyAboveTheSpeckle) {
  cv::Mat grass(200, 300, CV_8U);
  cv::RNG rng(11);
  rng.fill(grass, cv::RNG::NORMAL, 90, 25);
  cv::rectangle(grass, {120, 70, 40, 60}, cv::Scalar(240), cv::FILLED);  // a post against it
  grass(cv::Rect(0, 0, 300, 40)).setTo(0);                               // sky: no return
  const double plain = canny_high_threshold(grass, 0.10);
  const double floored = canny_high_threshold(grass, 0.10, 3);
  EXPECT_GT(floored, 1.3 * plain);
  const cv::Mat speckle = auto_canny(grass, 0.10, 0.5), kept = auto_canny(grass, 0.10, 0.5, 3);
  EXPECT_EQ(cv::countNonZero(kept != canny_at(grass, floored, 0.5)), 0);
  // Edges away from the post and the sky's border are speckle's.
  cv::Mat away(grass.size(), CV_8U, cv::Scalar(255));
  cv::rectangle(away, {112, 62, 56, 76}, cv::Scalar(0), cv::FILLED);
  away(cv::Rect(0, 0, 300, 48)).setTo(0);
  const int speckle_away = cv::countNonZero(speckle & away);
  const int kept_away = cv::countNonZero(kept & away);
  std::printf("edge cells away from the post and the sky: %d, above the speckle %d\n", speckle_away,
              kept_away);
  EXPECT_GT(speckle_away, 2000);
  EXPECT_LT(kept_away, speckle_away / 5);
  EXPECT_GT(cv::countNonZero(kept & ~away), 150);  // the post's outline (200 cells) and the sky's
  // Walls, shelves and a door, as a laboratory's windows hold them: their
  // edges are over a tenth of the gradients and the median is the walls'
  // (next to none), so the factor leaves the threshold as it was.
  cv::Mat room(200, 300, CV_8U, cv::Scalar(120));
  for (int x = 10; x < 300; x += 24)
    for (int y = 10; y < 200; y += 20)
      cv::rectangle(room, {x, y, 14, 12}, cv::Scalar(60 + (x + y) % 120), cv::FILLED);
  const double room_plain = canny_high_threshold(room, 0.10);
  EXPECT_GT(room_plain, 8);  // the shelves' edges, above the floor
  EXPECT_EQ(canny_high_threshold(room, 0.10, 3), room_plain);
}

// A photo with nothing left at the scan's resolution (a strip of pixels,
// or a narrow lens's photo over a few cells) ends the rescaling with a
// reason; cv::resize threw on the empty size it rounded to.
TEST(Rescale, APhotoWithNothingLeftAtTheScansResolutionFailsWithAReason) {
  const cv::Mat refl(200, 400, CV_8U, cv::Scalar(90));
  const cv::Mat strip(2, 3000, CV_8UC3, cv::Scalar(90, 90, 90));
  RescaleResult r;
  // 4.7 photo pixels a cell (the rig's lens), the camera rolled a little:
  // the strip's outline is 638 cells long and 32 high on the grid.
  const PlanarTransform t = PlanarTransform::from_rect({50, 80, 638, 0.43}, strip.size(), 0.05);
  ASSERT_NO_THROW(r = rescale(refl, strip, t));
  EXPECT_NE(r.message.find("too small to rescale"), std::string::npos) << r.message;
}

TEST(Rescale, RecoversAKnownPlanarTransform) {
  // A "photo" made from the reflectance image itself by a known transform:
  // rescaling from a rough rectangle must land on it.
  sim::StationOptions o;
  o.seed = 3;
  o.photos = 1;
  o.render_photos = false;
  const sim::Station st = sim::simulate_station(o);
  const cv::Mat refl = st.scan.reflectance_image();
  PlanarTransform truth = PlanarTransform::from_rect({600, 120, 300, 200}, {1200, 800}, 0.03);
  truth.tx = 12;
  truth.ty = -9;
  cv::Mat mx(800, 1200, CV_32F), my(800, 1200, CV_32F);
  for (int v = 0; v < 800; ++v)
    for (int u = 0; u < 1200; ++u) {
      const cv::Point2d p = truth.to_reflectance({double(u), double(v)});
      mx.at<float>(v, u) = float(p.x);
      my.at<float>(v, u) = float(p.y);
    }
  cv::Mat photo, photo3;
  cv::remap(refl, photo, mx, my, cv::INTER_LINEAR);
  cv::cvtColor(photo, photo3, cv::COLOR_GRAY2BGR);
  const PlanarTransform start = PlanarTransform::from_rect({590, 110, 320, 215}, {1200, 800});
  const RescaleResult r = rescale(refl, photo3, start);
  ASSERT_GT(r.mean_distance_after_px, 0) << r.message;
  EXPECT_LT(r.mean_distance_after_px, r.mean_distance_before_px);
  // Compare where both put the photo's corners in the reflectance image.
  double worst = 0;
  for (const cv::Point2d q : {cv::Point2d(0, 0), {1200, 0}, {0, 800}, {1200, 800}})
    worst = std::max(worst, cv::norm(r.transform.to_reflectance(q) - truth.to_reflectance(q)));
  EXPECT_LT(worst, 1.5) << r.message;
  EXPECT_FALSE(r.history.empty());
}

}  // namespace
}  // namespace scanrig

namespace scanrig {
namespace {

// A scan at half the LMS-Z210's resolution (0.36 deg cells, 9 photo pixels
// a cell): registered on a grid twice as fine, the photo is placed within
// the target; on the scan's own cells the same photo passed the gate 3.6 px
// off (bench: --scan-scale 0.5, docs/registration.md).
TEST(CoarseScan, APhotoOfAHalfResolutionScanIsRegisteredOnAFinerGrid) {
  sim::StationOptions o;
  o.seed = 1000;
  o.photos = 6;
  o.only_photos = {3};
  o.scanner.rows = 222;
  o.scanner.columns = 925;
  const sim::Station st = sim::simulate_station(o);
  const sim::Shot& shot = st.shots[3];
  const double f = st.nominal.camera.focal_px;
  RegistrationOptions ro;
  ro.mount = st.nominal.mount;
  const RegistrationReport rep =
      register_photo_at_pan(st.scan, shot.image, shot.pan_deg, st.nominal.mount, f, ro);
  EXPECT_TRUE(rep.success) << rep.reason;
  ASSERT_TRUE(rep.camera);
  EXPECT_EQ(rep.grid_upsampling, 2);
  const double err = median_error(st.scan, shot.truth, *rep.camera);
  EXPECT_LT(err, 2.0);
  // What is on the grid comes back on the scan's own cells.
  EXPECT_GT(rep.placement.transform.sx, 7);
  for (const Match& m : rep.matches) {
    EXPECT_GE(m.reflectance.x, -0.5);
    EXPECT_LT(m.reflectance.x, st.scan.cols);
    EXPECT_GE(m.reflectance.y, -0.5);
    EXPECT_LT(m.reflectance.y, st.scan.rows);
  }
  // On the scan's own cells it is further off.
  ro.target_cell_px = 0;
  const RegistrationReport coarse =
      register_photo_at_pan(st.scan, shot.image, shot.pan_deg, st.nominal.mount, f, ro);
  EXPECT_EQ(coarse.grid_upsampling, 1);
  ASSERT_TRUE(coarse.camera);
  EXPECT_GT(median_error(st.scan, shot.truth, *coarse.camera), err + 1.0);
}

}  // namespace
}  // namespace scanrig
