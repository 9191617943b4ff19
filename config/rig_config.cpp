#include "config/rig_config.hpp"

#include <toml++/toml.h>

#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>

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
  o << "pan_deg = [";
  for (size_t i = 0; i < c.plan.pan_deg.size(); ++i) o << (i ? ", " : "") << c.plan.pan_deg[i];
  o << "]\n";
  return o.str();
}

std::vector<double> spread_pan_positions(const ScannerConfig& s, int count) {
  std::vector<double> out;
  for (int i = 0; i < count; ++i)
    out.push_back(s.azimuth_start_deg + s.azimuth_span_deg * (i + 0.5) / count);
  return out;
}

}  // namespace scanrig
