// scanrig-sim: simulators. `station` writes a dataset with ground truth.
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <filesystem>

#include "simulators/station.hpp"

int main(int argc, char** argv) {
  using namespace scanrig;
  CLI::App app{"scanrig-sim: simulated hardware and worlds for scanrig"};
  app.require_subcommand(1);

  auto* station =
      app.add_subcommand("station", "write a simulated station dataset with ground truth");
  sim::StationOptions opt;
  std::string out_dir, scene = "laboratory", mount = "landscape";
  station->add_option("--seed", opt.seed, "world and noise seed")->capture_default_str();
  station->add_option("--photos", opt.photos, "photos, spread over the scan")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  station->add_option("--scene", scene, "laboratory | farmhouse")
      ->check(CLI::IsMember({"laboratory", "farmhouse"}))
      ->capture_default_str();
  station->add_option("--mount", mount, "landscape | portrait | sideways")
      ->check(CLI::IsMember({"landscape", "portrait", "sideways"}))
      ->capture_default_str();
  station->add_option("--rows", opt.scanner.rows, "scan rows")
      ->check(CLI::Range(8, 4000))
      ->capture_default_str();
  station->add_option("--cols", opt.scanner.columns, "scan columns")
      ->check(CLI::Range(8, 20000))
      ->capture_default_str();
  station->add_option("--span-deg", opt.scanner.azimuth_span_deg, "azimuth span of the frame scan")
      ->check(CLI::Range(10.0, 360.0))
      ->capture_default_str();
  station->add_option("--threads", opt.threads, "worker threads (0: all cores)")
      ->capture_default_str();
  station->add_option("--only-photos", opt.only_photos,
                      "render and write just these photos of the plan (e.g. --only-photos 1 2)");
  station->add_option("-o,--output", out_dir, "output directory")->required();

  CLI11_PARSE(app, argc, argv);

  if (*station) {
    opt.scene = scene == "farmhouse" ? sim::SceneKind::kFarmhouse : sim::SceneKind::kLaboratory;
    opt.mount = mount == "portrait"   ? sim::MountKind::kPortrait
                : mount == "sideways" ? sim::MountKind::kSideways
                                      : sim::MountKind::kLandscape;
    const auto t0 = std::chrono::steady_clock::now();
    const sim::Station st = sim::simulate_station(opt);
    const auto t1 = std::chrono::steady_clock::now();
    if (auto r = sim::write_station(st, out_dir); !r) {
      std::fprintf(stderr, "scanrig-sim: %s\n", r.error().message.c_str());
      return 2;
    }
    const auto t2 = std::chrono::steady_clock::now();
    std::printf("station %s: %s scene, seed %u, %d x %d scan (%d returns), %zu photos %dx%d (%s)\n",
                out_dir.c_str(), scene.c_str(), opt.seed, st.scan.rows, st.scan.cols,
                st.scan.valid_count(), st.shots.size(), st.nominal.camera.width,
                st.nominal.camera.height, mount.c_str());
    std::printf("simulated in %.1f s, written in %.1f s\n",
                std::chrono::duration<double>(t1 - t0).count(),
                std::chrono::duration<double>(t2 - t1).count());
  }
  return 0;
}
