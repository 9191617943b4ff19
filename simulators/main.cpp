// scanrig-sim: simulators. `station` writes a dataset with ground truth.
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "core/command_line.hpp"
#include "core/ptx.hpp"
#include "drivers/transport.hpp"
#include "simulators/lms_sim.hpp"
#include "simulators/rig.hpp"
#include "simulators/station.hpp"

namespace {
scanrig::sim::LmsSimulator* g_running = nullptr;
std::atomic<bool> g_stop{false};
void on_signal(int) {
  g_stop = true;
  if (g_running) g_running->stop();
}
}  // namespace

int main(int argc, char** argv) {
  using namespace scanrig;
  CLI::App app{"scanrig-sim: simulated hardware and worlds for scanrig"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "scanrig-sim " SCANRIG_VERSION);

  auto* station =
      app.add_subcommand("station", "write a simulated station dataset with ground truth");
  sim::StationOptions opt;
  std::string out_dir, scene = "laboratory", mount = "landscape";
  station->add_option("--seed", opt.seed, "world and noise seed")->capture_default_str();
  station->add_option("--photos", opt.photos, "photos, spread over the scan")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  station->add_option("--scene", scene, "laboratory | farmhouse")
      ->check(CLI::IsMember({"laboratory", "farmhouse"}))
      ->capture_default_str();
  station->add_option("--mount", mount, "landscape | portrait | sideways")
      ->check(CLI::IsMember({"landscape", "portrait", "sideways"}))
      ->capture_default_str();
  station->add_option("--rows", opt.scanner.rows, "scan rows")
      ->check(CLI::Range(8, 4000))
      ->capture_default_str();
  station->add_option("--cols", opt.scanner.columns, "scan columns")
      ->check(CLI::Range(8, 20000))
      ->capture_default_str();
  station->add_option("--span-deg", opt.scanner.azimuth_span_deg, "azimuth span of the frame scan")
      ->check(CLI::Range(10.0, 360.0))
      ->capture_default_str();
  std::string scanner_kind = "lms-z210";
  station
      ->add_option("--scanner", scanner_kind,
                   "lms-z210 | multibeam (64 rows over 360 degrees, its rig's camera; "
                   "--rows/--cols/--span-deg are then ignored)")
      ->check(CLI::IsMember({"lms-z210", "multibeam"}))
      ->capture_default_str();
  station->add_option("--threads", opt.threads, "worker threads (0: all cores)")
      ->check(CLI::Range(0, 256))
      ->capture_default_str();
  station->add_option("--only-photos", opt.only_photos,
                      "render and write just these photos of the plan (e.g. --only-photos 1 2)");
  station->add_option("-o,--output", out_dir, "output directory")->required();

  auto* scanner = app.add_subcommand(
      "scanner",
      "a simulated LMS-Z210 on a TCP port or a pseudo-terminal (docs/protocol/lms-z210.md)");
  std::string tcp, pty, station_dir;
  uint32_t scan_seed = 1;
  scanrig::sim::LmsSimOptions lopt;
  auto* tcp_opt =
      scanner->add_option("--tcp", tcp, "HOST:PORT to listen on (port 0: any free port)");
  scanner
      ->add_option("--pty", pty,
                   "serve on a pseudo-terminal, linked from this path (the host opens the link)")
      ->excludes(tcp_opt);
  scanner->add_option("--baud", lopt.baud, "serial: the instrument's baud rate, 8N1")
      ->check(CLI::Range(1200, 4000000))
      ->default_val(115200)
      ->capture_default_str();
  auto* st_opt = scanner->add_option("--station", station_dir, "serve this station's scan.ptx");
  scanner->add_option("--seed", scan_seed, "or simulate a laboratory scan with this seed")
      ->excludes(st_opt);
  scanner->add_option("--line-rate", lopt.line_rate_hz, "lines per second (0: as fast as read)")
      ->capture_default_str();
  scanner->add_option("--garbage", lopt.faults.garbage_per_byte, "random bytes per byte sent")
      ->check(CLI::Range(0.0, 0.5));
  scanner->add_option("--corrupt-every", lopt.faults.corrupt_every, "damage every Nth record");
  scanner->add_option("--drop-after", lopt.faults.drop_after_lines,
                      "hang up after this many lines sent (repeatable)");
  scanner->add_option("--stall-at", lopt.faults.stall_at_line, "go quiet before this line");
  scanner->add_option("--stall-ms", lopt.faults.stall_ms, "for this long");
  scanner->add_option("--low-batt-at", lopt.faults.low_batt_at_line,
                      "send mERROR:LOW_BATT before this line");
  scanner
      ->add_option("--clock-ppm", lopt.faults.clock_ppm,
                   "the instrument's timer runs this many ppm fast (+) or slow (-)")
      ->check(CLI::Range(-1000.0, 1000.0));

  auto* rig = app.add_subcommand(
      "rig",
      "the scanner, camera and GPIO a scanrig.toml names, over one simulated world, for scanrigd");
  sim::RigSimOptions ropt;
  std::string rig_scene = "laboratory";
  rig->add_option("--config", ropt.config, "the daemon's scanrig.toml")->required();
  rig->add_option("--seed", ropt.seed, "world and noise seed")->capture_default_str();
  rig->add_option("--scene", rig_scene, "laboratory | farmhouse")
      ->check(CLI::IsMember({"laboratory", "farmhouse"}))
      ->capture_default_str();
  rig->add_option("--line-rate", ropt.line_rate_hz, "scan lines per second (the LMS-Z210: 20)")
      ->check(CLI::Range(0.5, 5000.0))
      ->capture_default_str();
  rig->add_option("--truth", ropt.truth_dir,
                  "write ground truth here: texture.png, scan.ptx, frame-SEQ.json per frame");
  rig->add_option("--drop-after", ropt.faults.drop_after_lines,
                  "the scanner hangs up after this many lines sent (repeatable)");
  rig->add_option("--stall-at", ropt.faults.stall_at_line,
                  "the scanner goes quiet before this line");
  rig->add_option("--stall-ms", ropt.faults.stall_ms, "for this long");
  rig->add_option("--clock-ppm", ropt.faults.clock_ppm,
                  "the scanner's timer runs this many ppm fast (+) or slow (-) against the host's")
      ->check(CLI::Range(-1000.0, 1000.0))
      ->capture_default_str();
  rig->add_option("--garbage", ropt.faults.garbage_per_byte, "random bytes per byte sent")
      ->check(CLI::Range(0.0, 0.5));
  rig->add_option("--camera-quiet-after", ropt.camera_quiet_after,
                  "the camera stops answering after this many triggered frames");
  rig->add_option("--threads", ropt.threads, "rendering threads (0: all cores)")
      ->check(CLI::Range(0, 256));
  rig->add_option("--remount-deg", ropt.remount_deg,
                  "YAW,PITCH,ROLL: the camera put back turned by these from its seed's mount")
      ->delimiter(',')
      ->check(CLI::Range(-30.0, 30.0));

  if (const auto code = scanrig::parse_command_line(app, argc, argv)) return *code;

  if (*rig) {
    ropt.scene =
        rig_scene == "farmhouse" ? sim::SceneKind::kFarmhouse : sim::SceneKind::kLaboratory;
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    return sim::run_rig(ropt, g_stop);
  }

  if (*scanner) {
    if (tcp.empty() == pty.empty()) {
      std::fprintf(stderr, "scanrig-sim scanner: give --tcp HOST:PORT or --pty PATH\n");
      return 2;
    }
    Scan scan;
    if (!station_dir.empty()) {
      auto loaded = read_ptx_scan(station_dir + "/scan.ptx");
      if (!loaded) {
        std::fprintf(stderr, "scanrig-sim scanner: %s\n", loaded.error().message.c_str());
        return 2;
      }
      scan = std::move(*loaded);
    } else {
      sim::StationOptions so;
      so.seed = scan_seed;
      so.render_photos = false;
      scan = sim::simulate_station(so).scan;
    }
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    if (!pty.empty()) {
      auto line = sim::PtyLine::create(pty);
      if (!line) {
        std::fprintf(stderr, "scanrig-sim scanner: --pty %s\n", line.error().message.c_str());
        return 2;
      }
      sim::LmsSimulator simulator(scan, lopt);
      g_running = &simulator;
      std::printf("LMS-Z210 simulator: %d lines x %d points on serial %s (%s) at %d baud\n",
                  scan.cols, scan.rows, line->link_path().c_str(), line->slave_path().c_str(),
                  lopt.baud);
      std::fflush(stdout);
      simulator.serve(*line);
      std::printf("stopped after %d lines sent\n", simulator.lines_sent());
      return 0;
    }
    lopt.baud = 0;  // TCP carries what it carries
    uint16_t port = 0;
    auto fd = sim::listen_tcp(tcp, &port);
    if (!fd) {
      std::fprintf(stderr, "scanrig-sim scanner: --tcp %s\n", fd.error().message.c_str());
      return 2;
    }
    sim::LmsSimulator simulator(scan, lopt);
    g_running = &simulator;
    std::printf("LMS-Z210 simulator: %d lines x %d points on tcp %s:%u\n", scan.cols, scan.rows,
                tcp.substr(0, tcp.rfind(':')).c_str(), port);
    std::fflush(stdout);
    simulator.serve(fd->get());
    std::printf("stopped after %d lines sent\n", simulator.lines_sent());
    return 0;
  }

  if (*station) {
    opt.scene = scene == "farmhouse" ? sim::SceneKind::kFarmhouse : sim::SceneKind::kLaboratory;
    opt.mount = mount == "portrait"   ? sim::MountKind::kPortrait
                : mount == "sideways" ? sim::MountKind::kSideways
                                      : sim::MountKind::kLandscape;
    if (scanner_kind == "multibeam") {
      opt.scanner = sim::multibeam_scanner();
      opt.laser = sim::multibeam_laser();
      opt.multibeam_camera = true;
    }
    const auto t0 = std::chrono::steady_clock::now();
    const sim::Station st = sim::simulate_station(opt);
    const auto t1 = std::chrono::steady_clock::now();
    if (auto r = sim::write_station(st, out_dir); !r) {
      std::fprintf(stderr, "scanrig-sim: %s\n", r.error().message.c_str());
      return 2;
    }
    const auto t2 = std::chrono::steady_clock::now();
    std::printf("station %s: %s scene, seed %u, %d x %d scan (%d returns), %zu photos %dx%d (%s)\n",
                out_dir.c_str(), scene.c_str(), opt.seed, st.scan.rows, st.scan.cols,
                st.scan.valid_count(), st.shots.size(), st.nominal.camera.width,
                st.nominal.camera.height, mount.c_str());
    std::printf("simulated in %.1f s, written in %.1f s\n",
                std::chrono::duration<double>(t1 - t0).count(),
                std::chrono::duration<double>(t2 - t1).count());
  }
  return 0;
}
