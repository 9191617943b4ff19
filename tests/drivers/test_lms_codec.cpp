// The LMS-Z210 codec: records, replies and messages round-trip; commands
// parse strictly; and under random damage every unit that arrived intact is
// decoded, in order, and nothing is invented.
#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "drivers/lms_z210/codec.hpp"

namespace scanrig::lms {
namespace {

LineRecord random_line(std::mt19937& g, uint32_t line, uint8_t mask, int points) {
  LineRecord r;
  r.line = line;
  r.mask = mask;
  r.frame_angle_ugon4 = static_cast<int32_t>(g() % 3700000) - 10000;
  r.timer_10us = g();
  // Some records are blocks of a longer line, some answer a resend.
  const int rest = g() % 3 == 0 ? static_cast<int>(g() % 60) : 0;
  r.line_points = static_cast<uint16_t>(std::min(kMaxPoints, points + rest));
  r.first_point = static_cast<uint16_t>(g() % (r.line_points - points + 1));
  r.resent = g() % 4 == 0;
  for (int i = 0; i < points; ++i) {
    r.range_mm.push_back(g() % 8 == 0 ? 0 : 500 + g() % 350000);
    if (mask & kAmplitude) r.amplitude.push_back(static_cast<uint16_t>(g()));
    if (mask & kLineAngle)
      r.line_angle_ugon4.push_back(static_cast<int32_t>(g() % 900000) - 450000);
    if (mask & kQuality) r.quality.push_back(static_cast<uint8_t>(g()));
  }
  return r;
}

std::vector<Unit> decode_all(Decoder& d) {
  std::vector<Unit> out;
  while (auto u = d.next()) out.push_back(std::move(*u));
  return out;
}

TEST(LmsCodec, RecordsRepliesAndMessagesRoundTripInEveryMask) {
  std::mt19937 g(1);
  Decoder d;
  std::vector<LineRecord> sent;
  for (uint8_t mask : {1, 3, 5, 7, 9, 15}) {
    sent.push_back(random_line(g, mask, mask, 1 + mask * 37));
    auto bytes = encode_line(sent.back());
    ASSERT_TRUE(bytes);
    EXPECT_EQ(bytes->size(), kHeaderBytes + sent.back().range_mm.size() * point_bytes(mask) + 4);
    d.feed(*bytes);
  }
  d.feed(encode_reply({"SS", "SCANNING,12,1234"}));
  d.feed(encode_reply({"ST", ""}));
  d.feed(encode_message({"ERROR:LOW_BATT"}));
  const auto units = decode_all(d);
  ASSERT_EQ(units.size(), sent.size() + 3);
  for (size_t i = 0; i < sent.size(); ++i) EXPECT_EQ(std::get<LineRecord>(units[i]), sent[i]);
  EXPECT_EQ(std::get<Reply>(units[sent.size()]), (Reply{"SS", "SCANNING,12,1234"}));
  EXPECT_EQ(std::get<Reply>(units[sent.size() + 1]), (Reply{"ST", ""}));
  EXPECT_TRUE(std::get<Message>(units[sent.size() + 2]).is_error());
  EXPECT_EQ(d.stats().skipped_bytes, 0u);
  EXPECT_EQ(d.buffered(), 0u);
}

TEST(LmsCodec, WaitsForTheRestOfAUnitFedByteByByte) {
  std::mt19937 g(2);
  const LineRecord r = random_line(g, 7, 15, 444);
  const auto bytes = *encode_line(r);
  Decoder d;
  for (size_t i = 0; i + 1 < bytes.size(); ++i) {
    d.feed(std::span(&bytes[i], 1));
    ASSERT_FALSE(d.next()) << "decoded before byte " << i + 1 << " of " << bytes.size();
  }
  d.feed(std::span(&bytes.back(), 1));
  const auto u = d.next();
  ASSERT_TRUE(u);
  EXPECT_EQ(std::get<LineRecord>(*u), r);
}

TEST(LmsCodec, RefusesRecordsTheProtocolCannotCarry) {
  LineRecord r;
  EXPECT_FALSE(encode_line(r));  // no points
  r.range_mm.assign(kMaxPoints + 1, 1);
  EXPECT_FALSE(encode_line(r));
  r.range_mm.assign(10, 1);
  r.mask = kRange | kAmplitude;
  const auto e = encode_line(r);  // amplitude missing
  ASSERT_FALSE(e);
  EXPECT_NE(e.error().message.find("wrong length"), std::string::npos);
  r.mask = kAmplitude;  // no range block
  r.amplitude.assign(10, 1);
  EXPECT_FALSE(encode_line(r));
  r.mask = kRange | kAmplitude;
  r.line_points = 12;
  r.first_point = 3;  // points 3..12 of a 12-point line
  const auto beyond = encode_line(r);
  ASSERT_FALSE(beyond);
  EXPECT_NE(beyond.error().message.find("beyond the line's 12"), std::string::npos);
  r.first_point = 2;
  EXPECT_TRUE(encode_line(r));
}

TEST(LmsCodec, CommandsParseStrictly) {
  const Command c{"FS", {0, 3700000, 1850}};
  EXPECT_EQ(encode_command(c), "FS0,3700000,1850\r");
  EXPECT_EQ(*parse_command(encode_command(c)), c);
  EXPECT_EQ(*parse_command("SP"), (Command{"SP", {}}));
  EXPECT_EQ(*parse_command("PA-1250"), (Command{"PA", {-1250}}));
  for (const char* bad :
       {"", "s", "sp", "S1", "FS1,,2", "FS1,", "FS1;2", "ST x", "FS99999999999999999999999"})
    EXPECT_FALSE(parse_command(bad)) << bad;
  EXPECT_FALSE(parse_command(std::string(65, 'A')));
}

// Property: a stream of records, replies and messages with garbage inserted,
// bytes flipped and bytes dropped, fed in random chunks. Every unit whose
// bytes arrived untouched is decoded, in order; every decoded unit is one
// that was sent; damaged records are counted.
TEST(LmsCodec, UnderRandomDamageDecodesEveryIntactUnitAndInventsNothing) {
  for (uint32_t seed = 1; seed <= 20; ++seed) {
    std::mt19937 g(seed);
    std::vector<Unit> sent;
    std::vector<bool> intact;
    std::vector<uint8_t> stream;
    std::uniform_real_distribution<double> U(0, 1);
    const double garbage_rate = seed % 2 ? 1e-3 : 2e-2;
    auto garbage = [&] {
      // Garbage that looks like the start of units: the nastiest kind.
      static const uint8_t starts[] = {0xA5, 0x5A, '*', 'm', '\r', '\n', 'A'};
      const int n = 1 + static_cast<int>(g() % 6);
      for (int i = 0; i < n; ++i)
        stream.push_back(g() % 2 ? starts[g() % sizeof starts] : static_cast<uint8_t>(g()));
    };
    for (uint32_t line = 0; line < 300; ++line) {
      std::vector<uint8_t> bytes;
      if (g() % 10 == 0) {
        const Reply r{"SS", "SCANNING," + std::to_string(line)};
        const std::string s = encode_reply(r);
        bytes.assign(s.begin(), s.end());
        sent.emplace_back(r);
      } else if (g() % 20 == 0) {
        const Message m{"WARN:TEMP_HIGH," + std::to_string(line)};
        const std::string s = encode_message(m);
        bytes.assign(s.begin(), s.end());
        sent.emplace_back(m);
      } else {
        const LineRecord r =
            random_line(g, line, g() % 2 ? 15 : 3, 1 + static_cast<int>(g() % 444));
        bytes = *encode_line(r);
        sent.emplace_back(r);
      }
      bool ok = true;
      if (U(g) < 0.1) {  // damage inside this unit: flip, drop or insert
        const size_t at = g() % bytes.size();
        const int kind = static_cast<int>(g() % 3);
        if (kind == 0)
          bytes[at] ^= static_cast<uint8_t>(1 + g() % 255);
        else if (kind == 1)
          bytes.erase(bytes.begin() + static_cast<std::ptrdiff_t>(at));
        else
          bytes.insert(bytes.begin() + static_cast<std::ptrdiff_t>(at), static_cast<uint8_t>(g()));
        ok = false;
      }
      intact.push_back(ok);
      stream.insert(stream.end(), bytes.begin(), bytes.end());
      if (U(g) < garbage_rate * 400) garbage();
    }
    // The stream goes on after the last unit (a damaged header near the end
    // may claim bytes that would otherwise never come).
    stream.insert(stream.end(), kHeaderBytes + kMaxPoints * point_bytes(15) + kCrcBytes, 0);
    Decoder d;
    std::vector<Unit> got;
    for (size_t at = 0; at < stream.size();) {
      const size_t n = std::min(stream.size() - at, size_t{1} + g() % 3000);
      d.feed(std::span(stream.data() + at, n));
      at += n;
      while (auto u = d.next()) got.push_back(std::move(*u));
    }
    // Match decoded units to sent ones, in order. A damaged ASCII unit may
    // still read as a well-formed one (ASCII carries no checksum: the driver
    // checks that a reply echoes its command); a record never can.
    size_t k = 0;
    int intact_count = 0, matched_intact = 0, damaged_ascii = 0, unmatched_ascii = 0;
    for (size_t i = 0; i < sent.size(); ++i) {
      intact_count += intact[i];
      damaged_ascii += !intact[i] && !std::holds_alternative<LineRecord>(sent[i]);
    }
    for (const Unit& u : got) {
      size_t j = k;
      while (j < sent.size() && !(sent[j] == u)) ++j;
      if (j == sent.size()) {
        ASSERT_FALSE(std::holds_alternative<LineRecord>(u))
            << "seed " << seed << ": decoded a line record that was never sent";
        ++unmatched_ascii;
        continue;
      }
      matched_intact += intact[j];
      k = j + 1;
    }
    EXPECT_EQ(matched_intact, intact_count) << "seed " << seed;
    EXPECT_LE(unmatched_ascii, damaged_ascii) << "seed " << seed;
    EXPECT_GT(d.stats().skipped_bytes, 0u);
    EXPECT_GT(d.stats().corrupted_records, 0u) << "seed " << seed;
  }
}

}  // namespace
}  // namespace scanrig::lms
