// scenario.kind dataset as its users meet it, with real processes over real Fast DDS: fleets of
// logs written by another tool (scripts/fleet_logs.py: h5py's Minari layout and CSV) evaluated
// by fdpe-swarm and fdpe-sim with the same bits and the theta of an independent recomputation
// from the files (scripts/check_dataset_theta.py, numpy); fdpe-sim's own export read back as a
// swarm; the stopping rule through a kill -9 inside a vote; bad logs refused by every service
// with one line and exit 2 before DDS starts; an edited log that refuses to resume. Each test
// owns its DDS domain and folders and ends its processes.
#include <gtest/gtest.h>

#include <signal.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>

#include "../support/process.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/report/agent_results.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/sim/simulator.hpp"

using namespace fdpe;
namespace fs = std::filesystem;

namespace {

const std::string kPython = FDPE_PYTHON3;  // Debian's, with numpy and h5py (scripts/install-deps.sh)
const std::string kScripts = FDPE_SCRIPTS_DIR;
const std::string kConfigDir = FDPE_CONFIG_DIR;

std::string slurp(const fs::path& p) { return test::Process::slurp(p.string()); }

void write(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

/// Replaces the first `key: value` of a YAML text (flow or block) with `key: replacement`.
std::string set_key(std::string text, const std::string& key, const std::string& value) {
  const std::regex re("(" + key + ": *)[^,}\n# ]+");
  if (!std::regex_search(text, re)) throw std::runtime_error("no key " + key);
  return std::regex_replace(text, re, "$01" + value, std::regex_constants::format_first_only);
}

/// A folder of its own for one test, removed at the end (kept with FDPE_KEEP_TEST_OUTPUT).
struct Dir {
  fs::path path;
  explicit Dir(const std::string& name)
      : path(fs::temp_directory_path() / ("fdpe-datasets-" + name + "-" + std::to_string(::getpid()))) {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~Dir() {
    if (std::getenv("FDPE_KEEP_TEST_OUTPUT") == nullptr) {
      std::error_code ec;
      fs::remove_all(path, ec);
    }
  }
};

/// Runs a program to its end; its exit code, stdout and stderr.
struct Ran {
  int code = -1;
  std::string out, err;
};
Ran run(const Dir& d, const std::string& name, const std::vector<std::string>& argv, double timeout_s) {
  test::Process p(argv, (d.path / (name + ".out")).string(), (d.path / (name + ".err")).string());
  Ran r;
  r.code = p.wait(timeout_s);
  r.out = p.out();
  r.err = p.err();
  return r;
}

std::string last_line(const std::string& text) {
  std::string t = text;
  while (!t.empty() && t.back() == '\n') t.pop_back();
  const auto nl = t.rfind('\n');
  return nl == std::string::npos ? t : t.substr(nl + 1);
}

/// A fleet written by scripts/fleet_logs.py into d/fleet (HDF5 and CSV of the same logs) and the
/// two configs made this test's: its domain, results folder, J, epochs and DDS timeouts.
struct Fleet {
  fs::path h5_yaml, csv_yaml;
};
Fleet make_fleet(const Dir& d, int robots, int episodes, int epochs, int J, int salt, const std::string& extra = "",
                 const std::vector<std::string>& tool_args = {}) {
  const fs::path out = d.path / "fleet";
  std::vector<std::string> argv = {kPython, kScripts + "/fleet_logs.py", "--out", out.string(), "--format", "both",
                                   "--robots", std::to_string(robots), "--episodes", std::to_string(episodes),
                                   "--seed", "5", "--quiet"};
  argv.insert(argv.end(), tool_args.begin(), tool_args.end());
  const Ran g = run(d, "fleet_logs", argv, test::scaled(120));
  if (g.code != 0) throw std::runtime_error("fleet_logs.py failed: " + g.err);
  Fleet f;
  const int domain = test::unique_domain(salt);
  for (const auto& [from, to, results] : std::vector<std::tuple<std::string, fs::path*, std::string>>{
           {"fleet.yaml", &f.h5_yaml, "results-h5"}, {"fleet-csv.yaml", &f.csv_yaml, "results-csv"}}) {
    std::string text = slurp(out / from);
    text = set_key(text, "epochs", std::to_string(epochs));
    text = set_key(text, "iterations", std::to_string(J));
    text = set_key(text, "alone", "false");
    text = set_key(text, "dir", (d.path / results).string());
    text = set_key(text, "domain", std::to_string(domain) + ", start_timeout_s: " + std::to_string(test::scaled(60)) +
                                       ", iteration_timeout_s: " + std::to_string(test::scaled(20)));
    text += extra;
    *to = out / ("test-" + from);
    write(*to, text);
  }
  return f;
}

nlohmann::json summary(const fs::path& results) { return nlohmann::json::parse(slurp(results / "summary.json")); }

std::string results_of(const fs::path& yaml) { return config::load_config(yaml.string()).output.dir; }

}  // namespace

TEST(Datasets, HdfAndCsvFleetsOfAnotherToolRunAsSwarmsWithTheSimulatorsBitsAndTheFilesTheta) {
  Dir d("fleets");
  const Fleet f = make_fleet(d, 4, 60, 40, 100, 40, "", {"--states", "8", "--regions", "1"});
  std::map<std::string, std::string> finals;
  for (const fs::path& yaml : {f.h5_yaml, f.csv_yaml}) {
    SCOPED_TRACE(yaml.string());
    const Ran s = run(d, yaml.stem().string(), {FDPE_SWARM_BIN, "up", yaml.string(), "--no-progress"},
                      test::scaled(300));
    ASSERT_EQ(s.code, 0) << s.out << s.err;
    EXPECT_NE(s.out.find("each reading its own log"), std::string::npos) << s.out;
    const fs::path res = results_of(yaml);
    const auto j = summary(res);
    EXPECT_TRUE(j["extra"]["bit_identical_to_simulator"]["fast_diffusion"].get<bool>());
    EXPECT_EQ(j["scenario"], "dataset");
    EXPECT_TRUE(j["theta_o"].is_null()) << "logged data has no theta_o";
    ASSERT_TRUE(j["problem"]["condition_number"].is_number());
    EXPECT_GT(j["problem"]["condition_number"].get<double>(), 1.0);
    EXPECT_EQ(j["dataset"]["files"].size(), 4u);
    for (int k = 0; k < 4; ++k) EXPECT_TRUE(fs::exists(res / "agents" / ("agent-" + std::to_string(k) + ".value.json")));
    EXPECT_TRUE(fs::exists(res / "value.json"));
    // theta_emp as an outside recomputation from the files finds it.
    const Ran c = run(d, "check-" + yaml.stem().string(), {kPython, kScripts + "/check_dataset_theta.py", yaml.string(), res.string()},
                      test::scaled(120));
    EXPECT_EQ(c.code, 0) << c.out << c.err;
    finals[yaml.stem().string()] = slurp(res / "final_theta.csv");
  }
  // The same logs in two formats: the same bits.
  EXPECT_EQ(finals["test-fleet"], finals["test-fleet-csv"]);
}

TEST(Datasets, TheSimulatorReachesTheThetaOfTheFilesToOneInABillionAndFdpeValueEvaluatesIt) {
  Dir d("accuracy");
  // Until the votes find every change and disagreement below 1e-13 (a few thousand epochs).
  Fleet f = make_fleet(d, 4, 60, 50000, 100, 41, "", {"--states", "8", "--regions", "1"});
  write(f.csv_yaml, set_key(slurp(f.csv_yaml), "iterations", "100\n  tolerance: 1.0e-13"));
  const Ran s = run(d, "sim", {FDPE_SIM_BIN, "--config", f.csv_yaml.string(), "--no-progress"}, test::scaled(120));
  ASSERT_EQ(s.code, 0) << s.err;
  const fs::path res = results_of(f.csv_yaml);
  const Ran c = run(d, "check", {kPython, kScripts + "/check_dataset_theta.py", "--runs-too", f.csv_yaml.string(), res.string()},
                    test::scaled(120));
  EXPECT_EQ(c.code, 0) << c.out << c.err;
  // Each agent's own N: meta.json and summary.json say so, and the weights' mode is the logs'.
  const auto meta = nlohmann::json::parse(slurp(res / "dataset" / "meta.json"));
  const auto sum = summary(res);
  EXPECT_TRUE(meta["N"].is_null() && meta["B"].is_null() && sum["N"].is_null());
  ASSERT_EQ(meta["N_per_agent"].size(), 4u);
  for (std::size_t k = 0; k < 4; ++k)
    EXPECT_EQ(meta["N_per_agent"][k], sum["dataset"]["files"][k]["transitions"]) << "agent " << k;
  EXPECT_EQ(sum["importance"]["mode"], "probabilities");
  EXPECT_TRUE(sum["importance"]["ess_min_fraction"].is_number());
  // fdpe-value: V(s) = theta_s for one-hot features, for every state.
  std::string states = "state\n";
  for (int s8 = 0; s8 < 8; ++s8) states += std::to_string(s8) + "\n";
  write(d.path / "states.csv", states);
  const Ran v = run(d, "value", {FDPE_VALUE_BIN, (res / "value.json").string(), (d.path / "states.csv").string(), "--json"},
                    test::scaled(30));
  ASSERT_EQ(v.code, 0) << v.err;
  const auto values = nlohmann::json::parse(v.out)["values"];
  const auto theta = nlohmann::json::parse(slurp(res / "value.json"))["runs"][0]["theta"];
  ASSERT_EQ(values.size(), theta.size());
  for (std::size_t i = 0; i < values.size(); ++i) EXPECT_EQ(values[i].get<double>(), theta[i].get<double>());
  // A state that is no state of the map: one line naming the file and line, exit 2.
  write(d.path / "bad.csv", "state\n3\n2.5\n");
  const Ran b = run(d, "value-bad", {FDPE_VALUE_BIN, (res / "value.json").string(), (d.path / "bad.csv").string()}, test::scaled(30));
  EXPECT_EQ(b.code, 2);
  EXPECT_EQ(last_line(b.err), "fdpe-value: " + (d.path / "bad.csv").string() +
                                  ":3: state 2.5 is not a state of the one_hot features (an integer in 0..7)");
}

TEST(Datasets, TheSimulatorsOwnExportsReadBackByASwarmGiveTheGeneratedRunsBits) {
  for (const auto& [preset, epochs, salt] : std::vector<std::tuple<std::string, int, int>>{{"swarm-demo.yaml", 20, 42},
                                                                                            {"mdp-regions.yaml", 2, 43}}) {
    SCOPED_TRACE(preset);
    Dir d("roundtrip-" + preset.substr(0, preset.find('.')));
    // The generated run, in the simulator, with its export.
    config::Config gen = config::load_config(kConfigDir + "/" + preset);
    std::string text = slurp(kConfigDir + "/" + preset);
    text = set_key(text, "epochs", std::to_string(epochs));
    text = set_key(text, "profiles", kConfigDir + "/dds/fdpe-profiles.xml");
    text = set_key(text, "domain", std::to_string(test::unique_domain(salt)));
    write(d.path / "gen.yaml", set_key(text, "dir", (d.path / "gen").string()));
    ASSERT_EQ(run(d, "gen", {FDPE_SIM_BIN, "--config", (d.path / "gen.yaml").string(), "--no-progress"}, test::scaled(300)).code, 0);
    // The export as a dataset: columns features with its xi, J for B.
    const problem::Scenario sc = problem::build_scenario(gen);
    const int M = sc.agents.front().data->M;
    const auto s = text.find("\nscenario:"), a = text.find("\nalgorithm:");
    std::string back = text.substr(0, s) + "\nscenario:\n  kind: dataset\n  features: {kind: columns}\n  dataset:\n    path: " +
                       (d.path / "gen" / "dataset" / "features.csv").string() + "\n    agent_column: agent\n    x: \"x_{0.." +
                       std::to_string(M - 1) + "}\"\n    x_next: \"x_next_{0.." + std::to_string(M - 1) +
                       "}\"\n    reward: r\n    weights: xi\n    gamma: " + report::format_double(gen.scenario.gamma()) + "\n" +
                       text.substr(a);
    back = std::regex_replace(back, std::regex("\n  minibatch: *[0-9]+"), "\n  iterations: " + std::to_string(sc.J()));
    back = set_key(back, "dir", (d.path / "back").string());
    write(d.path / "back.yaml", back);
    const Ran r = run(d, "back", {FDPE_SWARM_BIN, "up", (d.path / "back.yaml").string(), "--no-progress"},
                      test::scaled(600));
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    EXPECT_EQ(slurp(d.path / "back" / "final_theta.csv"), slurp(d.path / "gen" / "final_theta.csv"));
  }
}

TEST(Datasets, TheStoppingRuleStopsEveryAgentAtTheSimulatorsEpochAlsoThroughAKillDuringAVote) {
  // Six robots on a path (a vote takes 5 rounds) with epochs of 6 rounds: most rounds are vote
  // rounds, and every epoch-end checkpoint holds a vote in flight.
  Dir d("stopping");
  const std::string path_topology =
      "topology: {kind: explicit, edges: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]]}\n";
  Fleet f = make_fleet(d, 6, 40, 3000, 6, 44, "", {"--regions", "1", "--states", "8"});
  std::string text = slurp(f.csv_yaml);
  text = std::regex_replace(text, std::regex("topology: [^\n]*\n"), path_topology);
  text = set_key(text, "iterations", "6\n  tolerance: 1.0e-4");
  text = std::regex_replace(text, std::regex("dds: \\{"), "dds: {liveliness_lease_s: " + std::to_string(test::scaled(2.0)) +
                                                            ", rejoin_timeout_s: " + std::to_string(test::scaled(8.0)) + ", ");
  write(f.csv_yaml, text);
  const config::Config cfg = config::load_config(f.csv_yaml.string());
  ASSERT_EQ(problem::build_network(cfg).graph.diameter(), 5);
  const problem::Scenario sc = problem::build_scenario(cfg);
  const problem::RunResult ref = sim::run_simulation(sc, cfg, cfg.algorithm.runs[0], 0);
  ASSERT_GE(ref.stopped_epoch, 20) << "the votes stop the run well before its 3000 epochs";
  ASSERT_LT(ref.stopped_epoch, 3000);

  std::vector<std::unique_ptr<test::Process>> agents(6);
  auto start = [&](int k, int n) {
    agents[static_cast<std::size_t>(k)] = std::make_unique<test::Process>(
        std::vector<std::string>{FDPE_AGENT_BIN, "--config", f.csv_yaml.string(), "--id", std::to_string(k)},
        (d.path / ("agent-" + std::to_string(k) + "." + std::to_string(n) + ".out")).string(),
        (d.path / ("agent-" + std::to_string(k) + "." + std::to_string(n) + ".err")).string());
  };
  for (int k = 0; k < 6; ++k) start(k, 1);
  // Kill agent 2 well inside the run, a few epochs before the stop.
  const fs::path log2 = d.path / "agent-2.1.err";
  const int kill_at = static_cast<int>(ref.stopped_epoch) / 2;
  ASSERT_TRUE(test::wait_until(
      [&] { return fdpe::test::epochs_reached(slurp(log2)) >= kill_at; },
      test::scaled(120)))
      << slurp(log2);
  agents[2]->signal(SIGKILL);
  ASSERT_EQ(agents[2]->wait(test::scaled(30)), 128 + SIGKILL);
  start(2, 2);
  for (int k = 0; k < 6; ++k) EXPECT_EQ(agents[static_cast<std::size_t>(k)]->wait(test::scaled(300)), 0) << "agent " << k;
  const std::string restarted = slurp(d.path / "agent-2.2.err");
  EXPECT_NE(restarted.find("\"vote_in_flight\":true"), std::string::npos) << restarted.substr(0, 2000);
  for (int k = 0; k < 6; ++k) {
    const auto res = report::read_agent_results(fs::path(cfg.output.dir) / "agents" / ("agent-" + std::to_string(k) + ".json"));
    ASSERT_EQ(res.runs.size(), 1u);
    EXPECT_EQ(res.runs[0].stopped_epoch, ref.stopped_epoch) << "agent " << k;
    EXPECT_EQ(res.runs[0].epochs_completed(), ref.stopped_epoch) << "agent " << k;
    const auto& th = res.runs[0].theta_per_epoch.back();
    for (std::size_t m = 0; m < th.size(); ++m)
      EXPECT_EQ(report::double_hex(th[m]), report::double_hex(ref.final_theta[static_cast<std::size_t>(k)](static_cast<Eigen::Index>(m))))
          << "agent " << k;
  }
  EXPECT_NE(slurp(d.path / "agent-0.1.err").find("\"event\":\"run_stopping\""), std::string::npos);
}

TEST(Datasets, ABadLogStopsEveryServiceWithOneLineNamingFileLineAndColumnBeforeDds) {
  Dir d("badlog");
  const Fleet f = make_fleet(d, 3, 20, 5, 10, 45);
  const fs::path csv1 = d.path / "fleet" / "robot-1.csv";
  // Line 5 of robot 1's log gets a NaN reward.
  std::stringstream in(slurp(csv1));
  std::string out, line;
  for (int n = 1; std::getline(in, line); ++n) {
    if (n == 5) line = std::regex_replace(line, std::regex("^([^,]*,[^,]*,[^,]*,)[^,]*"), "$01nan");
    out += line + "\n";
  }
  write(csv1, out);
  const std::string want = csv1.string() + ":5: column reward: is not a finite number (got nan)";
  const Ran a = run(d, "agent", {FDPE_AGENT_BIN, "--config", f.csv_yaml.string(), "--id", "1"}, test::scaled(60));
  EXPECT_EQ(a.code, 2);
  EXPECT_EQ(last_line(a.err), "fdpe-agent: " + want);
  // Nothing of DDS started: the agent said it started, then refused its data.
  EXPECT_EQ(a.err.find("neighbours_matched"), std::string::npos) << a.err;
  EXPECT_EQ(a.err.find("\"event\":\"waiting\""), std::string::npos) << a.err;
  const Ran s = run(d, "sim", {FDPE_SIM_BIN, "--config", f.csv_yaml.string(), "--no-progress"}, test::scaled(60));
  EXPECT_EQ(s.code, 2);
  EXPECT_EQ(last_line(s.err), "fdpe-sim: " + want);
  const Ran w = run(d, "swarm", {FDPE_SWARM_BIN, "up", f.csv_yaml.string(), "--no-progress"}, test::scaled(60));
  EXPECT_EQ(w.code, 2);
  EXPECT_EQ(last_line(w.err), "fdpe-swarm: " + want);
  EXPECT_EQ(w.out.find("started"), std::string::npos) << "no agent started: " << w.out;
  // A corrupted HDF5 log: the child that read it reports, the agent refuses with the file named.
  const fs::path h5 = d.path / "fleet" / "robot-2.h5";
  std::string bytes = slurp(h5);
  write(h5, bytes.substr(0, bytes.size() / 3));
  const Ran h = run(d, "agent-h5", {FDPE_AGENT_BIN, "--config", f.h5_yaml.string(), "--id", "2"}, test::scaled(60));
  EXPECT_EQ(h.code, 2);
  EXPECT_EQ(last_line(h.err).rfind("fdpe-agent: " + h5.string() + ": ", 0), 0u) << last_line(h.err);
  // A missing file.
  fs::remove(d.path / "fleet" / "robot-0.csv");
  const Ran m = run(d, "agent-missing", {FDPE_AGENT_BIN, "--config", f.csv_yaml.string(), "--id", "0"}, test::scaled(60));
  EXPECT_EQ(m.code, 2);
  EXPECT_EQ(last_line(m.err), "fdpe-agent: " + (d.path / "fleet" / "robot-0.csv").string() +
                                  ": cannot read the dataset file (No such file or directory)");
}

TEST(Datasets, AnEditedLogRefusesToResumeItsCheckpointAndFreshStartsOver) {
  Dir d("edited");
  const Fleet f = make_fleet(d, 1, 20, 5, 10, 46);
  const std::vector<std::string> agent = {FDPE_AGENT_BIN, "--config", f.csv_yaml.string(), "--id", "0"};
  ASSERT_EQ(run(d, "first", agent, test::scaled(60)).code, 0);
  const Ran again = run(d, "again", agent, test::scaled(60));
  EXPECT_EQ(again.code, 0);
  EXPECT_NE(again.err.find("\"event\":\"already_complete\""), std::string::npos);
  // One reward changed: another log, with the same configuration.
  const fs::path csv = d.path / "fleet" / "robot-0.csv";
  std::string text = slurp(csv);
  const auto second = text.find('\n') + 1;
  std::string row = text.substr(second, text.find('\n', second) - second);
  const std::string edited = std::regex_replace(row, std::regex("^([^,]*,[^,]*,[^,]*,)[^,]*"), "$010.5");
  ASSERT_NE(edited, row);
  write(csv, text.replace(second, row.size(), edited));
  const Ran refused = run(d, "edited", agent, test::scaled(60));
  EXPECT_EQ(refused.code, 2);
  EXPECT_NE(last_line(refused.err).find("holds a checkpoint of other data: " + csv.string() + " now digests to"), std::string::npos)
      << last_line(refused.err);
  EXPECT_NE(last_line(refused.err).find("--fresh discards the checkpoint"), std::string::npos);
  std::vector<std::string> fresh = agent;
  fresh.push_back("--fresh");
  EXPECT_EQ(run(d, "fresh", fresh, test::scaled(60)).code, 0);
}
