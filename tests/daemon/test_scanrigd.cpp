// scanrigd in its own process against the simulated rig (scanrig-sim rig),
// both as a user runs them: a whole scan, a pulled scanner cable, kill -9
// and resume, a camera that stops answering, bad configurations, bad
// control requests, and systemd's watchdog. The rig writes its ground truth
// (the true camera of every frame) beside, so the photos' angles and the
// registered cameras are checked against it.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <thread>

#include "core/camera_io.hpp"
#include "core/ptx.hpp"
#include "daemon/control.hpp"
#include "simulators/rig.hpp"
#include "simulators/station.hpp"

namespace scanrig {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

// A child process with its output in a log file; killed when dropped.
class Child {
 public:
  Child() = default;
  Child(const std::vector<std::string>& argv, const std::string& log,
        const std::vector<std::string>& env = {}) {
    pid_ = ::fork();
    if (pid_ == 0) {
      const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      ::dup2(fd, 1);
      ::dup2(fd, 2);
      for (const auto& e : env) ::putenv(const_cast<char*>(e.c_str()));
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      ::execv(args[0], args.data());
      ::_exit(127);
    }
  }
  Child(Child&& o) noexcept : pid_(std::exchange(o.pid_, -1)) {}
  Child& operator=(Child&& o) noexcept {
    std::swap(pid_, o.pid_);
    return *this;
  }
  ~Child() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
  }
  // The exit code, or -1 if it is still running after `timeout`.
  int wait(std::chrono::milliseconds timeout) {
    const auto end = Clock::now() + timeout;
    while (pid_ > 0) {
      int st = 0;
      if (::waitpid(pid_, &st, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      }
      if (Clock::now() > end) return -1;
      std::this_thread::sleep_for(20ms);
    }
    return -1;
  }
  void signal(int sig) const { ::kill(pid_, sig); }
  bool running() const { return pid_ > 0 && ::kill(pid_, 0) == 0; }

 private:
  pid_t pid_ = -1;
};

std::string slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

// A rig at reduced resolution (the paper's angular resolution, half the
// frame's lines and a quarter of the photo), its daemon, and helpers.
class Rig : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = (fs::temp_directory_path() /
            ("scanrigd-" +
             std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + "-" +
             std::to_string(::getpid())))
               .string();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    config_ = dir_ + "/scanrig.toml";
    write_config("");
  }
  void TearDown() override {
    daemon_ = Child();
    rig_ = Child();
    // SCANRIG_KEEP_TEST_DIRS keeps a passing test's files to look at.
    if (!HasFailure() && !std::getenv("SCANRIG_KEEP_TEST_DIRS")) fs::remove_all(dir_);
  }

  // The configuration, with `from` replaced by `to` (to make it wrong).
  void write_config(const std::string& extra, const std::string& from = "",
                    const std::string& to = "") {
    std::ostringstream f;
    // Paper-sized cells and photos over half the frame, or (for the tests
    // that need no registration) half the resolution and a quarter of the photo.
    if (paper_)
      f << "[scanner]\nrows = 444\ncolumns = 925\nazimuth_span_deg = 166.5\n"
        << "[camera]\nwidth = 1536\nheight = 1024\nfocal_px = 1400\n";
    else
      f << "[scanner]\nrows = 222\ncolumns = 462\nazimuth_span_deg = 166.5\n"
        << "[camera]\nwidth = 768\nheight = 512\nfocal_px = 700\n";
    f << "[mount]\noffset_m = [0.04, 0.0, 0.26]\n"
      << "[link]\ntransport = \"tcp\"\naddress = \"127.0.0.1:" << port_ << "\"\n"
      << "[camera_device]\ndevice = \"sim:" << dir_ << "/devices.sock\"\ntrigger = \"gpio\"\n"
      << "trigger_delay_us = 2000\n"  // the simulated camera's data sheet
      << "timeout_ms = 10000\n"       // the simulator renders each frame: slow under ASan
      << "[gpio]\nchip = \"sim:" << dir_ << "/devices.sock\"\ntrigger_line = \"CAM_TRIGGER\"\n"
      << "led_line = \"STATUS_LED\"\n"
      << "[storage]\npath = \"" << dir_ << "/sessions\"\n"
      << "[control]\nsocket = \"" << dir_ << "/control.sock\"\ngroup = \"\"\nthreads = 1\n"
      << extra;
    std::string text = f.str();
    if (!from.empty()) {
      const auto at = text.find(from);
      ASSERT_NE(at, std::string::npos) << from;
      text.replace(at, from.size(), to);
    }
    std::ofstream(config_) << text;
  }

  void start_rig(const std::vector<std::string>& faults = {}) {
    std::vector<std::string> argv = {SCANRIG_SIM_BIN, "rig", "--config",  config_,
                                     "--seed",        "3",   "--truth",   dir_ + "/truth",
                                     "--line-rate",   "60",  "--threads", "1"};
    argv.insert(argv.end(), faults.begin(), faults.end());
    rig_ = Child(argv, dir_ + "/rig.log");
    const auto end = Clock::now() + 60s;
    while (slurp(dir_ + "/rig.log").find("ready") == std::string::npos) {
      ASSERT_TRUE(rig_.running()) << slurp(dir_ + "/rig.log");
      ASSERT_LT(Clock::now(), end) << "the simulated rig did not come up";
      std::this_thread::sleep_for(50ms);
    }
  }

  void start_daemon(const std::vector<std::string>& args = {},
                    const std::vector<std::string>& env = {}) {
    std::vector<std::string> argv = {SCANRIGD_BIN, "--config", config_};
    argv.insert(argv.end(), args.begin(), args.end());
    daemon_ = Child(argv, dir_ + "/daemon.log", env);
    const auto end = Clock::now() + 30s;
    while (!ask({{"cmd", "status"}})) {
      ASSERT_TRUE(daemon_.running()) << slurp(dir_ + "/daemon.log");
      ASSERT_LT(Clock::now(), end) << "scanrigd did not answer";
      std::this_thread::sleep_for(50ms);
    }
  }

  std::optional<json> ask(const json& req) {
    auto r = control_request(dir_ + "/control.sock", req, 20s);
    if (!r) return std::nullopt;
    return *r;
  }

  json status() {
    auto s = ask({{"cmd", "status"}});
    EXPECT_TRUE(s) << "no status";
    return s.value_or(json{{"state", "?"}});
  }

  // Polls until `done(status)`, or fails after `timeout`.
  json wait_for(const std::function<bool(const json&)>& done, std::chrono::seconds timeout,
                const std::string& what) {
    const auto end = Clock::now() + timeout;
    for (;;) {
      const json s = status();
      if (done(s)) return s;
      if (Clock::now() > end) {
        ADD_FAILURE() << what << " did not happen; status: " << s.dump(1) << "\ndaemon log:\n"
                      << slurp(dir_ + "/daemon.log");
        return s;
      }
      std::this_thread::sleep_for(200ms);
    }
  }

  json run_scan(int photos, std::chrono::seconds timeout = 240s) {
    auto r = ask({{"cmd", "start"}, {"plan", {{"photos", photos}}}});
    EXPECT_TRUE(r && (*r)["ok"] == true) << (r ? r->dump() : "no reply");
    return wait_for([](const json& s) { return s["state"] == "idle" && s.contains("result"); },
                    timeout, "the scan's end");
  }

  // How far a registered photo's camera (status' entry) is from the
  // simulator's true one at its frame: the median over the scan's points
  // it sees. NaN, and a failure, when a file is missing.
  double truth_error_px(const json& photo, const std::string& session_dir, const Scan& scan) {
    char name[32];
    std::snprintf(name, sizeof name, "/photos/%02d.json", photo["index"].get<int>());
    const json meta = json::parse(slurp(session_dir + name), nullptr, false);
    if (!meta.is_object() || !meta.contains("sequence")) {
      ADD_FAILURE() << session_dir << name << ": no frame sequence";
      return NAN;
    }
    std::snprintf(name, sizeof name, "/truth/frame-%06u.json", meta["sequence"].get<uint32_t>());
    const auto truth = read_truth_json(dir_ + name);
    const auto cam = read_camera_yml(photo["registration"].get<std::string>() + "/camera.yml");
    if (!truth || !cam) {
      ADD_FAILURE() << (!truth ? truth.error().message : cam.error().message);
      return NAN;
    }
    return sim::median_error_px(scan, *truth, cam->camera, 1);
  }

  // Pan angles of the frames the camera made, by sequence number.
  std::map<uint32_t, double> truth_pans() {
    std::map<uint32_t, double> out;
    std::ifstream f(dir_ + "/truth/frames.jsonl");
    for (std::string line; std::getline(f, line);) {
      const json j = json::parse(line);
      out[j["sequence"].get<uint32_t>()] = j["pan_deg"].get<double>();
    }
    return out;
  }

  bool paper_ = false;
  std::string dir_, config_;
  int port_ = sim::free_loopback_port();
  Child rig_, daemon_;
};

