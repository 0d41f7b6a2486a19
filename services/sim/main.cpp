// fdpe-sim: the in-process network simulator. See `fdpe-sim --help` and docs/operations.md.
#include <memory>

#include "fdpe/config/config.hpp"
#include "fdpe/runtime/cli.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/service.hpp"
#include "sim_app.hpp"

int main(int argc, char** argv) {
  using namespace fdpe;
  CLI::App cli{"fdpe-sim: run Fast Diffusion, Diffusion GTD2 and ALG2 over K in-process agents.\n"
               "Exit codes: 0 ok, 1 error, 2 bad config, 4 diverged, 5 stopped by signal."};
  std::string config_path, log_level = "info", log_format = "auto";
  services::SimOptions opts;
  std::int64_t epochs = 0;
  bool no_progress = false;
  cli.add_option("-c,--config", config_path, "YAML config (default: the embedded auv-default.yaml)");
  cli.add_option("-o,--out", opts.out_dir, "results folder (overrides output.dir)");
  cli.add_option("-e,--epochs", epochs, "number of epochs (overrides algorithm.epochs)")->check(CLI::PositiveNumber);
  cli.add_option("--only", opts.only, "run only these runs (by name)")->delimiter(',');
  cli.add_flag("--no-progress", no_progress, "no terminal progress display");
  cli.add_flag("--alone", opts.alone,
               "also run each agent alone on its own data (the first fast_diffusion run): alone.csv, alone.png");
  runtime::add_log_level_option(cli, log_level, log_format);
  runtime::add_version_flag(cli, "fdpe-sim");
  if (const auto rc = runtime::parse_cli(cli, argc, argv)) return *rc;
  if (epochs > 0) opts.epochs = epochs;
  if (no_progress) opts.progress = false;
  runtime::init_logging("fdpe-sim", -1, log_level, log_format);
  return runtime::run_service("fdpe-sim", [&] {
    return std::make_unique<services::SimApp>(
        config_path.empty() ? config::default_config() : config::load_config(config_path), opts);
  });
}
