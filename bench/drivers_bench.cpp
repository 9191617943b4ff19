// Driver figures that need no hardware: the LMS-Z210 codec's throughput on
// one core, clean and under garbage, against the instrument's real data
// rate (docs/protocol/lms-z210.md: 12 000 points/s). Prints a table, writes
// JSON. Usage: drivers_bench [--lines N] [--json FILE]
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/resource.h>
#include <sys/socket.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "drivers/lms_z210/codec.hpp"
#include "drivers/scanner.hpp"
#include "simulators/lms_sim.hpp"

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

  // End to end: the simulator serving a 1850 x 444 frame, the driver taking
  // every line, with garbage and two pulled cables; over loopback TCP (as
  // fast as read) and over a pty through libserialport at a baud rate.
  scanrig::Scan scan = scanrig::Scan::allocate(kPoints, lines);
  for (int r = 0; r < kPoints; ++r)
    for (int c = 0; c < lines; ++c) {
      scan.valid(r, c) = 1;
      scan.range_m(r, c) = 3.f + 0.001f * static_cast<float>((r * 31 + c) % 5000);
      scan.reflectance(r, c) = 0.5f;
      scan.azimuth_rad(r, c) = -0.003f * static_cast<float>(c);
      scan.elevation_rad(r, c) = 0.7f - 0.003f * static_cast<float>(r);
    }
  struct Case {
    const char* link;
    double garbage;
    int baud;  // pty only
    int lines;
  };
  std::vector<Case> cases;
  for (double garbage : {0.0, 1e-5, 1e-4, 1e-3}) cases.push_back({"tcp", garbage, 0, lines});
  const bool pty = std::getenv("LD_PRELOAD") && std::strstr(std::getenv("LD_PRELOAD"), "pty_shim");
  if (pty) {
    cases.push_back({"pty", 1e-3, 4000000, lines});
    cases.push_back({"pty", 0, 115200, std::min(lines, 60)});
  }
  std::printf(
      "\nEnd to end, %d x %d frame (fewer lines at 115200 baud), hang-ups after 1/3 and 2/3 of "
      "the lines sent:\n\n",
      lines, kPoints);
  std::printf("%-5s %8s %9s %6s %3s %10s %6s %8s %8s %5s %10s %6s %7s %8s %8s\n", "link", "baud",
              "garbage", "lines", "ok", "lines/s", "gaps", "resends", "restarts", "recon",
              "corrupted", "block", "time s", "CPU wall", "CPU real");
  nlohmann::json e2e = nlohmann::json::array();
  for (const Case& k : cases) {
    scanrig::sim::LmsSimOptions so;
    so.faults.garbage_per_byte = k.garbage;
    so.faults.drop_after_lines = {k.lines / 3, 2 * k.lines / 3};
    so.baud = k.baud;
    scanrig::sim::LmsSimulator simulator(scan, so);
    std::unique_ptr<scanrig::Transport> link;
    std::jthread server;
    scanrig::UniqueFd lfd;
    std::optional<scanrig::sim::PtyLine> line;
    if (std::string(k.link) == "tcp") {
      lfd.reset(::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0));
      sockaddr_in a{};
      a.sin_family = AF_INET;
      a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
      socklen_t len = sizeof a;
      if (::bind(lfd.get(), reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
          ::listen(lfd.get(), 4) != 0 ||
          ::getsockname(lfd.get(), reinterpret_cast<sockaddr*>(&a), &len) != 0)
        return 1;
      server = std::jthread([&] { simulator.serve(lfd.get()); });
      scanrig::TcpOptions to;
      to.port = ntohs(a.sin_port);
      link = scanrig::make_tcp_transport(to);
    } else {
      auto made = scanrig::sim::PtyLine::create("/tmp/scanrig-bench-" + std::to_string(::getpid()) +
                                                ".tty");
      if (!made) return 1;
      line.emplace(std::move(*made));
      server = std::jthread([&] { simulator.serve(*line); });
      scanrig::SerialOptions o;
      o.device = line->link_path();
      o.baud = k.baud;
      link = scanrig::make_serial_transport(o);
    }
    auto scanner = scanrig::make_lms_z210(std::move(link), {});
    scanrig::FrameConfig f;
    f.points = kPoints;
    f.lines = k.lines;
    rusage r0{}, r1{};
    getrusage(RUSAGE_THREAD, &r0);
    const auto t0 = Clock::now();
    int got = 0;
    bool in_order = true;
    if (scanner->configure(f) && scanner->start())
      while (!scanner->finished() && since(t0) < 300) {
        auto l = scanner->next_line(std::chrono::milliseconds(200));
        if (!l) break;
        if (*l) in_order = in_order && (*l)->line == uint32_t(got++);
      }
    const double s = since(t0);
    getrusage(RUSAGE_THREAD, &r1);
    simulator.stop();
    server = {};
    const double cpu = (r1.ru_utime.tv_sec - r0.ru_utime.tv_sec) +
                       (r1.ru_utime.tv_usec - r0.ru_utime.tv_usec) * 1e-6 +
                       (r1.ru_stime.tv_sec - r0.ru_stime.tv_sec) +
                       (r1.ru_stime.tv_usec - r0.ru_stime.tv_usec) * 1e-6;
    const auto& st = scanner->stats();
    // CPU per line at the instrument's real line rate, as a share of a core.
    const double real_share = cpu / std::max(1, got) * (kRealPointsPerS / kPoints);
    char gtxt[32];
    std::snprintf(gtxt, sizeof gtxt, "%.0e", k.garbage);
    const bool ok = got == k.lines && in_order;
    std::printf(
        "%-5s %8s %9s %6d %3s %10.0f %6llu %8llu %8llu %5llu %10llu %6u %7.2f %7.2f%% %7.2f%%\n",
        k.link, k.baud ? std::to_string(k.baud).c_str() : "-", k.garbage > 0 ? gtxt : "0", got,
        ok ? "yes" : "NO", got / s, (unsigned long long)st.gaps,
        (unsigned long long)st.resend_requests, (unsigned long long)st.restarts,
        (unsigned long long)st.reconnects, (unsigned long long)st.corrupted_records,
        st.block_points, s, 100 * cpu / s, 100 * std::min(1.0, real_share));
    e2e.push_back({{"link", k.link},
                   {"baud", k.baud},
                   {"garbage_per_byte", k.garbage},
                   {"lines_asked", k.lines},
                   {"lines", got},
                   {"in_order", in_order},
                   {"lines_per_s", got / s},
                   {"gaps", st.gaps},
                   {"resend_requests", st.resend_requests},
                   {"restarts", st.restarts},
                   {"duplicates", st.duplicates},
                   {"reconnects", st.reconnects},
                   {"corrupted", st.corrupted_records},
                   {"block_points", st.block_points},
                   {"seconds", s},
                   {"driver_cpu_share_of_wall", cpu / s},
                   {"driver_cpu_share_at_real_rate", real_share}});
  }
  if (!pty)
    std::printf(
        "\n(pty rows need tests/drivers/pty_shim preloaded: scripts/bench.sh drivers does it)\n");
  std::printf(
      "\n(CPU wall: the driver thread's CPU time over the run's time, a share of one core. CPU "
      "real: its CPU time per line times the instrument's real 27 lines/s, meaningful where "
      "the link is faster than that; at 115200 baud the link itself allows only about 2.3 "
      "lines/s.)\n");
  std::ofstream(json_path) << nlohmann::json{{"codec", out}, {"end_to_end", e2e}}.dump(1) << "\n";
  return 0;
}
