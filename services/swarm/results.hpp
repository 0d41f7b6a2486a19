#pragma once
// The results of a swarm: every agent's results file (<results>/agents/agent-<k>.json) gathered
// into one results folder as fdpe-sim writes it (summary.json, curves, final_theta.csv, Figure
// 1), and every run's final thetas checked bit for bit against the in-process simulator.
// `fdpe-swarm up` does it once its processes have exited; `fdpe-swarm check` for a swarm run
// some other way (systemd units, compose).
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fdpe/config/config.hpp"

namespace fdpe::problem {
struct Scenario;
}

namespace fdpe::services {

/// What gather_and_report() found.
struct ResultsCheck {
  bool all_read = true;   ///< every agent's results file was read (and, when strict, is this run's, finished)
  bool identical = true;  ///< every run's final thetas are the simulator's (when compared)
  std::string plot_error;
};

/// Reads the K agents' results files (<out>/agents/agent-<k>.json), compares every run's final
/// thetas with the in-process simulator (when `compare` and `all_ok`: every process finished and
/// every file was read), writes the results folder as fdpe-sim does (summary.json with `extra`,
/// curves, final_theta.csv, Figure 1) and prints the summary table under `title`. `strict`
/// (fdpe-swarm check, results from elsewhere): every file must be of this run_id, say exit code 0
/// and hold every configured run with all its epochs.
ResultsCheck gather_and_report(const config::Config& cfg, const problem::Scenario& sc, const std::filesystem::path& out,
                               bool compare, bool all_ok, nlohmann::json extra, const std::string& title, bool strict);

/// `fdpe-swarm check`: the results of a swarm run some other way (systemd units, compose): reads
/// <results_dir>/agents/agent-<k>.json for every agent of `cfg`, writes the report there (as
/// `up` does) and compares every run with the in-process simulator bit for bit. Returns 0 when
/// every agent finished and matches, 1 when the bits differ, 6 when an agent's results are
/// missing, unfinished, of another run_id or without every configured run. `more`: folders to
/// gather from first, each holding agents/agent-<k>.* of some agents (a systemd swarm writes one
/// per agent); the files of the agents that <results_dir> lacks are copied into it.
int check_results(const config::Config& cfg, const std::string& results_dir, const std::vector<std::string>& more = {});

}  // namespace fdpe::services
