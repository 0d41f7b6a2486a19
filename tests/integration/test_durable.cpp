// Durable agents as real processes over real Fast DDS: SIGKILL and restart (by the launcher's
// chaos option and by hand), a kill in the middle of a checkpoint write, SIGSTOP longer than the
// liveliness lease, the data generator killed and restarted, an agent restarted after the data
// generator has gone, a neighbour that never comes back, damaged checkpoints, another run's
// checkpoint, and the faults a foreign participant found (a reader before start, a reader that
// never acknowledges, a flood of forged future tags, a child frozen at shutdown). Every run that
// completes is compared bit for bit with the in-process simulator. Each test owns its DDS domain
// and its folders, waits on log lines and exits, never on fixed sleeps, and ends its processes.
#include <gtest/gtest.h>

#include <signal.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>
#include <algorithm>

#include "../support/process.hpp"
#include "../support/small_swarm.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/report/agent_results.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"

using namespace fdpe;
namespace fs = std::filesystem;

namespace {

// dds.liveliness_lease_s and dds.rejoin_timeout_s in these tests. They and the start and
// iteration timeouts below are the services' own deadlines: scaled like the tests' waits
// (test::time_scale(), slower sanitizer builds), or a loaded ASan run outlives the rejoin timeout.
const double kLease = test::scaled(2.0);
const double kRejoin = test::scaled(8.0);

/// A private copy of config/small.yaml: K agents, E epochs, one or all runs, this test's domain,
/// short timeouts.
using Swarm = test::SmallSwarm;
Swarm make_swarm(const std::string& name, int K, int epochs, bool all_runs, int salt, const std::string& dds_extra = "") {
  return test::make_small_swarm(
      "fdpe-durable", name, K, epochs, salt,
      {!all_runs, "  liveliness_lease_s: " + std::to_string(kLease) + "\n  rejoin_timeout_s: " + std::to_string(kRejoin) +
                      "\n  start_timeout_s: " + std::to_string(test::scaled(60)) + "\n  iteration_timeout_s: " +
                      std::to_string(test::scaled(20)) + "\n  log_interval_s: 0.5\n" + dds_extra});
}

bool log_has(const fs::path& path, const std::string& needle) {
  return test::Process::slurp(path.string()).find(needle) != std::string::npos;
}

int count_of(const fs::path& path, const std::string& needle) {
  const std::string t = test::Process::slurp(path.string());
  int n = 0;
  for (auto p = t.find(needle); p != std::string::npos; p = t.find(needle, p + 1)) ++n;
  return n;
}

/// The processes of one swarm started by hand (as systemd or a user would), each with its log.
class Procs {
 public:
  explicit Procs(const Swarm& s) : s_(s) {}
  void datagen(const std::vector<std::string>& extra = {}) {
    std::vector<std::string> argv = {FDPE_DATAGEN_BIN, "--config", s_.yaml.string()};
    argv.insert(argv.end(), extra.begin(), extra.end());
    datagen_ = spawn("datagen", argv, {});
  }
  /// Agent k (again): the same command line every time, as a restart must be.
  void agent(int k, const std::vector<std::string>& env = {}, const std::vector<std::string>& extra = {}) {
    std::vector<std::string> argv = {FDPE_AGENT_BIN, "--config", s_.yaml.string(), "--id", std::to_string(k)};
    argv.insert(argv.end(), extra.begin(), extra.end());
    agents_[k] = spawn("agent-" + std::to_string(k), argv, env);
  }
  test::Process& agent_proc(int k) { return *agents_.at(k); }
  test::Process& datagen_proc() { return *datagen_; }
  /// The log of agent k's latest start.
  fs::path agent_log(int k) const { return last_log_.at("agent-" + std::to_string(k)); }
  fs::path datagen_log() const { return last_log_.at("datagen"); }
  /// Waits for every agent and expects each to exit 0 (the logs' tails otherwise).
  void expect_agents_complete(double timeout_s) {
    for (auto& [k, p] : agents_) {
      const int code = p->wait(timeout_s);
      EXPECT_EQ(code, 0) << "agent " << k << "\n" << agent_errs();
    }
  }
  std::string agent_errs() const {
    std::string out;
    for (const auto& [name, path] : last_log_) out += "--- " + name + ": " + tail(path) + "\n";
    return out;
  }

