#include "daemon/daemon.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <future>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>

#include "config/rig_config.hpp"
#include "daemon/control.hpp"
#include "daemon/head_track.hpp"
#include "daemon/notify.hpp"
#include "daemon/processor.hpp"
#include "daemon/session.hpp"
#include "drivers/camera.hpp"
#include "drivers/gpio.hpp"
#include "drivers/remote/remote.hpp"
#include "drivers/scanner.hpp"
#include "drivers/transport.hpp"
#include "drivers/v4l2/camera.hpp"
#include "tools/learned_rig.hpp"

namespace scanrig {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

namespace {

enum class State { kIdle, kScanning, kFinishing, kError };
const char* state_name(State s) {
  switch (s) {
    case State::kIdle:
      return "idle";
    case State::kScanning:
      return "scanning";
    case State::kFinishing:
      return "finishing";
    case State::kError:
      return "error";
  }
  return "?";
}

// A shot this far from its planned angle is taken again after the scan.
constexpr double kLateShotDeg = 2.0;
// How long a shot's angle waits for a line scanned after its exposure.
constexpr auto kExposureLineWait = std::chrono::seconds(5);

json error_reply(const std::string& message) { return {{"ok", false}, {"error", message}}; }

// A session name as the daemon makes them: no path separators, no dots first.
bool plain_name(const std::string& id) {
  return !id.empty() && id.size() < 128 && id[0] != '.' &&
         id.find_first_of("/\\") == std::string::npos;
}

json session_json(const SessionInfo& s) {
  return {{"id", s.id},
          {"dir", s.dir},
          {"state", s.state == SessionState::kFinished ? "finished" : "interrupted"},
          {"lines", s.lines_stored},
          {"lines_total", s.lines},
          {"photos", s.photos.size()}};
}

// One planned photo, as the acquisition thread tracks it.
struct Shot {
  double planned_deg = 0;
  bool fired = false;   // sent to the camera thread
  bool done = false;    // a photo is on disk
  bool missed = false;  // to retake after the scan
  bool retaken = false;
  std::string why;
};

struct CameraJob {
  int index = 0;
  double planned_deg = 0;
  bool retake = false;
  uint64_t generation = 0;  // the session run it belongs to
};

struct CameraResult {
  int index = 0;
  bool ok = false;
  std::string why;
  uint64_t generation = 0;
};

class DaemonImpl final : public Daemon {
 public:
  explicit DaemonImpl(DaemonOptions o, RigConfig cfg) : o_(std::move(o)), cfg_(std::move(cfg)) {}

  Result<void> init() {
    std::error_code ec;
    fs::create_directories(cfg_.storage.path, ec);
    if (ec) return fail(ErrorCode::kIo, cfg_.storage.path + ": cannot create: " + ec.message());
    ControlOptions co;
    co.group = cfg_.control.group;
    auto server = ControlServer::listen(cfg_.control.socket, co);
    if (!server) return std::unexpected(server.error());
    control_.emplace(std::move(*server));

    // The scanner: connected when a scan starts, so that a scanner switched
    // on after the daemon is no error.
    std::unique_ptr<Transport> link;
    if (cfg_.link.transport == "serial") {
      SerialOptions so;
      so.device = cfg_.link.device;
      so.baud = cfg_.link.baud;
      so.data_bits = cfg_.link.data_bits;
      so.stop_bits = cfg_.link.stop_bits;
      if (auto p = parse_parity(cfg_.link.parity)) so.parity = *p;
      if (auto f = parse_flow(cfg_.link.flow)) so.flow = *f;
      link = make_serial_transport(so);
    } else {
      auto addr = parse_tcp_address(cfg_.link.address);
      if (!addr)
        return fail(ErrorCode::kConfig,
                    o_.config_path + ": [link] address: " + addr.error().message);
      link = make_tcp_transport(*addr);
    }
    scanner_ = make_lms_z210(std::move(link), LmsOptions{});

    // The camera, through the kernel or a simulated rig's device server.
    if (auto remote = remote_device_path(cfg_.camera_device.device)) {
      remote_v4l2_ = make_remote_v4l2(*remote);
      camera_ = make_v4l2_camera(cfg_.camera_device.device, *remote_v4l2_);
    } else {
      camera_ = make_v4l2_camera(cfg_.camera_device.device, kernel_v4l2());
    }
    open_camera();

    open_gpio();
    show_led(State::kIdle);
    return {};
  }

