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

// How the daemon reaches the hardware and keeps its sessions (scanrig.toml;
// a station's rig.toml leaves them out). Strings are checked here for form
// (a pixel format, a parity, an LED pattern) so that a mistake is named
// with its line at start-up, not when the device is opened.
struct ScannerLink {
  std::string transport = "tcp";                // tcp | serial
  std::string address = "192.168.0.234:20002";  // tcp: HOST:PORT
  std::string device = "/dev/ttyUSB0";          // serial; a /dev/serial/by-id/ link is followed
  int baud = 115200;
  int data_bits = 8;
  std::string parity = "none";  // none | odd | even
  int stop_bits = 1;
  std::string flow = "none";  // none | xonxoff | rtscts | dtrdsr
  bool operator==(const ScannerLink&) const = default;
};

struct CameraDevice {
  std::string device = "/dev/video0";
  std::string pixel_format = "mjpeg";  // mjpeg | yuyv
  double exposure_us = 0;              // 0: the camera's automatic exposure
  double gain = -1;                    // -1: the device's default
  std::string trigger = "grab";  // grab (V4L2 on demand) | gpio (a pulse on gpio.trigger_line)
  int timeout_ms = 2000;         // a frame not there by then is retried, then reported
  // From the trigger edge to the start of the exposure (the camera's data
  // sheet): a triggered shot's angle is the head's then.
  double trigger_delay_us = 0;
  bool operator==(const CameraDevice&) const = default;
};

struct GpioConfig {
  std::string chip = "gpiochip0";  // name, path, label or number
  std::string trigger_line;        // offset or name; empty: no trigger line
  std::string led_line;            // empty: no status LED
  bool trigger_active_low = false, led_active_low = false;
  int trigger_pulse_us = 1000;
  std::string led_idle = "on", led_scanning = "blink 500", led_error = "100 100 100 700";
  bool operator==(const GpioConfig&) const = default;
};

struct StorageConfig {
  std::string path = "/var/lib/scanrig";  // one directory per session under it
  std::string fsync = "interval";         // never | record | interval
  int fsync_interval_ms = 1000;
  bool operator==(const StorageConfig&) const = default;
};

struct ControlConfig {
  std::string socket = "/run/scanrig/control.sock";
  std::string group = "scanrig";  // may talk to the daemon
  int threads = 0;                // registration workers (0: cores - 1, at least 1)
  bool operator==(const ControlConfig&) const = default;
};

// What the daemon does with the photos as they come (scanrigd).
struct ProcessingConfig {
  std::string blend =
      "multiband";  // the final texture: average | rectangular | weighted | multiband
  std::string preview_blend = "weighted";  // the live preview (cheaper)
  double margin_deg = 2;  // lines beyond a photo's registration window before it is registered
  // Place photos by the rig fitted to the session's registered photos
  // (core/session_rig.hpp) once three agree; false: each photo alone.
  bool session_rig = true;
  // With session_rig: keep the rig a finished session measured
  // (STORAGE/rig.json) and start the next session with it (docs/daemon.md).
  bool carry_rig = true;
  bool operator==(const ProcessingConfig&) const = default;
};

struct RigConfig {
  ScannerConfig scanner;
  CameraConfig camera;
  CameraMount mount;
  PlanConfig plan;
  // The daemon's: the same file as scanrig.toml.
  ScannerLink link;
  CameraDevice camera_device;
  GpioConfig gpio;
  StorageConfig storage;
  ControlConfig control;
  ProcessingConfig processing;
};

Result<RigConfig> parse_rig_config(const std::string& text, const std::string& name);
Result<RigConfig> load_rig_config(const std::string& path);
// TOML with a comment per key; parse_rig_config(format_rig_config(c)) == c.
// The daemon's sections are written when they differ from their defaults
// (a station's rig.toml stays a description of the rig).
std::string format_rig_config(const RigConfig& config);

// A head angle (degrees, as the instrument reports it, which may wrap at
// +-180) as the frame's sweep counts it: within 180 degrees of the frame's
// middle, so that the angles of one frame increase without a jump.
double frame_angle_in_sweep(const ScannerConfig& scanner, double deg);

// Evenly spread pan angles covering the scan's azimuth span.
std::vector<double> spread_pan_positions(const ScannerConfig& scanner, int count);

}  // namespace scanrig
