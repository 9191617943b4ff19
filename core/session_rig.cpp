#include "core/session_rig.hpp"

#include <algorithm>
#include <cmath>

#include "core/least_squares.hpp"

namespace scanrig {
namespace {

double median_of(std::vector<double> v) {
  if (v.empty()) return 1e9;
  const auto mid = v.begin() + v.size() / 2;
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

Eigen::Isometry3d pose_of(const TsaiCamera& c) {
  Eigen::Isometry3d p = Eigen::Isometry3d::Identity();
  p.linear() = c.R;
  p.translation() = c.T;
  return p;
}

TsaiCamera with_pose(TsaiCamera c, const Eigen::Isometry3d& p) {
  c.R = p.linear();
  c.T = p.translation();
  return c;
}

// Median pixel distance between two cameras' projections of the points.
double discrepancy(const TsaiCamera& a, const TsaiCamera& b,
                   const std::vector<Eigen::Vector3d>& points) {
  std::vector<double> d;
  d.reserve(points.size());
  for (const auto& X : points) {
    const auto pa = a.project(X), pb = b.project(X);
    d.push_back(pa && pb ? (*pa - *pb).norm() : 1e6);
  }
  return median_of(std::move(d));
}

// Shot j's camera carried to shot i's pan angle (j's lens, j's mount).
TsaiCamera carried(const HeadShot& j, double pan_deg) {
  return predict_camera(rig_of_camera(j.camera, j.pan_deg), pan_deg);
}

// The rig moved by x: a rotation vector before its rotation, a change of
// its centre on the head, the log of the focal length's change, kappa1's
// change (as the relative change of the radius at the half diagonal), the
// principal point's (in 100 px) and the log of sx's change.
SessionRig perturbed(const SessionRig& rig, const Eigen::VectorXd& x) {
  const TsaiCamera& start = rig.lens;
  const Eigen::Matrix3d R0 = rig.camera_from_head.linear();
  const Eigen::Vector3d centre0 = -R0.transpose() * rig.camera_from_head.translation();
  const double r2 =
      0.25 * (double(start.width) * start.width + double(start.height) * start.height);
  SessionRig out = rig;
  const Eigen::Matrix3d R = so3_exp(x.head<3>()) * R0;
  const Eigen::Vector3d centre = centre0 + x.segment<3>(3);
  out.camera_from_head.linear() = R;
  out.camera_from_head.translation() = -R * centre;
  out.lens = start;
  out.lens.f = start.f * std::exp(x(6));
  out.lens.kappa1 = start.kappa1 + x(7) / r2;
  out.lens.cx = start.cx + 100 * x(8);
  out.lens.cy = start.cy + 100 * x(9);
  out.lens.sx = start.sx * std::exp(x(10));
  out.lens.R = Eigen::Matrix3d::Identity();
  out.lens.T = Eigen::Vector3d::Zero();
  return out;
}

}  // namespace

Eigen::Isometry3d head_from_laser(double pan_deg) { return camera_from_laser(pan_deg, {}); }

std::vector<Eigen::Vector3d> points_in_view(const Scan& scan, const TsaiCamera& camera,
                                            int max_points) {
  std::vector<Eigen::Vector3d> all;
  for (int r = 0; r < scan.rows; r += 2)
    for (int c = 0; c < scan.cols; c += 2) {
      if (!scan.valid(r, c)) continue;
      const cv::Vec3f v = scan.xyz_m(r, c);
      const Eigen::Vector3d X(v[0], v[1], v[2]);
      const auto p = camera.project(X);
      if (p && p->x() >= 0 && p->y() >= 0 && p->x() <= camera.width - 1 &&
          p->y() <= camera.height - 1)
        all.push_back(X);
    }
  if (static_cast<int>(all.size()) <= max_points) return all;
  std::vector<Eigen::Vector3d> out;
  out.reserve(max_points);
  for (int k = 0; k < max_points; ++k) out.push_back(all[size_t(k) * all.size() / max_points]);
  return out;
}

namespace {

// The rig started from shot `seed`'s camera and fitted to `members` at
// once: least squares over the pixel distances between the rig's
// projections of each member's points and the member's own camera's.
SessionRig fit_to(std::span<const HeadShot> shots, const std::vector<int>& members, int seed) {
  const SessionRig seed_rig =
      rig_of_camera(shots[size_t(seed)].camera, shots[size_t(seed)].pan_deg);
  std::vector<std::vector<Eigen::Vector2d>> target;
  int m = 0;
  for (int i : members) {
    const HeadShot& s = shots[size_t(i)];
    auto& t = target.emplace_back();
    for (const auto& X : s.points) {
      const auto p = s.camera.project(X);
      t.push_back(p ? *p : Eigen::Vector2d(-1e6, -1e6));
    }
    m += static_cast<int>(s.points.size());
  }
  auto res = [&](const Eigen::VectorXd& x) {
    const SessionRig r = perturbed(seed_rig, x);
    Eigen::VectorXd e(2 * m);
    int k = 0;
    for (size_t mi = 0; mi < members.size(); ++mi) {
      const HeadShot& s = shots[size_t(members[mi])];
      const TsaiCamera c = predict_camera(r, s.pan_deg);
      for (size_t p = 0; p < s.points.size(); ++p) {
        const auto q = c.project(s.points[p]);
        // Cut at 20 px: a point the lens folds back costs like one far off.
        const Eigen::Vector2d dq =
            q ? Eigen::Vector2d(*q - target[mi][p]) : Eigen::Vector2d(20, 20);
        e(k++) = std::clamp(dq.x(), -20.0, 20.0);
        e(k++) = std::clamp(dq.y(), -20.0, 20.0);
      }
    }
    return e;
  };
  Eigen::VectorXd x = Eigen::VectorXd::Zero(11);
  LmOptions lo;
  lo.max_iterations = 50;
  lo.relative_tolerance = 1e-8;
  levenberg_marquardt(res, x, lo);
  return perturbed(seed_rig, x);
}

// The shot's distance from the rig (median px over its points).
double residual_of(const SessionRig& rig, const HeadShot& s) {
  return discrepancy(predict_camera(rig, s.pan_deg), s.camera, s.points);
}

}  // namespace

std::optional<SessionRig> fit_session_rig(std::span<const HeadShot> shots,
                                          const SessionRigOptions& o) {
  const int n = static_cast<int>(shots.size());
  // d(i, j): shot j's camera at shot i's pan angle, against shot i's camera.
  Eigen::MatrixXd d = Eigen::MatrixXd::Zero(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j)
      if (i != j)
        d(i, j) =
            discrepancy(carried(shots[j], shots[i].pan_deg), shots[i].camera, shots[i].points);
  // Two shots agree when one rig projects both within agree_px of their
  // own cameras. Carrying one camera to the other's pan angle tells it
  // at once when it is close; when it is not, the two may still share a
  // rig: a photo's centre and rotation trade against each other, and a
  // camera right in its own photo carries that trade to the other's, at
  // other depths. A pair that far apart is fitted.
  Eigen::MatrixXd pair = Eigen::MatrixXd::Constant(n, n, 1e9);
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) {
      if (shots[i].points.empty() || shots[j].points.empty()) continue;
      double v = std::max(d(i, j), d(j, i));
      if (v > o.agree_px && v <= o.pair_fit_px) {
        const SessionRig r = fit_to(shots, {i, j}, shots[i].trusted || !shots[j].trusted ? i : j);
        v = std::max(residual_of(r, shots[i]), residual_of(r, shots[j]));
      }
      pair(i, j) = pair(j, i) = v;
    }
  auto agree = [&](int i, int j) { return pair(i, j) <= o.agree_px; };
  // The largest agreeing set around one trusted shot; of equal sets, the
  // tighter.
  std::vector<int> best;
  double best_spread = 0;
  int seed = -1;
  for (int i = 0; i < n; ++i) {
    if (shots[i].points.empty() || !shots[i].trusted) continue;
    std::vector<int> m;
    double spread = 0;
    for (int j = 0; j < n; ++j)
      if (!shots[j].points.empty() && (i == j || agree(i, j))) {
        m.push_back(j);
        if (i != j) spread += pair(i, j);
      }
    if (m.size() > best.size() || (m.size() == best.size() && spread < best_spread)) {
      best = std::move(m);
      best_spread = spread;
      seed = i;
    }
  }
  const int min_shots = std::max(1, o.min_shots);
  // The one pair of shots that agree, when there is exactly one and both
  // passed their gates.
  std::vector<int> lone_pair;
  int pairs = 0;
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j)
      if (agree(i, j) && ++pairs == 1) lone_pair = {i, j};
  if (pairs != 1 || !o.lone_trusted_pair || !shots[lone_pair[0]].trusted ||
      !shots[lone_pair[1]].trusted)
    lone_pair.clear();
  int trusted_shots = 0;
  for (const HeadShot& s : shots) trusted_shots += s.trusted && !s.points.empty();
  const bool lone_shot = o.lone_trusted_shot && trusted_shots == 1;
  auto trusted_in = [&](const std::vector<int>& m) {
    int trusted = 0;
    for (int i : m) trusted += shots[i].trusted;
    return trusted;
  };
  auto founds = [&](const std::vector<int>& m) {  // by the rules before the lone shot
    return (static_cast<int>(m.size()) >= min_shots &&
            trusted_in(m) >= std::max(1, o.min_trusted)) ||
           (!lone_pair.empty() && m == lone_pair);
  };
  auto enough = [&](const std::vector<int>& m) {
    return founds(m) || (lone_shot && trusted_in(m) == 1);
  };
  if (!enough(best)) return std::nullopt;

