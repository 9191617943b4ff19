// The daemon on the simulated rig, as the field runs it: scanrigd and
// scanrig-sim rig (in this process, on their own threads: the same code as
// the two programs), a whole frame at the instrument's line rate with 12
// photos. Measures what issue 6 sets targets for: how soon each photo is in
// the preview after the lines cover it (target 1.5 s), and whether the
// daemon keeps up with the line rate while registering (the lines it stores
// per second against the instrument's), and how far the pan angle the
// daemon records for each shot is from where the simulated head was when
// the camera exposed (the simulator's truth). Prints a table and writes
// JSON.
//
// Usage: rig_bench [--line-rate HZ] [--photos K] [--seed N] [--json FILE] [--dir DIR]
//                  [--trigger-delay-us US] [--sessions N] [--clock-ppm PPM]
//                  [--remount-deg YAW[,PITCH[,ROLL]]]
// --clock-ppm: how far the simulated instrument's timer runs from the
// host's clock (default the simulated rig's: -40 ppm, a crystal's).
// --sessions N: N whole scans one after the other on the same rig, each
// session after the first starting from the rig the one before measured
// (processing.carry_rig: docs/daemon.md); a table for each.
// --remount-deg: before the second session the camera is taken off and put
// back turned by these degrees (the rig and the daemon restarted, as a
// field crew sets the rig up again): the rig carried from the first session
// is then wrong, and the second must find that out and measure its own.
// --trigger-delay-us: camera_device.trigger_delay_us in the daemon's
// configuration (2000, the simulated camera's data sheet: its delay is
// 2000 +- 500; 0 shows what an unconfigured delay costs).
// --dir: run in DIR and keep it (the configuration, the session, which is a
// station dataset for `scanrig process`, and every photo's registration);
// by default a temporary directory, removed at the end.

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <thread>

#include "core/camera_io.hpp"
#include "core/ptx.hpp"
#include "daemon/control.hpp"
#include "daemon/daemon.hpp"
#include "simulators/rig.hpp"
#include "simulators/station.hpp"

namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

double pct(std::vector<double> v, double q) {
  if (v.empty()) return -1;
  std::sort(v.begin(), v.end());
  return v[size_t(q * double(v.size() - 1) + 0.5)];
}

// The largest (-1 for none).
double most(const std::vector<double>& v) {
  return v.empty() ? -1 : *std::max_element(v.begin(), v.end());
}

}  // namespace