 private:
  static std::string tail(const fs::path& p) {
    const std::string t = test::Process::slurp(p.string());
    return t.size() > 1500 ? t.substr(t.size() - 1500) : t;
  }
  std::unique_ptr<test::Process> spawn(const std::string& name, const std::vector<std::string>& argv,
                                       const std::vector<std::string>& env) {
    const int n = ++starts_[name];
    const fs::path err = s_.dir / (name + "." + std::to_string(n) + ".log");
    last_log_[name] = err;
    return std::make_unique<test::Process>(argv, (s_.dir / (name + "." + std::to_string(n) + ".out")).string(),
                                           err.string(), env);
  }
  const Swarm& s_;
  std::unique_ptr<test::Process> datagen_;
  std::map<int, std::unique_ptr<test::Process>> agents_;
  std::map<std::string, int> starts_;
  std::map<std::string, fs::path> last_log_;
};

using test::expect_bit_identical_to_simulator;

/// Waits until agent k's log shows `n` epochs of progress (over all runs), or fails.
::testing::AssertionResult reached_epochs(const fs::path& log, int n, double timeout_s = 120) {
  if (test::wait_until([&] { return test::epochs_reached(test::Process::slurp(log.string())) >= n; }, timeout_s))
    return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << log << " did not reach " << n << " epochs";
}

std::vector<fs::path> checkpoint_files(const Swarm& s, int k) {
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(s.results() / "state" / ("agent-" + std::to_string(k)) / "checkpoints"))
    if (e.path().extension() == ".bin") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  return files;
}

/// Starts the generator and agents 0..K-1, waits until `victim` has logged `epochs` epochs, then
/// SIGKILLs it and reaps it.
::testing::AssertionResult start_all_then_kill(Procs& p, int K, int victim, int epochs) {
  p.datagen();
  for (int k = 0; k < K; ++k) p.agent(k);
  if (auto r = reached_epochs(p.agent_log(victim), epochs); !r) return r << "\n" << p.agent_errs();
  p.agent_proc(victim).signal(SIGKILL);
  const int code = p.agent_proc(victim).wait(30);
  if (code != 128 + SIGKILL) return ::testing::AssertionFailure() << "agent " << victim << " exited " << code;
  return ::testing::AssertionSuccess();
}

/// SIGTERMs `agents` and reaps them (before the test removes the folder they write in).
void stop_agents(Procs& p, std::initializer_list<int> agents) {
  for (int k : agents) p.agent_proc(k).signal(SIGTERM);
  for (int k : agents) {
    const int code = p.agent_proc(k).wait(60);
    EXPECT_TRUE(code == 5 || code == 3) << "agent " << k << " exited " << code;  // stopped, or its neighbour is gone
  }
}

/// Flips the bits of `mask` in the byte at `offset` of `file`.
void flip_bits(const fs::path& file, std::streamoff offset, char mask) {
  std::fstream f(file, std::ios::in | std::ios::out | std::ios::binary);
  f.seekg(offset);
  char c = 0;
  f.read(&c, 1);
  f.seekp(offset);
  f.put(static_cast<char>(c ^ mask));
  ASSERT_TRUE(f.good()) << "cannot rewrite byte " << offset << " of " << file;
}

/// Removes the test's folder, or keeps it (and says where) when the test failed.
void done(const Swarm& s) {
  if (::testing::Test::HasFailure()) {
    std::fprintf(stderr, "test folder kept for inspection: %s\n", s.dir.c_str());
    return;
  }
  fs::remove_all(s.dir);
}

}  // namespace

