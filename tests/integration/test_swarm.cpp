// The DDS swarm as real processes over Fast DDS on loopback: bit identity with the simulator,
// edge-only matching, both start orders, bad input and timeouts. Each test owns a DDS domain
// derived from its PID and waits on process exits or log lines, never on fixed sleeps.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <tuple>

#include "../support/process.hpp"
#include "../support/small_swarm.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"
#include "fdpe/version.hpp"

using namespace fdpe;
namespace fs = std::filesystem;

namespace {


/// A private copy of config/small.yaml with K agents, E epochs and this test's domain.
using Swarm = test::SmallSwarm;
Swarm make_swarm(const std::string& name, int K, int epochs, int domain_salt, const std::string& extra_dds = "") {
  return test::make_small_swarm("fdpe", name, K, epochs, domain_salt, {false, extra_dds});
}

nlohmann::json agent_results(const Swarm& s, int k) {
  std::ifstream f(s.agent_results(k));
  return nlohmann::json::parse(f);
}

using test::expect_bit_identical_to_simulator;

void expect_matched_exactly_degree(const Swarm& s) {
  const auto net = problem::build_network(s.cfg);
  for (int k = 0; k < s.cfg.swarm.agents; ++k) {
    const auto j = agent_results(s, k);
    EXPECT_EQ(j["degree"].get<int>(), net.graph.degree(k));
    EXPECT_EQ(j["writer_matched"].get<int>(), net.graph.degree(k)) << "agent " << k;
    EXPECT_EQ(j["reader_matched"].get<int>(), net.graph.degree(k)) << "agent " << k;
  }
}

std::vector<std::string> agent_argv(const Swarm& s, int k) {
  return {FDPE_AGENT_BIN, "--config", s.yaml.string(), "--id", std::to_string(k)};
}

std::string log_of(const Swarm& s, const std::string& name) { return (s.dir / (name + ".log")).string(); }

bool log_has(const std::string& path, const std::string& needle) {
  return test::Process::slurp(path).find(needle) != std::string::npos;
}

/// `fdpe-swarm check` on a swarm started by hand (as systemd or compose would): 0 and "yes" for
/// every run; 1 when one agent's final theta differs by one bit; 6 when a results file is of
/// another run_id or missing.
void expect_check_finds_what_the_agents_wrote(const Swarm& s) {
  auto check = [&](const std::string& name) {
    test::Process p({FDPE_SWARM_BIN, "check", s.yaml.string(), s.results().string()}, log_of(s, name + ".out"),
                    log_of(s, name + ".err"));
    const int code = p.wait(300);
    return std::make_pair(code, p.out() + p.err());
  };
  auto [code, out] = check("check-ok");
  ASSERT_EQ(code, 0) << out;
  for (const auto& r : s.cfg.algorithm.runs)
    EXPECT_TRUE(std::regex_search(out, std::regex("\n  " + r.name + " +[0-9]+ .* yes\n"))) << r.name << "\n" << out;
  EXPECT_TRUE(fs::exists(s.results() / "summary.json"));

  const fs::path a1 = s.agent_results(1), saved = s.dir / "agent-1.json.saved";
  fs::copy_file(a1, saved);
  auto j = agent_results(s, 1);
  auto& th = j["runs"][0]["theta_hex_per_epoch"].back()[0];  // one bit of one agent's final theta
  th = report::double_hex(std::nextafter(std::strtod(th.get<std::string>().c_str(), nullptr), 1e300));
  std::ofstream(a1) << j.dump();
  std::tie(code, out) = check("check-bit");
  EXPECT_EQ(code, 1) << out;
  EXPECT_NE(out.find(" NO"), std::string::npos) << out;

  j = agent_results(s, 1);
  j["run_id"] = "another-run";
  std::ofstream(a1) << j.dump();
  std::tie(code, out) = check("check-run-id");
  EXPECT_EQ(code, 6) << out;
  EXPECT_NE(out.find("agent 1: its results file belongs to run_id another-run"), std::string::npos) << out;

  fs::remove(a1);
  std::tie(code, out) = check("check-missing");
  EXPECT_EQ(code, 6) << out;
  fs::copy_file(saved, a1);
}

}  // namespace

class SwarmBitIdentity : public ::testing::TestWithParam<int> {};

