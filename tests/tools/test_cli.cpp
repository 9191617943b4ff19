// The executables as a user runs them: exit codes and messages.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <string>

#include "core/camera.hpp"
#include "core/camera_io.hpp"
#include "core/ptx.hpp"
#include "core/session_rig.hpp"
#include "simulators/station.hpp"
#include "tools/learned_rig.hpp"

namespace {

struct Result {
  int code;
  std::string out;
};

Result run(const std::string& cmd) {
  std::array<char, 4096> buf;
  std::string out;
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return {-1, ""};
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) out.append(buf.data(), n);
  const int status = pclose(p);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

const std::string kDir = (std::filesystem::temp_directory_path() / "scanrig_cli_station").string();

// Station 1000 with photo 1 alone (of a 12-photo plan), which several tests
// read and none writes. It is made once per build of scanrig-sim, beside it
// in the build tree; ctest runs the tests side by side, so a lock makes the
// others wait for the first. Returns the folder, or "" with the reason.
std::string shared_station(std::string* why) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::path(SCANRIG_SIM_BIN).parent_path() / "test-data" / "station1000";
  const std::string stamp =
      std::to_string(fs::last_write_time(SCANRIG_SIM_BIN).time_since_epoch().count());
  fs::create_directories(dir.parent_path());
  const int fd = ::open((dir.string() + ".lock").c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0644);
  if (fd < 0 || ::flock(fd, LOCK_EX) != 0) {
    *why = dir.string() + ".lock: cannot lock";
    if (fd >= 0) ::close(fd);
    return "";
  }
  std::string made;
  std::getline(std::ifstream(dir / "made-by"), made);
  if (made != stamp) {  // none yet, or from an earlier scanrig-sim
    fs::remove_all(dir);
    const Result r = run(std::string(SCANRIG_SIM_BIN) +
                         " station --seed 1000 --photos 12 --only-photos 1 -o " + dir.string());
    if (r.code == 0)
      std::ofstream(dir / "made-by") << stamp << "\n";
    else
      *why = "scanrig-sim station: " + r.out;
  }
  std::getline(std::ifstream(dir / "made-by"), made);
  ::close(fd);  // releases the lock
  return made == stamp ? dir.string() : "";
}

TEST(Cli, SimStationThenInfoOnEveryFileKind) {
  std::filesystem::remove_all(kDir);
  Result r = run(std::string(SCANRIG_SIM_BIN) +
                 " station --seed 3 --photos 2 --rows 100 --cols 400 -o " + kDir);
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("100 x 400 scan"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " info " + kDir + "/scan.ptx --reflectance-png " + kDir +
          "/r.png");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("100 rows x 400 columns"), std::string::npos) << r.out;
  EXPECT_TRUE(std::filesystem::exists(kDir + "/r.png"));
  r = run(std::string(SCANRIG_BIN) + " info " + kDir + "/photos/00.png");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("1536 x 1024"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " info " + kDir + "/truth/00.json");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("ground-truth camera"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " info " + kDir + "/rig.toml");
  EXPECT_EQ(r.code, 0) << r.out;
}

TEST(Cli, BadInputExitsTwoWithOneClearLine) {
  std::filesystem::create_directories(kDir);
  const std::string bad = kDir + "/bad.ptx";
  std::ofstream(bad) << "3\n2\n0 0 0\n";
  Result r = run(std::string(SCANRIG_BIN) + " info " + bad);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find(bad + ":3:"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " info /nonexistent.ptx");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("no such file"), std::string::npos);
  const std::string toml = kDir + "/bad.toml";
  std::ofstream(toml) << "[camera]\nwidth = 3.5\n";
  r = run(std::string(SCANRIG_BIN) + " info " + toml);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find(toml + ":2: key 'camera.width'"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_SIM_BIN) + " station --photos 0 -o " + kDir);
  EXPECT_NE(r.code, 0);
}

}  // namespace

