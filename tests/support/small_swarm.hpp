#pragma once
// A private swarm for one integration test: a copy of config/small.yaml with the test's agent
// count, epochs, run id, results folder and DDS domain, and the check that every agent's results
// file holds the in-process simulator's final theta bit for bit.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/report/agent_results.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"
#include "process.hpp"

namespace fdpe::test {

struct SmallSwarm {
  std::filesystem::path dir, yaml;
  config::Config cfg;
  std::filesystem::path log(const std::string& name) const { return dir / (name + ".log"); }
  std::filesystem::path results() const { return dir / "results"; }
  std::filesystem::path agent_results(int k) const {
    return results() / "agents" / ("agent-" + std::to_string(k) + ".json");
  }
};

struct SmallSwarmOptions {
  bool only_fast_diffusion = false;  ///< drop small.yaml's gtd2 and alg2 runs
  std::string append;                ///< appended to the YAML (small.yaml ends inside `dds:`)
  std::string base = "small.yaml";   ///< the preset copied (it must end inside `dds:` to append)
  std::vector<std::pair<std::string, std::string>> set;  ///< more keys to replace: (key, value)
  SmallSwarmOptions() = default;
  SmallSwarmOptions(bool only_fd, std::string appended) : only_fast_diffusion(only_fd), append(std::move(appended)) {}
};

/// Writes <tmp>/<prefix>-<name>-<pid>/swarm.yaml from FDPE_CONFIG_DIR/<o.base> (small.yaml) and
/// loads it. Throws std::runtime_error if the preset lacks a key that this edits.
inline SmallSwarm make_small_swarm(const std::string& prefix, const std::string& name, int K, int epochs,
                                   int domain_salt, const SmallSwarmOptions& o = {}) {
  namespace fs = std::filesystem;
  const std::string config_dir = FDPE_CONFIG_DIR;
  SmallSwarm s;
  s.dir = fs::temp_directory_path() / (prefix + "-" + name + "-" + std::to_string(getpid()));
  fs::remove_all(s.dir);
  fs::create_directories(s.dir);
  std::string text = Process::slurp(config_dir + "/" + o.base);
  auto set = [&](const std::string& key_regex, const std::string& value) {
    const std::regex re("(\n *" + key_regex + ": *)[^ #\n]+");
    if (!std::regex_search(text, re)) throw std::runtime_error(o.base + " has no key " + key_regex);
    text = std::regex_replace(text, re, "$01" + value, std::regex_constants::format_first_only);
  };
  set("agents", std::to_string(K));
  set("epochs", std::to_string(epochs));
  set("run_id", name);
  set("dir", s.results().string());
  set("domain", std::to_string(unique_domain(domain_salt)));
  set("profiles", config_dir + "/dds/fdpe-profiles.xml");
  for (const auto& [key, value] : o.set) set(key, value);
  if (o.only_fast_diffusion) {
    const std::regex runs("\n    - name: gtd2[\\s\\S]*?(\noutput:)");
    if (!std::regex_search(text, runs)) throw std::runtime_error("small.yaml has no gtd2 run before output:");
    text = std::regex_replace(text, runs, "$1");
  }
  text += o.append;
  s.yaml = s.dir / "swarm.yaml";
  std::ofstream(s.yaml) << text;
  s.cfg = config::load_config(s.yaml.string());
  return s;
}

/// Every agent's results file holds, for every run, all the epochs and the simulator's final
/// theta bit for bit.
inline void expect_bit_identical_to_simulator(const SmallSwarm& s) {
  const auto sc = problem::build_scenario(s.cfg);
  for (std::size_t r = 0; r < s.cfg.algorithm.runs.size(); ++r) {
    const auto ref = sim::run_simulation(sc, s.cfg, s.cfg.algorithm.runs[r], static_cast<std::uint32_t>(r));
    ASSERT_FALSE(ref.diverged);
    for (int k = 0; k < sc.K(); ++k) {
      const auto res = report::read_agent_results(s.agent_results(k));
      EXPECT_EQ(res.version, fdpe::version()) << "agent " << k << " of another build";
      EXPECT_EQ(res.commit, fdpe::commit()) << "agent " << k << " of another build";
      ASSERT_GT(res.runs.size(), r);
      ASSERT_EQ(res.runs[r].name, s.cfg.algorithm.runs[r].name);
      // A run the stopping rule ended early has the simulator's stopping epoch.
      ASSERT_EQ(res.runs[r].epochs_completed(), ref.stopped_epoch >= 0 ? ref.stopped_epoch : s.cfg.algorithm.epochs)
          << "agent " << k;
      const auto& th = res.runs[r].theta_per_epoch.back();
      ASSERT_EQ(static_cast<Eigen::Index>(th.size()), ref.final_theta[static_cast<std::size_t>(k)].size());
      for (int m = 0; m < static_cast<int>(th.size()); ++m)
        EXPECT_EQ(report::double_hex(th[static_cast<std::size_t>(m)]),
                  report::double_hex(ref.final_theta[static_cast<std::size_t>(k)](m)))
            << res.runs[r].name << " agent " << k << " theta_" << m;
    }
  }
}

}  // namespace fdpe::test
