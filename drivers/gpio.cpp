// Trigger pulses and LED patterns, on any GPIO backend.
#include "drivers/gpio.hpp"

#include <condition_variable>
#include <mutex>
#include <sstream>

namespace scanrig {

Result<std::chrono::steady_clock::time_point> pulse(OutputLine& line,
                                                    std::chrono::microseconds width) {
  using Clock = std::chrono::steady_clock;
  if (width.count() <= 0)
    return fail(ErrorCode::kInvalidInput, line.describe() + ": pulse width must be positive");
  const auto before = Clock::now();
  if (auto r = line.set(true); !r) return std::unexpected(r.error());
  const auto edge = before + (Clock::now() - before) / 2;
  std::this_thread::sleep_until(edge + width);
  if (auto r = line.set(false); !r) return std::unexpected(r.error());
  return edge;
}

Result<LedPattern> parse_led_pattern(const std::string& text) {
  if (text == "on") return LedPattern::on();
  if (text == "off") return LedPattern::off();
  std::istringstream in(text);
  std::string word;
  std::vector<long> ms;
  bool blink = false;
  while (in >> word) {
    if (word == "blink" && ms.empty() && !blink) {
      blink = true;
      continue;
    }
    char* end = nullptr;
    const long v = std::strtol(word.c_str(), &end, 10);
    if (*end != '\0' || v < 10 || v > 60000)
      return fail(ErrorCode::kConfig,
                  "LED pattern '" + text + "': '" + word + "' is not a duration of 10 to 60000 ms");
    ms.push_back(v);
  }
  if (blink && ms.size() != 1)
    return fail(ErrorCode::kConfig, "LED pattern '" + text + "': blink takes one duration");
  if (ms.empty() || (!blink && ms.size() % 2 != 0))
    return fail(ErrorCode::kConfig,
                "LED pattern '" + text + "': expected on, off, blink <ms> or pairs of on/off ms");
  LedPattern p;
  for (long v : ms) p.phases.emplace_back(v);
  if (blink) p.phases.push_back(p.phases[0]);
  return p;
}

struct StatusLed::State {
  std::unique_ptr<OutputLine> line;
  mutable std::mutex m;
  std::condition_variable_any cv;
  LedPattern pattern;
  uint64_t version = 0;
  std::optional<std::string> error;
};

StatusLed::StatusLed(std::unique_ptr<OutputLine> line) : s_(std::make_unique<State>()) {
  s_->line = std::move(line);
  thread_ = std::jthread([s = s_.get()](std::stop_token stop) {
    std::unique_lock lock(s->m);
    while (!stop.stop_requested()) {
      const uint64_t v = s->version;
      const LedPattern p = s->pattern;
      auto drive = [&](bool on) {
        if (auto r = s->line->set(on); !r) s->error = r.error().message;
      };
      if (p.phases.empty() || (p.phases.size() == 1 && p.phases[0].count() == 0)) {
        drive(!p.phases.empty());
        s->cv.wait(lock, stop, [&] { return s->version != v; });
        continue;
      }
      for (size_t i = 0; !stop.stop_requested() && s->version == v; i = (i + 1) % p.phases.size()) {
        drive(i % 2 == 0);
        s->cv.wait_for(lock, stop, p.phases[i], [&] { return s->version != v; });
      }
    }
    (void)s->line->set(false);
  });
}

StatusLed::~StatusLed() {
  thread_.request_stop();
  thread_.join();
}

void StatusLed::show(const LedPattern& pattern) {
  {
    std::lock_guard lock(s_->m);
    s_->pattern = pattern;
    ++s_->version;
  }
  s_->cv.notify_all();
}

std::optional<std::string> StatusLed::last_error() const {
  std::lock_guard lock(s_->m);
  return s_->error;
}

}  // namespace scanrig