  // One mount and one lens for the members, started from the seed shot's;
  // then every shot the fit explains is a member, and it is fitted again.
  std::vector<int> members = best;
  SessionRig rig;
  std::vector<int> fitted;
  for (int round = 0; round < 3;) {
    rig = fit_to(shots, members, seed);
    fitted = members;
    rig.residual_px.assign(n, 1e9);
    std::vector<int> next;
    for (int i = 0; i < n; ++i) {
      if (shots[i].points.empty()) continue;
      rig.residual_px[i] = residual_of(rig, shots[i]);
      if (rig.residual_px[i] <= o.member_px) next.push_back(i);
    }
    if (!enough(next)) {
      // One wrong shot that agrees with each of the others in pairs can
      // pull the joint fit off all of them: the member the fit explains
      // worst goes, and the rest are fitted again (each time one fewer).
      const auto worst = std::max_element(members.begin(), members.end(), [&](int a, int b) {
        return rig.residual_px[a] < rig.residual_px[b];
      });
      const int dropped = *worst;
      members.erase(worst);
      if (!enough(members)) return std::nullopt;
      if (dropped == seed)
        seed =
            *std::find_if(members.begin(), members.end(), [&](int i) { return shots[i].trusted; });
      continue;
    }
    if (next == members) break;
    members = std::move(next);
    ++round;
  }
  rig.members = fitted;
  rig.lone_shot = !founds(fitted);
  return rig;
}

