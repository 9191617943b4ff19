// The daemon's incremental processing on a simulated station: a photo waits
// until the lines reach its predicted field of view plus the margin, is then
// registered (into registration/NN/) and, if it passes its gate, blended
// into the preview; the final texture and model come when asked.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <thread>

#include "daemon/processor.hpp"
#include "simulators/station.hpp"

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

void wait_idle(const Processor& p) {
  for (int k = 0; k < 1200 && p.busy(); ++k) std::this_thread::sleep_for(50ms);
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
  // The nominal camera's half field of view across the lines, and the margin.
  const double half =
      std::atan(st.nominal.camera.width / 2.0 / st.nominal.camera.focal_px) * 180 / M_PI;
  int first_registering = -1;
  for (int c = 0; c < st.scan.cols; ++c) {
    const ScanLine l = line_of(st.scan, c);
    proc.add_line(l);
    const PhotoState s = proc.photos()[0].state;
    if (s != PhotoState::kTaken && first_registering < 0) first_registering = c;
    if (first_registering < 0) {
      EXPECT_LT(l.frame_angle_deg, pan + half + po.margin_deg) << "line " << c;
    }
  }
  ASSERT_GE(first_registering, 0) << "never registered";
  EXPECT_GE(line_of(st.scan, first_registering).frame_angle_deg, pan + half + po.margin_deg);
  proc.scan_complete();
  wait_idle(proc);
  const PhotoProgress p0 = proc.photos()[0];
  ASSERT_TRUE(p0.state == PhotoState::kRegistered || p0.state == PhotoState::kFailed);
  EXPECT_TRUE(fs::exists(dir / "registration" / "00" / "report.json"));
  if (p0.state == PhotoState::kRegistered) {
    EXPECT_TRUE(p0.camera.has_value());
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

}  // namespace
}  // namespace scanrig
