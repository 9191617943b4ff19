#include "simulators/rig.hpp"

#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <memory>
#include <opencv2/imgcodecs.hpp>
#include <optional>
#include <random>
#include <thread>

#include "config/rig_config.hpp"
#include "core/camera_io.hpp"
#include "core/ptx.hpp"
#include "drivers/remote/remote.hpp"
#include "drivers/transport.hpp"
#include "simulators/device_server.hpp"
#include "simulators/gpio_sim.hpp"
#include "simulators/station.hpp"
#include "simulators/v4l2_sim.hpp"

namespace scanrig::sim {

namespace {

int refuse(const std::string& what) {
  std::fprintf(stderr, "scanrig-sim rig: %s\n", what.c_str());
  return 2;
}

}  // namespace

int run_rig(const RigSimOptions& o, const std::atomic<bool>& stop) {
  namespace fs = std::filesystem;
  auto loaded = load_rig_config(o.config);
  if (!loaded) return refuse(loaded.error().message);
  const RigConfig cfg = *loaded;
  const auto camera_socket = remote_device_path(cfg.camera_device.device);
  if (!camera_socket)
    return refuse(o.config + ": [camera_device] device = \"" + cfg.camera_device.device +
                  "\": the simulated rig serves cameras at sim:PATH only");
  const bool gpio_trigger = cfg.camera_device.trigger == "gpio";
  const auto gpio_socket = remote_device_path(cfg.gpio.chip);
  if ((gpio_trigger || !cfg.gpio.led_line.empty()) && !gpio_socket)
    return refuse(o.config + ": [gpio] chip = \"" + cfg.gpio.chip +
                  "\": the simulated rig serves GPIO chips at sim:PATH only");

  // The world, the scan the instrument will take of it, and the camera as
  // it really is on this rig (not as the configuration describes it).
  const auto t0 = std::chrono::steady_clock::now();
  auto world = std::make_shared<const Scene>(make_world(o.scene, o.seed));
  LaserTruth colour;
  const Scan scan = simulate_scan(*world, cfg.scanner, LaserOptions{}, o.seed, &colour, o.threads);
  std::mt19937 gen(o.seed * 7919u + 17u);
  RigTruth truth = draw_rig_truth(cfg, gen);
  truth.mount.yaw_deg += o.remount_deg[0];
  truth.mount.pitch_deg += o.remount_deg[1];
  truth.mount.roll_deg += o.remount_deg[2];
  const double vignetting = std::uniform_real_distribution<double>(0.15, 0.35)(gen);
  if (!o.truth_dir.empty()) {
    std::error_code ec;
    fs::create_directories(o.truth_dir, ec);
    if (ec) return refuse(o.truth_dir + ": cannot create: " + ec.message());
    if (!cv::imwrite((fs::path(o.truth_dir) / "texture.png").string(), colour.colour))
      return refuse(o.truth_dir + "/texture.png: cannot write");
    if (auto r = write_ptx((fs::path(o.truth_dir) / "scan.ptx").string(), {scan}); !r)
      return refuse(r.error().message);
  }
  auto camera_at = [truth](double pan_deg) {
    OpenCvCamera cam = truth.lens;
    const Eigen::Isometry3d pose = camera_from_laser(pan_deg, truth.mount);
    cam.R = pose.linear();
    cam.t = pose.translation();
    return cam;
  };
  // Automatic exposure and white balance settle differently for each view.
  FrameSource render = [=, seed = o.seed, threads = o.threads](double pan_deg) {
    std::mt19937 g(seed * 1000003u + uint32_t(std::lround(std::abs(pan_deg) * 1000)));
    std::normal_distribution<double> n(0, 1);
    auto clampN = [&](double s, double lim) { return std::clamp(s * n(g), -lim, lim); };
    PhotoEffects fx;
    fx.gain = std::exp(clampN(0.18, 0.4));
    fx.white_balance = {1 + clampN(0.03, 0.08), 1, 1 + clampN(0.03, 0.08)};
    fx.vignetting = vignetting;
    fx.seed = g();
    return render_photo(*world, camera_at(pan_deg), fx, threads);
  };

  LmsSimOptions lo;
  lo.line_rate_hz = o.line_rate_hz;
  lo.faults = o.faults;
  std::optional<PtyLine> pty;
  UniqueFd listener;
  std::string scanner_at;
  if (cfg.link.transport == "serial") {
    lo.baud = cfg.link.baud;
    auto line = PtyLine::create(cfg.link.device);
    if (!line) return refuse("[link] device " + line.error().message);
    pty.emplace(std::move(*line));
    scanner_at = "serial " + pty->link_path() + " (" + pty->slave_path() + ")";
  } else {
    auto fd = listen_tcp(cfg.link.address);
    if (!fd) return refuse("[link] address: " + fd.error().message);
    listener = std::move(*fd);
    scanner_at = "tcp " + cfg.link.address;
  }
  LmsSimulator scanner(scan, lo);

  V4l2SimOptions vo;
  vo.path = cfg.camera_device.device;
  vo.sizes = {{cfg.camera.width, cfg.camera.height}, {cfg.camera.width / 2, cfg.camera.height / 2}};
  vo.seed = o.seed;
  V4l2SimDevice camera(render, vo);
  camera.set_trigger_mode(gpio_trigger);
  camera.set_pan_source([&scanner](auto t) { return scanner.head_deg_at(t); });
  const std::string truth_dir = o.truth_dir;
  camera.on_frame([&camera_at, truth_dir](uint32_t sequence, double pan_deg) {
    if (truth_dir.empty()) return;
    char name[48];
    std::snprintf(name, sizeof name, "frame-%06u.json", sequence);
    if (auto r = write_truth_json((fs::path(truth_dir) / name).string(), camera_at(pan_deg)); !r)
      std::fprintf(stderr, "scanrig-sim rig: %s\n", r.error().message.c_str());
    std::ofstream log(fs::path(truth_dir) / "frames.jsonl", std::ios::app);
    log << "{\"sequence\": " << sequence << ", \"pan_deg\": " << std::setprecision(10) << pan_deg
        << ", \"truth\": \"" << name << "\"}\n";
  });

  std::vector<std::string> lines;
  if (!cfg.gpio.trigger_line.empty()) lines.push_back(cfg.gpio.trigger_line);
  if (!cfg.gpio.led_line.empty()) lines.push_back(cfg.gpio.led_line);
  SimGpioChip chip(cfg.gpio.chip, lines);
  std::atomic<int> triggers{0};
  if (!cfg.gpio.trigger_line.empty())
    chip.wire(cfg.gpio.trigger_line,
              [&, active_low = cfg.gpio.trigger_active_low](const Transition& t) {
                if (t.level == active_low) return;  // the trailing edge
                if (o.camera_quiet_after >= 0 && ++triggers > o.camera_quiet_after)
                  camera.go_quiet(true);
                camera.trigger();
              });

  // The camera and the chip on one socket or two.
  std::vector<std::unique_ptr<DeviceServer>> servers;
  const bool shared = gpio_socket && *gpio_socket == *camera_socket;
  auto s1 = DeviceServer::listen(*camera_socket, &camera, shared ? &chip : nullptr);
  if (!s1) return refuse(s1.error().message);
  servers.push_back(std::move(*s1));
  if (gpio_socket && !shared) {
    auto s2 = DeviceServer::listen(*gpio_socket, nullptr, &chip);
    if (!s2) return refuse(s2.error().message);
    servers.push_back(std::move(*s2));
  }

  std::thread serve([&] {
    if (pty)
      scanner.serve(*pty);
    else
      scanner.serve(listener.get());
  });

  std::printf(
      "simulated rig ready in %.1f s: %s scene, seed %u; scanner %d lines x %d points on %s at "
      "%.0f lines/s; camera %s (%s); gpio %s\n",
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(),
      o.scene == SceneKind::kFarmhouse ? "farmhouse" : "laboratory", o.seed, scan.cols, scan.rows,
      scanner_at.c_str(), o.line_rate_hz, cfg.camera_device.device.c_str(),
      gpio_trigger ? "triggered by GPIO" : "grabbed", gpio_socket ? cfg.gpio.chip.c_str() : "none");
  std::fflush(stdout);
  while (!stop) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  scanner.stop();
  serve.join();
  std::printf("simulated rig stopped: %d lines sent, %u frames made\n", scanner.lines_sent(),
              camera.frames_made());
  return 0;
}

int free_loopback_port() {
  const int s = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (s < 0) return 0;
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t n = sizeof a;
  const bool ok = ::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0 &&
                  ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &n) == 0;
  ::close(s);
  return ok ? ntohs(a.sin_port) : 0;
}

}  // namespace scanrig::sim