TEST(Durable, TheLauncherRestartsAgentsItKillsAtRandomAndTheBitsAreTheSimulators) {
  const Swarm s = make_swarm("chaos", 10, 40, true, 1);
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress", "--restart", "on-failure",
                       "--chaos-kills", "3", "--chaos-seed", "2026"},
                      s.log("swarm.out").string(), s.log("swarm.err").string());
  ASSERT_EQ(swarm.wait(900), 0) << swarm.out() << swarm.err();
  expect_bit_identical_to_simulator(s);
  EXPECT_EQ(count_of(s.log("swarm.err"), "\"event\":\"chaos_kill\""), 3) << swarm.err();
  EXPECT_EQ(count_of(s.log("swarm.err"), "\"event\":\"recovered\""), 3) << swarm.err();
  std::ifstream f(s.results() / "summary.json");
  const auto summary = nlohmann::json::parse(f);
  int restarts = 0;
  for (const auto& [name, n] : summary["extra"]["restarts"].items()) restarts += n.get<int>();
  EXPECT_EQ(restarts, 3);
  for (const auto& r : s.cfg.algorithm.runs) EXPECT_TRUE(summary["extra"]["bit_identical_to_simulator"][r.name].get<bool>());
  EXPECT_NE(swarm.out().find("restarts: 3"), std::string::npos) << swarm.out();
  done(s);
}

TEST(Durable, AnAgentKilledByHandAndRestartedWithTheSameCommandLineResumesFromItsCheckpoint) {
  const Swarm s = make_swarm("byhand", 6, 60, false, 2);
  Procs p(s);
  ASSERT_TRUE(start_all_then_kill(p, 6, 2, 20));
  p.agent(2);
  p.expect_agents_complete(300);
  EXPECT_TRUE(log_has(p.agent_log(2), "\"resumed_from\"")) << test::Process::slurp(p.agent_log(2).string());
  EXPECT_EQ(report::read_agent_results(s.results() / "agents" / "agent-2.json").starts, 2u);
  expect_bit_identical_to_simulator(s);
  done(s);
}

// Auto steps: the agreed edges are part of the checkpoint, so an agent killed after the
// agreement rounds resumes with the same steps without its neighbours repeating them (they are
// long past them); the bits are the simulator's.
TEST(Durable, AnAutoStepsAgentKilledAfterTheAgreementResumesWithTheAgreedSteps) {
  test::SmallSwarmOptions o(true, "  liveliness_lease_s: " + std::to_string(kLease) + "\n  rejoin_timeout_s: " +
                                      std::to_string(kRejoin) + "\n  start_timeout_s: " + std::to_string(test::scaled(60)) +
                                      "\n  iteration_timeout_s: " + std::to_string(test::scaled(20)) +
                                      "\n  log_interval_s: 0.5\n");
  o.set = {{"mu_theta", "auto"}, {"mu_omega", "auto"}};
  const Swarm s = test::make_small_swarm("fdpe-durable", "autokill", 6, 60, 16, o);
  ASSERT_TRUE(s.cfg.algorithm.runs.front().auto_steps);
  Procs p(s);
  ASSERT_TRUE(start_all_then_kill(p, 6, 2, 20));
  p.agent(2);
  p.expect_agents_complete(300);
  EXPECT_TRUE(log_has(p.agent_log(2), "\"resumed_from\"")) << test::Process::slurp(p.agent_log(2).string());
  // The restart takes the agreed edges from its checkpoint: without them there it would refuse
  // its position (StateError, checked by removing them), and with other values its bits below
  // would differ from the simulator's.
  expect_bit_identical_to_simulator(s);
  done(s);
}