TEST_P(SwarmBitIdentity, EveryAgentEqualsTheSimulatorForEveryAlgorithm) {
  const int K = GetParam();
  // agent.epoch_log_interval_s: K=5 logs every epoch (0), K=10 only each run's first and last
  // (an interval longer than the run).
  const bool every_epoch = K == 5;
  const Swarm s = make_swarm("bits" + std::to_string(K), K, 6, K,
                             std::string("agent:\n  epoch_log_interval_s: ") + (every_epoch ? "0" : "3600") + "\n");
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, log_of(s, "swarm.out"),
                      log_of(s, "swarm.err"));
  ASSERT_EQ(swarm.wait(600), 0) << swarm.out() << swarm.err();
  expect_bit_identical_to_simulator(s);
  expect_matched_exactly_degree(s);
  // The launcher's own check and outputs agree.
  std::ifstream f(s.dir / "results" / "summary.json");
  const auto summary = nlohmann::json::parse(f);
  for (const auto& r : s.cfg.algorithm.runs)
    EXPECT_TRUE(summary["extra"]["bit_identical_to_simulator"][r.name].get<bool>()) << r.name;
  EXPECT_TRUE(fs::exists(s.dir / "results" / "figure1.png"));
  EXPECT_TRUE(fs::exists(s.dir / "results" / "dataset" / "features.csv"));
  // The epoch lines agent.epoch_log_interval_s lets through, each a parseable object: every epoch
  // (0), or each run's first and last (3600 s); every other line is JSON too.
  const std::string log = test::Process::slurp((s.dir / "results" / "logs" / "agent-0.log").string());
  std::istringstream lines(log);
  std::string line;
  std::vector<std::int64_t> logged;
  while (std::getline(lines, line)) {
    const auto j = nlohmann::json::parse(line);  // throws on a non-JSON line
    if (j["event"] == "epoch") {
      logged.push_back(j["epoch"].get<std::int64_t>());
      EXPECT_EQ(j["theta"].size(), 3u);
      EXPECT_GT(j["iterations_per_s"].get<double>(), 0.0);
    }
  }
  std::vector<std::int64_t> want;
  for (std::size_t r = 0; r < s.cfg.algorithm.runs.size(); ++r)
    for (std::int64_t e = 1; e <= 6; ++e)
      if (every_epoch || e == 1 || e == 6) want.push_back(e);
  EXPECT_EQ(logged, want);
  fs::remove_all(s.dir);
}

INSTANTIATE_TEST_SUITE_P(K, SwarmBitIdentity, ::testing::Values(5, 10));

// dds.combine_protocol: lockstep (docs/dds.md): vectors BEST_EFFORT on fdpe_vectors, re-sent by
// the protocol; hellos, re-requests and liveliness on the reliable fdpe_combine. Same bits.
TEST(SwarmLockstep, EveryAgentEqualsTheSimulatorForEveryAlgorithm) {
  const Swarm s = make_swarm("lockstep10", 10, 6, 31, "  combine_protocol: lockstep\n");
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, log_of(s, "swarm.out"),
                      log_of(s, "swarm.err"));
  ASSERT_EQ(swarm.wait(600), 0) << swarm.out() << swarm.err();
  expect_bit_identical_to_simulator(s);
  expect_matched_exactly_degree(s);
  std::uint64_t published = 0;
  for (int k = 0; k < s.cfg.swarm.agents; ++k) {
    const std::string log = test::Process::slurp((s.dir / "results" / "logs" / ("agent-" + std::to_string(k) + ".log")).string());
    EXPECT_NE(log.find("\"combine_protocol\":\"lockstep\""), std::string::npos) << "agent " << k;
    const auto j = agent_results(s, k);
    ASSERT_TRUE(j.contains("counters")) << j.dump();
    EXPECT_TRUE(j["counters"].contains("retransmitted"));
    published += j["counters"]["published"].get<std::uint64_t>();
  }
  EXPECT_GT(published, 0u);
  fs::remove_all(s.dir);
}

// scenario finite_mdp (config/mdp-regions.yaml, fewer samples and epochs): the behaviour tables
// travel in the trajectories, the agents rebuild the MDP from the seed, same bits for every run.
TEST(SwarmFiniteMdp, EveryAgentEqualsTheSimulatorForEveryAlgorithm) {
  test::SmallSwarmOptions o;
  o.base = "mdp-regions.yaml";
  o.set = {{"samples", "100"}};
  const Swarm s = test::make_small_swarm("fdpe", "mdp12", 12, 4, 37, o);
  ASSERT_EQ(s.cfg.scenario.kind, config::ScenarioKind::kFiniteMdp);
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, log_of(s, "swarm.out"),
                      log_of(s, "swarm.err"));
  ASSERT_EQ(swarm.wait(600), 0) << swarm.out() << swarm.err();
  expect_bit_identical_to_simulator(s);
  expect_matched_exactly_degree(s);
  EXPECT_TRUE(fs::exists(s.dir / "results" / "dataset" / "features.csv"));
  // summary.json carries the closed forms and each agent's own problem, as fdpe-sim's does.
  const auto summary = nlohmann::json::parse(test::Process::slurp((s.dir / "results" / "summary.json").string()));
  ASSERT_TRUE(summary.contains("finite_mdp")) << summary.dump().substr(0, 400);
  EXPECT_EQ(summary["finite_mdp"]["states"], s.cfg.scenario.mdp.states);
  EXPECT_EQ(summary["finite_mdp"]["lone_agents"].size(), 12u);
  fs::remove_all(s.dir);
}