  int run(const std::atomic<bool>& stop) override {
    std::thread control([&] {
      while (!stop && !quit_) control_->serve(200ms, [&](const json& r) { return handle(r); });
    });
    std::thread camera([&] { camera_loop(); });
    notifier_.ready(status_line());
    spdlog::info("scanrigd ready: {}", status_line());
    while (!stop) {
      notifier_.keep_alive();
      take_commands();
      switch (state_) {
        case State::kIdle:
        case State::kError: {
          std::unique_lock lock(cmd_m_);
          cmd_cv_.wait_for(lock, 100ms, [&] { return !commands_.empty(); });
          break;
        }
        case State::kScanning:
          step_scanning();
          if (o_.debug_stall_after_lines >= 0 &&
              lines_this_run_ >= uint64_t(o_.debug_stall_after_lines)) {
            spdlog::warn("debug: the acquisition loop stalls now (--debug-stall-after-lines)");
            while (!stop) std::this_thread::sleep_for(50ms);
          }
          break;
        case State::kFinishing:
          step_finishing();
          break;
      }
      publish();
    }
    notifier_.stopping();
    spdlog::info("scanrigd stopping ({})", state_name(state_));
    if (state_ == State::kScanning) {
      if (auto r = scanner_->stop(); !r) spdlog::warn("stopping the scan: {}", r.error().message);
    }
    quit_ = true;
    camera_cv_.notify_all();
    lines_coming(false);
    camera.join();
    control.join();
    drop_session();
    return 0;
  }

 private:
  // ---- devices -------------------------------------------------------------
  bool open_camera() {
    CameraFormat want;
    want.width = cfg_.camera.width;
    want.height = cfg_.camera.height;
    want.pixel = parse_pixel_format(cfg_.camera_device.pixel_format).value_or(PixelFormat::kMjpeg);
    auto f = camera_->open(want);
    std::lock_guard lock(state_m_);
    if (!f) {
      camera_error_ = f.error().message;
      spdlog::warn("camera: {}", camera_error_);
      return false;
    }
    camera_error_.clear();
    if (cfg_.camera_device.exposure_us > 0)
      if (auto r = camera_->set_exposure_us(cfg_.camera_device.exposure_us); !r)
        spdlog::warn("camera exposure: {}", r.error().message);
    if (cfg_.camera_device.gain >= 0)
      if (auto r = camera_->set_gain(cfg_.camera_device.gain); !r)
        spdlog::warn("camera gain: {}", r.error().message);
    camera_ok_ = true;
    return true;
  }

  // GPIO: the trigger line and the status LED, when configured. A chip
  // that is not there yet is reported in `status` and tried again at start.
  bool open_gpio() {
    const bool gpio_trigger = cfg_.camera_device.trigger == "gpio";
    if (!gpio_trigger && cfg_.gpio.led_line.empty()) return true;
    if (trigger_ || (!gpio_trigger && led_)) return true;
    auto fail_with = [&](const std::string& why) {
      std::lock_guard lock(state_m_);
      gpio_error_ = why;
      spdlog::warn("gpio: {}", why);
      return false;
    };
    if (!gpio_) {
      Result<std::unique_ptr<Gpio>> chip = std::unique_ptr<Gpio>();
      if (auto remote = remote_device_path(cfg_.gpio.chip))
        chip = open_remote_gpio(*remote);
      else
        chip = open_gpiod_chip(cfg_.gpio.chip);
      if (!chip) return fail_with(chip.error().message);
      gpio_ = std::move(*chip);
    }
    if (gpio_trigger && !trigger_) {
      auto t = gpio_->output({cfg_.gpio.trigger_line, "scanrigd", cfg_.gpio.trigger_active_low});
      if (!t) return fail_with(t.error().message);
      trigger_ = std::move(*t);
    }
    if (!cfg_.gpio.led_line.empty() && !led_) {
      auto l = gpio_->output({cfg_.gpio.led_line, "scanrigd", cfg_.gpio.led_active_low});
      if (!l) return fail_with(l.error().message);
      led_ = std::make_unique<StatusLed>(std::move(*l));
      show_led(state_);
    }
    std::lock_guard lock(state_m_);
    gpio_error_.clear();
    return true;
  }

  void show_led(State s) {
    if (!led_) return;
    const std::string& text = s == State::kError  ? cfg_.gpio.led_error
                              : s == State::kIdle ? cfg_.gpio.led_idle
                                                  : cfg_.gpio.led_scanning;
    if (auto p = parse_led_pattern(text)) led_->show(*p);
  }

  // ---- control (control thread) --------------------------------------------
  json handle(const json& req) {
    const std::string cmd = req.at("cmd").get<std::string>();
    if (cmd == "status") return status_json();
    if (cmd == "sessions") {
      std::vector<std::string> problems;
      json list = json::array();
      for (const SessionInfo& s : list_sessions(cfg_.storage.path, &problems))
        list.push_back(session_json(s));
      return {{"ok", true}, {"sessions", list}, {"problems", problems}};
    }
    if (cmd == "session") {
      if (!req.contains("id") || !req["id"].is_string() || !plain_name(req["id"]))
        return error_reply("session: give \"id\", a session name (see \"sessions\")");
      const std::string id = req["id"];
      for (const SessionInfo& s : list_sessions(cfg_.storage.path)) {
        if (s.id != id) continue;
        json j = session_json(s);
        j["ok"] = true;
        json photos = json::array();
        for (const SessionPhoto& p : s.photos)
          photos.push_back({{"index", p.index}, {"pan_deg", p.pan_deg}});
        j["photos_taken"] = photos;
        const fs::path result = fs::path(s.dir) / "result";
        if (fs::exists(result / "model.glb"))
          j["result"] = {{"texture", (result / "texture.png").string()},
                         {"borders", (result / "texture_borders.png").string()},
                         {"glb", (result / "model.glb").string()}};
        return j;
      }
      return error_reply("session '" + id + "': no such session under " + cfg_.storage.path);
    }
    if (cmd == "start" || cmd == "stop" || cmd == "resume") {
      auto done = std::make_shared<std::promise<json>>();
      auto reply = done->get_future();
      {
        std::lock_guard lock(cmd_m_);
        if (commands_.size() >= 8) return error_reply("busy: too many commands waiting");
        commands_.push_back({req, done});
      }
      cmd_cv_.notify_all();
      if (reply.wait_for(15s) != std::future_status::ready)
        return error_reply(cmd + ": the acquisition loop did not answer within 15 s");
      return reply.get();
    }
    return error_reply("unknown command '" + cmd +
                       "' (status, start, stop, sessions, session, resume)");
  }