namespace {

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

const std::string kRegDir =
    (std::filesystem::temp_directory_path() / "scanrig_cli_register").string();

TEST(CliRegister, RegistersAStationPhotoAndReportsIt) {
  std::filesystem::remove_all(kRegDir);
  std::string why;
  const std::string st = shared_station(&why);
  ASSERT_FALSE(st.empty()) << why;
  std::ifstream meta(st + "/photos/01.json");
  std::string text((std::istreambuf_iterator<char>(meta)), std::istreambuf_iterator<char>());
  const auto at = text.find("\"pan_deg\":");
  ASSERT_NE(at, std::string::npos);
  const double pan = std::stod(text.substr(at + 10));
  const std::string base = std::string(SCANRIG_BIN) + " register " + st + "/scan.ptx " + st +
                           "/photos/01.png --config " + st + "/rig.toml";
  Result r = run(base + " --pan-deg " + std::to_string(pan) + " -o " + kRegDir + "/out");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_FALSE(std::filesystem::exists(st + "/photos/00.png"));  // not asked for
  for (const char* f : {"camera.yml", "report.json", "edges_initial.png", "edges_rescaled.png",
                        "edges_calibrated.png", "matches.png"})
    EXPECT_TRUE(std::filesystem::exists(kRegDir + "/out/" + f)) << f;
  // With the pan angle, both cameras weighed are on record.
  const std::string report = slurp(kRegDir + "/out/report.json");
  for (const char* key : {"\"candidates\"", "\"source\": \"planar\"", "\"source\": \"pose search\"",
                          "\"edge_fit_px\"", "\"pose_search\""})
    EXPECT_NE(report.find(key), std::string::npos) << key;
  EXPECT_NE(report.find("\"edge_threshold\": \"window\""), std::string::npos);
  // The pan angle recorded beside the photo serves when none is given; the
  // reflectance edges' threshold may come from the whole scan.
  r = run(base + " --edge-threshold scan -o " + kRegDir + "/out2");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("pan placement"), std::string::npos) << r.out;
  EXPECT_NE(slurp(kRegDir + "/out2/report.json").find("\"edge_threshold\": \"scan\""),
            std::string::npos);
  r = run(std::string(SCANRIG_BIN) + " info " + kRegDir + "/out/camera.yml");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("success 1"), std::string::npos) << r.out;
  // Bad input: exit 2 with one line naming the problem.
  r = run(base + " --rect 10,20,-5,4 -o " + kRegDir + "/bad");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--rect"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " register " + st + "/scan.ptx " + st +
          "/photos/01.png --pan-deg 30 -o " + kRegDir + "/bad");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--config"), std::string::npos) << r.out;
  r = run(base + " --intrinsics " + st + "/rig.toml -o " + kRegDir + "/bad");
  EXPECT_EQ(r.code, 2) << r.out;
  for (const char* rect : {"1,1,0.001,0.001", "5000,10,200,100"}) {  // tiny; off the grid
    r = run(base + " --rect " + rect + " -o " + kRegDir + "/bad");
    EXPECT_EQ(r.code, 2) << rect << "\n" << r.out;
    EXPECT_NE(r.out.find("reflectance grid"), std::string::npos) << r.out;
  }
  {
    // A scan of 2 x 4 cells: the panorama search had no pixel left at its
    // coarse level (cv::resize threw, and the program aborted).
    std::ofstream tiny(kRegDir + "/tiny.ptx");
    tiny << "4\n2\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
    for (int i = 1; i <= 8; ++i) tiny << i << " 1 0.5 0.5\n";
  }
  r = run(std::string(SCANRIG_BIN) + " register " + kRegDir + "/tiny.ptx " + st +
          "/photos/01.png -o " + kRegDir + "/bad");
  EXPECT_EQ(r.code, 3) << r.out;
  EXPECT_NE(r.out.find("no place in the panorama"), std::string::npos) << r.out;
  // Searched over the panorama (no rectangle, no angle): the whole scan's threshold.
  EXPECT_NE(slurp(kRegDir + "/bad/report.json").find("\"edge_threshold\": \"scan\""),
            std::string::npos);
  r = run(base + " --pan-deg nan -o " + kRegDir + "/bad");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--pan-deg: not a finite angle"), std::string::npos) << r.out;
  r = run(base + " --edge-threshold photo -o " + kRegDir + "/bad");
  EXPECT_EQ(r.code, 2) << r.out;
  EXPECT_NE(r.out.find("--edge-threshold"), std::string::npos) << r.out;
}