// mu_theta: auto: the agents agree on the network's edges in diameter-many rounds over DDS
// before run 0, and every bit equals the simulator's, which agrees the same way in memory. A
// ring of 7 has diameter 3, so an agent's own edge is not its neighbours' minimum.
TEST(SwarmAutoSteps, TheAgentsAgreeOnTheNetworksEdgesAndEqualTheSimulator) {
  test::SmallSwarmOptions o;
  o.only_fast_diffusion = true;
  o.set = {{"mu_theta", "auto"}, {"mu_omega", "auto"}};
  Swarm s = test::make_small_swarm("fdpe", "auto7", 7, 6, 38, o);
  {
    std::string text = test::Process::slurp(s.yaml.string());
    const std::string from = "\ntopology:\n";
    const std::size_t at = text.find(from), end = text.find("\nscenario:", at);
    ASSERT_NE(at, std::string::npos);
    text.replace(at, end - at,
                 "\ntopology:\n  kind: explicit\n  edges: [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 0]]\n");
    std::ofstream(s.yaml) << text;
    s.cfg = config::load_config(s.yaml.string());
  }
  const auto sc = problem::build_scenario(s.cfg);
  ASSERT_EQ(sc.net.graph.diameter(), 3);
  // The edges differ between agents, or the agreement would be trivial.
  int owners = 0;
  for (const auto& e : sc.agent_step_edges) owners += e.omega == sc.step_edges->omega ? 1 : 0;
  ASSERT_LT(owners, sc.K());
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, log_of(s, "swarm.out"),
                      log_of(s, "swarm.err"));
  ASSERT_EQ(swarm.wait(600), 0) << swarm.out() << swarm.err();
  expect_bit_identical_to_simulator(s);
  for (int k = 0; k < 7; ++k)
    EXPECT_TRUE(log_has((s.results() / "logs" / ("agent-" + std::to_string(k) + ".log")).string(), "\"agreement_rounds\":3")) << k;
  fs::remove_all(s.dir);
}

// A swarm of one: no agreement rounds (diameter 0), the agent's own edges are the network's.
TEST(SwarmAutoSteps, ASwarmOfOneUsesItsOwnEdges) {
  test::SmallSwarmOptions o;
  o.only_fast_diffusion = true;
  o.set = {{"mu_theta", "auto"}, {"mu_omega", "auto"}};
  const Swarm s = test::make_small_swarm("fdpe", "auto1", 1, 5, 39, o);
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, log_of(s, "swarm.out"),
                      log_of(s, "swarm.err"));
  ASSERT_EQ(swarm.wait(300), 0) << swarm.out() << swarm.err();
  expect_bit_identical_to_simulator(s);
  EXPECT_TRUE(log_has((s.results() / "logs" / "agent-0.log").string(), "\"agreement_rounds\":0"));
  fs::remove_all(s.dir);
}

TEST(SwarmStartOrder, AgentsBeforeDatagenAndDatagenBeforeAgentsGiveTheSameBits) {
  for (const bool agents_first : {true, false}) {
    SCOPED_TRACE(agents_first ? "agents first" : "datagen first");
    const Swarm s = make_swarm(agents_first ? "order-a" : "order-d", 5, 3, agents_first ? 21 : 22);
    std::vector<std::unique_ptr<test::Process>> agents;
    std::unique_ptr<test::Process> datagen;
    auto start_agents = [&] {
      for (int k = 0; k < 5; ++k)
        agents.push_back(std::make_unique<test::Process>(agent_argv(s, k), log_of(s, "a" + std::to_string(k) + ".out"),
                                                         log_of(s, "a" + std::to_string(k) + ".err")));
    };
    auto start_datagen = [&] {
      datagen = std::make_unique<test::Process>(std::vector<std::string>{FDPE_DATAGEN_BIN, "--config", s.yaml.string()},
                                                log_of(s, "dg.out"), log_of(s, "dg.err"));
    };
    if (agents_first) {
      start_agents();
      // Every agent is up and waiting for its data before the generator exists.
      for (int k = 0; k < 5; ++k)
        ASSERT_TRUE(test::wait_until([&] { return log_has(log_of(s, "a" + std::to_string(k) + ".err"), "agent_start"); }, 60));
      start_datagen();
    } else {
      start_datagen();
      ASSERT_TRUE(test::wait_until([&] { return log_has(log_of(s, "dg.err"), "\"event\":\"published\""); }, 60));
      start_agents();
    }
    for (int k = 0; k < 5; ++k) EXPECT_EQ(agents[static_cast<std::size_t>(k)]->wait(300), 0) << agents[static_cast<std::size_t>(k)]->err();
    EXPECT_EQ(datagen->wait(120), 0) << datagen->err();
    expect_bit_identical_to_simulator(s);
    if (agents_first) expect_check_finds_what_the_agents_wrote(s);
    fs::remove_all(s.dir);
  }
}

