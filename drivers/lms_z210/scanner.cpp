// The LMS-Z210 driver's state machine: commands with their echoed replies,
// lines delivered once each and in order, resends for gaps, and reconnects
// that resume from the first missing line.
#include "drivers/scanner.hpp"

#include <cmath>
#include <deque>
#include <thread>

#include "drivers/lms_z210/codec.hpp"

namespace scanrig {

namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

int64_t ugon4(double deg) { return std::llround(deg * 400.0 / 360.0 * 1e4); }
double deg_of(int64_t u) { return double(u) / 1e4 * 360.0 / 400.0; }

class LmsZ210 final : public Scanner {
 public:
  LmsZ210(std::unique_ptr<Transport> link, const LmsOptions& o) : link_(std::move(link)), o_(o) {}

  Result<void> configure(const FrameConfig& f) override {
    if (f.points < 1 || f.points > lms::kMaxPoints || f.lines < 1)
      return fail(ErrorCode::kInvalidInput, "frame of " + std::to_string(f.lines) + " lines of " +
                                                std::to_string(f.points) + " points");
    frame_ = f;
    configured_ = true;
    if (!link_->is_open())
      if (auto r = connect(); !r) return r;
    return send_configuration();
  }

  Result<void> start() override {
    if (!configured_) return fail(ErrorCode::kInvalidInput, "start before configure");
    expected_ = 0;
    scanning_ = true;
    last_progress_ = Clock::now();
    return command({"ST", {0}});
  }

  Result<void> stop() override {
    scanning_ = false;
    return command({"SP", {}});
  }

  Result<void> move_to(double pan_deg, milliseconds timeout) override {
    if (scanning_ && !finished())
      return fail(ErrorCode::kInvalidInput, link_->describe() + ": PA while scanning");
    if (!link_->is_open())
      if (auto r = connect(); !r) return r;
    // Once only: sent again while the head turns, PA would be refused as busy.
    return command({"PA", {ugon4(pan_deg)}}, timeout, 1);
  }

  Result<ScannerStatus> status() override {
    if (!link_->is_open())
      if (auto r = connect(); !r) return std::unexpected(r.error());
    auto v = ask({"SS", {}});
    if (!v) return std::unexpected(v.error());
    // <state>,<next line>,<head angle>
    ScannerStatus st;
    const auto c1 = v->find(','), c2 = v->find(',', c1 == std::string::npos ? c1 : c1 + 1);
    const std::string state = v->substr(0, c1);
    char* end = nullptr;
    if (c1 == std::string::npos || c2 == std::string::npos)
      return fail(ErrorCode::kIo,
                  link_->describe() + ": SS reply '" + *v + "' is not state,line,angle");
    st.next_line = static_cast<uint32_t>(std::strtoul(v->c_str() + c1 + 1, &end, 10));
    st.head_deg = deg_of(std::strtoll(v->c_str() + c2 + 1, &end, 10));
    if (state == "IDLE")
      st.state = ScannerStatus::State::kIdle;
    else if (state == "SCANNING")
      st.state = ScannerStatus::State::kScanning;
    else if (state == "MOVING")
      st.state = ScannerStatus::State::kMoving;
    else
      return fail(ErrorCode::kIo, link_->describe() + ": SS state '" + state + "' unknown");
    return st;
  }

  bool finished() const override { return configured_ && expected_ >= uint32_t(frame_.lines); }
  const ScannerStats& stats() const override { return stats_; }

  Result<std::optional<ScanLine>> next_line(milliseconds timeout) override {
    const auto deadline = Clock::now() + timeout;
    for (;;) {
      while (!queue_.empty()) {
        lms::LineRecord r = std::move(queue_.front());
        queue_.pop_front();
        if (auto line = accept(std::move(r))) return line;
      }
      if (finished()) return std::optional<ScanLine>{};
      // A silent instrument with lines still to come: ask again.
      if (scanning_ && Clock::now() - last_progress_ > o_.line_timeout) {
        ++stats_.gaps;
        last_progress_ = Clock::now();
        if (auto r = send({"ST", {expected_}}); !r)
          if (auto c = reconnect(); !c) return std::unexpected(c.error());
      }
      const auto now = Clock::now();
      if (now >= deadline) return std::optional<ScanLine>{};
      if (auto r = pump(std::chrono::duration_cast<milliseconds>(deadline - now)); !r)
        if (auto c = reconnect(); !c) return std::unexpected(c.error());
    }
  }

 private:
  // Reads what the link has (up to `wait`) into the queue and the messages.
  Result<void> pump(milliseconds wait) {
    uint8_t buf[16384];
    auto n = link_->read(buf, std::min(wait, milliseconds(100)));
    if (!n) return std::unexpected(n.error());
    decoder_.feed(std::span(buf, *n));
    while (auto u = decoder_.next()) {
      if (auto* rec = std::get_if<lms::LineRecord>(&*u)) {
        queue_.push_back(std::move(*rec));
      } else if (auto* m = std::get_if<lms::Message>(&*u)) {
        stats_.last_message = m->text;
        stats_.instrument_errors += m->is_error();
      } else {
        replies_.push_back(std::get<lms::Reply>(*u));
      }
    }
    stats_.corrupted_records = decoder_.stats().corrupted_records;
    stats_.skipped_bytes = decoder_.stats().skipped_bytes;
    return {};
  }