  // ---- commands (acquisition thread) ---------------------------------------
  struct Command {
    json req;
    std::shared_ptr<std::promise<json>> reply;
  };

  void take_commands() {
    std::deque<Command> cmds;
    {
      std::lock_guard lock(cmd_m_);
      cmds.swap(commands_);
    }
    for (Command& c : cmds) {
      json reply;
      try {
        reply = command(c.req);
      } catch (const std::exception& e) {  // a request of the wrong shape
        reply = error_reply(std::string("bad request: ") + e.what());
      }
      c.reply->set_value(reply);
    }
  }

  json command(const json& req) {
    const std::string cmd = req.at("cmd");
    const bool busy = state_ == State::kScanning || state_ == State::kFinishing;
    if (cmd == "stop") {
      if (!busy)
        return error_reply("stop: nothing to stop (the daemon is " +
                           std::string(state_name(state_)) + ")");
      if (auto r = scanner_->stop(); !r) spdlog::warn("stop: {}", r.error().message);
      const std::string id = session_ ? session_->info().id : "";
      spdlog::info("session {} stopped by request; it can be resumed", id);
      drop_session();
      set_state(State::kIdle);
      return {{"ok", true}, {"session", id}, {"resumable", true}};
    }
    if (busy) return error_reply(cmd + ": a scan is running (stop it first)");
    if (cmd == "start") {
      auto plan = plan_from(req);
      if (!plan) return error_reply(plan.error().message);
      RigConfig rig = cfg_;
      rig.plan.pan_deg = *plan;
      auto s = Session::create(cfg_.storage.path, rig, log_options());
      if (!s) return error_reply("start: " + s.error().message);
      session_.emplace(std::move(*s));
      return begin(0);
    }
    // resume
    if (!req.contains("id") || !req["id"].is_string() || !plain_name(req["id"]))
      return error_reply("resume: give \"id\", a session name (see \"sessions\")");
    const std::string dir = cfg_.storage.path + "/" + req["id"].get<std::string>();
    auto s = Session::open(dir, log_options());
    if (!s) return error_reply("resume: " + s.error().message);
    if (s->info().state == SessionState::kFinished)
      return error_reply("resume: session " + s->info().id + " is finished");
    if (s->rig().scanner.rows != cfg_.scanner.rows ||
        s->rig().scanner.columns != cfg_.scanner.columns)
      return error_reply("resume: session " + s->info().id + " has a frame of " +
                         std::to_string(s->rig().scanner.columns) + " x " +
                         std::to_string(s->rig().scanner.rows) +
                         "; the scanner is configured for " + std::to_string(cfg_.scanner.columns) +
                         " x " + std::to_string(cfg_.scanner.rows));
    const auto& rec = s->recovery();
    spdlog::info("resuming session {}: {} intact lines, {} torn bytes dropped", s->info().id,
                 s->lines().size(), rec.torn_bytes);
    session_.emplace(std::move(*s));
    uint32_t first = 0;
    while (session_->lines().count(first)) ++first;
    return begin(first);
  }

  Result<std::vector<double>> plan_from(const json& req) {
    std::vector<double> pan = cfg_.plan.pan_deg;
    if (req.contains("plan")) {
      const json& p = req["plan"];
      if (p.is_object() && p.contains("photos") && p["photos"].is_number_integer()) {
        const int n = p["photos"];
        if (n < 1 || n > 64)
          return fail(ErrorCode::kInvalidInput, "start: plan.photos must be 1-64");
        pan = spread_pan_positions(cfg_.scanner, n);
      } else if (p.is_object() && p.contains("pan_deg") && p["pan_deg"].is_array()) {
        pan.clear();
        for (const json& a : p["pan_deg"]) {
          if (!a.is_number() || !std::isfinite(a.get<double>()))
            return fail(ErrorCode::kInvalidInput, "start: plan.pan_deg must hold numbers");
          pan.push_back(a);
        }
        if (pan.empty() || pan.size() > 64)
          return fail(ErrorCode::kInvalidInput, "start: plan.pan_deg must hold 1-64 angles");
      } else {
        return fail(ErrorCode::kInvalidInput,
                    "start: plan must be {\"photos\": N} or {\"pan_deg\": [A, ...]}");
      }
    }
    if (pan.empty()) pan = spread_pan_positions(cfg_.scanner, 12);
    const double lo = cfg_.scanner.azimuth_start_deg;
    const double hi = lo + cfg_.scanner.azimuth_span_deg;
    for (double a : pan)
      if (a < lo || a > hi)
        return fail(ErrorCode::kInvalidInput, "start: pan angle " + std::to_string(a) +
                                                  " is outside the frame (" + std::to_string(lo) +
                                                  " to " + std::to_string(hi) + " degrees)");
    std::sort(pan.begin(), pan.end());
    return pan;
  }