TEST_F(Rig, WholeScanTakesEveryPhotoAtItsAngleRegistersAndWritesTheModel) {
  paper_ = true;
  write_config("");
  start_rig();
  start_daemon();
  // Four registrations at the paper's resolution: under ASan a photo that
  // fails its gate and then the pose search takes 30-40 s, and the whole
  // run took 222 s in one CI run (a bound, not a measure: it ends when done).
  const json s = run_scan(4, 600s);
  ASSERT_EQ(s["state"], "idle");
  EXPECT_EQ(s["photos_taken"], 4);
  EXPECT_EQ(s["lines"], 925);
  const std::string session = s["session_dir"];
  // A finished session is a station dataset.
  auto scan = read_ptx_scan(session + "/scan.ptx");
  ASSERT_TRUE(scan) << scan.error().message;
  auto truth_scan = read_ptx_scan(dir_ + "/truth/scan.ptx");
  ASSERT_TRUE(truth_scan);
  EXPECT_EQ(scan->valid_count(), truth_scan->valid_count());
  const cv::Mat texture = cv::imread(s["result"]["texture"].get<std::string>());
  EXPECT_EQ(texture.size(), cv::Size(925, 444));
  EXPECT_TRUE(fs::file_size(s["result"]["glb"].get<std::string>()) > 1000);
  EXPECT_TRUE(fs::exists(s["result"]["borders"].get<std::string>()));

  // Each photo was exposed where the daemon says the head was, and each is
  // either registered or failed with a reason.
  const auto pans = truth_pans();
  int registered = 0;
  for (const json& p : s["photos"]) {
    const int i = p["index"];
    char name[16];
    std::snprintf(name, sizeof name, "/photos/%02d.json", i);
    ASSERT_TRUE(fs::exists(session + name)) << "photo " << i << " was not taken";
    const json meta = json::parse(slurp(session + name));
    const uint32_t seq = meta["sequence"];
    ASSERT_TRUE(pans.count(seq)) << "photo " << i << ": no frame " << seq << " in the truth";
    EXPECT_NEAR(meta["pan_deg"].get<double>(), pans.at(seq), 0.25) << "photo " << i;
    EXPECT_NEAR(meta["planned_pan_deg"].get<double>(), pans.at(seq), 1.0) << "photo " << i;
    ASSERT_TRUE(p["state"] == "registered" || p["state"] == "failed") << p.dump();
    EXPECT_TRUE(fs::exists(p["registration"].get<std::string>() + "/report.json")) << p.dump();
    if (p["state"] == "failed") {
      std::printf("photo %d: failed: %s\n", i, p.value("note", "").c_str());
      EXPECT_FALSE(p.value("note", "").empty()) << p.dump();
      continue;
    }
    ++registered;
    const double err = truth_error_px(p, session, *scan);
    // Its edges at the camera it has: the mean says more than the median
    // (whole cells, mostly); status gives both.
    const double mean_edge = p.value("mean_edge_px", -1.0);
    std::printf("photo %d: registered, %.2f px from the true camera (mean edge %.2f px)\n", i, err,
                mean_edge);
    EXPECT_GE(mean_edge, 0) << p.dump();
    EXPECT_GE(p.value("median_edge_px", -1.0), 0) << p.dump();
    // The product's target: within 2 px of the truth (over many stations
    // the registration bench measures how often; this one must).
    EXPECT_LT(err, 2.0) << "photo " << i;
  }
  std::printf("%d of %zu photos registered\n", registered, s["photos"].size());
  EXPECT_EQ(s["result"]["registered"], registered);
  EXPECT_EQ(registered, 4) << "every photo, by itself or by the session's rig";
  EXPECT_EQ(s["session_rig"]["fitted"], true) << s["session_rig"].dump();
  EXPECT_FALSE(s["session_rig"]["carried"].get<bool>()) << "the first session has none to carry";

  // The rig it measured is kept for the next session, which places every
  // photo by it from the first (each also registered alone, in the
  // background, for this session's own rig).
  const std::string kept = dir_ + "/sessions/rig.json";
  ASSERT_TRUE(fs::exists(kept)) << slurp(dir_ + "/daemon.log");
  EXPECT_NE(slurp(kept).find(fs::path(session).filename().string()), std::string::npos);
  const json next = run_scan(4, 600s);
  ASSERT_EQ(next["state"], "idle");
  EXPECT_NE(next["session_dir"], session);
  EXPECT_NE(slurp(dir_ + "/daemon.log").find("starting from the rig session"), std::string::npos);
  // The session keeps the rig it started from: `scanrig process` places
  // its photos by it too.
  EXPECT_TRUE(fs::exists(next["session_dir"].get<std::string>() + "/carried_rig.json"));
  EXPECT_FALSE(fs::exists(session + "/carried_rig.json"));
  auto next_scan = read_ptx_scan(next["session_dir"].get<std::string>() + "/scan.ptx");
  ASSERT_TRUE(next_scan) << next_scan.error().message;
  for (const json& p : next["photos"]) {
    const int i = p["index"];
    ASSERT_EQ(p["state"], "registered") << p.dump();
    EXPECT_EQ(p["placed_by"], "session rig") << p.dump();
    // The carried rig's check, at most once more by this session's own.
    EXPECT_GE(p.value("rig_checks", 0), 1) << p.dump();
    EXPECT_LT(truth_error_px(p, next["session_dir"].get<std::string>(), *next_scan), 2.0)
        << "photo " << i;
  }

  // The camera taken off and put back a few degrees turned, the rig set up
  // again: the carried rig no longer fits, its checks refuse the photos,
  // they register alone and this session measures its own rig.
  daemon_ = Child();
  rig_ = Child();  // (before the new one: it takes the same port)
  fs::rename(dir_ + "/rig.log", dir_ + "/rig-before.log");
  start_rig({"--remount-deg", "3,1.5,0"});
  start_daemon();
  const json moved = run_scan(4, 600s);
  ASSERT_EQ(moved["state"], "idle");
  const std::string log = slurp(dir_ + "/daemon.log");
  EXPECT_NE(log.find("the carried rig (v1) disagrees"), std::string::npos) << log;
  EXPECT_NE(log.find("in place of the rig carried from an earlier session"), std::string::npos)
      << log;
  EXPECT_FALSE(moved["session_rig"]["carried"].get<bool>()) << moved["session_rig"].dump();
  auto moved_scan = read_ptx_scan(moved["session_dir"].get<std::string>() + "/scan.ptx");
  ASSERT_TRUE(moved_scan) << moved_scan.error().message;
  for (const json& p : moved["photos"]) {
    const int i = p["index"];
    ASSERT_EQ(p["state"], "registered") << p.dump();
    EXPECT_LT(truth_error_px(p, moved["session_dir"].get<std::string>(), *moved_scan), 2.0)
        << "photo " << i;
  }
}

