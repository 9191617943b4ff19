// `scanrig info FILE`: what a scan, photo, camera or rig file holds.
#pragma once

#include <ostream>
#include <string>

namespace scanrig {

struct InfoOptions {
  std::string reflectance_png;  // for scans: also write the reflectance image here
};

// Prints a description to `out`; returns the process exit code (0, or 2 for
// bad input with the reason on `err`).
int print_info(const std::string& path, const InfoOptions& options, std::ostream& out,
               std::ostream& err);

}  // namespace scanrig