  RecordLogOptions log_options() const {
    RecordLogOptions l;
    l.fsync = cfg_.storage.fsync == "never"    ? FsyncPolicy::kNever
              : cfg_.storage.fsync == "record" ? FsyncPolicy::kEveryRecord
                                               : FsyncPolicy::kInterval;
    l.interval = std::chrono::milliseconds(cfg_.storage.fsync_interval_ms);
    return l;
  }

  // Starts (or resumes at `first_line`) the session in session_.
  json begin(uint32_t first_line) {
    const SessionInfo& info = session_->info();
    ProcessorOptions po;
    po.final_blend = parse_blend_mode(cfg_.processing.blend).value_or(BlendMode::kMultiband);
    po.preview_blend =
        parse_blend_mode(cfg_.processing.preview_blend).value_or(BlendMode::kWeighted);
    po.margin_deg = cfg_.processing.margin_deg;
    po.session_rig = cfg_.processing.session_rig;
    if (po.session_rig && cfg_.processing.carry_rig) {
      // The rig the last finished session measured, kept in the session as
      // it started with it (a resumed session goes on with that one, and
      // `scanrig process` reprocesses the session with it); a file that is
      // not one is reported and left for a person to look at, not used.
      std::string why;
      const std::string own = carried_rig_path(info.dir);
      const bool resumed = fs::exists(own);
      auto learned = load_learned_rig(resumed ? own : learned_rig_path(cfg_.storage.path),
                                      session_->rig(), &why);
      if (!learned) {
        spdlog::warn("session {}: not carrying a rig: {}", info.id, learned.error().message);
      } else if (!*learned) {
        spdlog::info("session {}: not carrying a rig: {}", info.id, why);
      } else {
        spdlog::info("session {}: starting from the rig session {} measured ({} photos registered)",
                     info.id, (*learned)->session, (*learned)->photos);
        po.carried_rig = (*learned)->rig;
        if (!resumed)
          if (auto w = save_learned_rig(own, **learned, session_->rig()); !w)
            spdlog::warn("session {}: {}", info.id, w.error().message);
      }
    }
    po.workers = cfg_.control.threads > 0
                     ? cfg_.control.threads
                     : std::max(1, int(std::thread::hardware_concurrency()) - 1);
    auto proc = std::make_shared<Processor>(session_->rig(), info.dir, po);
    proc->plan(session_->rig().plan.pan_deg);
    {
      std::lock_guard lock(camera_m_);
      ++generation_;
    }
    shots_.clear();
    for (double a : session_->rig().plan.pan_deg) {
      Shot shot;
      shot.planned_deg = a;
      shots_.push_back(shot);
    }
    for (const auto& [n, line] : session_->lines()) proc->add_line(line);
    for (const SessionPhoto& p : info.photos) {
      if (p.index < 0 || p.index >= int(shots_.size())) continue;
      shots_[size_t(p.index)].fired = shots_[size_t(p.index)].done = true;
      proc->photo_taken(p.index, p.pan_deg, session_photo_path(info.dir, p.index));
    }
    std::shared_ptr<Processor> old;  // let go of outside the lock: it waits for its workers
    {
      std::lock_guard lock(state_m_);
      old = std::exchange(processor_, proc);
    }
    old.reset();
    {
      std::lock_guard lock(angles_m_);
      head_ = HeadTrack();
    }
    lines_this_run_ = 0;
    last_sweep_ = -INFINITY;
    scan_started_ = Clock::now();
    if (!camera_ok_) open_camera();
    if (!open_gpio() && cfg_.camera_device.trigger == "gpio") {
      const std::string id = info.id, why = gpio_error_;
      drop_session();
      enter_error("gpio: " + why);
      return error_reply("start: the camera's trigger line: " + why + " (session " + id + " kept)");
    }
    if (int(first_line) >= cfg_.scanner.columns) {  // every line is there already
      set_state(State::kFinishing);
      return {{"ok", true}, {"session", info.id}, {"dir", info.dir}, {"first_line", first_line}};
    }
    FrameConfig f;
    f.points = cfg_.scanner.rows;
    f.lines = cfg_.scanner.columns;
    f.elevation_min_deg = cfg_.scanner.elevation_min_deg;
    f.elevation_max_deg = cfg_.scanner.elevation_max_deg;
    f.azimuth_start_deg = cfg_.scanner.azimuth_start_deg;
    f.azimuth_span_deg = cfg_.scanner.azimuth_span_deg;
    Result<void> r = scanner_->configure(f);
    if (r) r = scanner_->start(first_line);
    if (!r) {
      const std::string id = info.id;
      drop_session();
      enter_error("scanner: " + r.error().message);
      return error_reply("start: scanner: " + r.error().message + " (session " + id +
                         " kept; resume it when the scanner answers)");
    }
    set_state(State::kScanning);
    spdlog::info("session {}: scanning from line {} with {} photos planned", info.id, first_line,
                 shots_.size());
    return {{"ok", true}, {"session", info.id}, {"dir", info.dir}, {"first_line", first_line}};
  }