TEST_F(Rig, AScannerThatHangsUpMidScanIsReconnectedAndNoLineIsLost) {
  start_rig({"--drop-after", "150", "--drop-after", "300"});
  start_daemon();
  const json s = run_scan(2);
  EXPECT_EQ(s["lines"], 462);
  EXPECT_GE(s["scanner"]["reconnects"].get<int>(), 2);
  auto scan = read_ptx_scan(s["session_dir"].get<std::string>() + "/scan.ptx");
  ASSERT_TRUE(scan);
  auto truth = read_ptx_scan(dir_ + "/truth/scan.ptx");
  EXPECT_EQ(scan->valid_count(), truth->valid_count());
}

TEST_F(Rig, OverASerialLinkEveryLineArrivesInOrderAndTheScanEnds) {
  // The scanner on a pseudo-terminal, the daemon's real serial driver
  // (libserialport) on the other end: the rig as it is cabled in the field.
  // libserialport needs the test shim to open a pty (tests/drivers/pty_shim.cpp).
  write_config("", "transport = \"tcp\"",
               "transport = \"serial\"\ndevice = \"" + dir_ + "/scanner.tty\"\nbaud = 921600");
  start_rig();
  start_daemon({}, {"LD_PRELOAD=" SCANRIG_PTY_PRELOAD});
  const json s = run_scan(2);
  EXPECT_EQ(s["lines"], 462);
  EXPECT_EQ(s["photos_taken"], 2);
  EXPECT_EQ(s["scanner"]["corrupted_records"], 0) << s["scanner"].dump();
  auto scan = read_ptx_scan(s["session_dir"].get<std::string>() + "/scan.ptx");
  ASSERT_TRUE(scan);
  auto truth = read_ptx_scan(dir_ + "/truth/scan.ptx");
  ASSERT_TRUE(truth);
  EXPECT_EQ(scan->valid_count(), truth->valid_count());
  EXPECT_NE(slurp(dir_ + "/rig.log").find("serial " + dir_ + "/scanner.tty"), std::string::npos)
      << slurp(dir_ + "/rig.log");
  // Each line takes the serial line 15 ms to carry (its bytes at 921600
  // baud) while the head turns 21.6 deg/s: the angle of each shot comes
  // from the instrument's times, not from when its lines arrived (that put
  // it 0.40 deg behind). The bound leaves 4 ms for the trigger's way to the
  // simulated camera on a loaded machine. Each shot is the scan's own, not
  // a retake after it (whose angle is the planned one by construction).
  EXPECT_EQ(slurp(dir_ + "/daemon.log").find("retaking"), std::string::npos)
      << slurp(dir_ + "/daemon.log");
  const auto pans = truth_pans();
  for (const json& p : s["photos"]) {
    char name[16];
    std::snprintf(name, sizeof name, "/photos/%02d.json", p["index"].get<int>());
    const json meta = json::parse(slurp(s["session_dir"].get<std::string>() + name));
    ASSERT_TRUE(pans.count(meta["sequence"].get<uint32_t>())) << meta.dump();
    const double err = std::remainder(
        meta["pan_deg"].get<double>() - pans.at(meta["sequence"].get<uint32_t>()), 360.0);
    const double off = meta["pan_deg"].get<double>() - meta["planned_pan_deg"].get<double>();
    std::printf(
        "photo %d: recorded %.4f deg from the head's angle at the exposure, taken %.4f deg from "
        "its planned angle\n",
        p["index"].get<int>(), err, off);
    EXPECT_LT(std::abs(err), 0.1) << "photo " << p["index"];
    // Fired when the head reaches the planned angle by the lines' pace, not
    // when a line past it has come (at least the line's 15 ms on the wire
    // later, 0.32 deg).
    EXPECT_LT(std::abs(off), 0.2) << "photo " << p["index"];
  }
}

