// scanrig: the offline tool.
#include <CLI/CLI.hpp>
#include <iostream>

#include "tools/info.hpp"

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
  CLI11_PARSE(app, argc, argv);
  if (*info) return scanrig::print_info(file, info_opt, std::cout, std::cerr);
  return 0;
}
