#include "config/rig_config.hpp"

#include <toml++/toml.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>

#include "drivers/camera.hpp"
#include "drivers/gpio.hpp"
#include "drivers/transport.hpp"

namespace scanrig {

namespace {

struct ConfigError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

std::string where(const std::string& file, const toml::source_region& src) {
  return file + ":" + std::to_string(src.begin.line);
}

// Reads the keys of one table, remembering which were used, so that any key
// left over is reported as unknown.
class TableReader {
 public:
  TableReader(const toml::table& table, std::string prefix, const std::string& file)
      : table_(table), prefix_(std::move(prefix)), file_(file) {}

  const toml::node* find(const std::string& key) {
    seen_.insert(key);
    return table_.get(key);
  }

  [[noreturn]] void error(const toml::node& node, const std::string& key,
                          const std::string& what) const {
    throw ConfigError(where(file_, node.source()) + ": key '" + prefix_ + key + "': " + what);
  }

  void number(const std::string& key, double& out, double lo, double hi) {
    const toml::node* n = find(key);
    if (!n) return;
    if (const auto* i = n->as_integer()) {
      out = static_cast<double>(i->get());
    } else if (const auto* f = n->as_floating_point()) {
      out = f->get();
    } else {
      error(*n, key, "must be a number");
    }
    if (!std::isfinite(out) || out < lo || out > hi)
      error(*n, key,
            "value " + std::to_string(out) + " is outside " + std::to_string(lo) + " .. " +
                std::to_string(hi));
  }

  void integer(const std::string& key, int& out, int lo, int hi) {
    const toml::node* n = find(key);
    if (!n) return;
    const auto* i = n->as_integer();
    if (!i) error(*n, key, "must be a whole number");
    if (i->get() < lo || i->get() > hi)
      error(*n, key,
            "value " + std::to_string(i->get()) + " is outside " + std::to_string(lo) + " .. " +
                std::to_string(hi));
    out = static_cast<int>(i->get());
  }

  void numbers(const std::string& key, std::vector<double>& out, size_t min_n, size_t max_n,
               double lo, double hi) {
    const toml::node* n = find(key);
    if (!n) return;
    const auto* a = n->as_array();
    if (!a) error(*n, key, "must be an array of numbers");
    if (a->size() < min_n || a->size() > max_n)
      error(*n, key,
            "must hold " + std::to_string(min_n) + " to " + std::to_string(max_n) +
                " numbers, has " + std::to_string(a->size()));
    out.clear();
    for (const toml::node& e : *a) {
      double v = 0;
      if (const auto* i = e.as_integer())
        v = static_cast<double>(i->get());
      else if (const auto* f = e.as_floating_point())
        v = f->get();
      else
        error(e, key, "every element must be a number");
      if (!std::isfinite(v) || v < lo || v > hi)
        error(e, key,
              "element " + std::to_string(v) + " is outside " + std::to_string(lo) + " .. " +
                  std::to_string(hi));
      out.push_back(v);
    }
  }

  void text(const std::string& key, std::string& out,
            const std::function<std::optional<std::string>(const std::string&)>& check = {}) {
    const toml::node* n = find(key);
    if (!n) return;
    const auto* v = n->as_string();
    if (!v) error(*n, key, "must be a string");
    if (check)
      if (auto why = check(v->get())) error(*n, key, *why);
    out = v->get();
  }

  void boolean(const std::string& key, bool& out) {
    const toml::node* n = find(key);
    if (!n) return;
    const auto* v = n->as_boolean();
    if (!v) error(*n, key, "must be true or false");
    out = v->get();
  }

  void finish() const {
    for (const auto& [k, v] : table_) {
      const std::string key(k.str());
      if (!seen_.contains(key))
        throw ConfigError(where(file_, v.source()) + ": unknown key '" + prefix_ + key + "'");
    }
  }