TEST_F(Rig, AShotWhileTheInstrumentStallsGetsTheAngleWhereTheHeadStood) {
  // One photo planned at 60 deg; the instrument stops for 1.5 s before the
  // line about 1 deg short of it (lines 0.36 deg apart, 21.6 deg/s). The
  // daemon fires the shot by the lines' pace before that line, so the photo
  // sees the head standing there; its angle comes from the lines on both
  // sides of the exposure, once the scan goes on (the lines before it alone
  // put it at 60 deg, 1 deg off, and too close to its plan to be retaken).
  const double step = 166.5 / 462, planned = 60;
  const int stall_line = int(std::lround(planned / step - 0.5 - 1.0 / step));
  start_rig({"--stall-at", std::to_string(stall_line), "--stall-ms", "1500"});
  start_daemon();
  auto r = ask({{"cmd", "start"}, {"plan", {{"pan_deg", {planned}}}}});
  ASSERT_TRUE(r && (*r)["ok"] == true) << (r ? r->dump() : "no reply");
  const json s =
      wait_for([](const json& st) { return st["state"] == "idle" && st.contains("result"); }, 240s,
               "the scan's end");
  EXPECT_EQ(s["lines"], 462);
  EXPECT_EQ(slurp(dir_ + "/daemon.log").find("retaking"), std::string::npos)
      << slurp(dir_ + "/daemon.log");
  const json meta = json::parse(slurp(s["session_dir"].get<std::string>() + "/photos/00.json"));
  const auto pans = truth_pans();
  ASSERT_TRUE(pans.count(meta["sequence"].get<uint32_t>())) << meta.dump();
  const double truth = pans.at(meta["sequence"].get<uint32_t>());
  std::printf("photo 0: the head stood at %.4f deg, recorded %.4f deg, planned %.1f deg\n", truth,
              meta["pan_deg"].get<double>(), planned);
  EXPECT_GT(planned - truth, 0.5) << "the shot came before the stall";
  EXPECT_NEAR(meta["pan_deg"].get<double>(), truth, 0.1);
}