  // ---- acquisition -----------------------------------------------------------
  void step_scanning() {
    auto got = scanner_->next_line(line_wait());
    if (!got) {
      const std::string id = session_ ? session_->info().id : "";
      drop_session();
      enter_error("scanner: " + got.error().message + " (session " + id + " can be resumed)");
      return;
    }
    take_camera_results();
    if (*got) {
      const ScanLine& line = **got;
      bool fresh;
      Result<void> stored;
      {
        std::lock_guard lock(session_m_);
        fresh = !session_->lines().count(line.line);  // a resumed scan sends some again
        if (fresh) stored = session_->append_line(line);
      }
      if (!stored) {
        fail_session("storage: " + stored.error().message);
        return;
      }
      if (fresh) {
        const double sweep = frame_angle_in_sweep(cfg_.scanner, line.frame_angle_deg);
        processor_->add_line(line);
        ++lines_this_run_;
        {
          std::lock_guard lock(angles_m_);
          head_.add(line, sweep);
        }
        angles_cv_.notify_all();
        last_sweep_ = sweep;
      }
    }
    fire_shots();
    if (scanner_->finished()) {
      spdlog::info("session {}: the frame is complete", session_->info().id);
      set_state(State::kFinishing);
    }
  }

  // A triggered camera exposes this long after its edge: a shot is fired
  // that much before the head reaches its angle.
  Clock::duration trigger_lead() const {
    if (cfg_.camera_device.trigger != "gpio") return Clock::duration::zero();
    return std::chrono::duration_cast<Clock::duration>(
        std::chrono::duration<double>(cfg_.camera_device.trigger_delay_us * 1e-6));
  }

  // When a shot is due by the lines' pace (the instrument's clock on the
  // host's, head_track.hpp), less the trigger's lead. Nothing without lines
  // this run, with a head that stands still or an angle too far on.
  std::optional<Clock::time_point> shot_due(const Shot& s) {
    if (lines_this_run_ == 0) return std::nullopt;
    std::optional<Clock::time_point> t;
    {
      std::lock_guard lock(angles_m_);
      t = head_.when_at(s.planned_deg);
    }
    if (t) *t -= trigger_lead();
    return t;
  }

  // The earliest shot_due of the shots not yet fired.
  std::optional<Clock::time_point> next_shot_due() {
    std::optional<Clock::time_point> due;
    for (const Shot& s : shots_)
      if (const auto t = s.fired ? std::nullopt : shot_due(s); t && (!due || *t < *due)) due = t;
    return due;
  }

  // How long to wait for a line: 100 ms, or until the next shot is due.
  std::chrono::milliseconds line_wait() {
    const auto due = next_shot_due();
    if (!due) return 100ms;
    const auto left = std::chrono::ceil<std::chrono::milliseconds>(*due - Clock::now());
    return std::clamp(left, std::chrono::milliseconds(1), std::chrono::milliseconds(100));
  }

  void fire_shots() {
    // The head reaches a planned angle: fire now, by the lines' pace, not
    // when a line past it arrives (a serial line carries each line for
    // milliseconds, and lines can wait in the instrument). If the lines
    // show the head passed it long ago (a resumed scan, a gap in the
    // lines), leave it for a retake.
    if (lines_this_run_ == 0) return;
    const double step = cfg_.scanner.azimuth_span_deg / cfg_.scanner.columns;
    const double late = std::max(1.0, 3 * step);
    const auto now = Clock::now();
    for (size_t i = 0; i < shots_.size(); ++i) {
      Shot& s = shots_[i];
      if (s.fired) continue;
      if (last_sweep_ < s.planned_deg) {
        const auto due = shot_due(s);
        if (!due || *due > now) continue;
      }
      s.fired = true;
      if (last_sweep_ > s.planned_deg + late) {
        s.missed = true;
        s.why = "the head was past it when the scan resumed";
        processor_->photo_missed(int(i), s.why);
        continue;
      }
      queue_camera({int(i), s.planned_deg, false, generation_});
    }
  }

  void queue_camera(const CameraJob& job) {
    {
      std::lock_guard lock(camera_m_);
      camera_jobs_.push_back(job);
      ++camera_pending_;
    }
    camera_cv_.notify_all();
  }

  void take_camera_results() {
    std::deque<CameraResult> results;
    {
      std::lock_guard lock(camera_m_);
      results.swap(camera_results_);
    }
    for (const CameraResult& r : results) {
      if (r.generation != generation_ || r.index >= int(shots_.size())) continue;  // an old run's
      Shot& s = shots_[size_t(r.index)];
      s.done = r.ok;
      s.missed = !r.ok;
      s.why = r.why;
      if (!r.ok) processor_->photo_missed(r.index, r.why);
    }
  }

