// The simulated rig (`scanrig-sim rig`): one simulated world, and the
// scanner, the camera and the GPIO chip that the daemon's configuration
// names, each served where that configuration says the daemon will look —
// the scanner on its TCP address or on a pseudo-terminal at its serial
// device path, the camera and the chip on the Unix sockets of their
// `sim:PATH` devices (drivers/remote/). The camera shows the world from
// where the scanner simulator's head points when its trigger edge arrives
// (or when it grabs a frame): the daemon never says what to render.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <string>

#include "simulators/lms_sim.hpp"
#include "simulators/worlds.hpp"

namespace scanrig::sim {

struct RigSimOptions {
  std::string config;  // the daemon's scanrig.toml
  uint32_t seed = 1;
  SceneKind scene = SceneKind::kLaboratory;
  double line_rate_hz = 20;  // the instrument's frame scan: one line per column
  // The instrument's clock is a crystal's, not the host's: its timer runs
  // 40 ppm slow unless told otherwise (slow is the side a smallest delay
  // cannot follow: the offset grows).
  LmsFaults faults = [] {
    LmsFaults f;
    f.clock_ppm = -40;
    return f;
  }();
  // The camera taken off the head and put back: turned by these (yaw,
  // pitch, roll, degrees) from the mount the seed draws, so that a rig
  // measured before no longer holds.
  std::array<double, 3> remount_deg{0, 0, 0};
  int camera_quiet_after = -1;  // frames the camera makes before it stops answering (-1: never)
  // Ground truth: texture.png, scan.ptx, and per frame frame-SEQ.json (the
  // camera) and a line of frames.jsonl (sequence, pan angle).
  std::string truth_dir;
  int threads = 0;  // rendering threads (0: all cores)
};

// Runs until `stop`; prints one line when everything is served. Returns a
// process exit code (2: the configuration cannot be served).
int run_rig(const RigSimOptions& options, const std::atomic<bool>& stop);

// A TCP port on 127.0.0.1 that nothing listens on at the moment, for a
// simulated rig's scanner address in tests and benchmarks; 0 if the system
// gives none. (Another process may take it before the rig binds it.)
int free_loopback_port();

}  // namespace scanrig::sim