TEST_F(Rig, KillNineMidScanThenResumeKeepsEveryIntactLineAndCompletes) {
  start_rig();
  start_daemon();
  auto r = ask({{"cmd", "start"}, {"plan", {{"photos", 3}}}});
  ASSERT_TRUE(r && (*r)["ok"] == true);
  const std::string id = (*r)["session"];
  const json before =
      wait_for([](const json& s) { return s["lines"].get<int>() >= 200; }, 60s, "200 lines");
  daemon_.signal(SIGKILL);
  ASSERT_EQ(daemon_.wait(5s), 128 + SIGKILL);
  start_daemon();
  auto list = ask({{"cmd", "sessions"}});
  ASSERT_TRUE(list);
  ASSERT_EQ((*list)["sessions"].size(), 1u);
  const json& stored = (*list)["sessions"][0];
  EXPECT_EQ(stored["id"], id);
  EXPECT_EQ(stored["state"], "interrupted");
  EXPECT_GE(stored["lines"].get<int>(), before["lines"].get<int>());
  r = ask({{"cmd", "resume"}, {"id", id}});
  ASSERT_TRUE(r && (*r)["ok"] == true) << (r ? r->dump() : "");
  EXPECT_EQ((*r)["first_line"], stored["lines"]);
  const json s =
      wait_for([](const json& st) { return st["state"] == "idle" && st.contains("result"); }, 240s,
               "the resumed scan's end");
  EXPECT_EQ(s["lines"], 462);
  EXPECT_EQ(s["photos_taken"], 3);
  auto scan = read_ptx_scan(s["session_dir"].get<std::string>() + "/scan.ptx");
  ASSERT_TRUE(scan);
  auto truth = read_ptx_scan(dir_ + "/truth/scan.ptx");
  EXPECT_EQ(scan->valid_count(), truth->valid_count());
  // A finished session cannot be resumed again.
  r = ask({{"cmd", "resume"}, {"id", id}});
  ASSERT_TRUE(r);
  EXPECT_EQ((*r)["ok"], false);
  EXPECT_NE((*r)["error"].get<std::string>().find("finished"), std::string::npos);
}