// While the handshake is incomplete, agents announce their combine endpoints again every 5 s
// (lost endpoint discovery can otherwise stall a start for good, docs/networks.md). Here a late
// agent keeps its neighbours waiting past that: they re-announce, still match it, and the bits
// are the simulator's.
TEST(SwarmStartOrder, AgentsWaitingForALateNeighbourReannounceTheirEndpointsAndStillMatchIt) {
  const Swarm s = make_swarm("late", 4, 3, 23);
  test::Process datagen({FDPE_DATAGEN_BIN, "--config", s.yaml.string()}, log_of(s, "dg.out"), log_of(s, "dg.err"));
  std::vector<std::unique_ptr<test::Process>> agents;
  for (int k = 0; k < 3; ++k)
    agents.push_back(std::make_unique<test::Process>(agent_argv(s, k), log_of(s, "a" + std::to_string(k) + ".out"),
                                                     log_of(s, "a" + std::to_string(k) + ".err")));
  ASSERT_TRUE(test::wait_until(
      [&] {
        for (int k = 0; k < 3; ++k)
          if (log_has(log_of(s, "a" + std::to_string(k) + ".err"), "\"event\":\"endpoints_reannounced\"")) return true;
        return false;
      },
      120));
  agents.push_back(std::make_unique<test::Process>(agent_argv(s, 3), log_of(s, "a3.out"), log_of(s, "a3.err")));
  for (int k = 0; k < 4; ++k) EXPECT_EQ(agents[static_cast<std::size_t>(k)]->wait(300), 0) << agents[static_cast<std::size_t>(k)]->err();
  EXPECT_EQ(datagen.wait(120), 0) << datagen.err();
  expect_bit_identical_to_simulator(s);
  fs::remove_all(s.dir);
}

