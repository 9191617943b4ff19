// `scanrig register SCAN PHOTO -o OUTDIR`: one photo registered to one scan,
// with camera.yml, report.json and diagnostic pictures.
#pragma once

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <optional>
#include <ostream>
#include <string>

#include "config/rig_config.hpp"
#include "core/error.hpp"
#include "core/photo.hpp"
#include "core/registration.hpp"
#include "core/scan.hpp"
#include "core/session_rig.hpp"

namespace scanrig {

struct RegisterArgs {
  std::string scan, photo, out_dir;
  std::string rect;  // "x,y,w,h" in reflectance pixels
  std::optional<double> pan_deg;
  std::string config, intrinsics;
  int scan_index = 0;
  bool scan_edge_threshold = false;  // --edge-threshold scan
};

// One registration as `scanrig register` does it, on data already loaded:
// the start from the rectangle, else the pan angle (given, or from the
// photo's metadata when the rig is known), else a search of the panorama;
// the rig's lens and mount as priors. Writes camera.yml, report.json and the
// pictures into out_dir. Errors: bad input (the pan angle without a rig, an
// output folder that cannot be written).
struct RegisterInputs {
  std::optional<cv::Rect2d> rect;
  std::optional<double> pan_deg;
  std::optional<RigConfig> rig;
  // A calibrated lens (camera.yml without the pose): extrinsics only. One
  // that Tsai's single radial term cannot follow is taken out of the photo
  // first; camera.yml then carries the given lens.
  std::optional<OpenCvCamera> intrinsics;
  // The reflectance edges' threshold from the whole scan rather than the
  // registration's window (RegistrationOptions::reflectance_edge_high).
  bool scan_edge_threshold = false;
};
Result<RegistrationReport> register_with_rig(const Scan& scan, const Photo& photo,
                                             const RegisterInputs& in);
Result<RegistrationReport> register_and_write(const Scan& scan, const Photo& photo,
                                              const RegisterInputs& in, const std::string& out_dir);
// camera.yml, report.json and (unless told not to) the pictures of a
// registration with these inputs (register_and_write's second half).
Result<void> write_registration(const Scan& scan, const Photo& photo, const RegisterInputs& in,
                                const RegistrationReport& report, const std::string& out_dir,
                                bool pictures = true);
// The pictures alone (the paper's Figs. 3, 4 and 5: edges before and after,
// the re-projected red channel, the matches), into a folder that exists;
// the daemon draws them after the photo is in the preview.
void write_registration_pictures(const Scan& scan, const Photo& photo, const RegisterInputs& in,
                                 const RegistrationReport& report, const std::string& out_dir);

// The head's angle for a photo: given, or recorded beside it (photos/NN.json)
// when the rig is described and no rectangle is.
std::optional<double> pan_of(const Photo& photo, const RegisterInputs& in);

// A session's second pass (core/session_rig.hpp) over a photo that
// register_with_rig registered with these inputs: placed by the rig at its
// pan angle (pan_of) when it agrees with it. Nothing happens without one.
void place_by_session(const Scan& scan, const Photo& photo, const RegisterInputs& in,
                      const SessionRig& rig, RegistrationReport& report);
// The same for a photo not registered alone (the daemon, once it has a
// rig): a report with the pan angle's placement and, if the photo agrees,
// the rig's camera.
RegistrationReport place_by_session_alone(const Scan& scan, const Photo& photo,
                                          const RegisterInputs& in, const SessionRig& rig);

// One camera the registration weighed, as report.json lists it under
// "candidates" (the benchmark adds its error against the truth).
nlohmann::json candidate_json(const RegistrationReport::Candidate& c);

// Returns the exit code: 0 registered, 3 failed the quality gate, 2 bad input.
int run_register(const RegisterArgs& args, std::ostream& out, std::ostream& err);

}  // namespace scanrig