TEST_F(Rig, ACameraThatStopsAnsweringIsRetriedThenReportedAndTheScanStillEnds) {
  write_config("", "timeout_ms = 10000", "timeout_ms = 4000");
  start_rig({"--camera-quiet-after", "1"});
  start_daemon();
  const json s = run_scan(3);
  // One frame comes (photo 0, unless a slow build made it late and it was
  // retaken); after it the camera is quiet.
  int missed = 0;
  for (const json& p : s["photos"])
    if (p["state"] == "missed") {
      ++missed;
      EXPECT_NE(p.value("note", "").find("camera"), std::string::npos) << p.dump();
    }
  EXPECT_GE(missed, 2);
  EXPECT_EQ(s["photos_taken"].get<int>() + missed, 3);
  EXPECT_TRUE(s["camera"].contains("error")) << s["camera"].dump();
  EXPECT_GE(s["camera"]["timeouts"].get<int>(), 2);  // tried again, in the scan and after it
  EXPECT_TRUE(fs::exists(s["result"]["glb"].get<std::string>()));
  EXPECT_NE(slurp(dir_ + "/daemon.log").find("retaking"), std::string::npos);
}

TEST_F(Rig, BadConfigurationsAreRefusedNamingFileLineAndKey) {
  auto refused = [&](const std::string& from, const std::string& to, const std::string& expect) {
    write_config("", from, to);
    Child d({SCANRIGD_BIN, "--config", config_}, dir_ + "/bad.log");
    EXPECT_EQ(d.wait(20s), 2) << to;
    const std::string log = slurp(dir_ + "/bad.log");
    EXPECT_NE(log.find(expect), std::string::npos) << to << "\n" << log;
    fs::remove(dir_ + "/bad.log");
  };
  refused("[storage]\n", "[storage]\nfsync = \"sometimes\"\n",
          "scanrig.toml:24: key 'storage.fsync'");
  refused("[storage]\n", "[processing]\nblend = 3\n[storage]\n", "processing.blend");
  refused("[storage]\n", "[processing]\nblend = \"fancy\"\n[storage]\n", "fancy");
  refused("[storage]\n", "[processor]\n[storage]\n", "processor");
  refused("led_line", "led_scanning = \"blink fast\"\nled_line", "led_scanning");
  refused("trigger_line = \"CAM_TRIGGER\"", "trigger_line = \"\"", "trigger_line");
  refused("threads = 1", "threads = \"two\"", "threads");
  refused("group = \"\"", "group = \"\"\nsocket = \"x\"", "socket");
  refused("rows = 222", "rows = -5", "rows");
  write_config("", "control.sock", std::string(120, 'x'));
  Child d({SCANRIGD_BIN, "--config", config_}, dir_ + "/bad.log");
  EXPECT_EQ(d.wait(20s), 2);
  EXPECT_NE(slurp(dir_ + "/bad.log").find("socket"), std::string::npos) << slurp(dir_ + "/bad.log");
  Child missing({SCANRIGD_BIN, "--config", dir_ + "/none.toml"}, dir_ + "/missing.log");
  EXPECT_EQ(missing.wait(20s), 2);
  EXPECT_NE(slurp(dir_ + "/missing.log").find("none.toml"), std::string::npos);
  // A good configuration on a machine that stops the start (a file where the
  // control socket goes): exit 1, which systemd restarts (2 it does not).
  write_config("");
  std::ofstream(dir_ + "/control.sock") << "not a socket\n";
  Child held({SCANRIGD_BIN, "--config", config_}, dir_ + "/held.log");
  EXPECT_EQ(held.wait(20s), 1);
  EXPECT_NE(slurp(dir_ + "/held.log").find("control.sock: exists and is not a socket"),
            std::string::npos)
      << slurp(dir_ + "/held.log");
}