TEST(SwarmBadInput, BadYamlIsAOneLineErrorWithExitCode2ForEveryService) {
  const fs::path dir = fs::temp_directory_path() / ("fdpe-badyaml-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const fs::path bad = dir / "bad.yaml";
  std::ofstream(bad) << "swarm:\n  agents: 4\nalgorithm:\n  epochs: -1\n";
  for (const std::vector<std::string>& argv :
       {std::vector<std::string>{FDPE_AGENT_BIN, "--config", bad.string(), "--id", "0"},
        std::vector<std::string>{FDPE_DATAGEN_BIN, "--config", bad.string()},
        std::vector<std::string>{FDPE_SWARM_BIN, "up", bad.string()}}) {
    test::Process p(argv, (dir / "out").string(), (dir / "err").string());
    EXPECT_EQ(p.wait(60), 2) << argv[0];
    const std::string err = p.err();
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << argv[0] << ": " << err;
    EXPECT_NE(err.find("bad.yaml:4: algorithm.epochs"), std::string::npos) << argv[0] << ": " << err;
  }
  fs::remove_all(dir);
}

TEST(SwarmBadInput, UnknownAgentIdIsRejectedWithExitCode2) {
  const Swarm s = make_swarm("badid", 4, 1, 31);
  test::Process p({FDPE_AGENT_BIN, "--config", s.yaml.string(), "--id", "4"}, log_of(s, "o"), log_of(s, "e"));
  EXPECT_EQ(p.wait(60), 2);
  EXPECT_NE(p.err().find("--id 4 is not an agent of this swarm (0..3"), std::string::npos) << p.err();
  fs::remove_all(s.dir);
}

TEST(SwarmBadInput, AgentWithoutDataGeneratorLogsWhatItWaitsForThenTimesOut) {
  const Swarm s = make_swarm("nodatagen", 3, 1, 41, "\n");
  // Short waits for this test only (the file's dds section is extended in place).
  std::string text = test::Process::slurp(s.yaml.string());
  text = std::regex_replace(text, std::regex("\ndds:[^\n]*\n"), "\ndds:\n  start_timeout_s: 3\n  log_interval_s: 0.5\n");
  std::ofstream(s.yaml) << text;
  test::Process p(agent_argv(s, 0), log_of(s, "o"), log_of(s, "e"));
  EXPECT_EQ(p.wait(60), 3);
  const std::string err = p.err();
  EXPECT_NE(err.find("\"event\":\"waiting\""), std::string::npos) << err;
  EXPECT_NE(err.find("\"for\":\"trajectory\""), std::string::npos) << err;
  EXPECT_NE(err.find("\"event\":\"timeout\""), std::string::npos) << err;
  fs::remove_all(s.dir);
}

TEST(SwarmSignals, SigtermStopsAnAgentCleanlyWithTheStoppedCode) {
  const Swarm s = make_swarm("sigterm", 3, 1, 51);
  test::Process p(agent_argv(s, 1), log_of(s, "o"), log_of(s, "e"));
  ASSERT_TRUE(test::wait_until([&] { return log_has(log_of(s, "e"), "agent_start"); }, 60));
  p.signal(SIGTERM);
  EXPECT_EQ(p.wait(60), 5) << p.err();
  EXPECT_NE(p.err().find("\"event\":\"signal\""), std::string::npos);
  fs::remove_all(s.dir);
}

TEST(SwarmSignals, SigintStopsTheWholeSwarmWithTheStoppedCode) {
  const Swarm s = make_swarm("sigint", 3, 1000000, 71);  // would run for hours
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, log_of(s, "swarm.out"),
                      log_of(s, "swarm.err"));
  const std::string agent_log = (s.dir / "results" / "logs" / "agent-2.log").string();
  ASSERT_TRUE(test::wait_until([&] { return log_has(agent_log, "\"event\":\"run_start\""); }, 120)) << swarm.err();
  swarm.signal(SIGINT);
  EXPECT_EQ(swarm.wait(120), 5) << swarm.err();  // returns only once every child was reaped
  const std::string err = swarm.err();
  EXPECT_NE(err.find("\"event\":\"process_stopped\""), std::string::npos) << err;
  EXPECT_EQ(err.find("\"event\":\"process_failed\""), std::string::npos) << err;
  fs::remove_all(s.dir);
}

TEST(SwarmSignals, ASecondSignalKillsTheChildrenAndStillGivesTheStoppedCode) {
  const Swarm s = make_swarm("sigint2", 3, 1000000, 75);
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, log_of(s, "swarm.out"),
                      log_of(s, "swarm.err"));
  const std::string agent_log = (s.dir / "results" / "logs" / "agent-0.log").string();
  ASSERT_TRUE(test::wait_until([&] { return log_has(agent_log, "\"event\":\"run_start\""); }, 120)) << swarm.err();
  swarm.signal(SIGINT);
  // Two signals sent at once may merge into one: send the second once the first was handled.
  ASSERT_TRUE(test::wait_until([&] { return log_has(log_of(s, "swarm.err"), "forwarding SIGTERM"); }, 60));
  swarm.signal(SIGINT);  // impatient user: SIGKILL for every child still running
  EXPECT_EQ(swarm.wait(120), 5) << swarm.err();
  EXPECT_EQ(swarm.err().find("\"event\":\"process_failed\""), std::string::npos) << swarm.err();
  fs::remove_all(s.dir);
}

TEST(SwarmBadInput, MissingAgentBinaryIsExit2BeforeAnythingStarts) {
  const Swarm s = make_swarm("nobin", 3, 1, 81);
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--agent-bin", (s.dir / "no-such-agent").string()},
                      log_of(s, "o"), log_of(s, "e"));
  EXPECT_EQ(swarm.wait(60), 2) << swarm.err();
  EXPECT_NE(swarm.err().find("--agent-bin " + (s.dir / "no-such-agent").string() + ": not an executable file"),
            std::string::npos)
      << swarm.err();
  EXPECT_FALSE(fs::exists(s.dir / "results" / "logs" / "datagen.log"));  // the data generator never started
  fs::remove_all(s.dir);
}