 private:
  const toml::table& table_;
  std::string prefix_;
  const std::string& file_;
  std::set<std::string> seen_;
};

RigConfig parse_tables(const toml::table& root, const std::string& file) {
  RigConfig c;
  TableReader top(root, "", file);
  auto section = [&](const char* name) -> const toml::table* {
    const toml::node* n = top.find(name);
    if (!n) return nullptr;
    const toml::table* t = n->as_table();
    if (!t) top.error(*n, name, "must be a table ([" + std::string(name) + "])");
    return t;
  };
  if (const toml::table* t = section("scanner")) {
    TableReader r(*t, "scanner.", file);
    r.integer("rows", c.scanner.rows, 2, 20000);
    r.integer("columns", c.scanner.columns, 2, 100000);
    r.number("azimuth_start_deg", c.scanner.azimuth_start_deg, -360, 360);
    r.number("azimuth_span_deg", c.scanner.azimuth_span_deg, 1, 360);
    r.number("elevation_min_deg", c.scanner.elevation_min_deg, -90, 90);
    r.number("elevation_max_deg", c.scanner.elevation_max_deg, -90, 90);
    r.finish();
    if (c.scanner.elevation_max_deg <= c.scanner.elevation_min_deg)
      throw ConfigError(
          where(file, t->source()) +
          ": key 'scanner.elevation_max_deg' must exceed 'scanner.elevation_min_deg'");
  }
  if (const toml::table* t = section("camera")) {
    TableReader r(*t, "camera.", file);
    r.integer("width", c.camera.width, 16, 20000);
    r.integer("height", c.camera.height, 16, 20000);
    r.number("focal_px", c.camera.focal_px, 10, 100000);
    r.finish();
  }
  if (const toml::table* t = section("mount")) {
    TableReader r(*t, "mount.", file);
    std::vector<double> off{c.mount.offset_m.x(), c.mount.offset_m.y(), c.mount.offset_m.z()};
    r.numbers("offset_m", off, 3, 3, -2, 2);
    c.mount.offset_m = {off[0], off[1], off[2]};
    r.number("yaw_deg", c.mount.yaw_deg, -180, 180);
    r.number("pitch_deg", c.mount.pitch_deg, -90, 90);
    r.number("roll_deg", c.mount.roll_deg, -180, 180);
    r.finish();
  }
  if (const toml::table* t = section("plan")) {
    TableReader r(*t, "plan.", file);
    r.numbers("pan_deg", c.plan.pan_deg, 1, 1000, -720, 720);
    r.finish();
  }
  auto one_of = [](std::initializer_list<const char*> names) {
    return [names](const std::string& v) -> std::optional<std::string> {
      std::string list;
      for (const char* n : names) {
        if (v == n) return std::nullopt;
        list += std::string(list.empty() ? "" : ", ") + n;
      }
      return "'" + v + "' is not one of " + list;
    };
  };
  auto error_of = [](auto parsed) -> std::optional<std::string> {
    if (parsed) return std::nullopt;
    return parsed.error().message;
  };
  if (const toml::table* t = section("link")) {
    TableReader r(*t, "link.", file);
    r.text("transport", c.link.transport, one_of({"tcp", "serial"}));
    r.text("address", c.link.address,
           [&](const std::string& v) { return error_of(parse_tcp_address(v)); });
    r.text("device", c.link.device, [](const std::string& v) -> std::optional<std::string> {
      if (v.empty() || v[0] != '/') return "must be an absolute path";
      return std::nullopt;
    });
    r.integer("baud", c.link.baud, 50, 4000000);
    r.integer("data_bits", c.link.data_bits, 5, 8);
    r.text("parity", c.link.parity,
           [&](const std::string& v) { return error_of(parse_parity(v)); });
    r.integer("stop_bits", c.link.stop_bits, 1, 2);
    r.text("flow", c.link.flow, [&](const std::string& v) { return error_of(parse_flow(v)); });
    r.finish();
  }
  if (const toml::table* t = section("camera_device")) {
    TableReader r(*t, "camera_device.", file);
    r.text("device", c.camera_device.device);
    r.text("pixel_format", c.camera_device.pixel_format,
           [&](const std::string& v) { return error_of(parse_pixel_format(v)); });
    r.number("exposure_us", c.camera_device.exposure_us, 0, 10e6);
    r.number("gain", c.camera_device.gain, -1, 1e6);
    r.text("trigger", c.camera_device.trigger, one_of({"grab", "gpio"}));
    r.integer("timeout_ms", c.camera_device.timeout_ms, 10, 600000);
    r.number("trigger_delay_us", c.camera_device.trigger_delay_us, 0, 1e6);
    r.finish();
  }
  if (const toml::table* t = section("gpio")) {
    TableReader r(*t, "gpio.", file);
    auto led = [&](const std::string& v) { return error_of(parse_led_pattern(v)); };
    r.text("chip", c.gpio.chip);
    r.text("trigger_line", c.gpio.trigger_line);
    r.text("led_line", c.gpio.led_line);
    r.boolean("trigger_active_low", c.gpio.trigger_active_low);
    r.boolean("led_active_low", c.gpio.led_active_low);
    r.integer("trigger_pulse_us", c.gpio.trigger_pulse_us, 1, 1000000);
    r.text("led_idle", c.gpio.led_idle, led);
    r.text("led_scanning", c.gpio.led_scanning, led);
    r.text("led_error", c.gpio.led_error, led);
    r.finish();
  }
  if (const toml::table* t = section("storage")) {
    TableReader r(*t, "storage.", file);
    r.text("path", c.storage.path, [](const std::string& v) -> std::optional<std::string> {
      if (v.empty() || v[0] != '/') return "must be an absolute path";
      return std::nullopt;
    });
    r.text("fsync", c.storage.fsync, one_of({"never", "record", "interval"}));
    r.integer("fsync_interval_ms", c.storage.fsync_interval_ms, 1, 3600000);
    r.finish();
  }
  if (const toml::table* t = section("control")) {
    TableReader r(*t, "control.", file);
    r.text("socket", c.control.socket, [](const std::string& v) -> std::optional<std::string> {
      if (v.empty() || v[0] != '/') return "must be an absolute path";
      if (v.size() > 107) return "is longer than a Unix socket path may be (107 bytes)";
      return std::nullopt;
    });
    r.text("group", c.control.group);
    r.integer("threads", c.control.threads, 0, 256);
    r.finish();
  }
  if (const toml::table* t = section("processing")) {
    TableReader r(*t, "processing.", file);
    // (one_of's list lives as long as the call it is written in.)
    r.text("blend", c.processing.blend,
           one_of({"average", "rectangular", "weighted", "multiband"}));
    r.text("preview_blend", c.processing.preview_blend,
           one_of({"average", "rectangular", "weighted", "multiband"}));
    r.number("margin_deg", c.processing.margin_deg, 0, 90);
    r.boolean("session_rig", c.processing.session_rig);
    r.boolean("carry_rig", c.processing.carry_rig);
    r.finish();
  }
  if (c.camera_device.trigger == "gpio" && c.gpio.trigger_line.empty())
    throw ConfigError(file +
                      ": key 'camera_device.trigger' is gpio but 'gpio.trigger_line' is empty");
  top.finish();
  return c;
}

}  // namespace

Result<RigConfig> parse_rig_config(const std::string& text, const std::string& name) {
  try {
    const toml::table root = toml::parse(text, std::string_view(name));
    return parse_tables(root, name);
  } catch (const toml::parse_error& e) {
    return fail(ErrorCode::kConfig, name + ":" + std::to_string(e.source().begin.line) + ": " +
                                        std::string(e.description()));
  } catch (const ConfigError& e) {
    return fail(ErrorCode::kConfig, e.what());
  }
}

Result<RigConfig> load_rig_config(const std::string& path) {
  std::ifstream f(path);
  if (!f) return fail(ErrorCode::kIo, path + ": cannot open for reading");
  std::stringstream ss;
  ss << f.rdbuf();
  return parse_rig_config(ss.str(), path);
}

std::string format_rig_config(const RigConfig& c) {
  std::ostringstream o;
  o.precision(17);
  o << "# scanrig rig description (docs/config.md explains every key).\n\n";
  o << "[scanner]\n";
  o << "rows = " << c.scanner.rows << "                # points per vertical line\n";
  o << "columns = " << c.scanner.columns << "            # lines per frame scan\n";
  o << "azimuth_start_deg = " << c.scanner.azimuth_start_deg
    << "   # pan angle of the first line (clockwise from +x, seen from above)\n";
  o << "azimuth_span_deg = " << c.scanner.azimuth_span_deg << "\n";
  o << "elevation_min_deg = " << c.scanner.elevation_min_deg << "\n";
  o << "elevation_max_deg = " << c.scanner.elevation_max_deg << "\n\n";
  o << "[camera]\n";
  o << "width = " << c.camera.width << "\n";
  o << "height = " << c.camera.height << "\n";
  o << "focal_px = " << c.camera.focal_px << "   # nominal focal length in pixels\n\n";
  o << "[mount]\n";
  o << "offset_m = [" << c.mount.offset_m.x() << ", " << c.mount.offset_m.y() << ", "
    << c.mount.offset_m.z() << "]   # camera centre: forward, right, up in the head frame\n";
  o << "yaw_deg = " << c.mount.yaw_deg << "     # + turns the camera right\n";
  o << "pitch_deg = " << c.mount.pitch_deg << "   # + tilts it up\n";
  o << "roll_deg = " << c.mount.roll_deg << "    # about the optical axis; 90 = on its side\n\n";
  o << "[plan]\n";
  if (c.plan.pan_deg.empty()) {
    o << "# pan_deg = [...]   # head angles of the photos (none planned)\n";
  } else {
    o << "pan_deg = [";
    for (size_t i = 0; i < c.plan.pan_deg.size(); ++i) o << (i ? ", " : "") << c.plan.pan_deg[i];
    o << "]\n";
  }
  auto q = [](const std::string& v) {
    std::string out = "\"";
    for (char ch : v) {
      if (ch == '"' || ch == '\\') out += '\\';
      out += ch;
    }
    return out + "\"";
  };
  auto b = [](bool v) { return v ? "true" : "false"; };
  const RigConfig d;
  if (!(c.link == d.link)) {
    o << "\n[link]   # how the daemon reaches the scanner\n";
    o << "transport = " << q(c.link.transport) << "   # tcp | serial\n";
    o << "address = " << q(c.link.address) << "\n";
    o << "device = " << q(c.link.device) << "\n";
    o << "baud = " << c.link.baud << "\n";
    o << "data_bits = " << c.link.data_bits << "\n";
    o << "parity = " << q(c.link.parity) << "\n";
    o << "stop_bits = " << c.link.stop_bits << "\n";
    o << "flow = " << q(c.link.flow) << "\n";
  }
  if (!(c.camera_device == d.camera_device)) {
    o << "\n[camera_device]\n";
    o << "device = " << q(c.camera_device.device) << "\n";
    o << "pixel_format = " << q(c.camera_device.pixel_format) << "   # mjpeg | yuyv\n";
    o << "exposure_us = " << c.camera_device.exposure_us << "   # 0: automatic\n";
    o << "gain = " << c.camera_device.gain << "   # -1: the device's default\n";
    o << "trigger = " << q(c.camera_device.trigger) << "   # grab | gpio\n";
    o << "timeout_ms = " << c.camera_device.timeout_ms << "\n";
    o << "trigger_delay_us = " << c.camera_device.trigger_delay_us
      << "   # trigger edge to exposure start\n";
  }
  if (!(c.gpio == d.gpio)) {
    o << "\n[gpio]\n";
    o << "chip = " << q(c.gpio.chip) << "\n";
    o << "trigger_line = " << q(c.gpio.trigger_line) << "\n";
    o << "led_line = " << q(c.gpio.led_line) << "\n";
    o << "trigger_active_low = " << b(c.gpio.trigger_active_low) << "\n";
    o << "led_active_low = " << b(c.gpio.led_active_low) << "\n";
    o << "trigger_pulse_us = " << c.gpio.trigger_pulse_us << "\n";
    o << "led_idle = " << q(c.gpio.led_idle) << "\n";
    o << "led_scanning = " << q(c.gpio.led_scanning) << "\n";
    o << "led_error = " << q(c.gpio.led_error) << "\n";
  }
  if (!(c.storage == d.storage)) {
    o << "\n[storage]\n";
    o << "path = " << q(c.storage.path) << "\n";
    o << "fsync = " << q(c.storage.fsync) << "   # never | record | interval\n";
    o << "fsync_interval_ms = " << c.storage.fsync_interval_ms << "\n";
  }
  if (!(c.control == d.control)) {
    o << "\n[control]\n";
    o << "socket = " << q(c.control.socket) << "\n";
    o << "group = " << q(c.control.group) << "\n";
    o << "threads = " << c.control.threads << "\n";
  }
  if (!(c.processing == d.processing)) {
    o << "\n[processing]\n";
    o << "blend = " << q(c.processing.blend)
      << "   # average | rectangular | weighted | multiband\n";
    o << "preview_blend = " << q(c.processing.preview_blend) << "\n";
    o << "margin_deg = " << c.processing.margin_deg << "\n";
    o << "session_rig = " << (c.processing.session_rig ? "true" : "false") << "\n";
    o << "carry_rig = " << (c.processing.carry_rig ? "true" : "false") << "\n";
  }
  return o.str();
}

double frame_angle_in_sweep(const ScannerConfig& s, double deg) {
  const double mid = s.azimuth_start_deg + s.azimuth_span_deg / 2;
  return mid + std::remainder(deg - mid, 360.0);
}

std::vector<double> spread_pan_positions(const ScannerConfig& s, int count) {
  std::vector<double> out;
  for (int i = 0; i < count; ++i)
    out.push_back(s.azimuth_start_deg + s.azimuth_span_deg * (i + 0.5) / count);
  return out;
}

}  // namespace scanrig
