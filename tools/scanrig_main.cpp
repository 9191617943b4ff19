// scanrig: the offline tool.
#include <CLI/CLI.hpp>
#include <iostream>

#include "tools/info.hpp"
#include "tools/register.hpp"

int main(int argc, char** argv) {
  CLI::App app{"scanrig: offline registration, texturing and inspection of rig data"};
  app.require_subcommand(1);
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

  CLI11_PARSE(app, argc, argv);
  if (*info) return scanrig::print_info(file, info_opt, std::cout, std::cerr);
  if (*reg) {
    if (*pan_opt) ra.pan_deg = pan;
    return scanrig::run_register(ra, std::cout, std::cerr);
  }
  return 0;
}
