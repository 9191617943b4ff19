// What the scanner driver tests share: a small synthetic scan whose every
// value is known, and a guard that stops the simulator when a test ends early.
#pragma once

#include "core/scan.hpp"
#include "simulators/lms_sim.hpp"

namespace scanrig::testing {

inline Scan test_scan(int rows, int cols) {
  Scan s = Scan::allocate(rows, cols);
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      s.azimuth_rad(r, c) = static_cast<float>(-0.01 * c);
      s.elevation_rad(r, c) = static_cast<float>(0.6 - 0.02 * r);
      if ((r * 7 + c) % 13 == 0) continue;  // no return
      s.valid(r, c) = 1;
      s.range_m(r, c) = static_cast<float>(2 + 0.001 * (r * cols + c));
      s.reflectance(r, c) = static_cast<float>((r + c) % 100) / 100.f;
    }
  return s;
}

// Stops the simulator when a test ends early, before its thread is joined.
struct StopOnExit {
  sim::LmsSimulator& s;
  ~StopOnExit() { s.stop(); }
};

}  // namespace scanrig::testing
