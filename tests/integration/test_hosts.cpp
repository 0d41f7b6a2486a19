// Swarms over several hosts: fdpe-swarm up --hosts N puts the agents in N network namespaces
// joined by a bridge (fdpe/netlab/netlab.hpp), with UDP between them, optional packet loss
// (nftables, per datagram) and multicast dropped. Real agent processes, real Fast DDS, real
// namespaces; each test owns a DDS domain and waits on process exits and log lines. Needs root
// (network namespaces), as CI has.
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>

#include "../support/process.hpp"
#include "../support/small_swarm.hpp"

using namespace fdpe;
namespace fs = std::filesystem;

namespace {

using Swarm = test::SmallSwarm;

/// small.yaml with K agents and E epochs on every interface (the hosts' eth0), plus `dds`.
Swarm make_swarm(const std::string& name, int K, int epochs, int salt, bool only_fd, const std::string& dds = "") {
  return test::make_small_swarm("fdpe-hosts", name, K, epochs, salt,
                                {only_fd, "  participant_profile: fdpe_participant_lan\n" +
                                              std::string(dds.find("security:") == std::string::npos ? "  security: off\n" : "") + dds});
}

bool installed(const std::string& prog) {
  for (const char* d : {"/usr/sbin/", "/usr/bin/", "/sbin/", "/bin/"})
    if (::access((d + prog).c_str(), X_OK) == 0) return true;
  return false;
}

bool can_make_namespaces() { return ::geteuid() == 0 && installed("ip") && installed("nft"); }

#define REQUIRE_NAMESPACES()                                                                        \
  do {                                                                                              \
    if (!can_make_namespaces()) GTEST_SKIP() << "needs root, iproute2 and nftables (network namespaces)"; \
  } while (0)

int count_of(const std::string& text, const std::string& needle) {
  int n = 0;
  for (auto p = text.find(needle); p != std::string::npos; p = text.find(needle, p + 1)) ++n;
  return n;
}

/// The network namespaces of the lab of launcher `pid` that still exist.
std::vector<std::string> lab_namespaces(pid_t pid) {
  std::vector<std::string> out;
  std::error_code ec;
  const std::string prefix = "fdpe-" + std::to_string(pid) + "-";
  for (const auto& e : fs::directory_iterator("/run/netns", ec))
    if (e.path().filename().string().rfind(prefix, 0) == 0) out.push_back(e.path().filename().string());
  return out;
}

/// PIDs of the processes whose network namespace is `ns` and whose command name is `comm`.
std::vector<pid_t> pids_in(const std::string& ns, const std::string& comm) {
  std::vector<pid_t> out;
  struct stat want{};
  if (::stat(("/run/netns/" + ns).c_str(), &want) != 0) return out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator("/proc", ec)) {
    const std::string name = e.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    struct stat got{};
    if (::stat((e.path() / "ns" / "net").c_str(), &got) != 0 || got.st_ino != want.st_ino || got.st_dev != want.st_dev)
      continue;
    std::string c = test::Process::slurp((e.path() / "comm").string());
    while (!c.empty() && c.back() == '\n') c.pop_back();
    if (c == comm) out.push_back(static_cast<pid_t>(std::stol(name)));
  }
  return out;
}

/// Runs fdpe-swarm up with `extra` options; returns its exit code. The lab's namespaces must be
/// gone afterwards, whatever the outcome.
int up(const Swarm& s, const std::vector<std::string>& extra, std::string* out = nullptr) {
  std::vector<std::string> argv = {FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress"};
  argv.insert(argv.end(), extra.begin(), extra.end());
  test::Process p(argv, s.log("swarm.out").string(), s.log("swarm.err").string());
  const pid_t pid = p.pid();
  const int code = p.wait(900);
  if (out) *out = p.out() + p.err();
  EXPECT_TRUE(lab_namespaces(pid).empty()) << "namespaces left behind";
  return code;
}

void done(const Swarm& s) {
  if (::testing::Test::HasFailure()) {
    std::fprintf(stderr, "test folder kept for inspection: %s\n", s.dir.c_str());
    return;
  }
  fs::remove_all(s.dir);
}

nlohmann::json summary_of(const Swarm& s) {
  std::ifstream f(s.results() / "summary.json");
  return nlohmann::json::parse(f);
}

}  // namespace

