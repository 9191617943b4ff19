// scanrigctl: talks to scanrigd over its control socket (docs/daemon.md).
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <thread>

#include "config/rig_config.hpp"
#include "core/command_line.hpp"
#include "daemon/control.hpp"

namespace {

using nlohmann::json;
using namespace std::chrono_literals;

std::string fixed(double v, int digits) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", digits, v);
  return b;
}

std::string photo_row(const json& p) {
  std::ostringstream o;
  char idx[8];
  std::snprintf(idx, sizeof idx, "%02d", p.value("index", 0));
  o << "  " << idx << "  pan " << std::setw(6)
    << fixed(p.value("pan_deg", p.value("planned_pan_deg", 0.0)), 1) << "  " << std::left
    << std::setw(11) << p.value("state", "?") << std::right;
  if (p.contains("mean_edge_px")) {
    o << "  edge " << fixed(p["mean_edge_px"].get<double>(), 2) << " px (mean), ";
    if (p.value("placed_by", "") == "session rig")
      o << "placed by the session's rig";
    else
      o << p.value("inliers", 0) << " inliers";
  }
  if (p.contains("preview_latency_s"))
    o << ", in the preview " << fixed(p["preview_latency_s"].get<double>(), 2)
      << " s after the scan covered it";
  if (p.contains("note")) o << "  (" << p["note"].get<std::string>() << ")";
  return o.str();
}

