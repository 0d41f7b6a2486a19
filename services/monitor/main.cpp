// fdpe-monitor: a swarm's live state from its JSON logs (or its DDS status topic), and a figure
// drawn from the logs alone. See docs/monitoring.md.
#include <unistd.h>

#include <cstdio>

#include "fdpe/config/config.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/core/stop.hpp"
#include "fdpe/monitor/follower.hpp"
#include "fdpe/runtime/cli.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/service.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/signals.hpp"
#include "monitor_app.hpp"

int main(int argc, char** argv) {
  using namespace fdpe;
  CLI::App cli{"fdpe-monitor: follow a swarm's JSON log lines (files, folders of *.log, or stdin) and show every\n"
               "agent's state, run, epoch, sq_emp_error, iterations/s, restarts and silence; or read the DDS\n"
               "status topic (--dds); or draw the logs' learning curves, restarts and stalls (plot).\n"
               "Exit codes: 0 ok (also after SIGINT/SIGTERM while following), 1 error (I/O, DDS, gnuplot\n"
               "missing or failing, nothing to plot), 2 bad usage, unreadable path or bad config."};
  services::MonitorOptions o;
  bool no_colour = false;
  double stall_after = 0.0;
  std::string log_level = "error", log_format = "auto";  // Fast DDS warnings would break the table
  cli.add_option("paths", o.paths, "log files, folders (every *.log inside, also logs/*.log), '-' for stdin "
                                   "(the default when stdin is not a terminal)");
  cli.add_flag("--once", o.once, "print what the logs hold now and exit (no following)");
  cli.add_flag("--json", o.json, "JSON instead of the table: one document (--once), or one per line and update");
  cli.add_option("--interval", o.interval_s, "seconds between updates when following (default 2)")
      ->check(CLI::Range(0.05, 3600.0));
  auto* stall = cli.add_option("--stall-after", stall_after,
                               "an agent silent this many seconds is stalled (default: max(10, 3 x the waiting-line "
                               "interval, 3 x the median epoch duration) from the logs)")
                    ->check(CLI::Range(0.001, 1e9));
  cli.add_flag("--no-colour,--no-color", no_colour, "no ANSI colour (also when NO_COLOR is set)");
  cli.add_option("--dds", o.dds_config, "read the live fdpe_status DDS topic of the swarm of this YAML config instead "
                                        "of logs");
  cli.add_option("--participant-id", o.participant_id, "--dds: fixed RTPS participant id");
  cli.add_option("--wait", o.dds_wait_s, "--dds --once: wait up to this many seconds for every agent's status "
                                         "(default 10)")
      ->check(CLI::Range(0.0, 86400.0));
  runtime::add_log_level_option(cli, log_level, log_format);

  services::PlotCommand plot;
  double plot_stall = 0.0;
  auto* plot_cmd = cli.add_subcommand("plot", "draw the logs' squared empirical errors (one panel per run: every agent "
                                              "and their mean), restarts and stalls into a PNG with gnuplot");
  plot_cmd->add_option("paths", plot.paths, "log files, folders or '-'")->required();
  plot_cmd->add_option("-o,--output", plot.output, "PNG to write")->required();
  auto* plot_stall_opt = plot_cmd->add_option("--stall-after", plot_stall, "stall threshold in seconds (default: as "
                                                                           "for the table)")
                             ->check(CLI::Range(0.001, 1e9));
  plot_cmd->add_option("--gnuplot", plot.gnuplot, "gnuplot executable (default: gnuplot on PATH)");
  plot_cmd->add_option("--width", plot.width, "width in pixels (default 1400)")->check(CLI::Range(300, 10000));

  runtime::add_version_flag(cli, "fdpe-monitor");
  if (const auto rc = runtime::parse_cli(cli, argc, argv)) return *rc;
  runtime::init_logging("fdpe-monitor", -1, log_level, log_format);
  if (*stall) o.stall_after_s = stall_after;
  if (*plot_stall_opt) plot.stall_after_s = plot_stall;
  o.colour = !no_colour;

  try {
    if (*plot_cmd) return services::run_plot(plot);
    if (!o.dds_config.empty() && !o.paths.empty()) {
      std::fprintf(stderr, "fdpe-monitor: --dds reads the status topic: give no log paths with it\n");
      return runtime::kExitBadConfig;
    }
    if (o.dds_config.empty() && o.paths.empty()) {
      if (isatty(STDIN_FILENO) == 1) {
        std::fprintf(stderr, "fdpe-monitor: no input: give log files or folders (e.g. results/swarm-demo/logs), "
                             "'-' for stdin, or --dds FILE (--help)\n");
        return runtime::kExitBadConfig;
      }
      o.paths.push_back("-");
    }
    // SIGINT/SIGTERM end the following cleanly (exit 0): blocked here, before DDS starts threads.
    core::StopSource stop;
    runtime::StopSignals signals([&stop](int) { stop.request_stop(); });
    if (!o.dds_config.empty()) return services::run_dds_monitor(o, stop.token());
    return services::run_log_monitor(o, stop.token());
  } catch (const std::exception& e) {  // a PathError, ConfigError or CredentialsError is bad input (2)
    return runtime::exit_on("fdpe-monitor", e, runtime::Stage::kRunning);
  }
}