  std::optional<ScanLine> accept(lms::LineRecord r) {
    // The stream going back shows that a resend has taken effect.
    if (r.line < last_seen_) restart_seen_ = true;
    last_seen_ = r.line;
    if (r.line < expected_) {
      ++stats_.duplicates;
      return std::nullopt;
    }
    if (r.line > expected_) {
      // A line is missing: ask for the stream again from it, once per gap,
      // or again when the resent stream lost it too.
      if (resend_from_ != int64_t(expected_) || restart_seen_) {
        ++stats_.gaps;
        resend_from_ = expected_;
        restart_seen_ = false;
        (void)send({"ST", {expected_}});  // a failure shows on the next read
      }
      return std::nullopt;
    }
    ++expected_;
    ++stats_.lines;
    last_progress_ = Clock::now();
    ScanLine l;
    l.line = r.line;
    l.frame_angle_deg = deg_of(r.frame_angle_ugon4);
    l.timer_s = r.timer_10us * 1e-5;
    l.received = Clock::now();
    l.range_m.reserve(r.range_mm.size());
    for (uint32_t mm : r.range_mm) l.range_m.push_back(float(mm) / 1000.f);
    for (uint16_t a : r.amplitude) l.amplitude.push_back(float(a) / 65535.f);
    for (int32_t a : r.line_angle_ugon4) l.line_angle_deg.push_back(float(deg_of(a)));
    return l;
  }

  Result<void> send(const lms::Command& c) {
    const std::string s = lms::encode_command(c);
    return link_->write(std::span(reinterpret_cast<const uint8_t*>(s.data()), s.size()),
                        o_.reply_timeout);
  }

  // A command and its echoed reply (the reply's value, empty for a plain
  // echo); lines arriving meanwhile are kept.
  Result<void> command(const lms::Command& c, std::optional<milliseconds> wait = {},
                       int attempts = 3) {
    auto r = ask(c, wait, attempts);
    if (!r) return std::unexpected(r.error());
    return {};
  }

  // A command lost on a noisy line is sent again, up to `attempts` times.
  Result<std::string> ask(const lms::Command& c, std::optional<milliseconds> wait = {},
                          int attempts = 3) {
    const milliseconds timeout = wait.value_or(o_.reply_timeout);
    for (int attempt = 0; attempt < attempts; ++attempt) {
      if (auto r = send(c); !r) {
        if (auto rc = reconnect(false); !rc) return std::unexpected(rc.error());
        continue;
      }
      const auto deadline = Clock::now() + timeout;
      while (Clock::now() < deadline) {
        for (auto it = replies_.begin(); it != replies_.end(); ++it)
          if (it->command == c.name) {
            const lms::Reply rep = *it;
            replies_.erase(replies_.begin(), it + 1);
            if (rep.is_error())
              return fail(ErrorCode::kInvalidInput,
                          link_->describe() + ": " + c.name + " refused: " + rep.value);
            return rep.value;
          }
        if (auto r = pump(std::chrono::duration_cast<milliseconds>(deadline - Clock::now())); !r) {
          if (auto rc = reconnect(false); !rc) return std::unexpected(rc.error());
          break;
        }
      }
    }
    return fail(ErrorCode::kIo, link_->describe() + ": no reply to " + c.name);
  }

  Result<void> send_configuration() {
    const FrameConfig& f = frame_;
    if (auto r =
            command({"LS", {ugon4(f.elevation_min_deg), ugon4(f.elevation_max_deg), f.points}});
        !r)
      return r;
    if (auto r = command({"FS", {ugon4(f.azimuth_start_deg), ugon4(f.azimuth_span_deg), f.lines}});
        !r)
      return r;
    return command({"DM", {lms::kRange | lms::kAmplitude | lms::kLineAngle}});
  }

  Result<void> connect() { return link_->open(); }

  // Reopens the link with backoff, then restores the instrument's state:
  // the frame, and the scan from the first line not yet delivered.
  Result<void> reconnect(bool resume = true) {
    ++stats_.reconnects;
    auto wait = o_.backoff_first;
    const auto give_up = Clock::now() + o_.give_up_after;
    for (;;) {
      link_->close();
      if (auto r = link_->open(); r) break;
      if (Clock::now() + wait > give_up)
        return fail(ErrorCode::kIo, link_->describe() + ": gone, no reconnect within " +
                                        std::to_string(o_.give_up_after.count()) + " ms");
      std::this_thread::sleep_for(wait);
      wait = std::min(o_.backoff_max, wait * 2);
    }
    decoder_ = lms::Decoder();  // a half record from the old link is no use
    queue_.clear();
    replies_.clear();
    if (!resume || !configured_) return {};
    if (auto r = send_configuration(); !r) return r;
    resend_from_ = -1;
    restart_seen_ = false;
    last_seen_ = expected_;
    last_progress_ = Clock::now();
    if (scanning_) return command({"ST", {expected_}});
    return {};
  }

  std::unique_ptr<Transport> link_;
  LmsOptions o_;
  FrameConfig frame_;
  bool configured_ = false, scanning_ = false;
  uint32_t expected_ = 0;
  int64_t resend_from_ = -1;
  uint32_t last_seen_ = 0;
  bool restart_seen_ = false;
  Clock::time_point last_progress_ = Clock::now();
  lms::Decoder decoder_;
  std::deque<lms::LineRecord> queue_;
  std::vector<lms::Reply> replies_;
  ScannerStats stats_;
};

}  // namespace

std::unique_ptr<Scanner> make_lms_z210(std::unique_ptr<Transport> link, const LmsOptions& options) {
  return std::make_unique<LmsZ210>(std::move(link), options);
}

}  // namespace scanrig