TEST(SwarmBadInput, AStartUpFailureStopsTheProcessesAlreadyStarted) {
  const Swarm s = make_swarm("badexec", 3, 1, 85);
  const fs::path bad = s.dir / "not-a-program";
  std::ofstream(bad) << "this is not an executable format\n";
  fs::permissions(bad, fs::perms::owner_all);
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--agent-bin", bad.string()}, log_of(s, "o"),
                      log_of(s, "e"));
  EXPECT_EQ(swarm.wait(120), 1) << swarm.err();  // the data generator was already running
  const std::string err = swarm.err();
  EXPECT_NE(err.find("cannot start " + bad.string()), std::string::npos) << err;
  EXPECT_NE(err.find("\"event\":\"start_failed\""), std::string::npos) << err;
  EXPECT_NE(err.find("\"stopped\":[\"fdpe-datagen\"]"), std::string::npos) << err;
  fs::remove_all(s.dir);
}

TEST(SwarmDivergence, AnAgentWhoseVectorOverflowsReportsDivergenceWithItsExitCode) {
  Swarm s = make_swarm("diverge", 3, 5, 91);
  std::string text = test::Process::slurp(s.yaml.string());
  text = std::regex_replace(text, std::regex("\n  runs:[^\n]*(\n    [^\n]*)+"),
                            "\n  runs:\n    - {name: fd, algorithm: fast_diffusion, mu_theta: 1.0e+150, mu_omega: 1.0e+150}");
  std::ofstream(s.yaml) << text;
  s.cfg = config::load_config(s.yaml.string());
  ASSERT_EQ(s.cfg.algorithm.runs.size(), 1u);
  const auto ref = sim::run_simulation(problem::build_scenario(s.cfg), s.cfg, s.cfg.algorithm.runs[0], 0);
  ASSERT_TRUE(ref.diverged);
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, log_of(s, "swarm.out"),
                      log_of(s, "swarm.err"));
  EXPECT_EQ(swarm.wait(300), 6) << swarm.err();
  int diverged = 0;
  for (int k = 0; k < 3; ++k) {
    const auto log = test::Process::slurp((s.dir / "results" / "logs" / ("agent-" + std::to_string(k) + ".log")).string());
    EXPECT_EQ(log.find("\"event\":\"bad_input\""), std::string::npos) << log;
    if (log.find("\"event\":\"diverged\"") == std::string::npos) continue;
    ++diverged;
    EXPECT_NE(log.find("\"exit_code\":4"), std::string::npos) << log;
    EXPECT_TRUE(agent_results(s, k)["runs"][0]["diverged"].get<bool>());
    // The same epoch as the simulator names (it checks at epoch ends, the agent before sending).
    EXPECT_NE(log.find("\"epoch\":" + std::to_string(ref.diverged_epoch) + ",\"error\""), std::string::npos) << log;
  }
  EXPECT_GE(diverged, 1);
  EXPECT_NE(swarm.out().find("DIVERGED"), std::string::npos) << swarm.out();
  fs::remove_all(s.dir);
}

TEST(SwarmDatagen, ServeModeLogsAHeartbeatUntilSigtermThenExits0) {
  const Swarm s = make_swarm("serve", 2, 1, 95);
  std::string text = test::Process::slurp(s.yaml.string());
  text = std::regex_replace(text, std::regex("\ndds:[^\n]*\n"), "\ndds:\n  datagen_linger_s: 0.5\n  log_interval_s: 0.1\n");
  std::ofstream(s.yaml) << text;
  test::Process datagen({FDPE_DATAGEN_BIN, "--config", s.yaml.string(), "--serve"}, log_of(s, "o"), log_of(s, "e"));
  auto beats = [&] {
    const std::string e = test::Process::slurp(log_of(s, "e"));
    std::size_t n = 0;
    for (auto p = e.find("\"event\":\"serving\""); p != std::string::npos; p = e.find("\"event\":\"serving\"", p + 1)) ++n;
    return n;
  };
  // No agent ever confirms: the wait for confirmations ends, then the heartbeat (every 1 s here).
  ASSERT_TRUE(test::wait_until([&] { return beats() >= 2; }, 60)) << datagen.err();
  EXPECT_NE(datagen.err().find("\"trajectory_readers\":0"), std::string::npos) << datagen.err();
  datagen.signal(SIGTERM);
  EXPECT_EQ(datagen.wait(60), 0) << datagen.err();
  fs::remove_all(s.dir);
}