TEST(Durable, AKillInTheMiddleOfACheckpointWriteFallsBackToThePreviousCheckpoint) {
  const Swarm s = make_swarm("midwrite", 5, 30, false, 3);
  Procs p(s);
  p.datagen();
  for (int k = 0; k < 5; ++k)
    // Agent 1's saves: 1 its dataset copy, 2.. the checkpoints of epochs 1, 2, ...: the 7th save
    // (epoch 6's checkpoint) dies half written.
    p.agent(k, k == 1 ? std::vector<std::string>{"FDPE_TEST_KILL_IN_CHECKPOINT=7:mid_write"} : std::vector<std::string>{});
  EXPECT_EQ(p.agent_proc(1).wait(120), 128 + SIGKILL) << p.agent_errs();
  // The half-written temporary is there; the newest complete checkpoint is epoch 5's.
  bool temporary = false;
  for (const auto& e : fs::directory_iterator(s.results() / "state" / "agent-1" / "checkpoints"))
    temporary = temporary || e.path().string().find(".tmp.") != std::string::npos;
  EXPECT_TRUE(temporary);
  p.agent(1);
  p.expect_agents_complete(300);
  EXPECT_TRUE(log_has(p.agent_log(1), "\"resumed_from\":{\"at\":{\"epoch\":5")) << test::Process::slurp(p.agent_log(1).string());
  expect_bit_identical_to_simulator(s);
  done(s);
}

// agent.checkpoint_max_rounds below an epoch (J = 30): checkpoints every 7 rounds, between two
// rounds of an epoch; neighbours keep 3 x 7 + 2 rounds for a restart. An agent killed right
// after one of them became durable resumes there, mid-epoch, with the simulator's bits.
TEST(Durable, AnAgentKilledAfterACheckpointInsideAnEpochResumesBetweenTheSameTwoRounds) {
  const Swarm s = make_swarm("midepoch", 5, 30, false, 17, "agent:\n  checkpoint_max_rounds: 7\n");
  ASSERT_EQ(s.cfg.agent.checkpoint_max_rounds, 7);
  Procs p(s);
  p.datagen();
  for (int k = 0; k < 5; ++k)
    // Agent 1's saves: 1 its dataset copy, then a checkpoint every 7 rounds: the 10th save is the
    // 9th checkpoint, at round 63 = epoch 2, iteration 3; the agent dies once it is renamed.
    p.agent(k, k == 1 ? std::vector<std::string>{"FDPE_TEST_KILL_IN_CHECKPOINT=10:after_rename"} : std::vector<std::string>{});
  EXPECT_EQ(p.agent_proc(1).wait(120), 128 + SIGKILL) << p.agent_errs();
  p.agent(1);
  p.expect_agents_complete(300);
  EXPECT_TRUE(log_has(p.agent_log(1), "\"resumed_from\":{\"at\":{\"epoch\":2,\"iteration\":3,"))
      << test::Process::slurp(p.agent_log(1).string());
  EXPECT_TRUE(log_has(p.agent_log(1), "\"resumed_at\":{\"epoch\":2,\"iteration\":3}"))
      << test::Process::slurp(p.agent_log(1).string());
  expect_bit_identical_to_simulator(s);
  done(s);
}

TEST(Durable, AnAgentStoppedLongerThanTheLivelinessLeaseIsWaitedForAndTheSwarmFinishes) {
  const Swarm s = make_swarm("sigstop", 5, 60, false, 4);
  Procs p(s);
  p.datagen();
  for (int k = 0; k < 5; ++k) p.agent(k);
  ASSERT_TRUE(reached_epochs(p.agent_log(3), 15));
  p.agent_proc(3).signal(SIGSTOP);
  // Its neighbours see its liveliness lapse, log it, and wait for it (instead of exiting 3).
  ASSERT_TRUE(test::wait_until([&] { return log_has(p.agent_log(0), "\"reason\":\"liveliness_lost\"") ||
                                            log_has(p.agent_log(1), "\"reason\":\"liveliness_lost\"") ||
                                            log_has(p.agent_log(2), "\"reason\":\"liveliness_lost\"") ||
                                            log_has(p.agent_log(4), "\"reason\":\"liveliness_lost\""); },
                               30))
      << p.agent_errs();
  p.agent_proc(3).signal(SIGCONT);
  p.expect_agents_complete(300);
  expect_bit_identical_to_simulator(s);
  done(s);
}