std::optional<SessionRig> fit_session_rig(const Scan& scan,
                                          std::span<const std::optional<double>> pan_deg,
                                          std::span<const RegistrationReport* const> reports,
                                          const SessionRigOptions& options) {
  std::vector<HeadShot> shots;
  std::vector<int> photo_of;
  for (size_t i = 0; i < reports.size() && i < pan_deg.size(); ++i) {
    const RegistrationReport* r = reports[i];
    if (!r || !r->camera || !pan_deg[i]) continue;
    shots.push_back({*pan_deg[i], *r->camera, points_in_view(scan, *r->camera), r->success});
    photo_of.push_back(static_cast<int>(i));
  }
  auto rig = fit_session_rig(shots, options);
  if (!rig) return rig;
  std::vector<double> residual(reports.size(), 1e9);
  for (size_t k = 0; k < shots.size(); ++k) residual[size_t(photo_of[k])] = rig->residual_px[k];
  for (int& m : rig->members) m = photo_of[size_t(m)];
  rig->residual_px = std::move(residual);
  return rig;
}

void apply_session_rig(const Scan& scan, const cv::Mat& photo_bgr, double pan_deg,
                       const SessionRig& rig, RegistrationReport& rep,
                       const RegistrationOptions& gate) {
  const TsaiCamera cam = predict_camera(rig, pan_deg);
  const CameraCheck ck = check_camera(scan, photo_bgr, cam);
  rep.session.shots = static_cast<int>(rig.members.size());
  rep.session.edge_photos = rig.edge_photos;
  if (rep.camera)
    rep.session.own_residual_px = discrepancy(cam, *rep.camera, points_in_view(scan, *rep.camera));
  RegistrationReport::Candidate c;
  c.source = "session rig";
  c.camera = cam;
  c.edge_contrast = ck.edge_contrast;
  c.mean_edge_px = ck.mean_edge_px;
  c.edge_fit_px = ck.edge_fit_px;
  // A rig with no members here was measured elsewhere (one carried from
  // an earlier session, tools/learned_rig.hpp).
  const std::string refined =
      rig.edge_photos > 0 ? "refined on " + std::to_string(rig.edge_photos) + " photos' edges"
                          : std::string();
  const std::string fitted =
      rep.session.shots > 0
          ? "the session's rig (fitted to " + std::to_string(rep.session.shots) +
                " registered photos" + (refined.empty() ? "" : ", " + refined) + ")"
          : "the rig measured before this session" + (refined.empty() ? "" : " (" + refined + ")");
  std::string why;
  if (ck.median_edge_px < 0 || ck.edge_contrast < 0)
    why = "too few edges to check it";
  else if (ck.edge_contrast < gate.gate_min_edge_contrast)
    why = "edge contrast " + std::to_string(ck.edge_contrast) + " < " +
          std::to_string(gate.gate_min_edge_contrast);
  else if (ck.median_edge_px > gate.gate_median_edge_px)
    why = "median edge distance " + std::to_string(ck.median_edge_px) + " px above the gate of " +
          std::to_string(gate.gate_median_edge_px) + " px";
  c.success = why.empty();
  c.reason = c.success ? "agrees with the photo" : why;
  rep.candidates.push_back(c);
  if (!c.success) {
    rep.reason += "; " + fitted + " at pan " + std::to_string(pan_deg) +
                  " deg does not agree with the photo (" + why +
                  "): a photo of another place, a wrong pan angle, or a camera moved on its mount?";
    return;
  }
  const bool own_passed = rep.success;
  rep.session.used = true;
  rep.success = true;
  rep.camera = cam;
  rep.exported = to_opencv(cam);
  rep.median_edge_after_px = ck.median_edge_px;
  rep.mean_edge_after_px = ck.mean_edge_px;
  rep.edge_contrast = ck.edge_contrast;
  rep.edge_fit_px = ck.edge_fit_px;
  std::string own = own_passed ? "its own registration passed" : "its own registration failed";
  if (rep.session.own_residual_px >= 0)
    own += " and is " + std::to_string(rep.session.own_residual_px) + " px from it";
  rep.reason = "placed by " + fitted + ": median edge distance " +
               std::to_string(ck.median_edge_px) + " px, edge contrast " +
               std::to_string(ck.edge_contrast) + "; " + own;
}

