// fdpe-swarm: local launcher for a whole swarm on this host. See `fdpe-swarm up --help`.
#include <cstdio>

#include "fdpe/config/config.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/cli.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "swarm_app.hpp"

int main(int argc, char** argv) {
  using namespace fdpe;
  CLI::App cli{"fdpe-swarm: run an FDPE swarm of real processes on this host.\n"
               "Exit codes: 0 ok (and bit-identical to fdpe-sim), 1 error or mismatch, 2 bad config, "
               "5 stopped by SIGINT/SIGTERM, 6 a launched process failed (for good, after its restarts)."};
  cli.require_subcommand(1);
  cli.fallthrough();  // options of the launcher itself (--log-level) may follow "up CONFIG" too
  auto* up = cli.add_subcommand("up", "start fdpe-datagen and K fdpe-agent processes, wait, gather results");
  services::SwarmOptions opts;
  bool no_compare = false, no_progress = false;
  std::string log_level = "info";
  up->add_option("config", opts.config_path, "swarm YAML config")->required();
  up->add_option("-o,--out", opts.results_dir, "results folder (overrides output.dir)");
  up->add_option("--agent-bin", opts.agent_bin, "fdpe-agent executable");
  up->add_option("--datagen-bin", opts.datagen_bin, "fdpe-datagen executable");
  up->add_option("--participant-id-base", opts.participant_id_base,
                 "fixed RTPS participant ids from this base (automatic above 90 agents)");
  std::string restart = "no";
  up->add_option("--restart", restart, "restart policy for failed processes: no | on-failure (not after exit 2, 4, 5, 7)")
      ->check(CLI::IsMember({"no", "on-failure"}));
  up->add_option("--max-restarts", opts.max_restarts, "restarts per process under --restart on-failure (default 5)");
  up->add_option("--chaos-kills", opts.chaos_kills, "SIGKILL this many agents at random moments (needs --restart on-failure)");
  up->add_option("--chaos-seed", opts.chaos_seed, "seed of the chaos kills (which agents, when)");
  up->add_option("--chaos-agents", opts.chaos_agents, "only these agents may be killed (default: any)")->delimiter(',');
  up->add_option("--stop-timeout", opts.stop_timeout_s, "seconds between SIGTERM and SIGKILL when stopping (default 10)");
  up->add_flag("--resume", opts.resume, "keep the agents' checkpoints of an interrupted session and continue it");
  up->add_flag("--no-compare", no_compare, "skip the bit-for-bit check against the in-process simulator");
  up->add_flag("--no-progress", no_progress, "no live progress lines");
  runtime::add_log_level_option(cli, log_level);
  if (const auto rc = runtime::parse_cli(cli, argc, argv)) return *rc;
  opts.compare_with_simulator = !no_compare;
  opts.restart_on_failure = restart == "on-failure";
  opts.progress = !no_progress;
  runtime::init_logging("fdpe-swarm", -1, log_level);
  try {
    services::SwarmApp app(config::load_config(opts.config_path), opts);
    return app.run();
  } catch (const config::ConfigError& e) {
    std::fprintf(stderr, "fdpe-swarm: %s\n", e.what());
    return runtime::kExitBadConfig;
  } catch (const core::Error& e) {
    std::fprintf(stderr, "fdpe-swarm: %s: %s\n", opts.config_path.c_str(), e.what());
    return runtime::kExitBadConfig;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fdpe-swarm: %s\n", e.what());
    return runtime::kExitError;
  }
}