// dds.combine_protocol: lockstep. A BEST_EFFORT writer sends no liveliness heartbeats, so in
// Fast DDS 2.9 only its writes would assert MANUAL_BY_TOPIC liveliness, and an agent waiting
// longer than the lease would be declared lost. The reliable fdpe_combine writer carries it
// instead (docs/dds.md). Agent 3 is stopped; its neighbours wait for it longer than twice the
// lease, and the only agent the others report lost is agent 3. The swarm then finishes exactly.
TEST(Durable, LockstepAgentsWaitingLongerThanTheLeaseAreNotReportedLost) {
  const Swarm s = make_swarm("lockstep-lease", 5, 60, false, 15, "  combine_protocol: lockstep\n");
  Procs p(s);
  p.datagen();
  for (int k = 0; k < 5; ++k) p.agent(k);
  ASSERT_TRUE(reached_epochs(p.agent_log(3), 15));
  p.agent_proc(3).signal(SIGSTOP);
  // A neighbour of 3 logs that it has waited for 3's vector longer than twice the lease.
  const auto waited_long = [&] {
    for (int k : {0, 1, 2, 4}) {
      std::istringstream lines(test::Process::slurp(p.agent_log(k).string()));
      for (std::string line; std::getline(lines, line);) {
        if (line.find("\"event\":\"waiting\"") == std::string::npos) continue;
        const auto j = nlohmann::json::parse(line, nullptr, false);
        if (j.is_discarded() || !j.contains("missing") || !j.contains("waited_s")) continue;
        const auto& m = j["missing"];
        if (std::find(m.begin(), m.end(), 3) != m.end() && j["waited_s"].get<double>() > 2 * kLease) return true;
      }
    }
    return false;
  };
  ASSERT_TRUE(test::wait_until(waited_long, 60)) << p.agent_errs();
  p.agent_proc(3).signal(SIGCONT);
  p.expect_agents_complete(300);
  expect_bit_identical_to_simulator(s);
  int lost_3 = 0;
  for (int k = 0; k < 5; ++k) {
    EXPECT_TRUE(log_has(p.agent_log(k), "\"combine_protocol\":\"lockstep\"")) << "agent " << k;
    // Agent 3 itself, once continued, may find every neighbour's lease lapsed: it was stopped
    // while their assertions arrived. What matters is what the others saw.
    if (k == 3) continue;
    std::istringstream lines(test::Process::slurp(p.agent_log(k).string()));
    for (std::string line; std::getline(lines, line);) {
      if (line.find("\"event\":\"peer_lost\"") == std::string::npos) continue;
      const auto j = nlohmann::json::parse(line);
      EXPECT_EQ(j["neighbour"].get<int>(), 3) << "agent " << k << ": " << line;
      lost_3 += j["neighbour"].get<int>() == 3;
    }
  }
  EXPECT_GE(lost_3, 1);  // the frozen agent itself was noticed
  done(s);
}

TEST(Durable, TheDataGeneratorKilledDuringPublicationAndRestartedStillServesEveryAgent) {
  const Swarm s = make_swarm("datagen", 6, 10, false, 5);
  Procs p(s);
  for (int k = 0; k < 6; ++k) p.agent(k);
  p.datagen();
  ASSERT_TRUE(test::wait_until([&] { return log_has(p.datagen_log(), "\"event\":\"dds_participant\""); }, 60));
  p.datagen_proc().signal(SIGKILL);
  EXPECT_EQ(p.datagen_proc().wait(30), 128 + SIGKILL);
  p.datagen();
  EXPECT_EQ(p.datagen_proc().wait(300), 0) << test::Process::slurp(p.datagen_log().string());
  p.expect_agents_complete(300);
  expect_bit_identical_to_simulator(s);
  done(s);
}

