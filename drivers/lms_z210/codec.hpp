// The LMS-Z210 byte protocol (docs/protocol/lms-z210.md), without any port:
// commands and replies as text, line records as bytes, and a decoder that
// finds its way back after garbage or damage. Pure: bytes in, messages out.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "core/error.hpp"

namespace scanrig::lms {

// Data blocks of a point (the DM mask).
enum Block : uint8_t {
  kRange = 1,
  kAmplitude = 2,
  kLineAngle = 4,
  kQuality = 8,
};
constexpr int kMaxPoints = 1000;
constexpr size_t kHeaderBytes = 24, kCrcBytes = 4;
size_t point_bytes(uint8_t mask);

// A record carries a run of a line's points: the whole line, or a block of
// it (BK sets the block size), first_point counted from the top of the line.
struct LineRecord {
  uint32_t line = 0;              // number in the frame, from 0
  int32_t frame_angle_ugon4 = 0;  // head angle, 1e-4 gon
  uint32_t timer_10us = 0;        // at the record's first point
  uint16_t first_point = 0;
  uint16_t line_points = 0;  // points in the whole line (0 when encoding: the record's count)
  bool resent = false;       // sent again in answer to RL
  uint8_t mask = kRange | kAmplitude;
  std::vector<uint32_t> range_mm;         // 0: no return
  std::vector<uint16_t> amplitude;        // when the mask has it
  std::vector<int32_t> line_angle_ugon4;  // when the mask has it
  std::vector<uint8_t> quality;           // when the mask has it
  bool operator==(const LineRecord&) const = default;
};

// "*CMD" or "*CMD=VALUE".
struct Reply {
  std::string command, value;
  bool is_error() const { return value.rfind("ERR:", 0) == 0; }
  bool operator==(const Reply&) const = default;
};

// "mLEVEL:WHAT", e.g. mERROR:LOW_BATT; text is what follows the 'm'.
struct Message {
  std::string text;
  bool is_error() const { return text.rfind("ERROR:", 0) == 0; }
  bool operator==(const Message&) const = default;
};

using Unit = std::variant<LineRecord, Reply, Message>;

// Bytes of a line record. Errors: a record the protocol cannot carry (no
// or too many points, blocks missing for the mask).
Result<std::vector<uint8_t>> encode_line(const LineRecord& record);
std::string encode_reply(const Reply& reply);        // with <CR><LF>
std::string encode_message(const Message& message);  // with <CR><LF>

struct Command {
  std::string name;           // two upper-case letters
  std::vector<int64_t> args;  // decimal integers
  bool operator==(const Command&) const = default;
};
std::string encode_command(const Command& command);  // with <CR>
// One command line without its <CR>. Errors name what is wrong.
Result<Command> parse_command(std::string_view line);

struct DecoderStats {
  uint64_t bytes = 0;  // fed
  uint64_t records = 0, replies = 0, messages = 0;
  uint64_t skipped_bytes = 0;      // garbage between units
  uint64_t corrupted_records = 0;  // plausible header, bad CRC
};

// Streaming decoder: feed bytes as they come, take units out. Holds at most
// one unit's worth of undecided bytes beyond what it has been fed.
class Decoder {
 public:
  void feed(std::span<const uint8_t> bytes);
  void feed(std::string_view bytes) {
    feed(std::span(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size()));
  }
  // The next complete unit, or nullopt until more bytes arrive.
  std::optional<Unit> next();
  const DecoderStats& stats() const { return stats_; }
  size_t buffered() const { return buf_.size() - pos_; }

 private:
  void skip(size_t n);
  std::vector<uint8_t> buf_;
  size_t pos_ = 0;
  DecoderStats stats_;
};

}  // namespace scanrig::lms
