// Foundation figures: how long a default station takes to simulate and
// write, and how long its PTX takes to read. Prints a table (median of N
// runs) and writes JSON. Usage: foundation_bench [--runs N] [--json FILE]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "core/ptx.hpp"
#include "simulators/station.hpp"

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  int runs = 3;
  std::string json_path = "bench-foundation.json";
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string a = argv[i];
    if (a == "--runs")
      runs = std::max(1, std::atoi(argv[i + 1]));
    else if (a == "--json")
      json_path = argv[i + 1];
  }
  using namespace scanrig;
  const std::string dir =
      (std::filesystem::temp_directory_path() / "scanrig_bench_station").string();
  struct Row {
    std::string what;
    std::vector<double> t;
  };
  std::vector<Row> rows;
  for (auto kind : {sim::SceneKind::kLaboratory, sim::SceneKind::kFarmhouse}) {
    const std::string name = kind == sim::SceneKind::kLaboratory ? "laboratory" : "farmhouse";
    Row simulate{"simulate 12-photo " + name + " station", {}};
    Row write{"write it (PTX + 12 PNG)", {}};
    Row read{"read its 1850 x 444 PTX", {}};
    for (int r = 0; r < runs; ++r) {
      sim::StationOptions opt;
      opt.seed = 100 + r;
      opt.scene = kind;
      auto t0 = std::chrono::steady_clock::now();
      const sim::Station st = sim::simulate_station(opt);
      simulate.t.push_back(seconds_since(t0));
      t0 = std::chrono::steady_clock::now();
      if (!sim::write_station(st, dir)) return 1;
      write.t.push_back(seconds_since(t0));
      t0 = std::chrono::steady_clock::now();
      auto scans = read_ptx(dir + "/scan.ptx");
      read.t.push_back(seconds_since(t0));
      if (!scans) return 1;
    }
    rows.push_back(simulate);
    rows.push_back(write);
    rows.push_back(read);
  }
  std::filesystem::remove_all(dir);
  std::printf("%-40s %10s %10s %10s\n", "step", "median s", "min s", "max s");
  nlohmann::json j = nlohmann::json::array();
  for (const Row& r : rows) {
    const auto [lo, hi] = std::minmax_element(r.t.begin(), r.t.end());
    std::printf("%-40s %10.2f %10.2f %10.2f\n", r.what.c_str(), median(r.t), *lo, *hi);
    j.push_back({{"step", r.what},
                 {"median_s", median(r.t)},
                 {"min_s", *lo},
                 {"max_s", *hi},
                 {"runs", r.t.size()}});
  }
  std::printf("(%d runs each, %u hardware threads)\n", runs, std::thread::hardware_concurrency());
  std::ofstream(json_path) << j.dump(1) << "\n";
  return 0;
}
