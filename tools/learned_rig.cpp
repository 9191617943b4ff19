#include "tools/learned_rig.hpp"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/atomic_file.hpp"

namespace scanrig {
namespace {

using nlohmann::json;
constexpr const char* kFormat = "scanrig learned rig";
constexpr int kVersion = 1;

json describe(const RigConfig& c) {
  return {
      {"camera",
       {{"width", c.camera.width}, {"height", c.camera.height}, {"focal_px", c.camera.focal_px}}},
      {"mount",
       {{"offset_m", {c.mount.offset_m.x(), c.mount.offset_m.y(), c.mount.offset_m.z()}},
        {"yaw_deg", c.mount.yaw_deg},
        {"pitch_deg", c.mount.pitch_deg},
        {"roll_deg", c.mount.roll_deg}}}};
}

// What of the configuration a rig depends on differs from `was` (empty: nothing).
std::string difference(const json& was, const RigConfig& c) {
  const json now = describe(c);
  for (const auto& [section, keys] : now.items())
    for (const auto& [key, value] : keys.items()) {
      const json* old =
          was.contains(section) && was[section].is_object() && was[section].contains(key)
              ? &was[section][key]
              : nullptr;
      const bool same =
          old && (value.is_array() ? *old == value
                                   : old->is_number() &&
                                         std::abs(old->get<double>() - value.get<double>()) < 1e-9);
      if (!same)
        return section + "." + key + " was " + (old ? old->dump() : "not recorded") + ", is " +
               value.dump();
    }
  return "";
}

// A finite number at `key` of `j`; `where` names it in the error.
Result<double> number(const json& j, const char* key, const std::string& where) {
  if (!j.is_object() || !j.contains(key) || !j[key].is_number() ||
      !std::isfinite(j[key].get<double>()))
    return fail(ErrorCode::kInvalidInput, where + ": key '" + key + "' must be a finite number");
  return j[key].get<double>();
}

}  // namespace

std::string learned_rig_path(const std::string& storage) { return storage + "/rig.json"; }
std::string carried_rig_path(const std::string& session_dir) {
  return session_dir + "/carried_rig.json";
}

Result<std::optional<LearnedRig>> load_learned_rig(const std::string& path, const RigConfig& config,
                                                   std::string* why) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) {
    if (why) *why = "no rig measured yet (" + path + ")";
    return std::nullopt;
  }
  std::ifstream in(path);
  if (!in) return fail(ErrorCode::kIo, path + ": cannot read");
  std::stringstream text;
  text << in.rdbuf();
  const json j = json::parse(text.str(), nullptr, false);
  // (json::value throws on a value of another type: every key is looked at first.)
  const auto is = [&](const char* key, auto test) { return j.contains(key) && (j[key].*test)(); };
  if (!j.is_object() || !is("format", &json::is_string) || j["format"] != kFormat)
    return fail(ErrorCode::kInvalidInput,
                path + ": not a learned rig (no \"format\": \"" + std::string(kFormat) + "\")");
  if (!is("version", &json::is_number_integer) || j["version"] != kVersion)
    return fail(ErrorCode::kInvalidInput,
                path + ": version " + (j.contains("version") ? j["version"].dump() : "missing") +
                    ", this daemon reads " + std::to_string(kVersion));
  if (!j.contains("measured_under") || !j["measured_under"].is_object())
    return fail(ErrorCode::kInvalidInput,
                path + ": no \"measured_under\" (the camera and mount it was measured with)");
  if (const std::string d = difference(j["measured_under"], config); !d.empty()) {
    if (why) *why = path + " was measured under another configuration: " + d;
    return std::nullopt;
  }
  LearnedRig out;
  if (is("session", &json::is_string)) out.session = j["session"];
  if (is("photos", &json::is_number_integer)) out.photos = j["photos"];
  const json h = is("camera_from_head", &json::is_object) ? j["camera_from_head"] : json::object();
  if (!h.contains("rotation") || !h["rotation"].is_array() || h["rotation"].size() != 9 ||
      !h.contains("translation_m") || !h["translation_m"].is_array() ||
      h["translation_m"].size() != 3)
    return fail(ErrorCode::kInvalidInput,
                path +
                    ": camera_from_head needs \"rotation\" (9 numbers, by rows) and "
                    "\"translation_m\" (3)");
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
  for (int k = 0; k < 9; ++k) {
    const json& v = h["rotation"][size_t(k)];
    if (!v.is_number()) return fail(ErrorCode::kInvalidInput, path + ": rotation: not a number");
    R(k / 3, k % 3) = v.get<double>();
  }
  for (int k = 0; k < 3; ++k) {
    const json& v = h["translation_m"][size_t(k)];
    if (!v.is_number())
      return fail(ErrorCode::kInvalidInput, path + ": translation_m: not a number");
    t(k) = v.get<double>();
  }
  if (!R.allFinite() || !t.allFinite() ||
      (R * R.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-6 || R.determinant() < 0)
    return fail(ErrorCode::kInvalidInput, path + ": camera_from_head.rotation is not a rotation");
  if (t.norm() > 10)
    return fail(ErrorCode::kInvalidInput, path + ": camera_from_head.translation_m is " +
                                              std::to_string(t.norm()) + " m from the head");
  out.rig.camera_from_head.linear() = R;
  out.rig.camera_from_head.translation() = t;
  const json l = is("lens", &json::is_object) ? j["lens"] : json::object();
  const std::string lw = path + ": lens";
  TsaiCamera& lens = out.rig.lens;
  auto f = number(l, "f", lw);
  auto kappa1 = number(l, "kappa1", lw);
  auto cx = number(l, "cx", lw);
  auto cy = number(l, "cy", lw);
  auto sx = number(l, "sx", lw);
  for (const auto* r : {&f, &kappa1, &cx, &cy, &sx})
    if (!*r) return std::unexpected(r->error());
  lens.width = config.camera.width;
  lens.height = config.camera.height;
  lens.f = *f;
  lens.kappa1 = *kappa1;
  lens.cx = *cx;
  lens.cy = *cy;
  lens.sx = *sx;
  if (lens.f < 0.5 * config.camera.focal_px || lens.f > 2 * config.camera.focal_px ||
      lens.sx < 0.9 || lens.sx > 1.1 || std::abs(lens.cx - lens.width / 2.0) > lens.width / 4.0 ||
      std::abs(lens.cy - lens.height / 2.0) > lens.height / 4.0)
    return fail(ErrorCode::kInvalidInput,
                path + ": the lens (f " + std::to_string(lens.f) + " px, centre " +
                    std::to_string(lens.cx) + ", " + std::to_string(lens.cy) +
                    ") is not one of a " + std::to_string(config.camera.width) + " x " +
                    std::to_string(config.camera.height) + " camera of about " +
                    std::to_string(config.camera.focal_px) + " px");
  return out;
}

Result<void> save_learned_rig(const std::string& path, const LearnedRig& learned,
                              const RigConfig& config) {
  const Eigen::Matrix3d& R = learned.rig.camera_from_head.linear();
  const Eigen::Vector3d& t = learned.rig.camera_from_head.translation();
  json rotation = json::array();
  for (int k = 0; k < 9; ++k) rotation.push_back(R(k / 3, k % 3));
  const TsaiCamera& lens = learned.rig.lens;
  const json j = {
      {"format", kFormat},
      {"version", kVersion},
      {"session", learned.session},
      {"photos", learned.photos},
      {"measured_under", describe(config)},
      {"camera_from_head", {{"rotation", rotation}, {"translation_m", {t.x(), t.y(), t.z()}}}},
      {"lens",
       {{"f", lens.f},
        {"kappa1", lens.kappa1},
        {"cx", lens.cx},
        {"cy", lens.cy},
        {"sx", lens.sx}}}};
  return replace_file(path, j.dump(1) + "\n");
}

}  // namespace scanrig