// The median distance, in photo pixels, between where two cameras put the
// scan points the first one sees (every 4th cell).
double median_disagreement(const std::string& ptx, const scanrig::OpenCvCamera& truth,
                           const scanrig::OpenCvCamera& est) {
  auto scan = scanrig::read_ptx_scan(ptx);
  if (!scan) return 1e9;
  std::vector<double> e;
  const double rmax = truth.max_ideal_radius();
  for (int r = 0; r < scan->rows; r += 4)
    for (int c = 0; c < scan->cols; c += 4) {
      if (!scan->valid(r, c)) continue;
      const cv::Vec3f v = scan->xyz_m(r, c);
      const auto pt = truth.project_in_view({v[0], v[1], v[2]}, rmax);
      if (!pt || pt->x() < 0 || pt->y() < 0 || pt->x() >= truth.width || pt->y() >= truth.height)
        continue;
      const auto pe = est.project({v[0], v[1], v[2]});
      e.push_back(pe ? (*pe - *pt).norm() : 1e6);
    }
  if (e.empty()) return 1e9;
  std::nth_element(e.begin(), e.begin() + e.size() / 2, e.end());
  return e[e.size() / 2];
}

// An intrinsics-only camera.yml of a lens.
void write_intrinsics(const std::string& path, const scanrig::OpenCvCamera& lens) {
  scanrig::CameraFile f;
  f.camera = lens;
  f.has_pose = false;
  ASSERT_TRUE(scanrig::write_camera_yml(path, f));
}

TEST(CliRegister, AKnownLensIsKeptAndOnlyThePoseIsFound) {
  // The simulated lens has k2 and tangential terms that Tsai's one radial
  // term cannot follow: the photo is undistorted with it first, and
  // camera.yml carries the lens as given.
  const std::string dir = kRegDir + "_lens";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  std::string why;
  const std::string st = shared_station(&why);
  ASSERT_FALSE(st.empty()) << why;
  auto truth = scanrig::read_truth_json(st + "/truth/01.json");
  ASSERT_TRUE(truth);
  ASSERT_GT(scanrig::from_opencv(*truth).max_residual_px, 0.5);  // else this tests nothing
  write_intrinsics(dir + "/lens.yml", *truth);
  const Result r = run(std::string(SCANRIG_BIN) + " register " + st + "/scan.ptx " + st +
                       "/photos/01.png --config " + st + "/rig.toml --intrinsics " + dir +
                       "/lens.yml -o " + dir + "/out");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("undistorted with the given lens"), std::string::npos) << r.out;
  auto cam = scanrig::read_camera_yml(dir + "/out/camera.yml");
  ASSERT_TRUE(cam);
  EXPECT_LT((cam->camera.K - truth->K).norm(), 1e-9);
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(cam->camera.dist[i], truth->dist[i], 1e-12) << i;
  EXPECT_LT(median_disagreement(st + "/scan.ptx", *truth, cam->camera), 2.0);
}

