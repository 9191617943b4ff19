// `scanrig register SCAN PHOTO -o OUTDIR`: one photo registered to one scan,
// with camera.yml, report.json and diagnostic pictures.
#pragma once

#include <optional>
#include <ostream>
#include <string>

namespace scanrig {

struct RegisterArgs {
  std::string scan, photo, out_dir;
  std::string rect;  // "x,y,w,h" in reflectance pixels
  std::optional<double> pan_deg;
  std::string config, intrinsics;
  int scan_index = 0;
};

// Returns the exit code: 0 registered, 3 failed the quality gate, 2 bad input.
int run_register(const RegisterArgs& args, std::ostream& out, std::ostream& err);

}  // namespace scanrig