  void step_finishing() {
    take_camera_results();
    {
      std::unique_lock lock(camera_m_);
      if (camera_pending_ > 0) {
        camera_cv_.wait_for(lock, 100ms);
        return;
      }
    }
    // Shots the scan missed: turn the head there and take them, once.
    bool retaking = false;
    for (size_t i = 0; i < shots_.size(); ++i) {
      Shot& s = shots_[i];
      if (!s.fired) {  // the scan ended before the head got there
        s.fired = s.missed = true;
        s.why = "the scan ended before the head passed it";
      }
      if (s.missed && !s.retaken) {
        s.retaken = true;
        spdlog::info("photo {:02d}: retaking at {:.2f} deg ({})", i, s.planned_deg, s.why);
        queue_camera({int(i), s.planned_deg, true, generation_});
        retaking = true;
      }
    }
    if (retaking) return;
    // The lines on disk first; the last photos then register, and
    // scan.ptx (seconds of formatting on this thread) is written once the
    // processor is idle, before the final texture.
    if (!finished_session_) {
      finished_session_ = true;
      std::lock_guard lock(session_m_);
      if (auto r = session_->sync_lines(); !r) {
        spdlog::error("session {}: {}", session_->info().id, r.error().message);
        error_ = r.error().message;
      }
      processor_->scan_complete();
      return;
    }
    if (!final_queued_) {
      if (processor_->busy()) {
        std::this_thread::sleep_for(50ms);
        return;
      }
      {
        std::lock_guard lock(session_m_);
        if (auto r = session_->finish(); !r) {
          spdlog::error("session {}: {}", session_->info().id, r.error().message);
          error_ = r.error().message;
        }
      }
      final_queued_ = true;
      processor_->write_final();
      return;
    }
    if (!processor_->final_outputs()) {
      std::this_thread::sleep_for(50ms);
      return;
    }
    const FinalOutputs out = *processor_->final_outputs();
    if (out.ok) {
      spdlog::info("session {}: {} of {} photos registered; texture {}, model {}",
                   session_->info().id, out.registered, out.photos, out.texture, out.glb);
      if (const auto rig = processor_->rig_to_carry(); rig && cfg_.processing.carry_rig) {
        const LearnedRig learned{*rig, session_->info().id, out.registered};
        if (auto w =
                save_learned_rig(learned_rig_path(cfg_.storage.path), learned, session_->rig());
            !w)
          spdlog::warn("session {}: the rig it measured is not kept: {}", session_->info().id,
                       w.error().message);
      }
    } else
      spdlog::error("session {}: the texture failed: {}", session_->info().id, out.error);
    last_session_ = session_->info().id;
    session_.reset();  // the processor stays for status until the next start
    finished_session_ = final_queued_ = false;
    set_state(State::kIdle);
  }

  // ---- the camera thread ----------------------------------------------------
  void camera_loop() {
    for (;;) {
      CameraJob job;
      {
        std::unique_lock lock(camera_m_);
        camera_cv_.wait(lock, [&] { return quit_ || !camera_jobs_.empty(); });
        if (quit_) return;
        job = camera_jobs_.front();
        camera_jobs_.pop_front();
      }
      CameraResult r;
      try {
        r = shoot(job);
      } catch (const std::exception& e) {  // the shot fails, not the daemon
        r = {job.index, false, std::string("camera: ") + e.what()};
      }
      r.generation = job.generation;
      std::lock_guard lock(camera_m_);
      camera_results_.push_back(r);
      camera_pending_ = std::max(0, camera_pending_ - 1);
      camera_cv_.notify_all();
    }
  }