// A bad command line is bad input (exit 2, the option named), for the
// daemon, its client and the simulators alike: not CLI11's own codes (105
// and up), which a script or systemd cannot tell from a crash's.
TEST_F(Rig, BadCommandLinesExit2NamingTheOption) {
  const auto exits = [&](std::vector<std::string> argv, int code, const std::string& expect) {
    const std::string log = dir_ + "/cli.log";
    fs::remove(log);
    Child c(argv, log);
    EXPECT_EQ(c.wait(20s), code) << argv[0] << " " << argv[1] << "\n" << slurp(log);
    EXPECT_NE(slurp(log).find(expect), std::string::npos) << argv[1] << "\n" << slurp(log);
  };
  exits({SCANRIGD_BIN, "--frobnicate"}, 2, "--frobnicate");
  exits({SCANRIGD_BIN, "--log-level", "loud"}, 2, "loud");
  exits({SCANRIGD_BIN, "--help"}, 0, "--config");
  exits({SCANRIGCTL_BIN, "--socket", dir_ + "/none.sock", "fly"}, 2, "fly");
  exits({SCANRIGCTL_BIN, "--socket", dir_ + "/none.sock", "start", "--photos", "0"}, 2, "--photos");
  exits({SCANRIGCTL_BIN, "--socket", dir_ + "/none.sock", "session"}, 2, "ID");
  exits({SCANRIGCTL_BIN, "--socket", dir_ + "/none.sock", "--timeout", "-5", "status"}, 2,
        "--timeout");
  exits({SCANRIGCTL_BIN, "--socket", dir_ + "/none.sock", "watch", "--every", "0"}, 2, "--every");
  exits({SCANRIGCTL_BIN, "--help"}, 0, "watch");
  exits({SCANRIG_SIM_BIN, "rig", "--line-rate", "0"}, 2, "--line-rate");
  exits({SCANRIG_SIM_BIN, "station", "-o", dir_ + "/st", "--no-such-thing"}, 2, "--no-such-thing");
  exits({SCANRIG_SIM_BIN, "world"}, 2, "unknown command 'world' (the commands: station");
  exits({SCANRIG_SIM_BIN, "station", "-o", dir_ + "/st", "--threads", "-2"}, 2, "--threads");
  // A good command line against no daemon: unreachable, named.
  exits({SCANRIGCTL_BIN, "--socket", dir_ + "/none.sock", "status"}, 2, "none.sock");
}

