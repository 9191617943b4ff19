// `scanrig texture` (registered photos -> texture map and textured model) and
// `scanrig process` (a whole station: register every photo, then texture).
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include "core/scan.hpp"
#include "core/texture.hpp"

namespace scanrig {

struct TextureArgs {
  std::string scan, out_dir;
  std::vector<std::string> cameras, photos;  // one camera.yml per photo, in order
  std::string blend = "multiband";
  int zoom = 1;
  int scan_index = 0;
  int threads = 0;
};

struct ProcessArgs {
  std::string station, out_dir;
  std::string blend = "multiband";
  int zoom = 1;
  int threads = 0;
  // Place the photos by the rig fitted to the session's registered photos
  // (core/session_rig.hpp); off: each photo's own registration stands.
  bool session = true;
  // A rig measured before (tools/learned_rig.hpp): empty, the station's
  // carried_rig.json when it has one; "none": not even that.
  std::string rig_file;
};

// What the texture outputs hold, for the report and the summary.
struct TextureOutputs {
  int vertices = 0, triangles = 0;
  double covered_fraction = 0;  // of the scan's returns
  double write_s = 0;
};

// Writes texture.png (the laser grid), texture_xN.png (zoomed), Fig. 8b's
// texture_borders.png, coverage.png, model.obj/.mtl, model.ply, model.glb
// and texture_report.json into out_dir.
Result<TextureOutputs> write_texture_outputs(const Scan& scan, const TextureBuilder& builder,
                                             const TextureResult& result,
                                             const TextureOptions& options,
                                             const std::string& out_dir);

// Exit codes: 0 done, 2 bad input, 3 no photo gave any colour.
int run_texture(const TextureArgs& args, std::ostream& out, std::ostream& err);
// Exit codes: 0 done, 2 bad input, 3 no photo registered.
int run_process(const ProcessArgs& args, std::ostream& out, std::ostream& err);

}  // namespace scanrig
