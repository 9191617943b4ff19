// scanrigd: the acquisition daemon (systemd's scanrig.service).
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/sinks/systemd_sink.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <cstdlib>

#include "core/command_line.hpp"
#include "core/memory.hpp"
#include "daemon/daemon.hpp"

namespace {
std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }
}  // namespace

int main(int argc, char** argv) {
  scanrig::keep_freed_image_memory();  // core/memory.hpp
  CLI::App app{
      "scanrigd: drives the scanner and the camera, takes a photo at each planned pan position, "
      "registers and blends the photos as the scan lines arrive (docs/daemon.md)"};
  app.set_version_flag("--version", "scanrigd " SCANRIG_VERSION);
  scanrig::DaemonOptions o;
  o.config_path = "/etc/scanrig/scanrig.toml";
  app.add_option("-c,--config", o.config_path, "the rig's configuration (docs/config.md)")
      ->capture_default_str();
  std::string level = "info";
  app.add_option("--log-level", level, "trace | debug | info | warn | error")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error"}))
      ->capture_default_str();
  app.add_option("--debug-stall-after-lines", o.debug_stall_after_lines,
                 "tests only: hang the acquisition loop after this many lines")
      ->group("");  // hidden
  if (const auto code = scanrig::parse_command_line(app, argc, argv)) return *code;

  // Under systemd the journal takes the log (with priorities); otherwise stderr.
  if (std::getenv("JOURNAL_STREAM") || std::getenv("INVOCATION_ID"))
    spdlog::set_default_logger(std::make_shared<spdlog::logger>(
        "scanrigd", std::make_shared<spdlog::sinks::systemd_sink_mt>("scanrigd")));
  else
    spdlog::set_default_logger(spdlog::stderr_color_mt("scanrigd"));
  spdlog::set_level(spdlog::level::from_str(level));

  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  std::signal(SIGPIPE, SIG_IGN);
  auto d = scanrig::Daemon::create(o);
  if (!d) {
    spdlog::error("{}", d.error().message);
    std::fprintf(stderr, "scanrigd: %s\n", d.error().message.c_str());
    // 2: a configuration it refuses (scanrig.service does not restart it);
    // 1: the storage or the control socket failed, which a restart may mend.
    return d.error().code == scanrig::ErrorCode::kConfig ? 2 : 1;
  }
  return (*d)->run(g_stop);
}
