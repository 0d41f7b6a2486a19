// fdpe-datagen: generates and serves every agent's LQR trajectories. See docs/operations.md.
#include <memory>
#include <utility>
#include <vector>

#include "datagen_app.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/runtime/cli.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/service.hpp"

int main(int argc, char** argv) {
  using namespace fdpe;
  CLI::App cli{"fdpe-datagen: generate each agent's trajectories from the seed and serve them over DDS.\n"
               "Exit codes: 0 every agent confirmed, 1 error, 2 bad config, 3 confirmation timeout, 5 stopped."};
  std::string config_path, log_level = "info", log_format = "auto";
  services::DatagenOptions opts;
  cli.add_option("-c,--config", config_path, "swarm YAML config")->required();
  cli.add_option("--participant-id", opts.participant_id, "fixed RTPS participant id");
  std::vector<std::string> peers;
  cli.add_option("--peers", peers, "unicast discovery to these hosts' IPv4 addresses (overrides dds.peers)")->delimiter(',');
  cli.add_option("-o,--out", opts.results_dir, "results folder (overrides output.dir)");
  cli.add_flag("--serve", opts.linger_forever, "keep serving late joiners until SIGTERM");
  runtime::add_log_level_option(cli, log_level, log_format);
  runtime::add_version_flag(cli, "fdpe-datagen");
  if (const auto rc = runtime::parse_cli(cli, argc, argv)) return *rc;
  runtime::init_logging("fdpe-datagen", -1, log_level, log_format);
  return runtime::run_service("fdpe-datagen", [&] {
    config::Config cfg = config::load_config(config_path);
    if (!peers.empty()) config::override_peers(cfg, peers);
    return std::make_unique<services::DatagenApp>(std::move(cfg), opts);
  });
}
