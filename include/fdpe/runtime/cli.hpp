#pragma once
// Command-line plumbing shared by the service mains (CLI11).
#include <CLI/CLI.hpp>
#include <optional>
#include <string>

#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/version.hpp"

namespace fdpe::runtime {

/// Adds --log-level (debug, info, warn, error) bound to `level`, and --log-format (auto, text,
/// json) bound to `format`.
inline void add_log_level_option(CLI::App& app, std::string& level, std::string& format) {
  app.add_option("--log-level", level, "debug, info, warn or error")
      ->check(CLI::IsMember({"debug", "info", "warn", "error"}));
  app.add_option("--log-format", format,
                 "auto (readable text on a terminal, else one JSON object per line), text or json")
      ->check(CLI::IsMember({"auto", "text", "json"}));
}

/// Adds --version: prints "<program> <version> (commit <commit>)" and exits 0.
inline void add_version_flag(CLI::App& app, const std::string& program) {
  app.set_version_flag("--version", version_line(program), "print the version and the git commit it was built from");
}

/// Parses argv. Returns nothing to go on, or the exit code to return now: 0 after --help,
/// kExitBadConfig after a usage error (CLI11 has printed its message).
inline std::optional<int> parse_cli(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? kExitOk : kExitBadConfig;
  }
  return std::nullopt;
}

}  // namespace fdpe::runtime