TEST(Hosts, TenAgentsOnTenHostsMatchTheSimulator) {
  REQUIRE_NAMESPACES();
  const Swarm s = make_swarm("ten", 10, 20, 11, false);
  std::string out;
  ASSERT_EQ(up(s, {"--hosts", "10"}, &out), 0) << out;
  test::expect_bit_identical_to_simulator(s);
  EXPECT_EQ(summary_of(s)["extra"]["hosts"].get<int>(), 10);
  EXPECT_NE(out.find("\"event\":\"hosts_created\""), std::string::npos) << out;
  done(s);
}

TEST(Hosts, TenAgentsOnThreeHostsMatchTheSimulator) {
  REQUIRE_NAMESPACES();
  const Swarm s = make_swarm("three", 10, 20, 12, false);
  std::string out;
  ASSERT_EQ(up(s, {"--hosts", "3"}, &out), 0) << out;
  test::expect_bit_identical_to_simulator(s);
  EXPECT_NE(out.find("\"agents_per_host\":4"), std::string::npos) << out;
  done(s);
}

TEST(Hosts, AConfigOnLoopbackIsRefusedWithTheFieldToSet) {
  REQUIRE_NAMESPACES();
  const Swarm s = test::make_small_swarm("fdpe-hosts", "loopback", 4, 2, 13, {true, ""});
  std::string out;
  EXPECT_EQ(up(s, {"--hosts", "2"}, &out), 2) << out;
  EXPECT_NE(out.find("--hosts 2 needs DDS on every interface, and dds.participant_profile fdpe_participant is "
                     "loopback-only: use fdpe_participant_lan"),
            std::string::npos)
      << out;
  done(s);
}

// DDS traffic between hosts needs a security decision (docs/security.md): with dds.security
// unset the launcher refuses, in one line and before it makes any host; `off` is asked for and
// every process warns once.
TEST(Hosts, WithoutASecurityDecisionTheLauncherRefusesInOneLine) {
  REQUIRE_NAMESPACES();
  const Swarm s = test::make_small_swarm("fdpe-hosts", "undecided", 4, 2, 20, {true, "  participant_profile: fdpe_participant_lan\n"});
  test::Process p({FDPE_SWARM_BIN, "up", s.yaml.string(), "--hosts", "2", "--no-progress"}, s.log("swarm.out").string(),
                  s.log("swarm.err").string());
  const pid_t pid = p.pid();
  EXPECT_EQ(p.wait(120), 2) << p.err();
  EXPECT_EQ(count_of(p.err(), "\n"), 1) << p.err();
  EXPECT_NE(p.err().find("DDS traffic can leave this host (fdpe-swarm up --hosts 2) and dds.security is not set: make "
                         "certificates with `fdpe-swarm certs CONFIG DIR`"),
            std::string::npos)
      << p.err();
  EXPECT_EQ(p.out().find("hosts_created"), std::string::npos) << p.out();
  EXPECT_TRUE(lab_namespaces(pid).empty());
  // The agent itself refuses as well (a LAN profile, no launcher).
  test::Process a({FDPE_AGENT_BIN, "--config", s.yaml.string(), "--id", "0"}, s.log("agent.out").string(),
                  s.log("agent.err").string());
  EXPECT_EQ(a.wait(120), 2) << a.err();
  EXPECT_NE(a.err().find("participant profile fdpe_participant_lan is not limited to 127.0.0.1) and dds.security is not set"),
            std::string::npos)
      << a.err();
  done(s);
}