TEST(Durable, AnAgentRestartedAfterTheDataGeneratorHasExitedComputesFromItsOwnCopy) {
  const Swarm s = make_swarm("owncopy", 5, 60, false, 6);
  Procs p(s);
  p.datagen();
  for (int k = 0; k < 5; ++k) p.agent(k);
  EXPECT_EQ(p.datagen_proc().wait(120), 0);  // every agent confirmed: the generator is gone
  ASSERT_TRUE(reached_epochs(p.agent_log(4), 20));
  p.agent_proc(4).signal(SIGKILL);
  EXPECT_EQ(p.agent_proc(4).wait(30), 128 + SIGKILL);
  p.agent(4);
  p.expect_agents_complete(300);
  EXPECT_TRUE(log_has(p.agent_log(4), "\"event\":\"data_loaded\"")) << test::Process::slurp(p.agent_log(4).string());
  EXPECT_TRUE(log_has(p.agent_log(4), "\"source\":\"state_dir\""));
  expect_bit_identical_to_simulator(s);
  done(s);
}

TEST(Durable, ANeighbourThatNeverComesBackMakesEverySurvivorExit3NamingIt) {
  const Swarm s = make_swarm("lost", 6, 100000, false, 7);  // would run for hours
  Procs p(s);
  p.datagen();
  for (int k = 0; k < 6; ++k) p.agent(k);
  ASSERT_TRUE(reached_epochs(p.agent_log(5), 5));
  const auto killed = std::chrono::steady_clock::now();
  p.agent_proc(5).signal(SIGKILL);
  for (int k = 0; k < 5; ++k) {
    EXPECT_EQ(p.agent_proc(k).wait(120), 3) << "agent " << k << "\n" << p.agent_errs();
    EXPECT_TRUE(log_has(p.agent_log(k), "\"peer_lost\":5")) << "agent " << k << " names agent 5\n"
                                                           << test::Process::slurp(p.agent_log(k).string());
  }
  // Within the rejoin timeout after the loss was detected (the lease), with room for a loaded host.
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  EXPECT_LT(took, kLease + kRejoin + test::scaled(20.0));
  done(s);
}

TEST(Durable, ADamagedNewestCheckpointIsDetectedAndThePreviousOneUsed) {
  const Swarm s = make_swarm("corrupt", 5, 60, false, 8);
  Procs p(s);
  ASSERT_TRUE(start_all_then_kill(p, 5, 0, 15));
  auto files = checkpoint_files(s, 0);
  // Two kept; three when the kill fell between a new checkpoint's rename and the oldest's removal.
  ASSERT_GE(files.size(), 2u);
  ASSERT_LE(files.size(), 3u);
  flip_bits(files.back(), 100, 0x10);  // one flipped bit in the newest checkpoint's payload
  p.agent(0);
  p.expect_agents_complete(300);
  const std::string log = test::Process::slurp(p.agent_log(0).string());
  EXPECT_NE(log.find("\"event\":\"checkpoint_corrupt\""), std::string::npos) << log;
  EXPECT_NE(log.find("\"reason\":\"checksum_mismatch\""), std::string::npos) << log;
  EXPECT_NE(log.find("falling back to an older checkpoint"), std::string::npos) << log;
  expect_bit_identical_to_simulator(s);
  done(s);
}