TEST(CliRegister, TheRealSpinningLidarFrameEndsWithAClearOutcome) {
  // A real 64-beam frame and its photo (../shared/data/real), registered as
  // a user with a calibrated camera and a rough idea of the mount would.
  // It must end with a camera near the published one or a refusal with its
  // reason: never a crash, and never a wrong camera passed as good.
  const std::string real = std::string(SCANRIG_SOURCE_DIR) + "/../shared/data/real/pjlab_manual";
  if (!std::filesystem::exists(real + "/gt.json")) GTEST_SKIP() << "no " << real;
  const std::string dir = kRegDir + "_real";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  auto truth = scanrig::read_truth_json(real + "/gt.json");
  ASSERT_TRUE(truth);
  write_intrinsics(dir + "/lens.yml", *truth);
  std::ofstream(dir + "/rig.toml")
      << "[scanner]\nrows = 64\ncolumns = 1800\nazimuth_span_deg = 360\n"
         "elevation_min_deg = -25\nelevation_max_deg = 15\n"
         "[camera]\nwidth = 1920\nheight = 1200\nfocal_px = 2100\n"
         "[mount]\noffset_m = [0.6, 0, -0.3]\n";
  for (const std::string mode : {"pan", "none"}) {
    const std::string args = mode == "pan" ? " --config " + dir + "/rig.toml --pan-deg 0" : "";
    const Result r =
        run(std::string(SCANRIG_BIN) + " register " + real + "/scan.ptx " + real + "/image.png" +
            args + " --intrinsics " + dir + "/lens.yml -o " + dir + "/" + mode);
    ASSERT_TRUE(r.code == 0 || r.code == 3) << mode << ": " << r.out;
    EXPECT_NE(r.out.find(mode == "pan" ? "pan placement" : "search placement"), std::string::npos)
        << r.out;
    auto cam = scanrig::read_camera_yml(dir + "/" + mode + "/camera.yml");
    ASSERT_TRUE(cam) << mode;
    EXPECT_EQ(cam->success, r.code == 0) << mode;
    if (r.code == 0)
      EXPECT_LT(median_disagreement(real + "/scan.ptx", *truth, cam->camera), 5.0) << mode;
    else
      EXPECT_NE(r.out.find("FAILED: "), std::string::npos) << r.out;
  }
}

}  // namespace

#include "core/camera_io.hpp"

namespace {

const std::string kTexDir =
    (std::filesystem::temp_directory_path() / "scanrig_cli_texture").string();

TEST(CliTexture, TexturesAndExportsAndRejectsBadInput) {
  std::filesystem::remove_all(kTexDir);
  const std::string st = kTexDir + "/st";
  Result r = run(std::string(SCANRIG_SIM_BIN) +
                 " station --seed 3 --photos 3 --rows 222 --cols 925 -o " + st);
  ASSERT_EQ(r.code, 0) << r.out;
  // The true cameras as camera.yml files, as a registration would write them.
  for (int i = 0; i < 3; ++i) {
    auto truth = scanrig::read_truth_json(st + "/truth/0" + std::to_string(i) + ".json");
    ASSERT_TRUE(truth);
    scanrig::CameraFile f;
    f.camera = *truth;
    ASSERT_TRUE(scanrig::write_camera_yml(kTexDir + "/c" + std::to_string(i) + ".yml", f));
    f.success = false;
    ASSERT_TRUE(scanrig::write_camera_yml(kTexDir + "/failed" + std::to_string(i) + ".yml", f));
    f.success = true;
    f.camera.width = 800;
    ASSERT_TRUE(scanrig::write_camera_yml(kTexDir + "/narrow" + std::to_string(i) + ".yml", f));
  }
  const std::string bin = std::string(SCANRIG_BIN) + " texture " + st + "/scan.ptx ";
  const std::string photos =
      " " + st + "/photos/00.png " + st + "/photos/01.png " + st + "/photos/02.png";
  const std::string cams = " --camera " + kTexDir + "/c0.yml --camera " + kTexDir +
                           "/c1.yml --camera " + kTexDir + "/c2.yml";
  r = run(bin + cams + photos + " --blend weighted -o " + kTexDir + "/out");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("textured 3 of 3"), std::string::npos) << r.out;
  for (const char* f : {"texture.png", "texture_borders.png", "coverage.png", "model.obj",
                        "model.mtl", "model.ply", "model.glb", "texture_report.json"})
    EXPECT_TRUE(std::filesystem::exists(kTexDir + "/out/" + f)) << f;
  r = run(std::string(SCANRIG_BIN) + " info " + kTexDir + "/out/texture.png");
  EXPECT_NE(r.out.find("925 x 222"), std::string::npos) << r.out;  // the laser grid, like the truth
  r = run(bin + cams + photos + " --zoom 2 -o " + kTexDir + "/zoom");
  ASSERT_EQ(r.code, 0) << r.out;
  r = run(std::string(SCANRIG_BIN) + " info " + kTexDir + "/zoom/texture_x2.png");
  EXPECT_NE(r.out.find("1850 x 444"), std::string::npos) << r.out;
  EXPECT_NE(slurp(kTexDir + "/zoom/model.mtl").find("texture_x2.png"), std::string::npos);