namespace {
/// make_swarm with dds.security on, its certificates written by `fdpe-swarm certs`.
Swarm make_secure_swarm(const std::string& name, int K, int epochs, int salt, const std::string& dds = "") {
  const fs::path certs = fs::temp_directory_path() / ("fdpe-hosts-" + name + "-" + std::to_string(getpid())) / "certs";
  Swarm s = make_swarm(name, K, epochs, salt, true, "  security: " + certs.string() + "\n" + dds);
  test::Process c({FDPE_SWARM_BIN, "certs", s.yaml.string(), certs.string()}, s.log("certs.out").string(),
                  s.log("certs.err").string());
  EXPECT_EQ(c.wait(120), 0) << c.err();
  return s;
}
}  // namespace

// Secure discovery across hosts (docs/security.md): the launcher gives every participant the
// hosts' addresses, and discovery is unicast to them. Multicast between the hosts is dropped, so
// the swarm can only have started that way.
TEST(SecureHosts, TenAgentsOnTenHostsDiscoverOverUnicastWithoutMulticastAndMatchTheSimulator) {
  REQUIRE_NAMESPACES();
  const Swarm s = make_secure_swarm("secure10", 10, 20, 21);
  std::string out;
  ASSERT_EQ(up(s, {"--hosts", "10", "--drop-multicast"}, &out), 0) << out;
  test::expect_bit_identical_to_simulator(s);
  for (int k = 0; k < 10; ++k) {
    const std::string log = test::Process::slurp((s.results() / "logs" / ("agent-" + std::to_string(k) + ".log")).string());
    EXPECT_NE(log.find("\"discovery\":\"unicast to 10.77.0.254,10.77.0.1,"), std::string::npos) << k;
    EXPECT_NE(log.find("\"subject\":\"CN=agent-" + std::to_string(k) + ",O=FDPE\""), std::string::npos) << k;
  }
  done(s);
}

// Lockstep under security: best-effort vectors, 20% loss on every host and an agent SIGKILLed
// and restarted; the simulator's bits.
TEST(SecureHosts, LockstepAtTwentyPercentLossThroughAKillMatchesTheSimulator) {
  REQUIRE_NAMESPACES();
  const Swarm s = make_secure_swarm("securels", 10, 22, 22, "  combine_protocol: lockstep\n  heartbeat_ms: 5\n  announce_period_s: 1\n");
  std::string out;
  ASSERT_EQ(up(s, {"--hosts", "10", "--loss", "20", "--restart", "on-failure", "--chaos-kills", "1", "--chaos-seed", "5"}, &out), 0)
      << out;
  test::expect_bit_identical_to_simulator(s);
  EXPECT_EQ(count_of(out, "\"event\":\"chaos_kill\""), 1) << out;
  EXPECT_EQ(count_of(out, "\"event\":\"recovered\""), 1) << out;
  done(s);
}

