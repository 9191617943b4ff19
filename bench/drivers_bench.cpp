// Driver figures that need no hardware: the LMS-Z210 codec's throughput on
// one core, clean and under garbage, against the instrument's real data
// rate (docs/protocol/lms-z210.md: 12 000 points/s). Prints a table, writes
// JSON. Usage: drivers_bench [--lines N] [--json FILE]
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "drivers/lms_z210/codec.hpp"

namespace {

using namespace scanrig::lms;
using Clock = std::chrono::steady_clock;

double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

}  // namespace

int main(int argc, char** argv) {
  int lines = 1850;
  std::string json_path = "bench-drivers.json";
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--lines")) lines = std::max(1, std::atoi(argv[i + 1]));
    if (!std::strcmp(argv[i], "--json")) json_path = argv[i + 1];
  }
  constexpr int kPoints = 444;
  constexpr double kRealPointsPerS = 12000;  // the instrument's measurement rate
  std::mt19937 g(1);
  std::vector<std::vector<uint8_t>> records;
  for (int l = 0; l < lines; ++l) {
    LineRecord r;
    r.line = static_cast<uint32_t>(l);
    r.mask = kRange | kAmplitude | kLineAngle | kQuality;
    for (int i = 0; i < kPoints; ++i) {
      r.range_mm.push_back(1000 + g() % 100000);
      r.amplitude.push_back(static_cast<uint16_t>(g()));
      r.line_angle_ugon4.push_back(static_cast<int32_t>(g() % 900000));
      r.quality.push_back(static_cast<uint8_t>(g()));
    }
    records.push_back(*encode_line(r));
  }
  nlohmann::json out = nlohmann::json::array();
  std::printf("LMS-Z210 codec, %d lines x %d points, full mask (%zu bytes per line), one core\n\n",
              lines, kPoints, records[0].size());
  std::printf("%-26s %10s %12s %14s %18s\n", "case", "MB/s", "lines/s", "x real rate",
              "intact decoded");
  const double line_bytes = double(records[0].size());
  // lines/s: the stream's bytes per second in lines' worth of bytes.
  auto row = [&](const char* name, double bytes, double s, const std::string& decoded) {
    const double lps = bytes / s / line_bytes, real_lps = kRealPointsPerS / kPoints;
    std::printf("%-26s %10.1f %12.0f %14.0f %18s\n", name, bytes / s / 1e6, lps, lps / real_lps,
                decoded.c_str());
    out.push_back({{"case", name},
                   {"mb_per_s", bytes / s / 1e6},
                   {"lines_per_s", lps},
                   {"times_real_rate", lps / real_lps},
                   {"intact_decoded", decoded}});
  };
  {
    // Encoding (the simulator's side).
    LineRecord r;
    r.mask = 15;
    r.range_mm.assign(kPoints, 1234);
    r.amplitude.assign(kPoints, 77);
    r.line_angle_ugon4.assign(kPoints, 100);
    r.quality.assign(kPoints, 3);
    size_t bytes = 0;
    const auto t0 = Clock::now();
    for (int l = 0; l < lines; ++l) {
      r.line = static_cast<uint32_t>(l);
      bytes += encode_line(r)->size();
    }
    row("encode", double(bytes), since(t0), "-");
  }
  for (double garbage : {0.0, 1e-3, 1e-2}) {
    std::vector<uint8_t> stream;
    std::uniform_real_distribution<double> U(0, 1);
    size_t intact = 0;
    for (const auto& rec : records) {
      bool hit = false;
      for (uint8_t b : rec) {
        if (garbage > 0 && U(g) < garbage) {
          stream.push_back(static_cast<uint8_t>(g()));
          hit = hit || &b != &rec.front();  // garbage inside the record damages it
        }
        stream.push_back(b);
      }
      intact += !hit;
    }
    // Three passes over the stream, 4 KiB reads as from a port.
    const int passes = 3;
    size_t decoded = 0;
    const auto t0 = Clock::now();
    for (int p = 0; p < passes; ++p) {
      Decoder d;
      for (size_t at = 0; at < stream.size(); at += 4096) {
        d.feed(std::span(stream.data() + at, std::min<size_t>(4096, stream.size() - at)));
        while (auto u = d.next()) decoded += std::holds_alternative<LineRecord>(*u);
      }
    }
    const double s = since(t0);
    char name[64];
    std::snprintf(name, sizeof name, "decode, garbage %.0e/byte", garbage);
    row(garbage > 0 ? name : "decode, clean", double(stream.size()) * passes, s,
        std::to_string(decoded / passes) + " of " + std::to_string(intact));
  }
  std::printf(
      "\n(real rate: %.0f points/s = %.1f lines/s of %d points; target: decoding at least "
      "100x that.\n Garbage is injected between any two bytes: inside a record it damages "
      "the record, which is\n dropped, counted and asked for again by the driver.)\n",
      kRealPointsPerS, kRealPointsPerS / kPoints, kPoints);
  std::ofstream(json_path) << out.dump(1) << "\n";
  return 0;
}