  // A failed registration is left out with a warning; nothing usable: exit 3.
  r = run(bin + " --camera " + kTexDir + "/c0.yml --camera " + kTexDir + "/failed1.yml " + st +
          "/photos/00.png " + st + "/photos/01.png -o " + kTexDir + "/part");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("01 left out"), std::string::npos) << r.out;
  EXPECT_NE(slurp(kTexDir + "/part/texture_report.json").find("failed registration"),
            std::string::npos);
  r = run(bin + " --camera " + kTexDir + "/failed0.yml " + st + "/photos/00.png -o " + kTexDir +
          "/none");
  EXPECT_EQ(r.code, 3) << r.out;
  // Bad input: exit 2, naming the problem.
  r = run(bin + " --camera " + kTexDir + "/c0.yml" + photos + " -o " + kTexDir + "/bad");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("3 photo(s) but 1 --camera"), std::string::npos) << r.out;
  r = run(bin + cams + photos + " --blend smooth -o " + kTexDir + "/bad");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--blend 'smooth'"), std::string::npos) << r.out;
  std::ofstream(kTexDir + "/broken.yml") << "%YAML:1.0\nimage_width: [\n";
  r = run(bin + " --camera " + kTexDir + "/broken.yml " + st + "/photos/00.png -o " + kTexDir +
          "/bad");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("broken.yml"), std::string::npos) << r.out;
  r = run(bin + " --camera " + kTexDir + "/narrow0.yml " + st + "/photos/00.png -o " + kTexDir +
          "/bad");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("00.png: 00: the photo is 1536 x 1024 but its camera is for 800 x 1024"),
            std::string::npos)
      << r.out;
  r = run(std::string(SCANRIG_BIN) + " texture " + kTexDir + "/broken.yml --camera " + kTexDir +
          "/c0.yml " + st + "/photos/00.png -o " + kTexDir + "/bad");
  EXPECT_EQ(r.code, 2) << r.out;
}

TEST(CliProcess, RegistersEveryPhotoThenTexturesTheStation) {
  const std::string dir = kTexDir + "_process";
  std::filesystem::remove_all(dir);
  std::string why;
  const std::string st = shared_station(&why);
  ASSERT_FALSE(st.empty()) << why;
  Result r = run(std::string(SCANRIG_BIN) + " process " + st + " -o " + dir + "/out");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("1 of 1 photo(s) registered"), std::string::npos) << r.out;
  for (const char* f :
       {"registration/01/camera.yml", "registration/01/report.json",
        "registration/01/edges_calibrated.png", "texture.png", "texture_borders.png",
        "coverage.png", "model.glb", "model.obj", "model.ply"})
    EXPECT_TRUE(std::filesystem::exists(dir + "/out/" + f)) << f;
  r = run(std::string(SCANRIG_BIN) + " process " + dir + "/nowhere -o " + dir + "/bad");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("not a station folder"), std::string::npos) << r.out;
  r = run(std::string(SCANRIG_BIN) + " process " + st + " -o " + dir + "/bad --threads -4");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("--threads"), std::string::npos) << r.out;
}

