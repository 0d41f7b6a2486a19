// Uses fdpe::sim from an installed tree: loads a preset YAML (argv[1]), runs its first run for
// argv[2] epochs in the in-process simulator, and prints "<run>,<agent>,<hex>,..." per agent,
// the columns of fdpe-sim's final_theta.csv without the decimal ones: the install test compares
// them with what the installed fdpe-sim writes, bit for bit.
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <string>

#include "fdpe/config/config.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: consumer-sim CONFIG EPOCHS\n");
    return 2;
  }
  try {
    fdpe::config::Config cfg = fdpe::config::load_config(argv[1]);
    cfg.algorithm.epochs = std::stoll(argv[2]);
    const fdpe::problem::Scenario sc = fdpe::problem::build_scenario(cfg);
    const auto& run = cfg.algorithm.runs.at(0);
    const fdpe::problem::RunResult r = fdpe::sim::run_simulation(sc, cfg, run, 0);
    if (r.diverged) {
      std::fprintf(stderr, "consumer-sim: %s diverged\n", run.name.c_str());
      return 1;
    }
    for (std::size_t k = 0; k < r.final_theta.size(); ++k) {
      std::string line = run.name + "," + std::to_string(k);
      for (Eigen::Index m = 0; m < r.final_theta[k].size(); ++m) {
        const double v = r.final_theta[k](m);
        std::uint64_t bits = 0;
        std::memcpy(&bits, &v, sizeof bits);
        char hex[17];
        std::snprintf(hex, sizeof hex, "%016llx", static_cast<unsigned long long>(bits));
        line += std::string(",") + hex;
      }
      std::printf("%s\n", line.c_str());
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "consumer-sim: %s\n", e.what());
    return 1;
  }
  return 0;
}
