// A fuzz target for the LMS-Z210 codec in libFuzzer's form
// (LLVMFuzzerTestOneInput). Whatever the bytes, the decoder must not crash,
// must hold at most one unit's worth of undecided bytes, and may only return
// units that were in the input: a record it decodes re-encodes to bytes found
// in the input, a reply or message likewise. The command parser gets every
// <CR>-ended piece of the input.
//
// Built with -DSCANRIG_FUZZ=ON by a Clang that has libFuzzer (see
// docs/development.md), this file is the fuzzer. Otherwise it gets the main
// below, which runs the target on seeded random streams of valid units with
// damage, and on any files given: that is what ctest runs.
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <random>
#include <span>
#include <string>
#include <vector>

#include "drivers/lms_z210/codec.hpp"

namespace {

using namespace scanrig::lms;

bool contains(std::span<const uint8_t> hay, std::span<const uint8_t> needle) {
  return std::search(hay.begin(), hay.end(), needle.begin(), needle.end()) != hay.end();
}

[[noreturn]] void invented(const char* what) {
  std::fprintf(stderr, "codec fuzz: the decoder returned %s that was not in the input\n", what);
  std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::span<const uint8_t> in(data, size);
  Decoder d;
  // Feed in pieces whose sizes come from the data itself.
  size_t at = 0, step = size ? 1 + data[0] % 97 : 1;
  while (at < size) {
    const size_t n = std::min(step, size - at);
    d.feed(in.subspan(at, n));
    at += n;
    step = 1 + (step * 31 + data[at - 1]) % 4096;
    while (auto u = d.next()) {
      if (auto* r = std::get_if<LineRecord>(&*u)) {
        auto bytes = encode_line(*r);
        if (!bytes || !contains(in, *bytes)) invented("a line record");
      } else if (auto* rep = std::get_if<Reply>(&*u)) {
        const std::string s = encode_reply(*rep);
        if (!contains(in, std::span(reinterpret_cast<const uint8_t*>(s.data()), s.size())))
          invented("a reply");
      } else {
        const std::string s = encode_message(std::get<Message>(*u));
        if (!contains(in, std::span(reinterpret_cast<const uint8_t*>(s.data()), s.size())))
          invented("a message");
      }
    }
    if (d.buffered() > kHeaderBytes + size_t(kMaxPoints) * 11 + kCrcBytes + 4096) {
      std::fprintf(stderr, "codec fuzz: the decoder holds %zu undecided bytes\n", d.buffered());
      std::abort();
    }
  }
  // The command parser, on each <CR>-ended piece.
  const std::string text(reinterpret_cast<const char*>(data), size);
  for (size_t b = 0, e; (e = text.find('\r', b)) != std::string::npos; b = e + 1) {
    auto c = parse_command(std::string_view(text).substr(b, e - b));
    if (!c) continue;
    auto again = parse_command(encode_command(*c));
    if (!again || !(*again == *c)) std::abort();
  }
  return 0;
}

#ifndef SCANRIG_LIBFUZZER
// Streams of valid units, then damaged: bytes flipped, dropped, inserted.
int main(int argc, char** argv) {
  int runs = 0;
  for (int i = 1; i < argc; ++i) {
    std::ifstream f(argv[i], std::ios::binary);
    std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(f)), {});
    LLVMFuzzerTestOneInput(bytes.data(), bytes.size());
    ++runs;
  }
  if (argc > 1) {
    std::printf("%d files\n", runs);
    return 0;
  }
  std::mt19937 g(20261212);
  for (int run = 0; run < 30000; ++run) {
    std::vector<uint8_t> s;
    const int units = 1 + int(g() % 6);
    for (int u = 0; u < units; ++u) {
      const unsigned kind = g() % 4;
      if (kind == 0) {
        const std::string r = encode_reply({"ST", g() % 2 ? "" : "ERR:BUSY"});
        s.insert(s.end(), r.begin(), r.end());
      } else if (kind == 1) {
        const std::string m = encode_message({"ERROR:LOW_BATT"});
        s.insert(s.end(), m.begin(), m.end());
      } else {
        LineRecord r;
        r.line = g() % 2000;
        r.mask = uint8_t(1 | (g() % 16));
        const int n = 1 + int(g() % 60);
        r.line_points = uint16_t(n + g() % 20);
        r.first_point = uint16_t(g() % (r.line_points - n + 1));
        for (int k = 0; k < n; ++k) {
          r.range_mm.push_back(g());
          if (r.mask & kAmplitude) r.amplitude.push_back(uint16_t(g()));
          if (r.mask & kLineAngle) r.line_angle_ugon4.push_back(int32_t(g()));
          if (r.mask & kQuality) r.quality.push_back(uint8_t(g()));
        }
        auto b = encode_line(r);
        s.insert(s.end(), b->begin(), b->end());
      }
    }
    const int damage = int(g() % 8);
    for (int k = 0; k < damage && !s.empty(); ++k) {
      const size_t at = g() % s.size();
      switch (g() % 3) {
        case 0:
          s[at] ^= uint8_t(1 + g() % 255);
          break;
        case 1:
          s.erase(s.begin() + long(at));
          break;
        default:
          s.insert(s.begin() + long(at), uint8_t(g()));
          break;
      }
    }
    LLVMFuzzerTestOneInput(s.data(), s.size());
    ++runs;
  }
  std::printf("%d streams decoded, nothing invented\n", runs);
  return 0;
}
#endif