  CameraResult shoot(const CameraJob& job) {
    CameraResult out{job.index, false, ""};
    if (job.retake) {
      if (auto m = scanner_->move_to(job.planned_deg, 30s); !m) {
        out.why = "retake: the head did not turn there: " + m.error().message;
        return out;
      }
    }
    const auto timeout = std::chrono::milliseconds(cfg_.camera_device.timeout_ms);
    Result<CameraFrame> frame = fail(ErrorCode::kIo, "not tried");
    Clock::time_point fired{};
    for (int attempt = 0; attempt < 2 && !frame; ++attempt) {
      if (!camera_ok_ && !open_camera()) {
        frame = fail(ErrorCode::kIo, camera_error_);
        continue;
      }
      fired = Clock::now();
      if (trigger_) {
        auto edge = pulse(*trigger_, std::chrono::microseconds(cfg_.gpio.trigger_pulse_us));
        if (!edge) {
          frame = std::unexpected(edge.error());
          continue;
        }
        fired = *edge;
        frame = camera_->next_frame(timeout);
      } else {
        frame = camera_->capture(timeout);
      }
      if (!frame)
        spdlog::warn("photo {:02d}: attempt {}: {}", job.index, attempt + 1, frame.error().message);
    }
    if (!frame) {
      out.why = "camera: " + frame.error().message;
      std::lock_guard lock(state_m_);
      camera_error_ = frame.error().message;
      return out;
    }
    {
      std::lock_guard lock(state_m_);
      camera_error_.clear();
    }
    SessionPhoto p;
    p.index = job.index;
    p.planned_pan_deg = job.planned_deg;
    // Where the head was at the exposure: the lines' angles around it. A
    // triggered exposure starts the camera's delay after the edge.
    const auto exposure_start =
        trigger_
            ? fired + std::chrono::duration_cast<Clock::duration>(
                          std::chrono::duration<double>(cfg_.camera_device.trigger_delay_us * 1e-6))
            : frame->exposed;
    p.pan_deg = job.retake ? job.planned_deg : angle_at_exposure(exposure_start, job.index);
    if (!std::isfinite(p.pan_deg)) p.pan_deg = job.planned_deg;
    p.time_s = std::chrono::duration<double>(fired - scan_started_).count();
    p.sequence = frame->sequence;
    std::string dir;
    {
      std::lock_guard lock(session_m_);
      if (!session_) {
        out.why = "the session ended before the photo came";
        return out;
      }
      dir = session_->info().dir;
    }
    if (auto w = Session::write_photo(dir, p, frame->bgr); !w) {
      out.why = "storage: " + w.error().message;
      return out;
    }
    {
      std::lock_guard lock(session_m_);
      if (session_)
        if (auto w = session_->record_photo(p); !w) spdlog::warn("{}", w.error().message);
    }
    std::shared_ptr<Processor> proc;
    {
      std::lock_guard lock(state_m_);
      proc = processor_;
    }
    // A photo the camera delivered long after the head passed its angle
    // (a slow camera, a retried trigger) shows the wrong place: kept, but
    // taken again after the scan.
    const double late_deg = std::abs(p.pan_deg - job.planned_deg);
    if (!job.retake && late_deg > kLateShotDeg) {
      out.why = "taken " + std::to_string(late_deg) + " degrees from its planned angle";
      spdlog::warn("photo {:02d}: {}", job.index, out.why);
      return out;
    }
    if (proc) proc->photo_taken(job.index, p.pan_deg, session_photo_path(dir, job.index));
    spdlog::info("photo {:02d}: taken at {:.3f} deg (planned {:.3f}), frame {}", job.index,
                 p.pan_deg, job.planned_deg, p.sequence);
    out.ok = true;
    return out;
  }

  // The head's angle at an exposure, from the lines on both sides of it: a
  // shot is fired by the lines' pace before any line past it has come, and
  // only such a line says whether the head went on or stopped meanwhile (an
  // instrument that stalls right at the shot). Waits for it while lines
  // come, at most kExposureLineWait; then the lines before it say (the
  // head on for at most a line past the last; HeadTrack::angle_at).
  double angle_at_exposure(Clock::time_point t, int index) {
    std::unique_lock lock(angles_m_);
    angles_cv_.wait_for(lock, kExposureLineWait,
                        [&] { return quit_ || !lines_coming_ || head_.reached(t); });
    if (!head_.reached(t))
      spdlog::warn(
          "photo {:02d}: no line scanned after its exposure came; its angle is the "
          "lines' before it",
          index);
    return head_.angle_at(t);
  }

  // Whether lines are coming (the acquisition is scanning): the camera
  // thread waits for a line past a shot only then.
  void lines_coming(bool coming) {
    {
      std::lock_guard lock(angles_m_);
      lines_coming_ = coming;
    }
    angles_cv_.notify_all();
  }

  // ---- state -----------------------------------------------------------------
  void set_state(State s) {
    state_ = s;
    lines_coming(s == State::kScanning);
    show_led(s);
    notifier_.status(status_line());
    publish();
  }

  void enter_error(const std::string& why) {
    spdlog::error("{}", why);
    error_ = why;
    set_state(State::kError);
  }

  // The disk refused a line: stop scanning; what is written stays resumable.
  void fail_session(const std::string& why) {
    if (auto r = scanner_->stop(); !r) spdlog::warn("stop: {}", r.error().message);
    drop_session();
    enter_error(why);
  }

  void drop_session() {
    // Nothing in flight may write into a session that is closed.
    {
      std::lock_guard lock(camera_m_);
      camera_jobs_.clear();
      camera_pending_ = 0;
      camera_results_.clear();
      ++generation_;  // a shot still in the camera's hands belongs to no run now
    }
    std::lock_guard lock(session_m_);
    if (session_) last_session_ = session_->info().id;
    session_.reset();
    finished_session_ = final_queued_ = false;
  }

  std::string status_line() {
    std::string s = state_name(state_);
    if (session_) s += ": session " + session_->info().id;
    if (state_ == State::kScanning)
      s += ", " + std::to_string(session_lines()) + "/" + std::to_string(cfg_.scanner.columns) +
           " lines";
    if (!error_.empty() && state_ == State::kError) s += ": " + error_;
    return s;
  }

  uint64_t session_lines() {
    std::lock_guard lock(session_m_);
    return session_ ? session_->info().lines_stored : 0;
  }