// dds.datagen_linger_s bounds the wait for the next confirmation, not for all of them: a loaded
// K=100 host confirms slowly but steadily (issue 11: 53 of 100 after 120 s, and the generator's
// exit took the swarm down). The agents start one by one, about 0.6 x the linger time apart:
// the generator runs longer than the linger time in all, never that long without news.
TEST(SwarmDatagen, TheConfirmationWaitRestartsWithEveryNewConfirmation) {
  const double linger = test::scaled(8.0);
  const Swarm s = make_swarm("linger", 3, 2, 96, "  datagen_linger_s: " + std::to_string(linger) + "\n");
  const auto t0 = std::chrono::steady_clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); };
  test::Process datagen({FDPE_DATAGEN_BIN, "--config", s.yaml.string()}, log_of(s, "datagen.out"), log_of(s, "datagen.err"));
  std::vector<std::unique_ptr<test::Process>> agents;
  for (int k = 0; k < 3; ++k) {
    // Agent k starts once the generator has run 0.6 k x the linger time; the previous one has its
    // data by then, so it has confirmed it.
    ASSERT_TRUE(test::wait_until([&] { return elapsed() > 0.6 * k * linger; }, 3 * linger));
    ASSERT_TRUE(datagen.running()) << "the generator gave up although agents kept confirming\n" << datagen.err();
    const std::string name = "agent" + std::to_string(k);
    agents.push_back(std::make_unique<test::Process>(agent_argv(s, k), log_of(s, name + ".out"), log_of(s, name + ".err")));
    ASSERT_TRUE(test::wait_until([&] { return log_has(log_of(s, name + ".err"), "\"event\":\"data_received\""); },
                                 0.35 * linger))
        << agents.back()->err();
  }
  EXPECT_GT(elapsed(), 1.2 * linger);  // longer in all than the linger time
  EXPECT_EQ(datagen.wait(test::scaled(120)), 0) << datagen.err();
  EXPECT_TRUE(log_has(log_of(s, "datagen.err"), "\"event\":\"all_confirmed\"")) << datagen.err();
  for (auto& a : agents) EXPECT_EQ(a->wait(test::scaled(300)), 0) << a->err();
  expect_bit_identical_to_simulator(s);
  fs::remove_all(s.dir);
}

// A data generator that exits with an error after it delivered (issue 11: its wait for
// confirmations timed out on a loaded host) does not take the swarm down; one that fails before
// any agent has its data still does. The generator here is a wrapper around the real one.
TEST(SwarmDatagen, AnErrorExitAfterDeliveringIsIgnoredAndOneBeforeIsNot) {
  const Swarm s = make_swarm("dgexit", 3, 20, 97);
  const auto wrapper = [&](const std::string& name, bool run_real) {
    const fs::path p = s.dir / name;
    std::ofstream(p) << "#!/bin/sh\n" << (run_real ? std::string("'") + FDPE_DATAGEN_BIN + "' \"$@\" || exit $?\n" : "")
                     << "echo 'wrapper: exit 3' >&2\nexit 3\n";
    fs::permissions(p, fs::perms::owner_all);
    return p.string();
  };
  {
    test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress", "--datagen-bin",
                         wrapper("after.sh", true)},
                        log_of(s, "after.out"), log_of(s, "after.err"));
    ASSERT_EQ(swarm.wait(600), 0) << swarm.out() << swarm.err();
    EXPECT_NE(swarm.err().find("\"event\":\"datagen_exit_ignored\""), std::string::npos) << swarm.err();
    EXPECT_NE(swarm.out().find("exited 3 after every agent had its data (ignored)"), std::string::npos) << swarm.out();
    expect_bit_identical_to_simulator(s);
  }
  {
    test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress", "--datagen-bin",
                         wrapper("before.sh", false)},
                        log_of(s, "before.out"), log_of(s, "before.err"));
    EXPECT_EQ(swarm.wait(600), 6) << swarm.out() << swarm.err();
    EXPECT_NE(swarm.err().find("\"agents_without_data\":3"), std::string::npos) << swarm.err();
    EXPECT_EQ(swarm.err().find("datagen_exit_ignored"), std::string::npos) << swarm.err();
  }
  fs::remove_all(s.dir);
}

TEST(SwarmScale, HundredAgentProcessesFinishAShortRun) {
  // K=100 real processes on this host (explicit participant ids above 90 agents). Label: long.
  // Discovery of 101 participants on 2 vCPUs (load ~250) took 167 s on 2026-12-15, and the
  // binary before issue 7 failed the same way: longer than the default 120 s that the agents
  // wait for their data and the generator for their confirmations. These are the knobs a K=100
  // deployment on such a host sets; every wait is logged (`waiting`) meanwhile.
  Swarm s = make_swarm("scale100", 100, 20, 61, "  start_timeout_s: 600\n  datagen_linger_s: 600\n");
  std::string text = test::Process::slurp(s.yaml.string());
  text = std::regex_replace(text, std::regex("radius: 0.5"), "radius: 0.2");
  std::ofstream(s.yaml) << text;
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, log_of(s, "swarm.out"),
                      log_of(s, "swarm.err"));
  ASSERT_EQ(swarm.wait(3000), 0) << swarm.out() << swarm.err();
  s.cfg = config::load_config(s.yaml.string());
  expect_matched_exactly_degree(s);
  expect_bit_identical_to_simulator(s);
  std::printf("%s", swarm.out().c_str());
  fs::remove_all(s.dir);
}

