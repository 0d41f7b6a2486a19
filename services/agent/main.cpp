// fdpe-agent: one agent of the swarm, as a daemon. See `fdpe-agent --help` and docs/operations.md.
#include <memory>
#include <utility>
#include <vector>

#include "agent_app.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/runtime/cli.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/service.hpp"

int main(int argc, char** argv) {
  using namespace fdpe;
  CLI::App cli{"fdpe-agent: one agent of an FDPE swarm over Fast DDS.\n"
               "Exit codes: 0 done, 1 error, 2 bad config, id or state (a checkpoint of another run, a state\n"
               "directory in use, neighbours with another configuration), 3 timeout or peer lost for good,\n"
               "4 diverged, 5 stopped by SIGINT/SIGTERM, 7 a neighbour's replayed vector differed.\n"
               "Killed and restarted with the same command line, it resumes from its last checkpoint."};
  std::string config_path, log_level = "info", log_format = "auto";
  services::AgentOptions opts;
  cli.add_option("-c,--config", config_path, "swarm YAML config")->required();
  cli.add_option("-i,--id", opts.id, "this agent's id, 0..K-1")->required();
  cli.add_option("--participant-id", opts.participant_id, "fixed RTPS participant id (needed above ~100 per host)");
  cli.add_option("--only", opts.only, "run only these runs (by name)")->delimiter(',');
  std::vector<std::string> peers;
  cli.add_option("--peers", peers, "unicast discovery to these hosts' IPv4 addresses (overrides dds.peers)")->delimiter(',');
  cli.add_option("-o,--out", opts.results_dir, "results folder (overrides output.dir)");
  cli.add_option("--state-dir", opts.state_dir, "checkpoints and dataset copy (overrides agent.state_dir)");
  cli.add_flag("--fresh", opts.fresh, "discard this agent's checkpoints and dataset copy, start at round 0");
  runtime::add_log_level_option(cli, log_level, log_format);
  runtime::add_version_flag(cli, "fdpe-agent");
  if (const auto rc = runtime::parse_cli(cli, argc, argv)) return *rc;
  runtime::init_logging("fdpe-agent", opts.id, log_level, log_format);
  return runtime::run_service("fdpe-agent", [&] {
    config::Config cfg = config::load_config(config_path);
    if (!peers.empty()) config::override_peers(cfg, peers);
    return std::make_unique<services::AgentApp>(std::move(cfg), opts);
  });
}