void print_status(const json& s, bool photos) {
  std::cout << "state: " << s.value("state", "?");
  if (!s.value("session", "").empty())
    std::cout << "   session " << s["session"].get<std::string>();
  std::cout << "\n";
  if (s.contains("error")) std::cout << "error: " << s["error"].get<std::string>() << "\n";
  std::cout << "lines: " << s.value("lines", 0) << "/" << s.value("lines_total", 0) << " ("
            << fixed(s["scanner"].value("line_rate_hz", 0.0), 1) << " lines/s, "
            << s["scanner"].value("reconnects", 0) << " reconnects)\n";
  std::cout << "photos: " << s.value("photos_planned", 0) << " planned, "
            << s.value("photos_taken", 0) << " taken, " << s.value("photos_registered", 0)
            << " registered\n";
  if (s["camera"].contains("error"))
    std::cout << "camera: " << s["camera"]["error"].get<std::string>() << "\n";
  if (s.contains("session_rig") && s["session_rig"].is_object()) {
    const json& r = s["session_rig"];
    std::cout << "session rig: ";
    if (r.value("carried", false))
      std::cout << "carried from an earlier session"
                << (r.value("refined_on_edges", 0) > 0
                        ? ", refined on " + std::to_string(r.value("refined_on_edges", 0)) +
                              " photos' edges"
                        : std::string());
    else if (!r.value("fitted", false))
      std::cout << "none yet";
    else
      std::cout << "fitted to " << r.value("fitted_to", 0) << " photo(s)"
                << (r.value("founded_by_one_photo", false) ? ", founded by the one that passed"
                                                           : "")
                << (r.value("refined_on_edges", 0) > 0
                        ? ", refined on " + std::to_string(r.value("refined_on_edges", 0)) +
                              " photos' edges"
                        : std::string());
    std::cout << " (" << r.value("shots", 0) << " photo(s) registered alone, passed or not)\n";
  }
  if (photos)
    for (const json& p : s["photos"]) std::cout << photo_row(p) << "\n";
  if (s.contains("preview")) std::cout << "preview: " << s["preview"].get<std::string>() << "\n";
  if (s.contains("result")) {
    const json& r = s["result"];
    if (r.value("ok", false))
      std::cout << "texture map:   " << r.value("texture", "") << "\n"
                << "Fig. 8b view:  " << r.value("borders", "") << "\n"
                << "model (glTF):  " << r.value("glb", "") << "\n"
                << r.value("registered", 0) << " of " << r.value("photos", 0)
                << " photos in the texture, " << fixed(100 * r.value("covered_fraction", 0.0), 1)
                << "% of the returns coloured\n";
    else
      std::cout << "texture failed: " << r.value("error", "") << "\n";
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"scanrigctl: control and watch scanrigd"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "scanrigctl " SCANRIG_VERSION);
  std::string socket = "/run/scanrig/control.sock", config;
  bool as_json = false;
  int timeout_s = 20;
  auto* sock_opt =
      app.add_option("-s,--socket", socket, "the daemon's control socket")->capture_default_str();
  app.add_option("-c,--config", config, "read the socket's path from this scanrig.toml")
      ->excludes(sock_opt);
  app.add_flag("--json", as_json, "print the daemon's JSON replies (one per line)");
  app.add_option("--timeout", timeout_s, "seconds to wait for a reply")
      ->check(CLI::Range(1, 3600))
      ->capture_default_str();

  auto* status = app.add_subcommand("status", "the daemon's state, the scan, every photo");
  auto* start = app.add_subcommand("start", "start a scan (a new session)");
  int photos = 0;
  std::vector<double> pans;
  auto* n_opt = start->add_option("--photos", photos, "photos spread over the frame")
                    ->check(CLI::Range(1, 64));
  start->add_option("--pan", pans, "photos at these pan angles (degrees)")
      ->delimiter(',')
      ->excludes(n_opt);
  auto* stop = app.add_subcommand("stop", "stop the scan (the session stays resumable)");
  auto* sessions = app.add_subcommand("sessions", "the sessions on the daemon's storage");
  auto* session = app.add_subcommand("session", "one session");
  std::string id;
  session->add_option("ID", id, "the session")->required();
  auto* resume = app.add_subcommand("resume", "resume an interrupted session");
  resume->add_option("ID", id, "the session")->required();
  auto* watch =
      app.add_subcommand("watch", "live progress until the daemon is idle again, then the results");
  double every_s = 0.5;
  watch->add_option("--every", every_s, "seconds between updates")
      ->check(CLI::Range(0.05, 3600.0))
      ->capture_default_str();
  if (const auto code = scanrig::parse_command_line(app, argc, argv)) return *code;

  if (!config.empty()) {
    auto cfg = scanrig::load_rig_config(config);
    if (!cfg) {
      std::fprintf(stderr, "scanrigctl: %s\n", cfg.error().message.c_str());
      return 2;
    }
    socket = cfg->control.socket;
  }
  auto ask = [&](const json& req) -> std::optional<json> {
    auto r = scanrig::control_request(socket, req, std::chrono::seconds(timeout_s));
    if (!r) {
      std::fprintf(stderr, "scanrigctl: %s\n", r.error().message.c_str());
      return std::nullopt;
    }
    return *r;
  };
  auto reply_code = [&](const json& r) {
    if (as_json) std::cout << r.dump() << "\n";
    if (!r.value("ok", false)) {
      if (!as_json) std::fprintf(stderr, "scanrigctl: %s\n", r.value("error", "failed").c_str());
      return 1;
    }
    return 0;
  };

  json req;
  if (*status) req = {{"cmd", "status"}};
  if (*stop) req = {{"cmd", "stop"}};
  if (*sessions) req = {{"cmd", "sessions"}};
  if (*session) req = {{"cmd", "session"}, {"id", id}};
  if (*resume) req = {{"cmd", "resume"}, {"id", id}};
  if (*start) {
    req = {{"cmd", "start"}};
    if (photos > 0) req["plan"] = {{"photos", photos}};
    if (!pans.empty()) req["plan"] = {{"pan_deg", pans}};
  }
  if (*watch) {
    const bool tty = isatty(STDOUT_FILENO) && !as_json;
    std::string shown, progress;  // photo rows printed; the last progress line
    for (;;) {
      auto r = ask({{"cmd", "status"}});
      if (!r) return 2;
      if (!r->value("ok", false)) return reply_code(*r);
      const std::string state = r->value("state", "?");
      if (as_json) {
        std::cout << r->dump() << "\n" << std::flush;
      } else {
        std::ostringstream line;
        line << state << "  lines " << r->value("lines", 0) << "/" << r->value("lines_total", 0)
             << "  photos taken " << r->value("photos_taken", 0) << "/"
             << r->value("photos_planned", 0) << ", registered "
             << r->value("photos_registered", 0);
        for (const json& p : (*r)["photos"])
          if (p.value("state", "") == "registered" || p.value("state", "") == "failed" ||
              p.value("state", "") == "missed") {
            const std::string row = photo_row(p);
            if (shown.find(row) == std::string::npos)
              std::cout << (tty ? "\r\033[K" : "") << row << "\n";
            shown += row + "\n";
          }
        if (tty)
          std::cout << "\r\033[K" << line.str() << std::flush;
        else if (line.str() != progress)
          std::cout << line.str() << "\n" << std::flush;
        progress = line.str();
      }
      if (state == "idle" || state == "error") {
        if (!as_json) {
          std::cout << (tty ? "\r\033[K" : "") << "\n";
          print_status(*r, false);
        }
        return state == "error" ? 1 : 0;
      }
      std::this_thread::sleep_for(std::chrono::duration<double>(every_s));
    }
  }
  auto r = ask(req);
  if (!r) return 2;
  if (!as_json && r->value("ok", false)) {
    if (*status) print_status(*r, true);
    if (*start || *resume)
      std::cout << "session " << r->value("session", "") << " scanning from line "
                << r->value("first_line", 0) << " (" << r->value("dir", "") << ")\n";
    if (*stop) std::cout << "stopped session " << r->value("session", "") << " (resumable)\n";
    if (*sessions)
      for (const json& s : (*r)["sessions"])
        std::cout << s.value("id", "") << "  " << std::left << std::setw(12) << s.value("state", "")
                  << std::right << s.value("lines", 0) << "/" << s.value("lines_total", 0)
                  << " lines, " << s.value("photos", 0) << " photos  " << s.value("dir", "")
                  << "\n";
    if (*session) std::cout << r->dump(2) << "\n";
  }
  return reply_code(*r);
}
