#include "simulators/gpio_sim.hpp"

#include <cstdlib>

namespace scanrig::sim {

using Clock = std::chrono::steady_clock;

class SimOutput final : public OutputLine {
 public:
  SimOutput(SimGpioChip& chip, size_t index) : chip_(chip), index_(index) {}
  ~SimOutput() override {
    std::lock_guard lock(chip_.m_);
    chip_.lines_[index_].requested = false;
  }
  std::string describe() const override {
    return chip_.describe() + " line " + chip_.lines_[index_].name;
  }
  Result<void> set(bool active) override {
    std::unique_lock lock(chip_.m_);
    SimGpioChip::Line& l = chip_.lines_[index_];
    chip_.set_level(l, active != l.active_low, lock);
    return {};
  }

 private:
  SimGpioChip& chip_;
  size_t index_;
};

class SimInput final : public InputLine {
 public:
  SimInput(SimGpioChip& chip, size_t index) : chip_(chip), index_(index) {}
  ~SimInput() override {
    std::lock_guard lock(chip_.m_);
    chip_.lines_[index_].requested = false;
    chip_.lines_[index_].events.clear();
  }
  std::string describe() const override {
    return chip_.describe() + " line " + chip_.lines_[index_].name;
  }
  Result<std::optional<EdgeEvent>> wait_edge(std::chrono::milliseconds timeout) override {
    std::unique_lock lock(chip_.m_);
    SimGpioChip::Line& l = chip_.lines_[index_];
    if (!chip_.cv_.wait_for(lock, timeout, [&] { return !l.events.empty(); }))
      return std::optional<EdgeEvent>{};
    EdgeEvent e = l.events.front();
    l.events.pop_front();
    return std::optional<EdgeEvent>(e);
  }

 private:
  SimGpioChip& chip_;
  size_t index_;
};

SimGpioChip::SimGpioChip(std::string name, std::vector<std::string> line_names)
    : name_(std::move(name)) {
  lines_.resize(line_names.size());
  for (size_t i = 0; i < lines_.size(); ++i) lines_[i].name = std::move(line_names[i]);
}

SimGpioChip::~SimGpioChip() = default;

SimGpioChip::Line* SimGpioChip::find_locked(const std::string& id) {
  char* end = nullptr;
  const long offset = std::strtol(id.c_str(), &end, 10);
  if (!id.empty() && *end == '\0')
    return offset >= 0 && size_t(offset) < lines_.size() ? &lines_[size_t(offset)] : nullptr;
  for (Line& l : lines_)
    if (l.name == id) return &l;
  return nullptr;
}

const SimGpioChip::Line* SimGpioChip::find_locked(const std::string& id) const {
  return const_cast<SimGpioChip*>(this)->find_locked(id);
}

Result<SimGpioChip::Line*> SimGpioChip::claim(const LineRequest& q) {
  Line* l = find_locked(q.line);
  if (!l) return fail(ErrorCode::kConfig, describe() + ": no line '" + q.line + "'");
  if (l->requested) return fail(ErrorCode::kIo, describe() + " line " + q.line + ": in use");
  l->requested = true;
  l->active_low = q.active_low;
  l->events.clear();
  return l;
}

Result<std::unique_ptr<OutputLine>> SimGpioChip::output(const LineRequest& q, bool initial) {
  std::unique_lock lock(m_);
  auto l = claim(q);
  if (!l) return std::unexpected(l.error());
  (*l)->output = true;
  set_level(**l, initial != q.active_low, lock);
  return std::unique_ptr<OutputLine>(
      std::make_unique<SimOutput>(*this, size_t(*l - lines_.data())));
}

Result<std::unique_ptr<InputLine>> SimGpioChip::input(const LineRequest& q, Edge edge) {
  std::unique_lock lock(m_);
  auto l = claim(q);
  if (!l) return std::unexpected(l.error());
  (*l)->output = false;
  (*l)->edge = edge;
  return std::unique_ptr<InputLine>(std::make_unique<SimInput>(*this, size_t(*l - lines_.data())));
}

void SimGpioChip::set_level(Line& l, bool level, std::unique_lock<std::mutex>& lock) {
  if (l.level == level && !l.history.empty()) return;
  const Transition t{level, Clock::now()};
  const bool changed = l.level != level;
  l.level = level;
  l.history.push_back(t);
  if (changed && l.requested && !l.output) {
    // Edges as the consumer sees them: active-low inverts.
    const bool rising = level != l.active_low;
    if (l.edge == Edge::kBoth || (l.edge == Edge::kRising) == rising)
      l.events.push_back(EdgeEvent{rising, t.when});
  }
  auto wired = l.wired;
  lock.unlock();
  cv_.notify_all();
  if (changed && wired) wired(t);
  lock.lock();
}

void SimGpioChip::drive(const std::string& line, bool level) {
  std::unique_lock lock(m_);
  if (Line* l = find_locked(line); l && !(l->requested && l->output)) set_level(*l, level, lock);
}

bool SimGpioChip::level(const std::string& line) const {
  std::lock_guard lock(m_);
  const Line* l = find_locked(line);
  return l && l->level;
}

std::vector<Transition> SimGpioChip::history(const std::string& line) const {
  std::lock_guard lock(m_);
  const Line* l = find_locked(line);
  return l ? l->history : std::vector<Transition>{};
}

void SimGpioChip::wire(const std::string& line, std::function<void(const Transition&)> to) {
  std::lock_guard lock(m_);
  if (Line* l = find_locked(line)) l->wired = std::move(to);
}

}  // namespace scanrig::sim