TEST(Durable, WhenNoCheckpointIsGoodTheAgentRefusesToStartWithExit2) {
  const Swarm s = make_swarm("allbad", 3, 60, false, 9);
  Procs p(s);
  ASSERT_TRUE(start_all_then_kill(p, 3, 1, 5));
  const auto files = checkpoint_files(s, 1);
  ASSERT_FALSE(files.empty()) << p.agent_errs();
  for (const auto& f : files) fs::resize_file(f, 40);  // every checkpoint truncated
  p.agent(1);
  EXPECT_EQ(p.agent_proc(1).wait(60), 2) << p.agent_errs();
  const std::string err = p.agent_proc(1).err();
  EXPECT_NE(err.find("no usable checkpoint in"), std::string::npos) << err;
  EXPECT_NE(err.find("--fresh"), std::string::npos) << err;
  EXPECT_NE(err.find("\"reason\":\"truncated\""), std::string::npos) << err;
  stop_agents(p, {0, 2});
  done(s);
}

TEST(Durable, ADamagedResultsJournalIsExit2NotASilentResume) {
  // The thetas a checkpoint names live in results.journal: a flipped bit among them must stop
  // the agent (exit 2, the file named, --fresh offered), never give it other results.
  const Swarm s = make_swarm("journal", 3, 60, false, 14);
  Procs p(s);
  ASSERT_TRUE(start_all_then_kill(p, 3, 1, 5));
  const fs::path journal = s.results() / "state" / "agent-1" / "results.journal";
  ASSERT_GT(fs::file_size(journal), 16u + 60u);
  flip_bits(journal, 16 + 20, 0x01);  // inside the first record's theta
  p.agent(1);
  EXPECT_EQ(p.agent_proc(1).wait(60), 2) << p.agent_errs();
  const std::string err = p.agent_proc(1).err();
  EXPECT_NE(err.find(journal.string() + ": record 0"), std::string::npos) << err;
  EXPECT_NE(err.find("hash chain broken"), std::string::npos) << err;
  EXPECT_NE(err.find("--fresh"), std::string::npos) << err;
  stop_agents(p, {0, 2});
  done(s);
}

TEST(Durable, ACheckpointOfAnotherRunIsRefusedAndFreshDiscardsIt) {
  Swarm s = make_swarm("otherrun", 1, 3, false, 10);
  Procs p(s);
  p.datagen();
  p.agent(0);
  ASSERT_EQ(p.agent_proc(0).wait(120), 0) << p.agent_errs();
  // A second run of the same agent with another seed: its state directory holds the first's.
  std::string text = test::Process::slurp(s.yaml.string());
  text = std::regex_replace(text, std::regex("seed: 2019"), "seed: 2020");
  std::ofstream(s.yaml) << text;
  s.cfg = config::load_config(s.yaml.string());
  p.agent(0);
  EXPECT_EQ(p.agent_proc(0).wait(60), 2);
  EXPECT_NE(p.agent_proc(0).err().find("holds a checkpoint of another run"), std::string::npos) << p.agent_proc(0).err();
  p.datagen();
  p.agent(0, {}, {"--fresh"});
  EXPECT_EQ(p.agent_proc(0).wait(120), 0) << p.agent_errs();
  expect_bit_identical_to_simulator(s);
  // Run again on a complete checkpoint: nothing is left to do.
  p.agent(0);
  EXPECT_EQ(p.agent_proc(0).wait(60), 0);
  EXPECT_TRUE(log_has(p.agent_log(0), "\"event\":\"already_complete\""));
  done(s);
}

TEST(Durable, AForeignReaderBeforeStartAndAReaderThatNeverAcknowledgesHoldUpNothing) {
  const Swarm s = make_swarm("foreign", 4, 20, false, 11);
  // Before any agent exists: a reader of every agent's partition (a monitor, another DDS
  // implementation), then frozen so that it never acknowledges anything.
  test::Process reader({FDPE_FOREIGN_BIN, "--domain", std::to_string(s.cfg.dds.domain), "--profiles",
                        s.cfg.dds.profiles_file, "--mode", "reader", "--liveliness-lease", std::to_string(kLease), "--run-id",
                        s.cfg.swarm.run_id},
                       s.log("foreign.out").string(), s.log("foreign.err").string());
  ASSERT_TRUE(test::wait_until([&] { return reader.out().find("ready") != std::string::npos; }, 60));
  Procs p(s);
  p.datagen();
  for (int k = 0; k < 4; ++k) p.agent(k);
  ASSERT_TRUE(reached_epochs(p.agent_log(0), 1));
  reader.signal(SIGSTOP);
  p.expect_agents_complete(300);
  expect_bit_identical_to_simulator(s);
  reader.signal(SIGCONT);
  reader.signal(SIGTERM);
  EXPECT_EQ(reader.wait(30), 0);
  done(s);
}

