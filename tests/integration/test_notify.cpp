// The sd_notify protocol of fdpe-agent and fdpe-datagen, against a notification socket of the
// test's own (tests/support/notify_socket.hpp) in place of systemd: READY=1 only once the start
// barrier has passed (data, and every neighbour matched), WATCHDOG=1 while waiting and while
// computing, STATUS= with progress, STOPPING=1 on SIGTERM. Real processes over real Fast DDS,
// each test on its own domain; the waits are on log lines, messages and exits.
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <map>
#include <memory>

#include "../support/notify_socket.hpp"
#include "../support/process.hpp"
#include "../support/small_swarm.hpp"
#include "fdpe/problem/scenario.hpp"

using namespace fdpe;
namespace fs = std::filesystem;

namespace {

constexpr double kWatchdogS = 0.4;  // WATCHDOG_USEC given to the children: a ping every 0.2 s

int count_of(const fs::path& path, const std::string& needle) {
  const std::string t = test::Process::slurp(path.string());
  int n = 0;
  for (auto p = t.find(needle); p != std::string::npos; p = t.find(needle, p + 1)) ++n;
  return n;
}

std::vector<std::string> notify_env(const test::NotifySocket& sock) {
  return {"NOTIFY_SOCKET=" + sock.path().string(),
          "WATCHDOG_USEC=" + std::to_string(static_cast<long long>(kWatchdogS * 1e6))};
}

/// Index of the first of `pid`'s messages with a line starting with `prefix`, or -1.
int first_with(const std::vector<test::NotifySocket::Message>& ms, const std::string& prefix, int from = 0) {
  for (std::size_t i = static_cast<std::size_t>(std::max(from, 0)); i < ms.size(); ++i)
    if (("\n" + ms[i].text).find("\n" + prefix) != std::string::npos) return static_cast<int>(i);
  return -1;
}

struct Started {
  std::unique_ptr<test::Process> proc;
  std::chrono::steady_clock::time_point at;
};

Started start(const test::SmallSwarm& s, const std::string& name, const std::vector<std::string>& argv,
              const std::vector<std::string>& env) {
  return {std::make_unique<test::Process>(argv, s.log(name + ".out").string(), s.log(name).string(), env),
          std::chrono::steady_clock::now()};
}

}  // namespace