TEST_F(Rig, BadControlRequestsGetJsonErrorsAndTheDaemonCarriesOn) {
  start_daemon();  // no rig: the daemon starts anyway, and says what is missing
  auto err = [&](const json& req, const std::string& expect) {
    auto r = ask(req);
    ASSERT_TRUE(r) << req.dump();
    EXPECT_EQ((*r)["ok"], false) << req.dump();
    EXPECT_NE((*r)["error"].get<std::string>().find(expect), std::string::npos)
        << req.dump() << " -> " << r->dump();
  };
  err({{"cmd", "fly"}}, "unknown command");
  err({{"cmd", "stop"}}, "nothing to stop");
  err({{"cmd", "start"}, {"plan", {{"photos", 0}}}}, "1-64");
  err({{"cmd", "start"}, {"plan", {{"pan_deg", {10, "x"}}}}}, "numbers");
  err({{"cmd", "start"}, {"plan", {{"pan_deg", {500}}}}}, "outside the frame");
  err({{"cmd", "start"}, {"plan", "all"}}, "plan must be");
  err({{"cmd", "resume"}, {"id", "../../etc"}}, "session name");
  err({{"cmd", "resume"}, {"id", "nope"}}, "nope");
  err({{"cmd", "session"}}, "id");
  err({{"cmd", "start"}}, "trigger line");  // no rig there: the error says what is missing
  // Raw garbage on the socket.
  const int s = ::socket(AF_UNIX, SOCK_STREAM, 0);
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  std::snprintf(a.sun_path, sizeof a.sun_path, "%s", (dir_ + "/control.sock").c_str());
  ASSERT_EQ(::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  const std::string junk = "{not json\n[1,2]\n";
  ASSERT_EQ(::write(s, junk.data(), junk.size()), ssize_t(junk.size()));
  std::string got;
  char buf[512];
  const auto end = Clock::now() + 5s;
  while (std::count(got.begin(), got.end(), '\n') < 2 && Clock::now() < end) {
    const ssize_t n = ::recv(s, buf, sizeof buf, MSG_DONTWAIT);
    if (n > 0) got.append(buf, size_t(n));
    std::this_thread::sleep_for(10ms);
  }
  ::close(s);
  EXPECT_EQ(std::count(got.begin(), got.end(), '\n'), 2) << got;
  EXPECT_NE(got.find("\"ok\":false"), std::string::npos) << got;
  // A session that is interrupted (the scanner was not there) stays listed.
  auto list = ask({{"cmd", "sessions"}});
  ASSERT_TRUE(list);
  EXPECT_EQ((*list)["sessions"].size(), 1u);
  EXPECT_EQ(status()["state"], "error");
}

TEST_F(Rig, TheWatchdogIsPingedFromTheLoopAndStopsWhenTheLoopIsStuck) {
  start_rig();
  // systemd's side: a datagram socket the daemon notifies.
  const std::string path = dir_ + "/notify.sock";
  const int s = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  sockaddr_un a{};
  a.sun_family = AF_UNIX;
  std::snprintf(a.sun_path, sizeof a.sun_path, "%s", path.c_str());
  ASSERT_EQ(::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  start_daemon({"--debug-stall-after-lines", "100"},
               {"NOTIFY_SOCKET=" + path, "WATCHDOG_USEC=400000"});
  auto messages_for = [&](std::chrono::milliseconds span) {
    std::vector<std::string> out;
    const auto end = Clock::now() + span;
    char buf[4096];
    while (Clock::now() < end) {
      const ssize_t n = ::recv(s, buf, sizeof buf, MSG_DONTWAIT);
      if (n > 0)
        out.emplace_back(buf, size_t(n));
      else
        std::this_thread::sleep_for(5ms);
    }
    return out;
  };
  auto pings = [](const std::vector<std::string>& m) {
    return std::count_if(m.begin(), m.end(), [](const std::string& x) {
      return x.find("WATCHDOG=1") != std::string::npos;
    });
  };
  const auto idle = messages_for(1500ms);
  EXPECT_GE(pings(idle), 4) << "idle, the loop pings every 200 ms";
  auto r = ask({{"cmd", "start"}, {"plan", {{"photos", 2}}}});
  ASSERT_TRUE(r && (*r)["ok"] == true);
  std::this_thread::sleep_for(3s);  // 100 lines at 60 lines/s, then stuck
  char drain[4096];
  while (::recv(s, drain, sizeof drain, MSG_DONTWAIT) > 0) {
  }
  const auto stuck = messages_for(1500ms);
  EXPECT_EQ(pings(stuck), 0) << "a stuck loop must not vouch for itself";
  // The control thread still answers: the watchdog is what notices.
  EXPECT_EQ(status()["state"], "scanning");
  ::close(s);
}

}  // namespace
}  // namespace scanrig
