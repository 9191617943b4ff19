// The programs' command lines: one rule for how a bad one ends.
// Header-only, for the mains that link CLI11 (scanrig, scanrigd,
// scanrigctl, scanrig-sim); the libraries do not depend on it.
#pragma once

#include <CLI/CLI.hpp>
#include <filesystem>
#include <iostream>
#include <optional>
#include <string>
#include <vector>

namespace scanrig {

// Exit code for a command line that is bad input: the same 2 as a bad file or
// a bad configuration (docs/architecture.md, exit codes), not CLI11's own
// (105 and up), which a script or systemd cannot tell from a crash's.
inline constexpr int kBadCommandLine = 2;

// Parses argv into `app`. nullopt: go on. Otherwise the program's exit code,
// CLI11's message already printed: 0 after --help or --version, and
// kBadCommandLine for an unknown option, a missing argument or a value out
// of range (the message names the option).
// A word that is no command, where one is required, is named with the
// commands there are (CLI11 says only that one is required).
inline std::optional<int> parse_command_line(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
    return std::nullopt;
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);
    const std::vector<std::string> left = app.remaining();
    if (app.get_require_subcommand_min() > 0 && app.get_subcommands().empty() && !left.empty() &&
        !left.front().starts_with('-')) {
      std::string commands;
      for (const CLI::App* c : app.get_subcommands([](const CLI::App*) { return true; }))
        commands += (commands.empty() ? "" : ", ") + c->get_name();
      std::cerr << std::filesystem::path(argv[0]).filename().string() << ": unknown command '"
                << left.front() << "' (the commands: " << commands << ")\n";
      return kBadCommandLine;
    }
    app.exit(e);
    return kBadCommandLine;
  }
}

}  // namespace scanrig
