// The rig's configuration (the daemon's scanrig.toml; a station's rig.toml is
// the same format): what a field engineer writes about the scanner, the
// camera and its mount, and the photo plan. Loading is strict: an unknown
// key, a wrong type or an impossible value is an error naming file, line and key.
#pragma once

#include <string>
#include <vector>

#include "core/camera.hpp"
#include "core/error.hpp"

namespace scanrig {

struct ScannerConfig {
  int rows = 444;                 // points per line (paper: 444)
  int columns = 1850;             // lines per frame (paper: 1850)
  double azimuth_start_deg = 0;   // pan angle of the first line, clockwise from +x
  double azimuth_span_deg = 333;  // LMS-Z210 frame range
  double elevation_min_deg = -40;
  double elevation_max_deg = 40;  // LMS-Z210: 80 degrees line scan
};

struct CameraConfig {
  int width = 1536;
  int height = 1024;
  double focal_px = 1400;  // nominal, from the lens and sensor data sheets
};

struct PlanConfig {
  std::vector<double> pan_deg;  // head angles at which photos are taken
};

struct RigConfig {
  ScannerConfig scanner;
  CameraConfig camera;
  CameraMount mount;
  PlanConfig plan;
};

Result<RigConfig> parse_rig_config(const std::string& text, const std::string& name);
Result<RigConfig> load_rig_config(const std::string& path);
// TOML with a comment per key; parse_rig_config(format_rig_config(c)) == c.
std::string format_rig_config(const RigConfig& config);

// Evenly spread pan angles covering the scan's azimuth span.
std::vector<double> spread_pan_positions(const ScannerConfig& scanner, int count);

}  // namespace scanrig
