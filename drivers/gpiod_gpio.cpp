// GPIO through libgpiod v1. Lines are requested from a chip shared by every
// line taken from it, so the chip stays open while any line is held.
#include "drivers/gpio.hpp"

#include <gpiod.h>

#include <cerrno>
#include <cstring>

namespace scanrig {

namespace {

struct ChipCloser {
  void operator()(gpiod_chip* c) const { gpiod_chip_close(c); }
};
using ChipPtr = std::shared_ptr<gpiod_chip>;

std::string why(int e = errno) { return std::strerror(e); }

class GpiodLine {
 public:
  GpiodLine(ChipPtr chip, gpiod_line* line, std::string name)
      : chip_(std::move(chip)), line_(line), name_(std::move(name)) {}
  ~GpiodLine() { gpiod_line_release(line_); }
  GpiodLine(const GpiodLine&) = delete;
  GpiodLine& operator=(const GpiodLine&) = delete;

 protected:
  ChipPtr chip_;
  gpiod_line* line_;
  std::string name_;
};

class GpiodOutput final : public OutputLine, GpiodLine {
 public:
  using GpiodLine::GpiodLine;
  std::string describe() const override { return name_; }
  Result<void> set(bool active) override {
    if (gpiod_line_set_value(line_, active ? 1 : 0) != 0)
      return fail(ErrorCode::kIo, name_ + ": cannot set: " + why());
    return {};
  }
};

class GpiodInput final : public InputLine, GpiodLine {
 public:
  using GpiodLine::GpiodLine;
  std::string describe() const override { return name_; }
  Result<std::optional<EdgeEvent>> wait_edge(std::chrono::milliseconds timeout) override {
    timespec ts{};
    ts.tv_sec = static_cast<time_t>(timeout.count() / 1000);
    ts.tv_nsec = static_cast<long>(timeout.count() % 1000) * 1000000L;
    const int r = gpiod_line_event_wait(line_, &ts);
    if (r < 0) return fail(ErrorCode::kIo, name_ + ": waiting for an edge: " + why());
    if (r == 0) return std::optional<EdgeEvent>{};
    gpiod_line_event ev{};
    if (gpiod_line_event_read(line_, &ev) != 0)
      return fail(ErrorCode::kIo, name_ + ": reading the edge: " + why());
    EdgeEvent e;
    e.rising = ev.event_type == GPIOD_LINE_EVENT_RISING_EDGE;
    // The v1 uAPI stamps events with CLOCK_MONOTONIC (Linux 5.7 and later).
    e.when = std::chrono::steady_clock::time_point(std::chrono::seconds(ev.ts.tv_sec) +
                                                   std::chrono::nanoseconds(ev.ts.tv_nsec));
    return std::optional<EdgeEvent>(e);
  }
};

class GpiodChip final : public Gpio {
 public:
  GpiodChip(ChipPtr chip, std::string name) : chip_(std::move(chip)), name_(std::move(name)) {}
  std::string describe() const override { return "gpio " + name_; }

  Result<std::unique_ptr<OutputLine>> output(const LineRequest& q, bool initial) override {
    auto line = find(q.line);
    if (!line) return std::unexpected(line.error());
    const int flags = q.active_low ? GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW : 0;
    if (gpiod_line_request_output_flags(*line, q.consumer.c_str(), flags, initial ? 1 : 0) != 0)
      return fail(ErrorCode::kIo, name(q) + ": cannot request as output: " + why());
    return std::unique_ptr<OutputLine>(std::make_unique<GpiodOutput>(chip_, *line, name(q)));
  }

  Result<std::unique_ptr<InputLine>> input(const LineRequest& q, Edge edge) override {
    auto line = find(q.line);
    if (!line) return std::unexpected(line.error());
    const int flags = q.active_low ? GPIOD_LINE_REQUEST_FLAG_ACTIVE_LOW : 0;
    const char* c = q.consumer.c_str();
    const int r =
        edge == Edge::kRising    ? gpiod_line_request_rising_edge_events_flags(*line, c, flags)
        : edge == Edge::kFalling ? gpiod_line_request_falling_edge_events_flags(*line, c, flags)
                                 : gpiod_line_request_both_edges_events_flags(*line, c, flags);
    if (r != 0) return fail(ErrorCode::kIo, name(q) + ": cannot request edge events: " + why());
    return std::unique_ptr<InputLine>(std::make_unique<GpiodInput>(chip_, *line, name(q)));
  }

 private:
  std::string name(const LineRequest& q) const { return describe() + " line " + q.line; }

  Result<gpiod_line*> find(const std::string& id) {
    char* end = nullptr;
    const long offset = std::strtol(id.c_str(), &end, 10);
    gpiod_line* line = nullptr;
    if (!id.empty() && *end == '\0') {
      if (offset < 0 || offset >= long(gpiod_chip_num_lines(chip_.get())))
        return fail(ErrorCode::kConfig, describe() + ": no line " + id + " (the chip has " +
                                            std::to_string(gpiod_chip_num_lines(chip_.get())) +
                                            ")");
      line = gpiod_chip_get_line(chip_.get(), static_cast<unsigned>(offset));
    } else {
      line = gpiod_chip_find_line(chip_.get(), id.c_str());
    }
    if (!line) return fail(ErrorCode::kConfig, describe() + ": no line '" + id + "'");
    if (gpiod_line_is_requested(line) || gpiod_line_is_used(line))
      return fail(ErrorCode::kIo,
                  describe() + " line " + id + ": in use by " +
                      (gpiod_line_consumer(line) ? gpiod_line_consumer(line) : "another consumer"));
    return line;
  }

  ChipPtr chip_;
  std::string name_;
};

}  // namespace

Result<std::unique_ptr<Gpio>> open_gpiod_chip(const std::string& chip) {
  gpiod_chip* c = gpiod_chip_open_lookup(chip.c_str());
  if (!c) return fail(ErrorCode::kIo, "gpio " + chip + ": cannot open: " + why());
  ChipPtr p(c, ChipCloser{});
  std::string name = gpiod_chip_name(c);
  if (const char* label = gpiod_chip_label(c); label && *label)
    name += " (" + std::string(label) + ")";
  return std::unique_ptr<Gpio>(std::make_unique<GpiodChip>(std::move(p), std::move(name)));
}

}  // namespace scanrig