SessionRig refine_rig_on_edges(const Scan& scan, std::span<const RigPhoto> photos,
                               const SessionRig& rig, double max_move_px) {
  std::vector<EdgeFitObjective> obj;
  std::vector<double> pans;
  double ppc = 0;
  for (const RigPhoto& p : photos) {
    if (!p.photo || p.photo->empty()) continue;
    EdgeFitObjective o(scan, *p.photo, predict_camera(rig, p.pan_deg));
    if (o.edges() < 100) continue;
    ppc += o.pixels_per_cell();
    pans.push_back(p.pan_deg);
    obj.push_back(std::move(o));
  }
  if (obj.size() < 2) return rig;
  ppc /= obj.size();
  int m = 0;
  for (const auto& o : obj) m += o.edges();
  Eigen::VectorXd x = Eigen::VectorXd::Zero(11);
  for (const double cap : {1.5 * ppc, 0.8 * ppc}) {
    // Each photo weighs the same: its distances over the root of its count.
    auto res = [&](const Eigen::VectorXd& xx) {
      const SessionRig r = perturbed(rig, xx);
      Eigen::VectorXd e(m);
      int k = 0;
      for (size_t i = 0; i < obj.size(); ++i) {
        obj[i].distances(predict_camera(r, pans[i]), cap, e.data() + k);
        e.segment(k, obj[i].edges()) /= std::sqrt(double(obj[i].edges()));
        k += obj[i].edges();
      }
      return e;
    };
    LmOptions lo;
    lo.max_iterations = 30;
    lo.relative_tolerance = 1e-6;
    levenberg_marquardt(res, x, lo);
  }
  SessionRig out = perturbed(rig, x);
  // How far the edges moved: a refinement that drags them far (photos of
  // something else, edges that fit elsewhere) is not trusted.
  std::vector<double> moved;
  for (size_t i = 0; i < obj.size(); ++i)
    moved.push_back(
        discrepancy(predict_camera(rig, pans[i]), predict_camera(out, pans[i]), obj[i].points()));
  if (median_of(moved) > max_move_px) return rig;
  out.edge_photos = static_cast<int>(obj.size());
  return out;
}

TsaiCamera predict_camera(const SessionRig& rig, double pan_deg) {
  return with_pose(rig.lens, rig.camera_from_head * head_from_laser(pan_deg));
}

SessionRig rig_of_camera(const TsaiCamera& camera, double pan_deg) {
  SessionRig rig;
  rig.camera_from_head = pose_of(camera) * head_from_laser(pan_deg).inverse();
  rig.lens = camera;
  return rig;
}

}  // namespace scanrig
