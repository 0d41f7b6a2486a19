// Multi-process tests of DdsNeighbourExchange: the test spawns dds_exchange_peer processes on a
// DDS domain derived from its PID, waits for them (killing them after a generous deadline),
// and checks exit codes, matched counts and that every peer received exactly its neighbours'
// vectors for every round. No sleeps: processes are awaited with waitpid on helper threads.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <fcntl.h>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <signal.h>
#include <spawn.h>
#include <sstream>
#include <string>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>
#include <vector>

extern char** environ;
#include "../support/process.hpp"  // fdpe::test::unique_domain: a host-wide locked DDS domain

namespace {

namespace fs = std::filesystem;

/// A domain no other DDS test process on this host uses (unique_domain); one per test case.
int test_domain() { return fdpe::test::unique_domain(); }

struct Proc {
  pid_t pid = -1;
  std::string name;
  fs::path out, log;
  int status = -1;  // waitpid status
  bool done = false;
};

class ProcessGroup {
 public:
  explicit ProcessGroup(std::string tag) {
    dir_ = fs::temp_directory_path() / ("fdpe-dds-test-" + std::to_string(getpid()) + "-" + tag);
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  ~ProcessGroup() {
    kill_all();
    for (auto& t : waiters_)
      if (t.joinable()) t.join();
    if (!::testing::Test::HasFailure()) fs::remove_all(dir_);
  }

  /// Starts the peer binary with `args` (plus --out); stdout and stderr go to <name>.log.
  Proc& spawn(const std::string& name, std::vector<std::string> args) {
    auto p = std::make_unique<Proc>();
    p->name = name;
    p->out = dir_ / (name + ".json");
    p->log = dir_ / (name + ".log");
    args.insert(args.begin(), FDPE_DDS_PEER);
    args.push_back("--out");
    args.push_back(p->out.string());
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 1, p->log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_adddup2(&fa, 1, 2);
    const int rc = posix_spawn(&p->pid, FDPE_DDS_PEER, &fa, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&fa);
    if (rc != 0) throw std::runtime_error("posix_spawn failed for " + name);
    Proc* raw = p.get();
    procs_.push_back(std::move(p));
    waiters_.emplace_back([this, raw] {
      int st = 0;
      while (waitpid(raw->pid, &st, 0) < 0 && errno == EINTR) {
      }
      std::lock_guard<std::mutex> lk(mu_);
      raw->status = st;
      raw->done = true;
      cv_.notify_all();
    });
    return *raw;
  }

  /// Waits for every process; after `timeout` kills the rest and returns false.
  bool wait_all(std::chrono::seconds timeout) {
    std::unique_lock<std::mutex> lk(mu_);
    const bool ok = cv_.wait_for(lk, timeout, [&] {
      for (auto& p : procs_)
        if (!p->done) return false;
      return true;
    });
    lk.unlock();
    if (!ok) kill_all();
    for (auto& t : waiters_)
      if (t.joinable()) t.join();
    waiters_.clear();
    return ok;
  }

  const fs::path& dir() const { return dir_; }

 private:
  void kill_all() {
    std::lock_guard<std::mutex> lk(mu_);
    for (auto& p : procs_)
      if (!p->done && p->pid > 0) ::kill(p->pid, SIGKILL);
  }
  fs::path dir_;
  std::vector<std::unique_ptr<Proc>> procs_;
  std::vector<std::thread> waiters_;
  std::mutex mu_;
  std::condition_variable cv_;
};

int exit_code(const Proc& p) { return WIFEXITED(p.status) ? WEXITSTATUS(p.status) : 128 + WTERMSIG(p.status); }

nlohmann::json read_json(const fs::path& f) {
  std::ifstream in(f);
  if (!in) return nullptr;
  nlohmann::json j;
  in >> j;
  return j;
}

std::string read_text(const fs::path& f) {
  std::ifstream in(f);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// JSON log lines of a peer with the given event.
std::vector<nlohmann::json> log_events(const fs::path& log, const std::string& event) {
  std::vector<nlohmann::json> out;
  std::ifstream in(log);
  std::string line;
  while (std::getline(in, line)) {
    auto j = nlohmann::json::parse(line, nullptr, false);
    if (!j.is_discarded() && j.is_object() && j.value("event", "") == event) out.push_back(j);
  }
  return out;
}

std::string ids(const std::vector<int>& v) {
  std::string s;
  for (int x : v) s += (s.empty() ? "" : ",") + std::to_string(x);
  return s;
}

struct Graph {
  std::string name;
  std::vector<std::vector<int>> neighbours;  // per agent, ascending
};

void run_swarm(const Graph& g) {
  const int domain = test_domain();
  const std::string run_id = "exchange-test-" + std::to_string(getpid());
  const int runs = 2, epochs = 2, iterations = 60;
  ProcessGroup group(g.name);
  std::vector<Proc*> peers;
  for (std::size_t k = 0; k < g.neighbours.size(); ++k)
    peers.push_back(&group.spawn("peer" + std::to_string(k),
                                 {"--domain", std::to_string(domain), "--agent", std::to_string(k), "--neighbours",
                                  ids(g.neighbours[k]), "--runs", std::to_string(runs), "--epochs",
                                  std::to_string(epochs), "--iterations", std::to_string(iterations), "--run-id",
                                  run_id, "--profiles", FDPE_DDS_PROFILES, "--start-timeout", "60",
                                  "--iteration-timeout", "30", "--log-interval", "1"}));
  ASSERT_TRUE(group.wait_all(std::chrono::seconds(180))) << "peers did not finish; logs in " << group.dir();

  std::vector<nlohmann::json> res;
  for (auto* p : peers) {
    EXPECT_EQ(exit_code(*p), 0) << p->name << " log:\n" << read_text(p->log);
    res.push_back(read_json(p->out));
    ASSERT_TRUE(res.back().is_object()) << p->name << " wrote no result";
  }
  const std::uint64_t rounds = static_cast<std::uint64_t>(runs) * epochs * iterations;
  for (std::size_t k = 0; k < res.size(); ++k) {
    const auto& r = res[k];
    const int deg = static_cast<int>(g.neighbours[k].size());
    SCOPED_TRACE("agent " + std::to_string(k));
    EXPECT_EQ(r["status"], "ok");
    EXPECT_EQ(r["degree"], deg);
    EXPECT_EQ(r["writer_matched"], deg);
    EXPECT_EQ(r["reader_matched"], deg);
    EXPECT_EQ(r["rounds"], rounds);
    EXPECT_EQ(r["mismatches"], 0u);
    EXPECT_EQ(r["acknowledged"], true);
    EXPECT_EQ(r["counters"]["published"], rounds);
    EXPECT_EQ(r["counters"]["accepted"], rounds * static_cast<std::uint64_t>(deg));
    EXPECT_EQ(r["counters"]["rejected"], 0u);
    EXPECT_EQ(r["counters"]["duplicates"], 0u);
    EXPECT_EQ(r["counters"]["stale"], 0u);
    // What k received from n is, byte for byte, what n sent.
    ASSERT_EQ(r["received"].size(), g.neighbours[k].size());
    for (int n : g.neighbours[k])
      EXPECT_EQ(r["received"][std::to_string(n)], res[static_cast<std::size_t>(n)]["sent"]) << "from " << n;
  }
}

TEST(DdsExchange, ThreePeersOnAPathReceiveExactlyTheirNeighboursVectors) {
  // 0 - 1 - 2: agent 0 must never see agent 2's vectors (partitions follow the edges).
  run_swarm({"path", {{1}, {0, 2}, {1}}});
}

TEST(DdsExchange, ThreePeersOnATriangle) { run_swarm({"triangle", {{1, 2}, {0, 2}, {0, 1}}}); }

TEST(DdsExchange, AbsentNeighbourTimesOutAtMatchingAndSaysWhatItWaitsFor) {
  ProcessGroup group("absent");
  Proc& p = group.spawn("lonely", {"--domain", std::to_string(test_domain()), "--agent", "0", "--neighbours", "1",
                                   "--start-timeout", "3", "--log-interval", "0.5"});
  ASSERT_TRUE(group.wait_all(std::chrono::seconds(60)));
  EXPECT_EQ(exit_code(p), 3) << read_text(p.log);
  EXPECT_EQ(read_json(p.out)["status"], "matching_timeout");
  const auto waiting = log_events(p.log, "waiting");
  ASSERT_FALSE(waiting.empty()) << read_text(p.log);
  EXPECT_EQ(waiting.front()["for"], "neighbour_matching");
  EXPECT_EQ(waiting.front()["degree"], 1);
  EXPECT_EQ(waiting.front()["reader_matched"], 0);
  ASSERT_EQ(log_events(p.log, "matching_timeout").size(), 1u) << read_text(p.log);
}

TEST(DdsExchange, MissingVectorTimesOutNamingTheMissingNeighbour) {
  ProcessGroup group("missing");
  Proc& p = group.spawn("lonely", {"--domain", std::to_string(test_domain()), "--agent", "2", "--neighbours", "0,5",
                                   "--skip-match", "--iteration-timeout", "2", "--start-timeout", "1",
                                   "--log-interval", "0.5"});
  ASSERT_TRUE(group.wait_all(std::chrono::seconds(60)));
  EXPECT_EQ(exit_code(p), 3) << read_text(p.log);
  EXPECT_EQ(read_json(p.out)["status"], "timeout");
  const auto waiting = log_events(p.log, "waiting");
  ASSERT_FALSE(waiting.empty()) << read_text(p.log);
  EXPECT_EQ(waiting.front()["for"], "neighbour_vectors");
  EXPECT_EQ(waiting.front()["missing"], nlohmann::json::array({0, 5}));
  EXPECT_EQ(waiting.front()["tag"]["iteration"], 0);
  const auto timeouts = log_events(p.log, "exchange_timeout");
  ASSERT_EQ(timeouts.size(), 1u) << read_text(p.log);
  EXPECT_EQ(timeouts.front()["missing"], nlohmann::json::array({0, 5}));
}

TEST(DdsExchange, KilledNeighbourIsReportedAsPeerLostByBothSurvivors) {
  // A triangle: each survivor has another live neighbour, which under Fast DDS 2.9's AUTOMATIC
  // liveliness would keep the dead one "alive" until the 60 s participant lease. The iteration
  // timeout (45 s) is below that lease, so only per-writer liveliness can pass this test.
  const int domain = test_domain();
  ProcessGroup group("lost");
  const std::vector<std::string> common = {"--domain", std::to_string(domain), "--epochs", "1", "--iterations",
                                           "100000", "--liveliness-lease", "1.5", "--iteration-timeout", "45",
                                           "--log-interval", "0.5", "--profiles", FDPE_DDS_PROFILES};
  auto with = [&](std::vector<std::string> extra) {
    extra.insert(extra.end(), common.begin(), common.end());
    return extra;
  };
  Proc& s0 = group.spawn("survivor0", with({"--agent", "0", "--neighbours", "1,2"}));
  Proc& victim = group.spawn("victim", with({"--agent", "1", "--neighbours", "0,2", "--die-after", "50"}));
  Proc& s2 = group.spawn("survivor2", with({"--agent", "2", "--neighbours", "0,1"}));
  ASSERT_TRUE(group.wait_all(std::chrono::seconds(120))) << read_text(s0.log);
  EXPECT_EQ(exit_code(victim), 128 + SIGKILL);
  for (Proc* s : {&s0, &s2}) {
    SCOPED_TRACE(s->name);
    EXPECT_EQ(exit_code(*s), 3) << read_text(s->log);
    EXPECT_EQ(read_json(s->out)["status"], "peer_lost");
    const auto failed = log_events(s->log, "exchange_failed");
    ASSERT_EQ(failed.size(), 1u) << read_text(s->log);
    EXPECT_EQ(failed.front()["peer_lost"], 1);
    EXPECT_EQ(failed.front()["reason"], "liveliness_lost");
    // The other survivor may exit first and be logged as lost ("unmatched") too.
    bool victim_logged = false;
    for (const auto& l : log_events(s->log, "peer_lost"))
      victim_logged |= l["neighbour"] == 1 && l["reason"] == "liveliness_lost";
    EXPECT_TRUE(victim_logged) << read_text(s->log);
  }
}

}  // namespace