  // What the control thread reports, copied from the acquisition thread.
  void publish() {
    Published p;
    p.state = state_;
    p.session = session_ ? session_->info().id : last_session_;
    p.dir = session_ ? session_->info().dir
                     : (last_session_.empty() ? "" : cfg_.storage.path + "/" + last_session_);
    if (session_) last_lines_ = session_lines();
    p.lines = last_lines_;
    p.scanner = scanner_->stats();
    p.camera = camera_->stats();
    p.error = error_;
    p.photos_planned = int(shots_.size());
    for (const Shot& s : shots_) p.photos_taken += s.done;
    std::lock_guard lock(state_m_);
    published_ = std::move(p);
  }

  json status_json() {
    Published p;
    std::shared_ptr<Processor> proc;
    std::string camera_error;
    {
      std::lock_guard lock(state_m_);
      p = published_;
      proc = processor_;
      camera_error = camera_error_;
    }
    json j = {{"ok", true},
              {"state", state_name(p.state)},
              {"session", p.session},
              {"session_dir", p.dir},
              {"lines", p.lines},
              {"lines_total", cfg_.scanner.columns},
              {"photos_planned", p.photos_planned},
              {"photos_taken", p.photos_taken}};
    if (!p.error.empty()) j["error"] = p.error;
    j["scanner"] = {{"lines", p.scanner.lines},
                    {"line_rate_hz", p.scanner.line_rate_hz},
                    {"reconnects", p.scanner.reconnects},
                    {"restarts", p.scanner.restarts},
                    {"gaps", p.scanner.gaps},
                    {"corrupted_records", p.scanner.corrupted_records},
                    {"last_message", p.scanner.last_message}};
    j["camera"] = {{"device", cfg_.camera_device.device},
                   {"frames", p.camera.frames},
                   {"timeouts", p.camera.timeouts},
                   {"damaged", p.camera.damaged},
                   {"reopens", p.camera.reopens}};
    if (!camera_error.empty()) j["camera"]["error"] = camera_error;
    {
      std::lock_guard lock(state_m_);
      if (!gpio_error_.empty()) j["gpio_error"] = gpio_error_;
    }
    int registered = 0;
    if (proc) {
      const json ps = proc->status();
      for (const json& ph : ps["photos"]) registered += ph["state"] == "registered";
      j["photos"] = ps["photos"];
      j["preview"] = ps["preview"];
      j["session_rig"] = ps["session_rig"];
      if (ps.contains("result")) j["result"] = ps["result"];
    } else {
      j["photos"] = json::array();
    }
    j["photos_registered"] = registered;
    return j;
  }

  struct Published {
    State state = State::kIdle;
    std::string session, dir, error;
    uint64_t lines = 0;
    ScannerStats scanner;
    CameraStats camera;
    int photos_planned = 0, photos_taken = 0;
  };

  DaemonOptions o_;
  RigConfig cfg_;
  Notifier notifier_;
  std::optional<ControlServer> control_;
  std::unique_ptr<Scanner> scanner_;
  std::unique_ptr<V4l2Syscalls> remote_v4l2_;
  std::unique_ptr<Camera> camera_;
  std::unique_ptr<Gpio> gpio_;
  std::unique_ptr<OutputLine> trigger_;
  std::unique_ptr<StatusLed> led_;

  // The acquisition thread's.
  State state_ = State::kIdle;
  std::string error_, last_session_;
  std::vector<Shot> shots_;
  bool finished_session_ = false, final_queued_ = false;
  uint64_t lines_this_run_ = 0, last_lines_ = 0;
  double last_sweep_ = -INFINITY;  // the last line's head angle, in the sweep
  Clock::time_point scan_started_{};

  std::mutex session_m_;  // session_: the acquisition and camera threads
  std::optional<Session> session_;

  std::mutex angles_m_;                // head_, lines_coming_: the acquisition and camera threads
  std::condition_variable angles_cv_;  // a line added, or lines_coming_ changed
  bool lines_coming_ = false;
  HeadTrack head_;  // the recent lines' head angles and times

  std::mutex camera_m_;
  std::condition_variable camera_cv_;
  std::deque<CameraJob> camera_jobs_;
  std::deque<CameraResult> camera_results_;
  int camera_pending_ = 0;
  uint64_t generation_ = 0;  // written under camera_m_ by the acquisition thread
  std::atomic<bool> camera_ok_{false};

  std::mutex cmd_m_;
  std::condition_variable cmd_cv_;
  std::deque<Command> commands_;
  std::atomic<bool> quit_{false};

  std::mutex state_m_;  // what the control thread reads
  Published published_;
  std::shared_ptr<Processor> processor_;
  std::string camera_error_, gpio_error_;
};

}  // namespace

Result<std::unique_ptr<Daemon>> Daemon::create(const DaemonOptions& o) {
  auto cfg = load_rig_config(o.config_path);
  // Unreadable or refused, the configuration is the operator's to mend
  // (scanrigd exits 2 and systemd does not restart it); the start-up's
  // other failures (the storage, the control socket) may pass.
  if (!cfg) return fail(ErrorCode::kConfig, cfg.error().message);
  auto d = std::make_unique<DaemonImpl>(o, *cfg);
  if (auto r = d->init(); !r) return std::unexpected(r.error());
  return std::unique_ptr<Daemon>(std::move(d));
}

}  // namespace scanrig
