// The LMS-Z210 driver's state machine: commands with their echoed replies,
// lines delivered once each and in order, resends for gaps, and reconnects
// that resume from the first missing line.
#include "drivers/scanner.hpp"

#include <algorithm>
#include <cmath>
#include <deque>
#include <map>
#include <thread>

#include "drivers/lms_z210/codec.hpp"
#include "drivers/recent_rate.hpp"

namespace scanrig {

namespace {

using Clock = std::chrono::steady_clock;
using std::chrono::milliseconds;

constexpr uint8_t kMask = lms::kRange | lms::kAmplitude | lms::kLineAngle;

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
    stats_.block_points = uint32_t(block_ > 0 ? block_ : f.points);
    if (!link_->is_open())
      if (auto r = connect(); !r) return r;
    return send_configuration();
  }

  Result<void> start(uint32_t first_line) override {
    if (!configured_) return fail(ErrorCode::kInvalidInput, "start before configure");
    if (int64_t(first_line) >= frame_.lines)
      return fail(ErrorCode::kInvalidInput, "start at line " + std::to_string(first_line) +
                                                " of a frame of " + std::to_string(frame_.lines));
    expected_ = first_line;
    partial_.clear();
    asked_.clear();
    stream_pos_.reset();
    line_times_ = RecentRate{};  // the pause before a resumed scan is not the link's
    scanning_ = true;
    last_progress_ = Clock::now();
    return command({"ST", {int64_t(first_line)}});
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
        take(std::move(r));
      }
      if (auto line = deliver()) return line;
      if (finished()) return std::optional<ScanLine>{};
      if (scanning_) {
        if (auto r = chase(); !r)
          if (auto c = reconnect(); !c) return std::unexpected(c.error());
        if (auto r = adapt_block(); !r)
          if (auto c = reconnect(); !c) return std::unexpected(c.error());
      }
      const auto now = Clock::now();
      if (now >= deadline) return std::optional<ScanLine>{};
      if (auto r = pump(std::chrono::ceil<milliseconds>(deadline - now)); !r)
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
        // The frame is complete: whatever is still missing was lost.
        if (m->text.rfind("INFO:SCAN_END", 0) == 0 && stream_pos_)
          note_lost(*stream_pos_, pos(uint32_t(frame_.lines), 0));
      } else {
        const lms::Reply& rep = std::get<lms::Reply>(*u);
        if (rep.command == "RL" || (rep.command == "BK" && !configuring_)) {
          // RL and BK while scanning are not waited for; a refusal of a line
          // the instrument no longer keeps means the stream has to restart.
          if (rep.command == "RL" && rep.value == "ERR:GONE") resend_gone_ = true;
        } else {
          replies_.push_back(rep);
          if (replies_.size() > 64) replies_.erase(replies_.begin());
        }
      }
    }
    stats_.corrupted_records = decoder_.stats().corrupted_records;
    stats_.skipped_bytes = decoder_.stats().skipped_bytes;
    return {};
  }

  // A line being put together from its records.
  struct Partial {
    int32_t frame_angle_ugon4 = 0;
    uint32_t timer_10us = 0;
    std::vector<uint32_t> range_mm;
    std::vector<uint16_t> amplitude;
    std::vector<int32_t> line_angle_ugon4;
    std::vector<uint8_t> have;
    int missing = 0;
    size_t bytes = 0;  // of the records first sent that brought its points
  };
  // Stream positions: (line, point) packed so that they order as the stream.
  static uint64_t pos(uint32_t line, uint32_t point) { return (uint64_t(line) << 16) | point; }

  Partial& partial(uint32_t line) {
    auto [it, fresh] = partial_.try_emplace(line);
    if (fresh) {
      const size_t n = size_t(frame_.points);
      it->second.range_mm.assign(n, 0);
      it->second.amplitude.assign(n, 0);
      it->second.line_angle_ugon4.assign(n, 0);
      it->second.have.assign(n, 0);
      it->second.missing = frame_.points;
    }
    return it->second;
  }

  // A record from the instrument: its points go into their line; a jump in
  // the stream shows what was lost on the way, which is asked for again.
  void take(lms::LineRecord r) {
    const size_t n = r.range_mm.size();
    if (r.line_points != frame_.points || r.line >= uint32_t(frame_.lines)) {
      ++stats_.foreign_records;  // not this frame's shape: a firmware or configuration mismatch
      return;
    }
    if (!r.resent) {
      const uint64_t at = pos(r.line, r.first_point);
      if (stream_pos_ && at > *stream_pos_) note_lost(*stream_pos_, at);
      const uint32_t end = r.first_point + uint32_t(n);
      stream_pos_ = end == uint32_t(frame_.points) ? pos(r.line + 1, 0) : pos(r.line, end);
    }
    if (r.line < expected_) {
      ++stats_.duplicates;
      return;
    }
    Partial& p = partial(r.line);
    if (r.first_point == 0) {
      p.frame_angle_ugon4 = r.frame_angle_ugon4;
      p.timer_10us = r.timer_10us;
    }
    // The first sending's records only: they left the instrument one after
    // the other from the line's time, so the line came no sooner than
    // their bytes take (a resend's wait is longer than its own bytes).
    if (!r.resent) p.bytes += lms::kHeaderBytes + n * lms::point_bytes(r.mask) + lms::kCrcBytes;
    bool fresh = false;
    for (size_t i = 0; i < n; ++i) {
      const size_t k = r.first_point + i;
      if (p.have[k]) continue;
      fresh = true;
      p.have[k] = 1;
      --p.missing;
      p.range_mm[k] = r.range_mm[i];
      if (!r.amplitude.empty()) p.amplitude[k] = r.amplitude[i];
      if (!r.line_angle_ugon4.empty()) p.line_angle_ugon4[k] = r.line_angle_ugon4[i];
    }
    // Any intact record shows the instrument alive and streaming: a stream
    // of duplicates (resent from an earlier ST) is on its way to what is
    // missing, and restarting it again would only set it back.
    last_progress_ = Clock::now();
    if (!fresh) ++stats_.duplicates;
    window_bytes_ += lms::kHeaderBytes + n * lms::point_bytes(r.mask) + lms::kCrcBytes;
    window_points_ += n;
    ++window_records_;
  }

  // Everything between two stream positions that has not arrived.
  void note_lost(uint64_t from, uint64_t to) {
    const uint32_t N = uint32_t(frame_.points);
    for (uint32_t line = uint32_t(from >> 16); line <= uint32_t(to >> 16); ++line) {
      if (line >= uint32_t(frame_.lines)) break;
      const uint32_t first = line == uint32_t(from >> 16) ? uint32_t(from & 0xffff) : 0;
      const uint32_t end = line == uint32_t(to >> 16) ? uint32_t(to & 0xffff) : N;
      if (line < expected_ || first >= end) continue;
      stats_.gaps += ask_again(line, first, end);
    }
  }

  // RL for the runs of [first, end) of a line still missing; remembered so
  // that a resend lost in its turn is asked for again.
  // Returns how many runs were asked for.
  int ask_again(uint32_t line, uint32_t first, uint32_t end) {
    Partial& p = partial(line);
    int runs = 0;
    for (uint32_t k = first; k < end;) {
      if (p.have[k]) {
        ++k;
        continue;
      }
      uint32_t e = k;
      while (e < end && !p.have[e]) ++e;
      ++stats_.resend_requests;
      (void)send({"RL", {line, k, e - k}});  // a failure shows on the next read
      asked_.push_back({line, k, e, Clock::now()});
      ++runs;
      k = e;
    }
    return runs;
  }

  // Keeps the missing points coming: resends that did not arrive are asked
  // for again; a line the instrument no longer keeps (RL refused as GONE),
  // or 2 s without an intact record, restarts the stream from the first
  // line not delivered.
  Result<void> chase() {
    const auto now = Clock::now();
    std::vector<Asked> again;
    for (auto it = asked_.begin(); it != asked_.end();) {
      if (it->line < expected_) {
        it = asked_.erase(it);
      } else if (now - it->when > o_.resend_timeout) {
        again.push_back(*it);
        it = asked_.erase(it);
      } else {
        ++it;
      }
    }
    for (const Asked& a : again) ask_again(a.line, a.first, a.end);
    if (resend_gone_ || now - last_progress_ > o_.line_timeout) {
      resend_gone_ = false;
      last_progress_ = now;
      asked_.clear();
      ++stats_.restarts;
      stream_pos_.reset();
      return send({"ST", {expected_}});
    }
    return {};
  }

  std::optional<ScanLine> deliver() {
    auto it = partial_.find(expected_);
    if (it == partial_.end() || it->second.missing > 0) return std::nullopt;
    Partial p = std::move(it->second);
    partial_.erase(it);
    ScanLine l;
    l.line = expected_++;
    ++stats_.lines;
    // The line rate the link really carries, over the last 20 lines and 2 s.
    const auto now = Clock::now();
    line_times_.add(now);
    stats_.line_rate_hz = line_times_.hz();
    l.frame_angle_deg = deg_of(p.frame_angle_ugon4);
    l.timer_s = p.timer_10us * 1e-5;
    l.received = now;
    l.transfer_s = double(p.bytes) * link_->seconds_per_byte();
    l.range_m.reserve(p.range_mm.size());
    for (uint32_t mm : p.range_mm) l.range_m.push_back(float(mm) / 1000.f);
    for (uint16_t a : p.amplitude) l.amplitude.push_back(float(a) / 65535.f);
    for (int32_t a : p.line_angle_ugon4) l.line_angle_deg.push_back(float(deg_of(a)));
    return l;
  }

  // Chooses the record size for the line's noise: with a byte error rate q
  // and h bytes of framing per record, records of sqrt(h / q) bytes carry
  // the most (longer ones are lost too often, shorter ones are mostly
  // framing). q is estimated from the share of records that arrived damaged.
  Result<void> adapt_block() {
    const uint64_t corrupted = decoder_.stats().corrupted_records - window_corrupted0_;
    const uint64_t seen = window_records_ + corrupted;
    if (!o_.adaptive_blocks || seen < 64) return {};
    const double avg_bytes = window_records_ ? double(window_bytes_) / window_records_ : 1e4;
    const double f = double(corrupted) / double(seen);
    const int S = int(lms::point_bytes(kMask));
    const int h = int(lms::kHeaderBytes + lms::kCrcBytes);
    int want = frame_.points;
    if (f > 0) {
      const double q = -std::log1p(-std::min(f, 0.999)) / avg_bytes;
      want = int((std::sqrt(h / q) - h) / S);
    } else if (block_ > 0) {
      want = block_ * 2;
    }
    want = std::clamp(want, 8, frame_.points);
    const int current = block_ > 0 ? block_ : frame_.points;
    // The records' own sizes show whether the instrument took the last BK
    // (its last block of a line is shorter, hence the margin).
    const double observed = window_records_ ? double(window_points_) / window_records_ : current;
    const bool not_taken = observed > 1.25 * current || observed < 0.5 * current;
    window_records_ = window_bytes_ = window_points_ = 0;
    window_corrupted0_ = decoder_.stats().corrupted_records;
    if (std::abs(want - current) * 4 <= current && !not_taken) return {};
    if (std::abs(want - current) * 4 > current) block_ = want >= frame_.points ? 0 : want;
    stats_.block_points = uint32_t(block_ > 0 ? block_ : frame_.points);
    // Not waited for, so that a lost echo cannot hold up next_line: a BK
    // that did not arrive shows in the next window's record sizes.
    return send({"BK", {block_}});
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
        if (auto r = pump(std::chrono::ceil<milliseconds>(deadline - Clock::now())); !r) {
          if (auto rc = reconnect(false); !rc) return std::unexpected(rc.error());
          break;
        }
      }
    }
    return fail(ErrorCode::kIo, link_->describe() + ": no reply to " + c.name);
  }

  Result<void> send_configuration() {
    configuring_ = true;
    struct Done {
      bool& flag;
      ~Done() { flag = false; }
    } done{configuring_};
    const FrameConfig& f = frame_;
    if (auto r =
            command({"LS", {ugon4(f.elevation_min_deg), ugon4(f.elevation_max_deg), f.points}});
        !r)
      return r;
    if (auto r = command({"FS", {ugon4(f.azimuth_start_deg), ugon4(f.azimuth_span_deg), f.lines}});
        !r)
      return r;
    if (auto r = command({"DM", {kMask}}); !r) return r;
    return command({"BK", {block_}});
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
    window_corrupted0_ = 0;
    queue_.clear();
    replies_.clear();
    asked_.clear();
    stream_pos_.reset();
    if (!resume || !configured_) return {};
    if (auto r = send_configuration(); !r) return r;
    last_progress_ = Clock::now();
    if (scanning_) return command({"ST", {expected_}});
    return {};
  }

  std::unique_ptr<Transport> link_;
  LmsOptions o_;
  FrameConfig frame_;
  bool configured_ = false, scanning_ = false;
  uint32_t expected_ = 0;  // the next line to deliver
  std::map<uint32_t, Partial> partial_;
  std::optional<uint64_t> stream_pos_;  // where the instrument's stream is (new records)
  struct Asked {
    uint32_t line, first, end;
    Clock::time_point when;
  };
  std::vector<Asked> asked_;
  bool resend_gone_ = false;
  bool configuring_ = false;  // BK's echo is waited for only while configuring
  RecentRate line_times_;
  int block_ = 0;  // points per record asked of the instrument; 0: whole lines
  uint64_t window_records_ = 0, window_bytes_ = 0, window_points_ = 0, window_corrupted0_ = 0;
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