TEST(Durable, AFloodOfForgedFutureTagsIsCountedAndTheSwarmStillFinishesExactly) {
  // The forged rounds must stay in the future while the flood lasts: epochs 1800..1999 of 2000.
  // With 500..999 of 1000, agents made faster (statuses throttled) reached epoch 500 before the
  // flood was through, and none of it counted as outside the window (a full-suite run, twice).
  const Swarm s = make_swarm("flood", 4, 2000, false, 12);
  Procs p(s);
  p.datagen();
  for (int k = 0; k < 4; ++k) p.agent(k);
  ASSERT_TRUE(reached_epochs(p.agent_log(0), 2));
  // Impersonate agent 0 towards its neighbours, with far-future rounds.
  test::Process flood({FDPE_FOREIGN_BIN, "--domain", std::to_string(s.cfg.dds.domain), "--profiles",
                       s.cfg.dds.profiles_file, "--mode", "flood", "--as-agent", "0", "--count", "100000", "--liveliness-lease", std::to_string(kLease),
                       "--from-epoch", "1800", "--to-epoch", "1999", "--run-id", s.cfg.swarm.run_id},
                      s.log("flood.out").string(), s.log("flood.err").string());
  EXPECT_EQ(flood.wait(300), 0) << flood.err();
  p.expect_agents_complete(600);
  expect_bit_identical_to_simulator(s);
  // The neighbours of agent 0 counted what fell outside the window, and logged it sparingly.
  const auto net = problem::build_network(s.cfg);
  std::uint64_t outside = 0;
  for (int n : net.graph.neighbours[0]) {
    const auto res = report::read_agent_results(s.results() / "agents" / ("agent-" + std::to_string(n) + ".json"));
    outside += res.counters.at("outside_window").get<std::uint64_t>();
    EXPECT_LT(count_of(p.agent_log(n), "\"reason\":\"outside_window\""), 200) << "rate-limited";
  }
  EXPECT_GT(outside, 1000u);
  done(s);
}

TEST(Durable, TheLauncherEscalatesToSigkillForAChildFrozenAtShutdown) {
  const Swarm s = make_swarm("frozen", 3, 100000, false, 13);
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress", "--stop-timeout", "3"},
                      s.log("swarm.out").string(), s.log("swarm.err").string());
  const fs::path agent_log = s.results() / "logs" / "agent-1.log";
  ASSERT_TRUE(reached_epochs(agent_log, 2)) << swarm.err();
  // Find agent 1's PID (a child of the launcher) and freeze it for good.
  pid_t pid = -1;
  for (const auto& e : fs::directory_iterator("/proc")) {
    const std::string cmd = test::Process::slurp((e.path() / "cmdline").string());
    if (cmd.find(s.yaml.string()) != std::string::npos && cmd.find("fdpe-agent") != std::string::npos &&
        cmd.find(std::string("--id") + '\0' + "1" + '\0') != std::string::npos)
      pid = static_cast<pid_t>(std::stol(e.path().filename().string()));
  }
  ASSERT_GT(pid, 0);
  ::kill(pid, SIGSTOP);
  swarm.signal(SIGINT);
  EXPECT_EQ(swarm.wait(120), 5) << swarm.err();
  EXPECT_TRUE(log_has(s.log("swarm.err"), "\"event\":\"escalating\"")) << swarm.err();
  done(s);
}
