#pragma once
// fdpe-monitor's three modes, each a function of its options and a stop token (SIGINT/SIGTERM):
// following logs, reading the DDS status topic, and drawing a figure from logs.
// Return values are the documented exit codes (main.cpp's --help).
#include <optional>
#include <string>
#include <vector>

#include "fdpe/core/stop.hpp"

namespace fdpe::services {

struct MonitorOptions {
  std::vector<std::string> paths;         ///< files, folders, "-" (stdin)
  bool once = false;                      ///< a snapshot of what the sources hold now
  bool json = false;                      ///< JSON instead of the table (one document per update)
  double interval_s = 2.0;                ///< between updates when following
  std::optional<double> stall_after_s;    ///< fixed stall threshold; unset: derived from the logs
  bool colour = true;                     ///< ANSI colour on a terminal (off: NO_COLOR, --no-colour)
  // --dds
  std::string dds_config;                 ///< the swarm's YAML: domain, run_id, K, runs
  int participant_id = -1;
  double dds_wait_s = 10.0;               ///< --once: wait this long for every agent's status
};

struct PlotCommand {
  std::vector<std::string> paths;
  std::string output;
  std::optional<double> stall_after_s;
  std::string gnuplot = "gnuplot";
  int width = 1400;
};

/// Follows (or reads once) the logs. Throws monitor::PathError for an unreadable path.
int run_log_monitor(const MonitorOptions& o, const core::StopToken& stop);
/// The same table from the fdpe_status topic. Throws config::ConfigError for a bad config.
int run_dds_monitor(const MonitorOptions& o, const core::StopToken& stop);
/// `fdpe-monitor plot`. Throws monitor::PathError for an unreadable path.
int run_plot(const PlotCommand& p);

}  // namespace fdpe::services