// A rig measured before (scanrigd's STORAGE/rig.json, a session's
// carried_rig.json): `scanrig process --rig` places the photos by it; a
// file that is not one, or one measured under another rig.toml, is bad
// input. (Station 1000's photo 1, which passes alone: one photo's camera
// does not replace a measured rig.)
TEST(CliProcess, PlacesThePhotosByARigMeasuredBefore) {
  namespace fs = std::filesystem;
  const std::string dir = kTexDir + "_process_rig";
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::string why;
  const std::string st = shared_station(&why);
  ASSERT_FALSE(st.empty()) << why;
  auto rig = scanrig::load_rig_config(st + "/rig.toml");
  ASSERT_TRUE(rig) << rig.error().message;
  auto truth = scanrig::read_truth_json(st + "/truth/01.json");
  ASSERT_TRUE(truth) << truth.error().message;
  const double pan = nlohmann::json::parse(slurp(st + "/photos/01.json"))["pan_deg"];
  // The true camera taken back to the head, a few hundredths of a degree off.
  scanrig::LearnedRig learned;
  learned.session = "20261224T120000Z";
  learned.photos = 12;
  learned.rig = scanrig::rig_of_camera(scanrig::from_opencv(*truth).camera, pan);
  learned.rig.camera_from_head.linear() =
      Eigen::AngleAxisd(0.03 * M_PI / 180, Eigen::Vector3d(0, 1, 1).normalized())
          .toRotationMatrix() *
      learned.rig.camera_from_head.linear();
  ASSERT_TRUE(scanrig::save_learned_rig(dir + "/rig.json", learned, *rig));

  const std::string process = std::string(SCANRIG_BIN) + " process " + st;
  Result r = run(process + " -o " + dir + "/out --rig " + dir + "/rig.json");
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("session rig: carried from " + dir +
                       "/rig.json (measured in session 20261224T120000Z; 1 photo(s) registered "
                       "alone)"),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("1 photo(s) placed by it"), std::string::npos) << r.out;
  auto placed = scanrig::read_camera_yml(dir + "/out/registration/01/camera.yml");
  ASSERT_TRUE(placed) << placed.error().message;
  auto scan = scanrig::read_ptx_scan(st + "/scan.ptx");
  ASSERT_TRUE(scan);
  EXPECT_LT(scanrig::sim::median_error_px(*scan, *truth, placed->camera), 1.0);

  // Bad input, before any photo is registered: exit 2, naming it.
  std::ofstream(dir + "/broken.json") << "{\"format\": \"scanrig learned rig\", \"version\": 1}";
  r = run(process + " -o " + dir + "/bad --rig " + dir + "/broken.json");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find(dir + "/broken.json: no \"measured_under\""), std::string::npos) << r.out;
  std::ofstream(dir + "/broken.json")
      << slurp(dir + "/rig.json")
             .replace(slurp(dir + "/rig.json").find("camera_from_head"), 16, "camera_to_head");
  r = run(process + " -o " + dir + "/bad --rig " + dir + "/broken.json");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find(dir + "/broken.json: camera_from_head needs"), std::string::npos) << r.out;
  scanrig::RigConfig other = *rig;
  other.camera.focal_px += 100;
  ASSERT_TRUE(scanrig::save_learned_rig(dir + "/other.json", learned, other));
  r = run(process + " -o " + dir + "/bad --rig " + dir + "/other.json");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("measured under another configuration: camera.focal_px"), std::string::npos)
      << r.out;
  r = run(process + " -o " + dir + "/bad --rig " + dir + "/nowhere.json");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.out.find("nowhere.json"), std::string::npos) << r.out;
  fs::remove_all(dir);
}

}  // namespace
