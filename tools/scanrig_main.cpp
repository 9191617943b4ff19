// scanrig: the offline tool.
#include <CLI/CLI.hpp>
#include <iostream>

#include "core/command_line.hpp"
#include "core/memory.hpp"
#include "tools/info.hpp"
#include "tools/register.hpp"
#include "tools/texture.hpp"

int main(int argc, char** argv) {
  scanrig::keep_freed_image_memory();  // core/memory.hpp
  CLI::App app{"scanrig: offline registration, texturing and inspection of rig data"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "scanrig " SCANRIG_VERSION);
  auto* info = app.add_subcommand("info", "print what a scan, photo, camera or rig file holds");
  std::string file;
  scanrig::InfoOptions info_opt;
  info->add_option("FILE", file, "a .ptx, image, camera.yml, truth .json or .toml file")
      ->required();
  info->add_option("--reflectance-png", info_opt.reflectance_png,
                   "for a scan: write its reflectance image to this PNG");

  auto* reg = app.add_subcommand("register",
                                 "register a photo to a scan (camera.yml, report.json, pictures)");
  scanrig::RegisterArgs ra;
  double pan = 0;
  reg->add_option("SCAN", ra.scan, "structured scan (.ptx)")->required();
  reg->add_option("PHOTO", ra.photo, "colour photo (PNG/JPEG)")->required();
  reg->add_option("-o,--output", ra.out_dir, "output directory")->required();
  reg->add_option("--rect", ra.rect, "x,y,w,h: the photo's area in reflectance pixels");
  auto* pan_opt = reg->add_option("--pan-deg", pan, "head angle at capture (needs --config)");
  reg->add_option("--config", ra.config, "rig configuration (rig.toml / scanrig.toml)");
  reg->add_option("--intrinsics", ra.intrinsics,
                  "known intrinsics (camera.yml without pose): extrinsics only");
  reg->add_option("--scan-index", ra.scan_index, "which scan of a multi-scan PTX")
      ->capture_default_str();
  std::string edge_threshold = "window";
  reg->add_option("--edge-threshold", edge_threshold,
                  "the reflectance edges' threshold: from the registration's window, or from "
                  "the whole scan (always, when neither --rect nor a pan angle is given)")
      ->check(CLI::IsMember({"window", "scan"}))
      ->capture_default_str();

  auto* tex = app.add_subcommand(
      "texture", "re-project registered photos into the scan: texture map and textured model");
  scanrig::TextureArgs ta;
  tex->add_option("SCAN", ta.scan, "structured scan (.ptx)")->required();
  tex->add_option("PHOTO", ta.photos, "photos, in the order of their --camera files")->required();
  tex->add_option("--camera", ta.cameras, "camera.yml of a photo (once per photo, in order)")
      ->required()
      ->allow_extra_args(false);  // one file per --camera: the photos follow
  tex->add_option("-o,--output", ta.out_dir, "output directory")->required();
  tex->add_option("--blend", ta.blend, "average, rectangular, weighted (paper) or multiband")
      ->capture_default_str();
  tex->add_option("--zoom", ta.zoom, "texture cells per scan cell along each axis (1-8)")
      ->capture_default_str();
  tex->add_option("--scan-index", ta.scan_index, "which scan of a multi-scan PTX")
      ->capture_default_str();
  tex->add_option("--threads", ta.threads, "worker threads (0: one per core)")
      ->check(CLI::Range(0, 256))
      ->capture_default_str();

  auto* proc = app.add_subcommand(
      "process", "a station folder: register every photo, then texture (the offline pipeline)");
  scanrig::ProcessArgs pa;
  proc->add_option("STATIONDIR", pa.station, "station dataset (rig.toml, scan.ptx, photos/)")
      ->required();
  proc->add_option("-o,--output", pa.out_dir, "output directory")->required();
  proc->add_option("--blend", pa.blend, "average, rectangular, weighted (paper) or multiband")
      ->capture_default_str();
  proc->add_option("--zoom", pa.zoom, "texture cells per scan cell along each axis (1-8)")
      ->capture_default_str();
  proc->add_option("--threads", pa.threads, "photos registered at once (0: up to 2)")
      ->check(CLI::Range(0, 256))
      ->capture_default_str();
  proc->add_flag("!--no-session", pa.session,
                 "keep each photo's own registration (no rig fitted to the session's photos)");
  proc->add_option("--rig", pa.rig_file,
                   "a rig measured before (scanrigd's STORAGE/rig.json), placing the photos "
                   "unless they agree on one; by default the station's carried_rig.json if it has "
                   "one; none: not that either");

  if (const auto code = scanrig::parse_command_line(app, argc, argv)) return *code;
  if (*tex) return scanrig::run_texture(ta, std::cout, std::cerr);
  if (*proc) return scanrig::run_process(pa, std::cout, std::cerr);
  if (*info) return scanrig::print_info(file, info_opt, std::cout, std::cerr);
  if (*reg) {
    if (*pan_opt) ra.pan_deg = pan;
    ra.scan_edge_threshold = edge_threshold == "scan";
    return scanrig::run_register(ra, std::cout, std::cerr);
  }
  return 0;
}