TEST(Notify, ReadyComesOnlyAfterEveryNeighbourIsMatchedAndTheWatchdogIsPingedWhileWaitingAndComputing) {
  const auto s = test::make_small_swarm("fdpe-notify", "ready", 4, 300, 71,
                                        {false, "  start_timeout_s: 60\n  log_interval_s: 0.5\n"});
  test::NotifySocket sock(s.dir / "notify.sock");
  const auto env = notify_env(sock);
  const auto net = problem::build_network(s.cfg);
  const int held = 3;  // started last: its neighbours cannot pass the start barrier before it
  const auto& waiting = net.graph.neighbours[held];
  ASSERT_FALSE(waiting.empty());

  auto datagen = start(s, "datagen", {FDPE_DATAGEN_BIN, "--config", s.yaml.string()}, env);
  std::map<int, Started> agents;
  for (int k = 0; k < 4; ++k)
    if (k != held)
      agents[k] = start(s, "agent-" + std::to_string(k),
                        {FDPE_AGENT_BIN, "--config", s.yaml.string(), "--id", std::to_string(k)}, env);
  // The held agent's neighbours have their data and have logged their wait three times (1 s).
  for (int n : waiting)
    ASSERT_TRUE(test::wait_until([&] { return count_of(s.log("agent-" + std::to_string(n)), "neighbour_handshake") >= 3; },
                                 60))
        << "agent " << n << " never waited for the handshake:\n" << test::Process::slurp(s.log("agent-" + std::to_string(n)));
  for (int n : waiting) {
    const pid_t pid = agents.at(n).proc->pid();
    EXPECT_EQ(sock.count(pid, "READY=1"), 0) << "agent " << n << " said READY before its neighbour " << held << " ran";
    EXPECT_GE(sock.count(pid, "WATCHDOG=1"), 2) << "agent " << n << " sent no watchdog pings while it waited";
    EXPECT_GE(first_with(sock.messages(pid), "STATUS=start barrier: waiting for neighbours"), 0);
  }
  agents[held] = start(s, "agent-" + std::to_string(held),
                       {FDPE_AGENT_BIN, "--config", s.yaml.string(), "--id", std::to_string(held)}, env);

  std::map<int, double> seconds;
  for (auto& [k, a] : agents) {
    ASSERT_EQ(a.proc->wait(300), 0) << "agent " << k << ":\n" << a.proc->err();
    seconds[k] = std::chrono::duration<double>(std::chrono::steady_clock::now() - a.at).count();
  }
  ASSERT_EQ(datagen.proc->wait(120), 0) << datagen.proc->err();
  test::expect_bit_identical_to_simulator(s);

  const auto dg = sock.messages(datagen.proc->pid());
  EXPECT_EQ(sock.count(datagen.proc->pid(), "READY=1"), 1);
  EXPECT_GE(first_with(dg, "STATUS=all 4 agents confirmed"), first_with(dg, "READY=1"));
  for (const auto& [k, a] : agents) {
    const pid_t pid = a.proc->pid();
    const auto ms = sock.messages(pid);
    EXPECT_EQ(sock.count(pid, "READY=1"), 1) << "agent " << k;
    const int ready = first_with(ms, "READY=1");
    const int barrier = first_with(ms, "STATUS=start barrier: waiting for neighbours");
    ASSERT_GE(barrier, 0) << "agent " << k;
    EXPECT_GT(ready, barrier) << "agent " << k;
    // The first run's statuses after READY (epoch-end ones come at most every 100 ms).
    EXPECT_GT(first_with(ms, "STATUS=running: run fast_diffusion (1/3), epoch ", ready + 1), ready) << "agent " << k;
    // Epoch-end statuses come at most every 100 ms, but a run's last epoch always (300 of 300).
    EXPECT_GT(first_with(ms, "STATUS=running: run alg2 (3/3), epoch 300"), ready) << "agent " << k;
    const int finished = first_with(ms, "STATUS=finished");
    ASSERT_GT(finished, ready) << "agent " << k;
    // While computing (READY to finished: no waits but the rounds' own), pings go on.
    int computing = 0;
    for (int i = ready; i < finished; ++i) computing += test::NotifySocket::has_line(ms[i].text, "WATCHDOG=1") ? 1 : 0;
    const double compute_s = std::chrono::duration<double>(ms[finished].at - ms[ready].at).count();
    EXPECT_GE(computing, compute_s / (kWatchdogS / 2) / 4)
        << "agent " << k << ": " << computing << " pings in " << compute_s << " s of computing";
    // One ping per half watchdog period over the agent's life: generous bounds, not a timing.
    const double expected = seconds.at(k) / (kWatchdogS / 2);
    const int pings = sock.count(pid, "WATCHDOG=1");
    EXPECT_GE(pings, expected / 4) << "agent " << k << ": " << pings << " pings in " << seconds.at(k) << " s";
    EXPECT_LE(pings, expected + 2) << "agent " << k << ": " << pings << " pings in " << seconds.at(k) << " s";
  }
  if (!::testing::Test::HasFailure()) fs::remove_all(s.dir);  // kept for inspection otherwise
}

TEST(Notify, SigtermWhileWaitingForDataSendsStoppingAndExitsFive) {
  const auto s = test::make_small_swarm("fdpe-notify", "stopping", 2, 10, 72,
                                        {true, "  start_timeout_s: 60\n  log_interval_s: 0.3\n"});
  test::NotifySocket sock(s.dir / "notify.sock");
  auto a = start(s, "agent-0", {FDPE_AGENT_BIN, "--config", s.yaml.string(), "--id", "0"}, notify_env(sock));
  // No data generator: the agent waits for its trajectory, and keeps pinging while it does.
  ASSERT_TRUE(test::wait_until([&] { return count_of(s.log("agent-0"), "\"for\":\"trajectory\"") >= 3; }, 60))
      << test::Process::slurp(s.log("agent-0"));
  const pid_t pid = a.proc->pid();
  EXPECT_GE(sock.count(pid, "WATCHDOG=1"), 2);
  EXPECT_EQ(sock.count(pid, "READY=1"), 0);
  EXPECT_GE(first_with(sock.messages(pid), "STATUS=waiting_data"), 0);
  a.proc->signal(SIGTERM);
  EXPECT_EQ(a.proc->wait(30), 5) << a.proc->err();
  EXPECT_EQ(sock.count(pid, "STOPPING=1"), 1);
  if (!::testing::Test::HasFailure()) fs::remove_all(s.dir);  // kept for inspection otherwise
}
