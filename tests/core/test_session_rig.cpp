// The session's rig: one mount and one lens fitted to a session's
// registered photos, and photos placed by it from their pan angles.
#include <gtest/gtest.h>

#include <random>

#include "core/session_rig.hpp"
#include "simulators/station.hpp"

namespace scanrig {
namespace {

constexpr double kDeg = M_PI / 180;

TsaiCamera true_lens() {
  TsaiCamera c;
  c.width = 1536;
  c.height = 1024;
  c.f = 1432;
  c.kappa1 = -4e-8;
  c.cx = 780;
  c.cy = 497;
  c.sx = 1.001;
  return c;
}

CameraMount true_mount() {
  CameraMount m;
  m.offset_m = {0.05, 0.01, 0.27};
  m.yaw_deg = 1.3;
  m.pitch_deg = -0.8;
  m.roll_deg = 0.6;
  return m;
}

TsaiCamera at_pan(const TsaiCamera& lens, const CameraMount& mount, double pan_deg) {
  TsaiCamera c = lens;
  const Eigen::Isometry3d pose = camera_from_laser(pan_deg, mount);
  c.R = pose.linear();
  c.T = pose.translation();
  return c;
}

// Points the camera sees, 4 to 15 m away, over its whole photo.
std::vector<Eigen::Vector3d> seen_points(const TsaiCamera& c, std::mt19937& g) {
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Eigen::Vector3d> pts;
  for (int k = 0; k < 150; ++k) {
    const Eigen::Vector2d px(u(g) * (c.width - 1), u(g) * (c.height - 1));
    const Eigen::Vector2d s = c.undistorted_sensor(px);
    const Eigen::Vector3d ray(s.x() / c.f, s.y() / c.f, 1);
    const Eigen::Vector3d xc = ray * (4 + 11 * u(g));
    pts.push_back(c.R.transpose() * (xc - c.T));
  }
  return pts;
}

double median_distance(const TsaiCamera& a, const TsaiCamera& b,
                       const std::vector<Eigen::Vector3d>& pts) {
  std::vector<double> d;
  for (const auto& X : pts) {
    const auto pa = a.project(X), pb = b.project(X);
    d.push_back(pa && pb ? (*pa - *pb).norm() : 1e6);
  }
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  return d[d.size() / 2];
}

// What one photo's registration gives: the right camera up to a principal
// point off by up to 10 px with the rotation that makes up for it (the
// trade a single photo cannot settle) and a few hundredths of a degree.
TsaiCamera registered(const TsaiCamera& truth, std::mt19937& g) {
  std::uniform_real_distribution<double> u(-1, 1);
  TsaiCamera c = truth;
  const double dx = 10 * u(g), dy = 10 * u(g);
  c.cx += dx;
  c.cy += dy;
  const Eigen::Matrix3d make_up =
      (Eigen::AngleAxisd(-std::atan(dx / c.f), Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(std::atan(dy / c.f), Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  const Eigen::Matrix3d noise =
      Eigen::AngleAxisd(0.03 * kDeg, Eigen::Vector3d(u(g), u(g), u(g)).normalized())
          .toRotationMatrix();
  const Eigen::Vector3d centre = -truth.R.transpose() * truth.T;
  c.R = noise * make_up * truth.R;
  c.T = -c.R * centre;
  return c;
}

// `n` photos of the true rig from `first_pan` every `step` degrees, each
// registered alone (registered()), each with the points it sees.
std::vector<HeadShot> session_of(int n, double first_pan, double step, std::mt19937& g) {
  std::vector<HeadShot> shots;
  for (int k = 0; k < n; ++k) {
    const double pan = first_pan + step * k;
    const TsaiCamera truth = at_pan(true_lens(), true_mount(), pan);
    shots.push_back({pan, registered(truth, g), seen_points(truth, g)});
  }
  return shots;
}

// A wrong registration: the camera turned by `deg` about `axis`.
void turn(HeadShot& s, double deg, const Eigen::Vector3d& axis) {
  s.camera.R = Eigen::AngleAxisd(deg * kDeg, axis).toRotationMatrix() * s.camera.R;
}

TEST(SessionRig, FitsOneMountAndLensToPhotosThatEachTradeRotationForPrincipalPoint) {
  std::mt19937 g(5);
  const TsaiCamera lens = true_lens();
  const CameraMount mount = true_mount();
  std::vector<HeadShot> shots = session_of(10, 15, 30, g);
  // Two wrong registrations: turned by a degree and a half.
  for (int k : {3, 7}) turn(shots[k], 1.5, Eigen::Vector3d::UnitY());
  const auto rig = fit_session_rig(shots);
  ASSERT_TRUE(rig);
  EXPECT_EQ(rig->members, (std::vector<int>{0, 1, 2, 4, 5, 6, 8, 9}));
  EXPECT_GT(rig->residual_px[3], 20);
  EXPECT_LT(rig->residual_px[0], 3);
  // At pan angles no photo had, the rig's camera is closer to the truth
  // than the photos' own cameras were to theirs, on average.
  double own = 0;
  for (int k : rig->members) {
    const TsaiCamera truth = at_pan(lens, mount, shots[k].pan_deg);
    own += median_distance(shots[k].camera, truth, shots[k].points) / rig->members.size();
  }
  EXPECT_GT(own, 0.8);
  for (double pan : {0.0, 100.0, 200.0}) {
    const TsaiCamera truth = at_pan(lens, mount, pan);
    const auto pts = seen_points(truth, g);
    EXPECT_LT(median_distance(predict_camera(*rig, pan), truth, pts), 0.8 * own) << "pan " << pan;
  }
  // The lens as well: its focal length within a percent.
  EXPECT_NEAR(rig->lens.f, lens.f, 0.01 * lens.f);
}

// Photos of scenes at different depths, each registered alone with its
// centre a few centimetres aside and the turn that makes up for it at its
// own scene's depth: right in its own photo, each camera carried to another
// pan angle, where the scene is nearer or further, is many pixels off. One
// rig fitted to any two explains both, and the four make one rig.
TEST(SessionRig, PhotosThatTradeTheirCentreForTheirTurnAgreeWhenOneRigExplainsThem) {
  std::mt19937 g(8);
  std::uniform_real_distribution<double> u(-1, 1);
  const TsaiCamera lens = true_lens();
  const CameraMount mount = true_mount();
  const double depths[] = {2.5, 4, 6, 9};
  std::vector<HeadShot> shots;
  for (int k = 0; k < 4; ++k) {
    const double pan = 20 + 45 * k;
    const TsaiCamera truth = at_pan(lens, mount, pan);
    HeadShot s{pan, truth, {}};
    for (int p = 0; p < 150; ++p) {
      const Eigen::Vector2d px((0.5 + 0.45 * u(g)) * lens.width, (0.5 + 0.45 * u(g)) * lens.height);
      const Eigen::Vector2d q = truth.undistorted_sensor(px);
      const Eigen::Vector3d xc =
          Eigen::Vector3d(q.x() / truth.f, q.y() / truth.f, 1) * depths[k] * (1 + 0.04 * u(g));
      s.points.push_back(truth.R.transpose() * (xc - truth.T));
    }
    // The centre 5 cm aside (in the camera's x/y), turned back at its depth.
    const double a = M_PI * (k + 0.5) / 2;
    const Eigen::Vector3d aside(0.05 * std::cos(a), 0.05 * std::sin(a), 0);
    const Eigen::Matrix3d back =
        (Eigen::AngleAxisd(std::atan(aside.x() / depths[k]), Eigen::Vector3d::UnitY()) *
         Eigen::AngleAxisd(-std::atan(aside.y() / depths[k]), Eigen::Vector3d::UnitX()))
            .toRotationMatrix();
    const Eigen::Vector3d centre = -truth.R.transpose() * truth.T + truth.R.transpose() * aside;
    s.camera.R = back * truth.R;
    s.camera.T = -s.camera.R * centre;
    EXPECT_LT(median_distance(s.camera, truth, s.points), 1.5) << "shot " << k;
    shots.push_back(std::move(s));
  }
  // Carried to each other, no two are within 4 px of each other.
  const auto rig = fit_session_rig(shots);
  ASSERT_TRUE(rig);
  EXPECT_EQ(rig->members, (std::vector<int>{0, 1, 2, 3}));
  for (double pan : {40.0, 110.0}) {
    const TsaiCamera truth = at_pan(lens, mount, pan);
    EXPECT_LT(median_distance(predict_camera(*rig, pan), truth, seen_points(truth, g)), 1.5)
        << "pan " << pan;
  }
  // Told to compare the carried cameras only, it finds no rig.
  SessionRigOptions carried_only;
  carried_only.pair_fit_px = 0;
  EXPECT_FALSE(fit_session_rig(shots, carried_only));
}

// Two photos that passed their gates and agree found a rig when no other
// two agree (a session of four, two of which failed); less does not.
TEST(SessionRig, TwoTrustedPhotosThatAloneAgreeFoundARigAndNothingLessDoes) {
  std::mt19937 g(6);
  std::vector<HeadShot> shots = session_of(4, 20, 40, g);
  // Two photos wrong in two different ways.
  turn(shots[1], 2, Eigen::Vector3d::UnitX());
  turn(shots[3], -3, Eigen::Vector3d::UnitX());
  const auto rig = fit_session_rig(shots);
  ASSERT_TRUE(rig);
  EXPECT_EQ(rig->members, (std::vector<int>{0, 2}));
  for (int k : {1, 3}) {  // the wrong ones, placed by the two right ones
    const TsaiCamera truth = at_pan(true_lens(), true_mount(), shots[k].pan_deg);
    EXPECT_LT(median_distance(predict_camera(*rig, shots[k].pan_deg), truth, shots[k].points), 2)
        << "shot " << k;
  }
  SessionRigOptions no_pairs;
  no_pairs.lone_trusted_pair = false;
  EXPECT_FALSE(fit_session_rig(shots, no_pairs));
  // One of the two failed its gate: it may join a fit, not found one (the
  // other then founds a rig of its own: TheOnlyPhotoThatPassedFoundsARigOfItsOwn).
  shots[2].trusted = false;
  no_pairs.lone_trusted_pair = true;
  no_pairs.lone_trusted_shot = false;
  EXPECT_FALSE(fit_session_rig(shots, no_pairs));
  shots[2].trusted = true;
  // The two wrong ones wrong the same way agree with each other: two pairs,
  // and nothing says which is right.
  turn(shots[3], 5, Eigen::Vector3d::UnitX());
  EXPECT_FALSE(fit_session_rig(shots));
  // One shot alone: a rig of its own when it passed, none when it failed.
  shots.resize(1);
  const auto alone = fit_session_rig(shots);
  ASSERT_TRUE(alone);
  EXPECT_TRUE(alone->lone_shot);
  shots[0].trusted = false;
  EXPECT_FALSE(fit_session_rig(shots));
  EXPECT_FALSE(fit_session_rig(std::vector<HeadShot>{}));
}

// One photo passed its gate and two that failed theirs agree with it (the
// daemon's functional test under load: four right cameras, 1.0-1.5 px from
// the truth, three refused by coverage or mean edge distance): the three
// found a rig and it places the fourth. Shots that failed found nothing
// among themselves, however many agree.
TEST(SessionRig, OneTrustedPhotoAndTwoThatAgreeWithItFoundARig) {
  std::mt19937 g(11);
  std::vector<HeadShot> shots = session_of(4, 20, 42, g);
  for (int k : {1, 2, 3}) shots[k].trusted = false;
  turn(shots[3], 3, Eigen::Vector3d::UnitX());  // wrong: agrees with nothing
  const auto rig = fit_session_rig(shots);
  ASSERT_TRUE(rig);
  EXPECT_FALSE(rig->lone_shot);
  EXPECT_EQ(rig->members, (std::vector<int>{0, 1, 2}));
  const TsaiCamera truth = at_pan(true_lens(), true_mount(), shots[3].pan_deg);
  EXPECT_LT(median_distance(predict_camera(*rig, shots[3].pan_deg), truth, shots[3].points), 2);
  SessionRigOptions two_trusted;
  two_trusted.min_trusted = 2;
  two_trusted.lone_trusted_shot = false;
  EXPECT_FALSE(fit_session_rig(shots, two_trusted));
  // Without the trusted one, the two that failed and agree found nothing;
  // nor do three.
  shots[0].trusted = false;
  EXPECT_FALSE(fit_session_rig(shots));
  turn(shots[3], -3, Eigen::Vector3d::UnitX());
  EXPECT_FALSE(fit_session_rig(shots));
}

// The only photo that passed its gate founds a rig of its own when nothing
// else does (the others wrong and disagreeing); it says so, for the daemon
// places only the photos that fail alone by such a rig. Two photos that
// passed and disagree leave no rig: nothing says which is right.
TEST(SessionRig, TheOnlyPhotoThatPassedFoundsARigOfItsOwn) {
  std::mt19937 g(12);
  std::vector<HeadShot> shots = session_of(4, 20, 42, g);
  for (int k : {1, 2, 3}) shots[k].trusted = false;
  turn(shots[1], 2, Eigen::Vector3d::UnitX());
  turn(shots[2], -3, Eigen::Vector3d::UnitY());
  turn(shots[3], 4, Eigen::Vector3d::UnitX());
  const auto rig = fit_session_rig(shots);
  ASSERT_TRUE(rig);
  EXPECT_TRUE(rig->lone_shot);
  EXPECT_EQ(rig->members, (std::vector<int>{0}));
  EXPECT_LT(
      median_distance(predict_camera(*rig, shots[0].pan_deg), shots[0].camera, shots[0].points),
      0.1);
  SessionRigOptions no_lone_shot;
  no_lone_shot.lone_trusted_shot = false;
  EXPECT_FALSE(fit_session_rig(shots, no_lone_shot));
  // A second that passed, disagreeing with the first: no rig.
  shots[3].trusted = true;
  EXPECT_FALSE(fit_session_rig(shots));
  // Agreeing with it: the lone pair, a rig of the usual kind.
  turn(shots[3], -4, Eigen::Vector3d::UnitX());
  const auto pair = fit_session_rig(shots);
  ASSERT_TRUE(pair);
  EXPECT_FALSE(pair->lone_shot);
  EXPECT_EQ(pair->members, (std::vector<int>{0, 3}));
}

// A wrong shot that agrees with each right one in pairs (a rig fitted to
// the two explains both) but not with all of them at once: fitted jointly,
// it pulls the fit off every member; dropped, the right ones make the rig.
// (The replayed daemon session of the Rig test: four shots agreeing in
// pairs within 1.6-3.2 px, the joint fit 3.1-10.3 px from them.)
TEST(SessionRig, AShotThatPullsTheJointFitOffTheOthersIsDropped) {
  std::mt19937 g(6);
  std::vector<HeadShot> shots = session_of(4, 20, 42, g);
  shots[1].trusted = false;
  shots[2].trusted = false;
  turn(shots[2], 0.6, Eigen::Vector3d::UnitZ());
  SessionRigOptions tight;
  tight.member_px = 1.6;  // the right ones' joint fit with the wrong one is 1.7-1.9 px off them
  const auto rig = fit_session_rig(shots, tight);
  ASSERT_TRUE(rig);
  EXPECT_EQ(rig->members, (std::vector<int>{0, 1, 3}));
  EXPECT_GT(rig->residual_px[2], 3);
}

// On a simulated farmhouse, where a photo of a road and a horizon cannot be
// placed alone: four registered photos place the others by their pan angles.
TEST(SessionRig, PlacesPhotosByThePanAngleAndRefusesOnesThatDisagree) {
  sim::StationOptions o;
  o.seed = 1008;  // farmhouse; photo 2 is horizon, grass and a road (bench/ fails it alone)
  o.photos = 12;
  o.scene = sim::SceneKind::kFarmhouse;
  o.only_photos = {2, 5};  // the images used; the "registered" photos need none
  const sim::Station st = sim::simulate_station(o);
  std::mt19937 g(7);
  std::vector<RegistrationReport> reps(12);
  std::vector<std::optional<double>> pans(12);
  std::vector<const RegistrationReport*> ptrs(12, nullptr);
  for (int k : {6, 9, 10, 11}) {  // "registered" alone: the truth give or take
    reps[k].success = true;
    reps[k].camera = registered(from_opencv(st.shots[k].truth).camera, g);
  }
  for (int k = 0; k < 12; ++k) {
    pans[k] = st.shots[k].pan_deg;
    ptrs[k] = &reps[k];
  }
  const auto rig = fit_session_rig(st.scan, pans, ptrs);
  ASSERT_TRUE(rig);
  EXPECT_EQ(rig->members, (std::vector<int>{6, 9, 10, 11}));

  // Photo 2, whose own registration failed, at its own pan angle.
  RegistrationReport rep;
  rep.reason = "too few inliers";
  apply_session_rig(st.scan, st.shots[2].image, st.shots[2].pan_deg, *rig, rep);
  EXPECT_TRUE(rep.success) << rep.reason;
  EXPECT_TRUE(rep.session.used);
  EXPECT_EQ(rep.session.shots, 4);
  ASSERT_TRUE(rep.camera && rep.exported);
  const auto truth = from_opencv(st.shots[2].truth).camera;
  EXPECT_LT(median_distance(*rep.camera, truth, points_in_view(st.scan, truth)), 2.0);
  EXPECT_NE(rep.reason.find("session's rig"), std::string::npos) << rep.reason;
  ASSERT_FALSE(rep.candidates.empty());
  EXPECT_EQ(rep.candidates.back().source, "session rig");

  // Photo 5's image recorded with photo 2's pan angle (a wrong angle, or a
  // photo of something else): the rig's camera does not fit it.
  RegistrationReport wrong;
  wrong.reason = "too few inliers";
  apply_session_rig(st.scan, st.shots[5].image, st.shots[2].pan_deg, *rig, wrong);
  EXPECT_FALSE(wrong.success);
  EXPECT_FALSE(wrong.session.used);
  EXPECT_NE(wrong.reason.find("does not agree"), std::string::npos) << wrong.reason;

  // A blank photo is not placed either.
  RegistrationReport blank;
  apply_session_rig(st.scan, cv::Mat(1024, 1536, CV_8UC3, cv::Scalar(90, 90, 90)),
                    st.shots[2].pan_deg, *rig, blank);
  EXPECT_FALSE(blank.success);
}

// A rig a few pixels off — what a fit to three or four photos' own cameras
// can be — refined on the photos' edges at once (station 1000, a laboratory).
TEST(SessionRig, RefinedOnThePhotosEdgesTheRigLandsCloserToTheTruth) {
  sim::StationOptions o;
  o.seed = 1000;
  o.photos = 12;
  o.only_photos = {1, 2, 5, 8};
  const sim::Station st = sim::simulate_station(o);
  const TsaiCamera truth1 = from_opencv(st.shots[1].truth).camera;
  SessionRig off = rig_of_camera(truth1, st.shots[1].pan_deg);
  // 3-4 px: the rig turned by 0.05 degrees, its principal point 3 px aside.
  off.camera_from_head.linear() =
      Eigen::AngleAxisd(0.05 * kDeg, Eigen::Vector3d(1, 1, 0).normalized()).toRotationMatrix() *
      off.camera_from_head.linear();
  off.lens.cx += 3;
  std::vector<RigPhoto> photos;
  for (int k : o.only_photos) photos.push_back({st.shots[k].pan_deg, &st.shots[k].image});
  const SessionRig refined = refine_rig_on_edges(st.scan, photos, off);
  EXPECT_EQ(refined.edge_photos, 4);
  for (int k : o.only_photos) {
    const TsaiCamera truth = from_opencv(st.shots[k].truth).camera;
    const auto pts = points_in_view(st.scan, truth);
    const double before = median_distance(predict_camera(off, st.shots[k].pan_deg), truth, pts);
    const double after = median_distance(predict_camera(refined, st.shots[k].pan_deg), truth, pts);
    EXPECT_GT(before, 2.0) << "photo " << k;
    EXPECT_LT(after, 1.0) << "photo " << k;
  }
  // One photo is not enough to refine a rig: it comes back as it was.
  const SessionRig alone =
      refine_rig_on_edges(st.scan, std::span<const RigPhoto>(photos.data(), 1), off);
  EXPECT_EQ(alone.edge_photos, 0);
  EXPECT_EQ(alone.lens.cx, off.lens.cx);
}

}  // namespace
}  // namespace scanrig
