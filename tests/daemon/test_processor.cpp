// The daemon's incremental processing on a simulated station: a photo waits
// until the lines reach its predicted field of view plus the margin, is then
// registered (into registration/NN/) and, if it passes its gate, blended
// into the preview; the final texture and model come when asked.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "core/camera_io.hpp"
#include "core/session_rig.hpp"
#include "daemon/processor.hpp"
#include "daemon/session.hpp"
#include "simulators/station.hpp"
#include "tools/register.hpp"

namespace scanrig {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

ScanLine line_of(const Scan& s, int c) {
  ScanLine l;
  l.line = uint32_t(c);
  l.frame_angle_deg = -s.azimuth_rad(s.rows / 2, c) * 180 / M_PI;
  for (int r = 0; r < s.rows; ++r) {
    l.range_m.push_back(s.valid(r, c) ? s.range_m(r, c) : 0.f);
    l.amplitude.push_back(s.reflectance(r, c));
    l.line_angle_deg.push_back(float(s.elevation_rad(r, c) * 180 / M_PI));
  }
  return l;
}

// A bound, not a measure: it returns when the work is done.
void wait_idle(const Processor& p, std::chrono::seconds bound = 60s) {
  const auto end = std::chrono::steady_clock::now() + bound;
  while (p.busy() && std::chrono::steady_clock::now() < end) std::this_thread::sleep_for(50ms);
  ASSERT_FALSE(p.busy());
}

TEST(Processor, APhotoIsRegisteredOnceTheLinesCoverItsViewAndTheMargin) {
  sim::StationOptions so;
  so.seed = 11;
  so.photos = 2;
  so.scanner.rows = 222;
  so.scanner.columns = 925;
  so.scanner.azimuth_span_deg = 166.5;
  so.only_photos = {0};
  const sim::Station st = sim::simulate_station(so);
  const fs::path dir = fs::temp_directory_path() / ("processor-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "photos");
  const std::string photo = (dir / "photos" / "00.png").string();
  ASSERT_TRUE(cv::imwrite(photo, st.shots[0].image));

  ProcessorOptions po;
  po.margin_deg = 8;
  Processor proc(st.nominal, dir.string(), po);
  proc.plan(st.nominal.plan.pan_deg);
  const double pan = st.shots[0].pan_deg;
  proc.photo_taken(0, pan, photo);
  proc.photo_missed(1, "camera: no frame");
  // The nominal camera's half field of view across the lines, the window
  // the registration works on beyond it (and its fallback's views further
  // on), and the margin.
  const double view =
      std::atan(st.nominal.camera.width / 2.0 / st.nominal.camera.focal_px) * 180 / M_PI;
  const RegistrationOptions ro;
  const double half = view * (1 + 2 * ro.window_margin) + ro.pan_fallback_window_deg;
  std::map<uint32_t, ScanLine> lines;  // also for the offline registration below
  for (int c = 0; c < st.scan.cols; ++c) lines[uint32_t(c)] = line_of(st.scan, c);
  int first_registering = -1;
  for (int c = 0; c < st.scan.cols; ++c) {
    const ScanLine& l = lines[uint32_t(c)];
    proc.add_line(l);
    const PhotoState s = proc.photos()[0].state;
    if (s != PhotoState::kTaken && first_registering < 0) first_registering = c;
    if (first_registering < 0) {
      EXPECT_LT(l.frame_angle_deg, pan + half + po.margin_deg) << "line " << c;
    }
  }
  ASSERT_GE(first_registering, 0) << "never registered";
  EXPECT_GE(lines[uint32_t(first_registering)].frame_angle_deg, pan + half + po.margin_deg);
  proc.scan_complete();
  wait_idle(proc);
  const PhotoProgress p0 = proc.photos()[0];
  ASSERT_TRUE(p0.state == PhotoState::kRegistered || p0.state == PhotoState::kFailed);
  EXPECT_TRUE(fs::exists(dir / "registration" / "00" / "report.json"));
  // The daemon registered the photo as offline on the same lines, to the
  // precision of camera.yml: its window was all there when it started,
  // and the lines beyond it do not count.
  RegisterInputs in;
  in.rig = st.nominal;
  in.pan_deg = pan;
  const Scan same_lines = scan_from_lines(lines, st.scan.rows, st.scan.cols);
  auto offline = register_with_rig(same_lines, Photo{st.shots[0].image, {}, pan}, in);
  ASSERT_TRUE(offline);
  EXPECT_EQ(offline->success, p0.state == PhotoState::kRegistered) << offline->reason;
  auto daemons = read_camera_yml((dir / "registration" / "00" / "camera.yml").string());
  ASSERT_TRUE(daemons) << daemons.error().message;
  ASSERT_TRUE(offline->camera && offline->exported);
  double worst = 0;
  for (const auto& X : points_in_view(same_lines, *offline->camera)) {
    const auto a = daemons->camera.project(X), b = offline->exported->camera.project(X);
    worst = std::max(worst, a && b ? (*a - *b).norm() : 1e9);
  }
  EXPECT_LT(worst, 0.01);
  if (p0.state == PhotoState::kRegistered) {
    ASSERT_TRUE(p0.camera.has_value());
    EXPECT_GE(p0.preview_latency_s, 0);
    const cv::Mat preview = cv::imread((dir / "preview" / "texture.png").string());
    EXPECT_EQ(preview.size(), cv::Size(st.scan.cols, st.scan.rows));
  } else {
    EXPECT_FALSE(p0.note.empty());
  }
  EXPECT_EQ(proc.photos()[1].state, PhotoState::kMissed);

  proc.write_final();
  wait_idle(proc);
  const auto out = proc.final_outputs();
  ASSERT_TRUE(out);
  ASSERT_TRUE(out->ok) << out->error;
  EXPECT_EQ(out->photos, 2);
  EXPECT_EQ(out->registered, p0.state == PhotoState::kRegistered ? 1 : 0);
  EXPECT_TRUE(fs::exists(out->glb));
  EXPECT_EQ(cv::imread(out->texture).size(), cv::Size(st.scan.cols, st.scan.rows));
  const auto status = proc.status();
  EXPECT_EQ(status["photos"][1]["state"], "missed");
  EXPECT_EQ(status["photos"][1]["note"], "camera: no frame");
  fs::remove_all(dir);
}

// With a session's rig, a photo is dispatched once the lines cover its
// view, the registration's window and the margin: the rig's check at its
// camera needs no more. One the rig refuses (here a blank photo) goes back
// to wait for the reach of a registration alone, its fallback's views too.
TEST(Processor, WithARigAPhotoWaitsOnlyForTheLinesItsCheckNeeds) {
  sim::StationOptions so;
  so.seed = 2;  // photo 1 passes alone (at HEAD also seeds 1, 3 and 6, not 4 and 5)
  so.photos = 6;
  so.scanner.rows = 222;
  so.scanner.columns = 925;
  so.scanner.azimuth_span_deg = 166.5;
  so.only_photos = {1, 2};  // photo 0's window begins before the frame
  const sim::Station st = sim::simulate_station(so);
  const fs::path dir =
      fs::temp_directory_path() / ("processor-reach-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "photos");
  ProcessorOptions po;
  Processor proc(st.nominal, dir.string(), po);
  proc.plan(st.nominal.plan.pan_deg);
  std::vector<double> pan(4);
  for (int k = 0; k < 6; ++k) {
    if (k < 1 || k > 3) {
      proc.photo_missed(k, "not in this test");
      continue;
    }
    const cv::Mat image = k < 3 ? st.shots[k].image
                                : cv::Mat(st.shots[1].image.size(), CV_8UC3, cv::Scalar::all(128));
    const std::string photo = (dir / "photos" / (std::to_string(k) + ".png")).string();
    ASSERT_TRUE(cv::imwrite(photo, image));
    pan[size_t(k)] = k < 3 ? st.shots[k].pan_deg : st.nominal.plan.pan_deg[3];
    proc.photo_taken(k, pan[size_t(k)], photo);
  }
  const double view =
      std::atan(st.nominal.camera.width / 2.0 / st.nominal.camera.focal_px) * 180 / M_PI;
  const RegistrationOptions ro;
  const double check = view * (1 + 2 * ro.window_margin) + po.margin_deg;
  const double alone = check + ro.pan_fallback_window_deg;
  int c = 0;
  // Feeds the lines below `deg`; photo `waiting` (if any) must wait meanwhile.
  const auto feed_to = [&](double deg, int waiting) {
    for (; c < st.scan.cols; ++c) {
      const ScanLine l = line_of(st.scan, c);
      if (l.frame_angle_deg >= deg) break;
      proc.add_line(l);
      if (waiting >= 0) {
        ASSERT_EQ(proc.photos()[size_t(waiting)].state, PhotoState::kTaken) << "line " << c;
      }
    }
  };
  // Photo 1, registered alone, founds the rig.
  feed_to(pan[1] + alone, 1);
  feed_to(pan[1] + alone + 1, -1);
  wait_idle(proc);
  ASSERT_EQ(proc.photos()[1].state, PhotoState::kRegistered) << proc.photos()[1].note;
  ASSERT_TRUE(proc.status()["session_rig"]["fitted"].get<bool>());
  // Photo 2 is placed by it before the lines reach what it would need alone.
  feed_to(pan[2] + check, 2);
  feed_to(pan[2] + check + 1, -1);
  ASSERT_LT(check + 1, alone);
  wait_idle(proc);
  EXPECT_EQ(proc.photos()[2].state, PhotoState::kRegistered) << proc.photos()[2].note;
  EXPECT_TRUE(proc.photos()[2].by_rig);
  // The blank photo: refused by the rig, it waits for the rest of its reach.
  feed_to(pan[3] + check, 3);
  feed_to(pan[3] + check + 1, -1);
  wait_idle(proc);
  EXPECT_EQ(proc.photos()[3].state, PhotoState::kTaken);
  feed_to(pan[3] + alone, 3);
  feed_to(1e9, -1);
  proc.scan_complete();
  wait_idle(proc);
  const PhotoProgress p3 = proc.photos()[3];
  EXPECT_EQ(p3.state, PhotoState::kFailed);
  EXPECT_FALSE(p3.note.empty());
  // The rig that refused it is not asked again.
  EXPECT_EQ(p3.rig_checks, 1);
  EXPECT_EQ(proc.photos()[2].rig_checks, 1);
  EXPECT_TRUE(fs::exists(dir / "registration" / "03" / "report.json"));
  fs::remove_all(dir);
}

// Station 1003 at the paper's resolution: photo 9 fails alone, far off
// (`scanrig process --no-session` on `scanrig-sim station --seed 1003`:
// its cameras are no better than themselves turned), and of 10 and 11 one
// at least passes. The first photo that passes founds a rig
// (SessionRigOptions::lone_trusted_shot); the one that failed before is
// then placed by it at once, the later one as it comes, also registered
// alone for the shot it gives the rig; at the end every photo is placed by
// the final rig, refined on all their edges.
TEST(Processor, OnceAPhotoPassesTheRestArePlacedByTheSessionsRig) {
  sim::StationOptions so;
  so.seed = 1003;
  so.photos = 12;
  constexpr int kFirst = 9, kLast = 11;  // the photos given, in order
  so.only_photos = {9, 10, 11};
  const sim::Station st = sim::simulate_station(so);
  const fs::path dir = fs::temp_directory_path() / ("processor-rig-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "photos");
  ProcessorOptions po;
  po.workers = 1;  // in order
  Processor proc(st.nominal, dir.string(), po);
  proc.plan(st.nominal.plan.pan_deg);
  for (int k = 0; k < 12; ++k) {
    if (k < kFirst || k > kLast) {
      proc.photo_missed(k, "not in this test");
      continue;
    }
    const std::string photo = (dir / "photos" / (std::to_string(k) + ".png")).string();
    ASSERT_TRUE(cv::imwrite(photo, st.shots[k].image));
    proc.photo_taken(k, st.shots[k].pan_deg, photo);
  }
  for (int c = 0; c < st.scan.cols; ++c) proc.add_line(line_of(st.scan, c));
  proc.scan_complete();
  wait_idle(proc, 600s);  // three registrations; under ASan each takes many seconds
  auto photos = proc.photos();
  int by_rig = 0;
  for (int k = kFirst; k <= kLast; ++k) {
    ASSERT_EQ(photos[k].state, PhotoState::kRegistered) << "photo " << k << ": " << photos[k].note;
    by_rig += photos[k].by_rig;
  }
  // Before the final pass: one photo alone (there was no rig before it);
  // photo 9, which failed alone before there was a rig, placed by the one
  // that photo founded, and in the preview; the other placed as it came.
  EXPECT_TRUE(photos[9].by_rig);
  EXPECT_GE(photos[9].preview_latency_s, 0) << "photo 9 is in the preview";
  EXPECT_EQ(by_rig, kLast - kFirst);
  // Every photo gave the rig its shot, those it placed too: the rig is
  // no longer the one photo founded alone.
  const auto rig = proc.status()["session_rig"];
  EXPECT_EQ(rig["shots"], kLast - kFirst + 1) << rig.dump();
  EXPECT_EQ(rig["founded_by_one_photo"], false) << rig.dump();
  EXPECT_GE(rig["fitted_to"].get<int>(), 3) << rig.dump();

  proc.write_final();
  wait_idle(proc, 600s);
  const auto out = proc.final_outputs();
  ASSERT_TRUE(out && out->ok);
  EXPECT_EQ(out->registered, kLast - kFirst + 1);
  photos = proc.photos();
  const auto status = proc.status();
  for (int k = kFirst; k <= kLast; ++k) {
    EXPECT_TRUE(photos[k].by_rig) << "photo " << k;
    EXPECT_EQ(status["photos"][k]["placed_by"], "session rig");
    ASSERT_TRUE(photos[k].camera);
    EXPECT_LT(sim::median_error_px(st.scan, st.shots[k].truth, *photos[k].camera), 2.0)
        << "photo " << k;
    // Its registration folder holds the camera it has now.
    const std::string nn = (k < 10 ? "0" : "") + std::to_string(k);
    const std::string report = dir / "registration" / nn / "report.json";
    ASSERT_TRUE(fs::exists(report));
    std::ifstream f(report);
    const auto j = nlohmann::json::parse(f);
    EXPECT_TRUE(j["session"]["used"].get<bool>()) << report;
  }
  fs::remove_all(dir);
}

// The rig an earlier session measured, as the daemon carries it to the
// next (ProcessorOptions::carried_rig): the first photo is placed by it at
// once, even one that fails alone (station 1003 photo 9, as above); a rig
// that no longer fits the camera (turned 4 degrees: the camera remounted)
// is refused by the photo's edges, and the photo is registered alone.
TEST(Processor, ARigCarriedFromAnEarlierSessionPlacesThePhotosFromTheFirst) {
  sim::StationOptions so;
  so.seed = 1003;
  so.photos = 12;
  so.only_photos = {9};
  const sim::Station st = sim::simulate_station(so);
  // "Measured" on photo 3: its true camera taken back to the head, and the
  // hundredths of a degree a fit is off by.
  const TsaiCamera truth3 = from_opencv(st.shots[3].truth).camera;
  SessionRig measured = rig_of_camera(truth3, st.shots[3].pan_deg);
  measured.camera_from_head.linear() =
      Eigen::AngleAxisd(0.03 * M_PI / 180, Eigen::Vector3d(1, 0, 1).normalized())
          .toRotationMatrix() *
      measured.camera_from_head.linear();
  SessionRig remounted = measured;
  remounted.camera_from_head.linear() =
      Eigen::AngleAxisd(4 * M_PI / 180, Eigen::Vector3d::UnitY()).toRotationMatrix() *
      remounted.camera_from_head.linear();

  for (const bool right : {true, false}) {
    SCOPED_TRACE(right ? "the rig as measured" : "the camera remounted since");
    const fs::path dir =
        fs::temp_directory_path() / ("processor-carried-" + std::to_string(::getpid()));
    fs::remove_all(dir);
    fs::create_directories(dir / "photos");
    ProcessorOptions po;
    po.carried_rig = right ? measured : remounted;
    Processor proc(st.nominal, dir.string(), po);
    proc.plan(st.nominal.plan.pan_deg);
    for (int k = 0; k < 12; ++k)
      if (k != 9) proc.photo_missed(k, "not in this test");
    const std::string photo = (dir / "photos" / "9.png").string();
    ASSERT_TRUE(cv::imwrite(photo, st.shots[9].image));
    proc.photo_taken(9, st.shots[9].pan_deg, photo);
    EXPECT_TRUE(proc.status()["session_rig"]["carried"].get<bool>());
    EXPECT_FALSE(proc.status()["session_rig"]["fitted"].get<bool>());
    for (int c = 0; c < st.scan.cols; ++c) proc.add_line(line_of(st.scan, c));
    proc.scan_complete();
    wait_idle(proc, 600s);
    const PhotoProgress p = proc.photos()[9];
    EXPECT_EQ(p.rig_checks, 1);
    if (right) {
      ASSERT_EQ(p.state, PhotoState::kRegistered) << p.note;
      EXPECT_TRUE(p.by_rig);
      EXPECT_GE(p.preview_latency_s, 0) << "in the preview";
      ASSERT_TRUE(p.camera);
      EXPECT_LT(sim::median_error_px(st.scan, st.shots[9].truth, *p.camera), 2.0);
    } else {
      EXPECT_EQ(p.state, PhotoState::kFailed);  // alone, as it does
      EXPECT_FALSE(p.by_rig);
    }
    // Its registration alone (for the rig's shot, or because the rig was
    // refused) fails: one untrusted shot fits no rig, and the carried one
    // stands.
    const auto rig = proc.status()["session_rig"];
    EXPECT_EQ(rig["shots"], 1) << rig.dump();
    EXPECT_TRUE(rig["carried"].get<bool>()) << rig.dump();
    proc.write_final();
    wait_idle(proc, 600s);
    ASSERT_TRUE(proc.final_outputs() && proc.final_outputs()->ok);
    // Only a rig that placed the photos goes on to the next session.
    EXPECT_EQ(proc.rig_to_carry().has_value(), right);
    fs::remove_all(dir);
  }
}

}  // namespace
}  // namespace scanrig