// Issue 11's K=100 run: the paper's network (auv-default.yaml: K=100, N=60, B=2, r=0.2) for 200
// epochs of Fast Diffusion with the lockstep protocol, 6000 rounds, to completion and bit for bit
// (about 6 minutes on 2 cores since the adaptive re-send factor; 25 before). Label: long.
TEST(SwarmScale, HundredLockstepAgentsRunThePapersNetworkFor200Epochs) {
  test::SmallSwarmOptions o;
  o.base = "auv-default.yaml";
  o.only_fast_diffusion = true;
  o.set = {{"combine_protocol", "lockstep"}, {"start_timeout_s", "600"}, {"datagen_linger_s", "600"}};
  Swarm s = test::make_small_swarm("fdpe", "lock100", 100, 200, 62, o);
  ASSERT_EQ(s.cfg.dds.combine_protocol, config::DdsConfig::CombineProtocol::kLockstep);
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, log_of(s, "swarm.out"),
                      log_of(s, "swarm.err"));
  ASSERT_EQ(swarm.wait(3000), 0) << swarm.out() << swarm.err();
  expect_matched_exactly_degree(s);
  expect_bit_identical_to_simulator(s);
  std::printf("%s", swarm.out().c_str());
  fs::remove_all(s.dir);
}

// Which FDPE runs: every binary prints CMake's version and the git commit with --version; the
// first line of every service's log, summary.json and each agent's results file carry the same.
TEST(Version, EveryBinaryAndEveryServiceSaysWhichBuildItIs) {
  const std::regex line("(fdpe-[a-z]+) " + std::regex_replace(std::string(FDPE_CMAKE_VERSION), std::regex("\\."), "\\.") +
                        " \\(commit ([0-9a-f]{12}(-dirty)?|unknown)\\)\n");
  const Swarm s = make_swarm("version", 4, 1, 61);
  for (const std::string bin : {FDPE_AGENT_BIN, FDPE_DATAGEN_BIN, FDPE_SWARM_BIN, FDPE_SIM_BIN, FDPE_MONITOR_BIN,
                                 FDPE_VALUE_BIN}) {
    test::Process p({bin, "--version"}, s.log("version.out").string(), s.log("version.err").string());
    ASSERT_EQ(p.wait(30), 0) << bin << ": " << p.err();
    std::smatch m;
    const std::string out = p.out();
    ASSERT_TRUE(std::regex_match(out, m, line)) << bin << " printed: " << out;
    EXPECT_EQ(m[1].str(), fs::path(bin).filename().string());
    EXPECT_EQ(m[2].str(), std::string(fdpe::commit())) << "the binary and the test come from one build";
  }
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"}, s.log("swarm.out").string(),
                      s.log("swarm.err").string());
  ASSERT_EQ(swarm.wait(300), 0) << swarm.err();
  int logs = 0;
  for (const auto& e : fs::directory_iterator(s.results() / "logs")) {
    if (e.path().extension() != ".log") continue;
    std::ifstream f(e.path());
    std::string first;
    ASSERT_TRUE(std::getline(f, first)) << e.path();
    const auto j = nlohmann::json::parse(first);
    EXPECT_EQ(j.value("version", ""), FDPE_CMAKE_VERSION) << e.path() << ": " << first;
    EXPECT_EQ(j.value("commit", ""), fdpe::commit()) << e.path() << ": " << first;
    ++logs;
  }
  EXPECT_GE(logs, 5) << "the agents' and the generator's logs";
  std::ifstream sf(s.results() / "summary.json");
  const auto summary = nlohmann::json::parse(sf);
  EXPECT_EQ(summary.at("version"), FDPE_CMAKE_VERSION);
  EXPECT_EQ(summary.at("commit"), fdpe::commit());
  for (int k = 0; k < 4; ++k) {
    const auto j = agent_results(s, k);
    EXPECT_EQ(j.at("version"), FDPE_CMAKE_VERSION) << "agent " << k;
    EXPECT_EQ(j.at("commit"), fdpe::commit()) << "agent " << k;
  }
  fs::remove_all(s.dir);
}