int main(int argc, char** argv) {
  double rate = 20;
  int photos = 12;
  uint32_t seed = 1;
  std::string json_path = "bench-rig.json";
  std::string keep_dir;
  double trigger_delay_us = 2000;
  int sessions = 1;
  double clock_ppm = scanrig::sim::RigSimOptions{}.faults.clock_ppm;
  std::array<double, 3> turn{0, 0, 0};
  std::optional<std::array<double, 3>> remount;
  // Each option takes a value; anything else (--help among them) prints the
  // usage instead of starting a two-minute run.
  for (int i = 1; i < argc; i += 2) {
    const bool has_value = i + 1 < argc;
    if (has_value && !std::strcmp(argv[i], "--line-rate"))
      rate = std::atof(argv[i + 1]);
    else if (has_value && !std::strcmp(argv[i], "--photos"))
      photos = std::atoi(argv[i + 1]);
    else if (has_value && !std::strcmp(argv[i], "--seed"))
      seed = uint32_t(std::atoi(argv[i + 1]));
    else if (has_value && !std::strcmp(argv[i], "--json"))
      json_path = argv[i + 1];
    else if (has_value && !std::strcmp(argv[i], "--dir"))
      keep_dir = argv[i + 1];
    else if (has_value && !std::strcmp(argv[i], "--trigger-delay-us"))
      trigger_delay_us = std::atof(argv[i + 1]);
    else if (has_value && !std::strcmp(argv[i], "--clock-ppm"))
      clock_ppm = std::atof(argv[i + 1]);
    else if (has_value && !std::strcmp(argv[i], "--sessions"))
      sessions = std::max(1, std::atoi(argv[i + 1]));
    else if (has_value && !std::strcmp(argv[i], "--remount-deg") &&
             std::sscanf(argv[i + 1], "%lf,%lf,%lf", &turn[0], &turn[1], &turn[2]) >= 1)
      remount = turn;
    else {
      std::fprintf(stderr,
                   "usage: rig_bench [--line-rate HZ] [--photos K] [--seed N] [--json FILE] "
                   "[--dir DIR] [--trigger-delay-us US] [--sessions N] [--clock-ppm PPM] "
                   "[--remount-deg YAW[,PITCH[,ROLL]]]\n");
      return 2;
    }
  }
  const fs::path dir =
      !keep_dir.empty() ? fs::absolute(keep_dir)
                        : fs::temp_directory_path() / ("rig-bench-" + std::to_string(::getpid()));
  std::error_code ec;
  if (!keep_dir.empty() && fs::exists(dir) && !fs::is_empty(dir, ec)) {
    std::fprintf(stderr, "rig_bench: --dir %s: not empty (it is kept, so it must start so)\n",
                 dir.c_str());
    return 2;
  }
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string config = (dir / "scanrig.toml").string();
  std::ofstream(config) << "[mount]\noffset_m = [0.04, 0.0, 0.26]\n"
                        << "[link]\naddress = \"127.0.0.1:" << scanrig::sim::free_loopback_port()
                        << "\"\n"
                        << "[camera_device]\ndevice = \"sim:" << dir.string()
                        << "/dev.sock\"\ntrigger = \"gpio\"\ntrigger_delay_us = "
                        << trigger_delay_us << "\n"
                        << "[gpio]\nchip = \"sim:" << dir.string()
                        << "/dev.sock\"\ntrigger_line = \"CAM_TRIGGER\"\n"
                        << "[storage]\npath = \"" << dir.string() << "/sessions\"\n"
                        << "[control]\nsocket = \"" << dir.string()
                        << "/ctl.sock\"\ngroup = \"\"\n";

  scanrig::sim::RigSimOptions ro;
  ro.config = config;
  ro.seed = seed;
  ro.line_rate_hz = rate;
  ro.faults.clock_ppm = clock_ppm;
  ro.truth_dir = (dir / "truth").string();  // each frame's true pan angle
  ro.threads = 1;  // the camera renders on one core, as a camera's own electronics would
  // The simulated rig and the daemon on their threads; taken down and
  // brought up again between sessions when the camera is remounted.
  struct Running {
    std::atomic<bool> stop{false};
    std::thread rig, daemon;
    ~Running() {
      stop = true;
      if (daemon.joinable()) daemon.join();
      if (rig.joinable()) rig.join();
    }
  };
  std::unique_ptr<scanrig::Daemon> daemon;
  std::unique_ptr<Running> up;  // after the daemon: stopped and joined before it goes
  auto bring_up = [&]() -> bool {
    up.reset();
    daemon.reset();
    fs::remove(dir / "dev.sock");
    up = std::make_unique<Running>();
    up->rig = std::thread([&, r = up.get()] { scanrig::sim::run_rig(ro, r->stop); });
    while (!fs::exists(dir / "dev.sock"))
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    scanrig::DaemonOptions dopt;
    dopt.config_path = config;
    auto created = scanrig::Daemon::create(dopt);
    if (!created) {
      std::fprintf(stderr, "rig_bench: %s\n", created.error().message.c_str());
      return false;
    }
    daemon = std::move(*created);
    up->daemon = std::thread([&, r = up.get()] { daemon->run(r->stop); });
    return true;
  };
  if (!bring_up()) return 2;
  const std::string sock = (dir / "ctl.sock").string();
  auto ask = [&](const json& r) {
    auto a = scanrig::control_request(sock, r, std::chrono::seconds(20));
    return a ? *a : json{{"ok", false}};
  };
  json runs = json::array();
  for (int session = 0; session < sessions; ++session) {
    if (sessions > 1)
      std::printf("%ssession %d of %d\n", session ? "\n" : "", session + 1, sessions);
    if (session == 1 && remount) {
      ro.remount_deg = *remount;
      std::printf("the camera remounted: turned by yaw %.2f, pitch %.2f, roll %.2f deg\n",
                  ro.remount_deg[0], ro.remount_deg[1], ro.remount_deg[2]);
      if (!bring_up()) return 2;
    }
    const auto t0 = Clock::now();
    const json started = ask({{"cmd", "start"}, {"plan", {{"photos", photos}}}});
    if (!started.value("ok", false)) {
      std::fprintf(stderr, "rig_bench: start: %s\n", started.dump().c_str());
      return 2;
    }
    double scan_end_s = -1;
    int last_lines = 0;
    json s;
    for (;;) {
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
      s = ask({{"cmd", "status"}});
      const int lines = s.value("lines", 0);
      if (scan_end_s < 0 && s.value("state", "") != "scanning" &&
          lines == s.value("lines_total", -1))
        scan_end_s = std::chrono::duration<double>(Clock::now() - t0).count();
      last_lines = lines;
      if (s.value("state", "") == "idle" && s.contains("result")) break;
      if (s.value("state", "") == "error") break;
    }
    const double total_s = std::chrono::duration<double>(Clock::now() - t0).count();

    // The pan angle the camera was really at, by frame sequence number.
    std::map<uint32_t, double> true_pan;
    {
      std::ifstream f(dir / "truth" / "frames.jsonl");
      for (std::string line; std::getline(f, line);) {
        const json j = json::parse(line, nullptr, false);
        if (j.is_object() && j.contains("sequence") && j.contains("pan_deg"))
          true_pan[j["sequence"].get<uint32_t>()] = j["pan_deg"].get<double>();
      }
    }
    // A photo's metadata in the session (discarded if it is not there).
    auto photo_meta = [&](int index) {
      char name[16];
      std::snprintf(name, sizeof name, "%02d.json", index);
      std::ifstream f(fs::path(s.value("session_dir", "")) / "photos" / name);
      return json::parse(f, nullptr, false);
    };
    // How far the angle the daemon recorded for a shot is from where the
    // head was at the exposure (nan: not taken, or no frame in the truth).
    auto shot_error_deg = [&](const json& meta) {
      if (!meta.is_object() || !meta.contains("sequence") || !meta.contains("pan_deg"))
        return double(NAN);
      const auto it = true_pan.find(meta["sequence"].get<uint32_t>());
      if (it == true_pan.end()) return double(NAN);
      // The simulator's angle is in [-180, 180), the daemon's in the sweep.
      return std::remainder(meta["pan_deg"].get<double>() - it->second, 360.0);
    };

    // How far from its planned angle a shot was taken (nan: not taken).
    auto from_plan_deg = [](const json& meta) {
      if (!meta.is_object() || !meta.contains("planned_pan_deg") || !meta.contains("pan_deg"))
        return double(NAN);
      return meta["pan_deg"].get<double>() - meta["planned_pan_deg"].get<double>();
    };

    std::vector<double> latency, reg, preview, shot_err, off_plan, truth_err;
    int registered = 0;
    // How far each registered photo's camera is from the true one (the
    // simulator's, at the frame's exposure): the median over the scan's
    // points it sees, as registration_bench measures it.
    const auto scan = scanrig::read_ptx_scan(s.value("session_dir", "") + "/scan.ptx");
    auto error_px = [&](const json& p, const json& meta) {
      if (!scan || p.value("state", "") != "registered" || !meta.is_object() ||
          !meta.contains("sequence"))
        return double(NAN);
      char name[32];
      std::snprintf(name, sizeof name, "frame-%06u.json", meta["sequence"].get<uint32_t>());
      const auto truth = scanrig::read_truth_json((dir / "truth" / name).string());
      const auto cam = scanrig::read_camera_yml(p.value("registration", "") + "/camera.yml");
      if (!truth || !cam) return double(NAN);
      return scanrig::sim::median_error_px(*scan, *truth, cam->camera, 2);
    };
    std::printf(
        "photo  pan deg  from plan deg  shot err deg  state       placed by     err px  mean edge "
        "px  "
        "inliers  register s  preview s  preview latency s\n");
    for (const json& p : s["photos"]) {
      const json meta = photo_meta(p.value("index", 0));
      const double err = shot_error_deg(meta), off = from_plan_deg(meta);
      if (std::isfinite(err)) shot_err.push_back(std::abs(err));
      if (std::isfinite(off)) off_plan.push_back(std::abs(off));
      const bool r = p.value("state", "") == "registered";
      const double px = error_px(p, meta);
      if (std::isfinite(px)) truth_err.push_back(px);
      registered += r;
      if (p.contains("register_s")) reg.push_back(p["register_s"]);
      if (p.contains("preview_latency_s")) latency.push_back(p["preview_latency_s"]);
      if (p.contains("preview_s")) preview.push_back(p["preview_s"]);
      std::printf(
          "%5d  %7.2f  %13.4f  %12.4f  %-10s  %-12s  %6.2f  %12.2f  %7d  %10.2f  %9.2f  %17s\n",
          p.value("index", 0), p.value("pan_deg", 0.0), off, err, p.value("state", "?").c_str(),
          p.value("placed_by", "-").c_str(), px, p.value("mean_edge_px", -1.0),
          p.value("inliers", 0), p.value("register_s", 0.0), p.value("preview_s", 0.0),
          p.contains("preview_latency_s")
              ? std::to_string(p["preview_latency_s"].get<double>()).substr(0, 5).c_str()
              : "-");
    }
    const int columns = s.value("lines_total", 0);
    const double scan_s = scan_end_s > 0 ? scan_end_s : total_s;
    std::printf("\nlines %d of %d in %.1f s: %.2f lines/s stored (instrument %.1f lines/s)\n",
                last_lines, columns, scan_s, last_lines / scan_s, rate);
    std::printf(
        "registered %d of %zu; register s median %.2f; preview s median %.2f; preview latency s "
        "median %.2f, max %.2f (target 1.5); result %.1f s after the scan ended\n",
        registered, s["photos"].size(), pct(reg, 0.5), pct(preview, 0.5), pct(latency, 0.5),
        most(latency), total_s - scan_s);
    std::printf("camera against the truth px median %.2f, max %.2f; under 2 px %zd of %zu\n",
                pct(truth_err, 0.5), most(truth_err),
                std::count_if(truth_err.begin(), truth_err.end(), [](double e) { return e < 2; }),
                truth_err.size());
    std::printf(
        "shot angle error deg (recorded against true, |.|) median %.4f, max %.4f over %zu\n",
        pct(shot_err, 0.5), most(shot_err), shot_err.size());
    std::printf("shot from its planned angle deg (|.|) median %.4f, max %.4f over %zu\n",
                pct(off_plan, 0.5), most(off_plan), off_plan.size());
    const json& rig_status = s.value("session_rig", json::object());
    std::printf("session rig: %s\n", rig_status.dump().c_str());
    runs.push_back(json{{"line_rate_hz", rate},
                        {"from_plan_deg", off_plan},
                        {"shot_error_deg_median", pct(shot_err, 0.5)},
                        {"shot_error_deg", shot_err},
                        {"lines", last_lines},
                        {"scan_s", scan_s},
                        {"stored_lines_per_s", last_lines / scan_s},
                        {"total_s", total_s},
                        {"registered", registered},
                        {"truth_error_px", truth_err},
                        {"register_s_median", pct(reg, 0.5)},
                        {"preview_s_median", pct(preview, 0.5)},
                        {"preview_latency_s_median", pct(latency, 0.5)},
                        {"preview_latency_s", latency},
                        {"status", s}});
  }
  up.reset();
  std::ofstream(json_path) << (sessions == 1 ? runs[0] : json{{"sessions", runs}}).dump(1) << "\n";
  if (keep_dir.empty()) fs::remove_all(dir);
  return 0;
}