// SIGTERM to the launcher mid-run: it stops the agents (exit 5) and removes its hosts. A launcher
// that is SIGKILLed cannot: the next launcher removes the hosts of dead launchers first.
TEST(Hosts, ASignalledLauncherRemovesItsHostsAndTheNextRemovesAKilledOnes) {
  REQUIRE_NAMESPACES();
  const Swarm s = make_swarm("signal", 4, 600, 18, true);
  const fs::path log0 = s.results() / "logs" / "agent-0.log";
  auto running = [&] { return test::Process::slurp(log0.string()).find("\"event\":\"epoch\"") != std::string::npos; };
  {
    test::Process p({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress", "--hosts", "2"}, s.log("term.out").string(),
                    s.log("term.err").string());
    ASSERT_TRUE(test::wait_until(running, 300)) << p.err();
    EXPECT_EQ(lab_namespaces(p.pid()).size(), 4u) << "bridge, station, 2 hosts";
    p.signal(SIGTERM);
    EXPECT_EQ(p.wait(120), 5) << p.err();
    EXPECT_TRUE(lab_namespaces(p.pid()).empty());
  }
  pid_t killed = -1;
  {
    fs::remove(log0);
    test::Process p({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress", "--hosts", "2"}, s.log("kill.out").string(),
                    s.log("kill.err").string());
    killed = p.pid();
    ASSERT_TRUE(test::wait_until(running, 300)) << p.err();
    // Its agents outlive it (they would end at their own timeouts): end them here.
    std::vector<pid_t> orphans;
    for (const auto& ns : lab_namespaces(killed))
      for (const char* comm : {"fdpe-agent", "fdpe-datagen"})
        for (pid_t q : pids_in(ns, comm)) orphans.push_back(q);
    p.signal(SIGKILL);
    EXPECT_EQ(p.wait(60), 128 + SIGKILL);
    for (pid_t q : orphans) ::kill(q, SIGKILL);
    // Its namespaces stay (another test's launcher, starting now, may already remove them).
  }
  std::string out;
  EXPECT_EQ(up(s, {"--hosts", "1", "--resume"}, &out), 0) << out;  // the checkpoints make it short
  // Removed by this launcher (stale_namespace_removed), or by another test's launcher first.
  EXPECT_TRUE(lab_namespaces(killed).empty()) << out;
  done(s);
}

// Multicast dropped in and out of every namespace: simple discovery finds nobody. The agents say
// what they wait for, then time out (exit 3); the launcher fails (6) and removes the hosts.
TEST(Discovery, WithoutMulticastSimpleDiscoveryFindsNobodyAndTimesOut) {
  REQUIRE_NAMESPACES();
  const Swarm s = make_swarm("nomcast", 4, 5, 14, true, "  start_timeout_s: 6\n  log_interval_s: 1\n");
  std::string out;
  EXPECT_EQ(up(s, {"--hosts", "4", "--drop-multicast"}, &out), 6) << out;
  EXPECT_TRUE(std::regex_search(out, std::regex("fdpe-agent [0-3] exited 3"))) << out;
  // Every agent says what it waits for; the first to time out logs it and exits 3, and the
  // launcher then stops the others (which one is first varies: agent 0 was SIGTERMed once).
  std::string logs;
  for (int k = 0; k < 4; ++k) {
    const std::string log = test::Process::slurp((s.results() / "logs" / ("agent-" + std::to_string(k) + ".log")).string());
    EXPECT_NE(log.find("\"event\":\"waiting\""), std::string::npos) << "agent " << k << "\n" << log;
    logs += log;
  }
  EXPECT_TRUE(std::regex_search(logs, std::regex("\"event\":\"(matching_)?timeout\""))) << logs.substr(0, 4000);
  done(s);
}

/// Whether agent k has a durable checkpoint (a complete checkpoint-*.bin; temporaries end in
/// .tmp.<...>). Killing it before that restarts it from scratch, without "resumed_from".
bool has_checkpoint(const Swarm& s, int k) {
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(s.results() / "state" / ("agent-" + std::to_string(k)) / "checkpoints", ec))
    if (e.path().extension() == ".bin") return true;
  return false;
}

// The same network with a Discovery Server on the station: bit-identical. Mid-run the server is
// SIGKILLed (the launcher restarts it), then an agent: the restarted agent can only find its
// neighbours again through the restarted server.
TEST(Discovery, DiscoveryServerWithoutMulticastSurvivesAServerRestartAndAnAgentRejoinsThroughIt) {
  REQUIRE_NAMESPACES();
  const Swarm s = make_swarm("server", 10, 60, 15, false, "  discovery_servers: [\"10.77.0.254:11811\"]\n");
  std::vector<std::string> argv = {FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress", "--hosts", "10",
                                   "--drop-multicast", "--restart", "on-failure"};
  test::Process p(argv, s.log("swarm.out").string(), s.log("swarm.err").string());
  const std::string station = "fdpe-" + std::to_string(p.pid()) + "-st";
  const std::string host3 = "fdpe-" + std::to_string(p.pid()) + "-h3";
  const fs::path log3 = s.results() / "logs" / "agent-3.log";
  // Running, and agent 3 has a checkpoint to resume from (the epoch line comes before the write).
  ASSERT_TRUE(test::wait_until([&] { return has_checkpoint(s, 3); }, 300)) << p.err();
  const auto server = pids_in(station, "fast-discovery-");
  ASSERT_EQ(server.size(), 1u) << "the Discovery Server on the station";
  ASSERT_EQ(::kill(server[0], SIGKILL), 0);
  ASSERT_TRUE(test::wait_until([&] { return std::regex_search(p.err(), std::regex("process_restarted[^\n]*discovery-server 0")); }, 60))
      << p.err();
  const auto agent = pids_in(host3, "fdpe-agent");
  ASSERT_EQ(agent.size(), 1u) << "agent 3 on host 3";
  ASSERT_EQ(::kill(agent[0], SIGKILL), 0);
  ASSERT_EQ(p.wait(900), 0) << p.out() << p.err();
  EXPECT_TRUE(lab_namespaces(p.pid()).empty());
  test::expect_bit_identical_to_simulator(s);
  const std::string l3 = test::Process::slurp(log3.string());
  EXPECT_NE(l3.find("\"resumed_from\""), std::string::npos) << "agent 3 restarted from its checkpoint";
  EXPECT_NE(l3.find("servers 10.77.0.254:11811"), std::string::npos) << "a Discovery Server client";
  const auto sum = summary_of(s);
  EXPECT_EQ(sum["extra"]["restarts"]["fdpe-agent 3"].get<int>(), 1);
  EXPECT_EQ(sum["extra"]["discovery_server_restarts"]["discovery-server 0"].get<int>(), 1);
  done(s);
}

/// The PID of the Discovery Server with id `id` among `pids` (its command line has "-i <id>").
pid_t server_with_id(const std::vector<pid_t>& pids, int id) {
  for (pid_t q : pids) {
    std::string cmd = test::Process::slurp("/proc/" + std::to_string(q) + "/cmdline");
    for (char& c : cmd)
      if (c == '\0') c = ' ';
    if (cmd.find(" -i " + std::to_string(id) + " ") != std::string::npos) return q;
  }
  return -1;
}

// Redundant servers: two on the station. Server 0 is frozen (SIGSTOP: alive to the launcher,
// useless to its clients), then agent 3 is killed: its restart can only discover its neighbours
// through server 1. Server 0 is thawed only once agent 3 has matched them again.
TEST(Discovery, WithRedundantServersARestartedAgentRejoinsThroughTheOneStillWorking) {
  REQUIRE_NAMESPACES();
  const Swarm s = make_swarm("redundant", 10, 60, 19, true,
                             "  discovery_servers: [\"10.77.0.254:11811\", \"10.77.0.254:11812\"]\n");
  test::Process p({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-progress", "--hosts", "10", "--drop-multicast",
                   "--restart", "on-failure"},
                  s.log("swarm.out").string(), s.log("swarm.err").string());
  const std::string station = "fdpe-" + std::to_string(p.pid()) + "-st";
  const std::string host3 = "fdpe-" + std::to_string(p.pid()) + "-h3";
  const fs::path log3 = s.results() / "logs" / "agent-3.log";
  // Running, and agent 3 has a checkpoint to resume from (the epoch line comes before the write).
  ASSERT_TRUE(test::wait_until([&] { return has_checkpoint(s, 3); }, 300)) << p.err();
  const pid_t server0 = server_with_id(pids_in(station, "fast-discovery-"), 0);
  ASSERT_GT(server0, 0) << "Discovery Server 0 on the station";
  ASSERT_EQ(::kill(server0, SIGSTOP), 0);
  const auto agent = pids_in(host3, "fdpe-agent");
  ASSERT_EQ(agent.size(), 1u);
  ASSERT_EQ(::kill(agent[0], SIGKILL), 0);
  const bool rejoined = test::wait_until([&] {
    const std::string l = test::Process::slurp(log3.string());
    const auto resumed = l.find("\"resumed_from\"");
    return resumed != std::string::npos && l.find("\"event\":\"neighbours_matched\"", resumed) != std::string::npos;
  }, 300);
  ::kill(server0, SIGCONT);
  ASSERT_TRUE(rejoined) << test::Process::slurp(log3.string());
  ASSERT_EQ(p.wait(900), 0) << p.out() << p.err();
  test::expect_bit_identical_to_simulator(s);
  EXPECT_NE(test::Process::slurp(log3.string()).find("servers 10.77.0.254:11811;10.77.0.254:11812"), std::string::npos);
  done(s);
}

// 20% of the UDP datagrams dropped on every host's input: all three algorithms end with the
// simulator's bits (about 1000 rounds in all).
TEST(Loss, TwentyPercentOnEveryHostAllAlgorithmsMatchTheSimulator) {
  REQUIRE_NAMESPACES();
  const Swarm s = make_swarm("loss20", 10, 11, 16, false);
  std::string out;
  ASSERT_EQ(up(s, {"--hosts", "10", "--loss", "20"}, &out), 0) << out;
  test::expect_bit_identical_to_simulator(s);
  EXPECT_EQ(summary_of(s)["extra"]["loss_percent"].get<double>(), 20.0);
  done(s);
}

// dds.combine_protocol: lockstep at 20% and 40% loss on every host: best-effort vectors re-sent
// by the protocol's adaptive timer, all three algorithms, the simulator's bits.
namespace {
void expect_lockstep_exact_under_loss(int loss, int salt) {
  const Swarm s = make_swarm("lsloss" + std::to_string(loss), 10, 11, salt, false, "  combine_protocol: lockstep\n");
  std::string out;
  ASSERT_EQ(up(s, {"--hosts", "10", "--loss", std::to_string(loss)}, &out), 0) << out;
  test::expect_bit_identical_to_simulator(s);
  EXPECT_EQ(summary_of(s)["extra"]["loss_percent"].get<double>(), static_cast<double>(loss));
  std::uint64_t retransmitted = 0;
  for (int k = 0; k < 10; ++k) {
    std::ifstream f(s.agent_results(k));
    retransmitted += nlohmann::json::parse(f)["counters"]["retransmitted"].get<std::uint64_t>();
  }
  EXPECT_GT(retransmitted, 0u);  // the repair was the protocol's: nothing else re-sends a lost vector
  done(s);
}
}  // namespace

TEST(Loss, LockstepTwentyPercentOnEveryHostAllAlgorithmsMatchTheSimulator) {
  REQUIRE_NAMESPACES();
  expect_lockstep_exact_under_loss(20, 18);
}

TEST(Loss, LockstepFortyPercentOnEveryHostAllAlgorithmsMatchTheSimulator) {
  REQUIRE_NAMESPACES();
  expect_lockstep_exact_under_loss(40, 19);
}

// 20% loss and one agent SIGKILLed at a random moment and restarted: it rejoins over the lossy
// links and the bits are still the simulator's. With the lossy-link settings of docs/networks.md
// (the test above runs the defaults).
TEST(Loss, TwentyPercentWithAnAgentKilledAndRestarted) {
  REQUIRE_NAMESPACES();
  const Swarm s = make_swarm("loss20kill", 10, 33, 17, true, "  heartbeat_ms: 5\n  announce_period_s: 1\n");
  std::string out;
  ASSERT_EQ(up(s, {"--hosts", "10", "--loss", "20", "--restart", "on-failure", "--chaos-kills", "1", "--chaos-seed", "9"},
               &out),
            0)
      << out;
  test::expect_bit_identical_to_simulator(s);
  EXPECT_EQ(count_of(out, "\"event\":\"chaos_kill\""), 1) << out;
  EXPECT_EQ(count_of(out, "\"event\":\"recovered\""), 1) << out;
  done(s);
}
