// fdpe-monitor as a process (label integration): on the logs of a real swarm with a kill -9
// and a restart, on a live swarm (its growing logs and its DDS status topic), following files
// that appear and grow, its exit codes, and `plot`. Every swarm runs on a DDS domain of its own
// (flock-locked, tests/support/process.hpp); every process is killed when its test ends, also
// on failure (test::Process); waits are on conditions, with timeouts only as failures.
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "../support/process.hpp"
#include "../support/small_swarm.hpp"
#include "fdpe/runtime/subprocess.hpp"

using namespace fdpe;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

const std::string kMonitor = FDPE_MONITOR_BIN;

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("fdpe-mon-" + name + "-" + std::to_string(getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

struct Result {
  int code = -1;
  std::string out, err;
};

/// Runs a command to its end (at most timeout_s: then it is killed and code is -1).
Result run(const std::vector<std::string>& argv, const fs::path& dir, const std::string& name, double timeout_s = 120,
        const std::vector<std::string>& env = {}) {
  test::Process p(argv, (dir / (name + ".out")).string(), (dir / (name + ".err")).string(), env);
  Result r;
  r.code = p.wait(timeout_s);
  r.out = p.out();
  r.err = p.err();
  return r;
}

/// `fdpe-monitor --once --json ...`, parsed (null when it failed or printed no JSON).
json once_json(std::vector<std::string> args, const fs::path& dir, const std::string& name) {
  args.insert(args.begin(), {kMonitor, "--once", "--json"});
  const Result r = run(args, dir, name);
  if (r.code != 0) return nullptr;
  json j = json::parse(r.out, nullptr, false);
  return j.is_discarded() ? json(nullptr) : j;
}

std::vector<json> json_lines(const fs::path& file) {
  std::vector<json> v;
  std::ifstream in(file);
  std::string line;
  while (std::getline(in, line)) {
    json j = json::parse(line, nullptr, false);
    if (!j.is_discarded() && j.is_object()) v.push_back(std::move(j));
  }
  return v;
}

bool is_png(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  char sig[8] = {};
  in.read(sig, 8);
  return in.gcount() == 8 && std::string(sig, 8) == std::string("\x89PNG\r\n\x1a\n", 8) && fs::file_size(p) > 8;
}

std::string line(double ago_s, int agent, const std::string& event, json f = json::object()) {
  const double t = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count() - ago_s;
  const std::time_t s = static_cast<std::time_t>(t);
  std::tm tm{};
  gmtime_r(&s, &tm);
  char ts[64];
  std::snprintf(ts, sizeof ts, "%04d-%02d-%02dT%02d:%02d:%02d.%06dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>((t - std::floor(t)) * 1e6));
  f["ts"] = ts;
  f["level"] = "info";
  f["service"] = "fdpe-agent";
  f["agent"] = agent;
  f["event"] = event;
  return f.dump() + "\n";
}

std::string epoch(double ago_s, int agent, int e, double err) {
  return line(ago_s, agent, "epoch",
              {{"run", "fast_diffusion"}, {"run_index", 0}, {"epoch", e}, {"epochs", 10}, {"sq_emp_error", err},
               {"iterations_per_s", 900.0}, {"theta", {1, 2, 3}}});
}

void append(const fs::path& p, const std::string& text) {
  std::ofstream o(p, std::ios::app);
  o << text;
}

const json* agent_of(const json& doc, int k) {
  for (const auto& a : doc["agents"])
    if (a["agent"] == k) return &a;
  return nullptr;
}

}  // namespace

// (a) The logs of a real swarm in which one agent was SIGKILLed and restarted.
TEST(MonitorSwarm, AKilledAndRestartedAgentEndsFinishedWithOneRestart) {
  const int K = 5, E = 40;
  const test::SmallSwarm s = test::make_small_swarm("fdpe-mon", "chaos", K, E, 41);
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-compare", "--no-progress", "--restart",
                       "on-failure", "--chaos-kills", "1", "--chaos-seed", "7", "--log-level", "info"},
                      s.log("swarm.out").string(), s.log("swarm.err").string());
  ASSERT_EQ(swarm.wait(600), 0) << swarm.out() << swarm.err();

  // The launcher's log names the victim.
  int victim = -1, kills = 0;
  for (const auto& j : json_lines(s.log("swarm.err")))
    if (j.value("event", "") == "chaos_kill") {
      ++kills;
      const std::string p = j.value("process", "");
      ASSERT_EQ(p.rfind("fdpe-agent ", 0), 0u) << p;
      victim = std::stoi(p.substr(11));
    }
  ASSERT_EQ(kills, 1) << swarm.err();
  ASSERT_GE(victim, 0);
  const fs::path logs = s.results() / "logs";
  // Its own log says it was started twice.
  int starts = 0;
  for (const auto& j : json_lines(logs / ("agent-" + std::to_string(victim) + ".log")))
    if (j.value("event", "") == "agent_start") starts = std::max(starts, j.value("start", 0));
  ASSERT_EQ(starts, 2);

  const std::string last_run = s.cfg.algorithm.runs.back().name;
  auto check = [&](const json& doc, const std::string& what) {
    SCOPED_TRACE(what);
    ASSERT_TRUE(doc.is_object()) << "fdpe-monitor --once --json failed";
    EXPECT_EQ(doc["schema"], "fdpe-monitor/1");
    EXPECT_EQ(doc["skipped"], 0);
    EXPECT_EQ(doc["summary"]["agents"], K);
    EXPECT_EQ(doc["summary"]["seen"], K);
    EXPECT_EQ(doc["summary"]["finished"], K);
    EXPECT_EQ(doc["summary"]["alive"], 0);
    EXPECT_EQ(doc["summary"]["restarts"], 1);
    ASSERT_EQ(doc["agents"].size(), static_cast<std::size_t>(K));
    for (int k = 0; k < K; ++k) {
      SCOPED_TRACE("agent " + std::to_string(k));
      const json* a = agent_of(doc, k);
      ASSERT_NE(a, nullptr);
      EXPECT_EQ((*a)["state"], "finished") << (*a)["detail"];
      EXPECT_EQ((*a)["exit_code"], 0);
      EXPECT_EQ((*a)["run"], last_run);
      EXPECT_EQ((*a)["run_index"], static_cast<int>(s.cfg.algorithm.runs.size()) - 1);
      EXPECT_EQ((*a)["epoch"], E);
      EXPECT_EQ((*a)["epochs"], E);
      EXPECT_EQ((*a)["restarts"], k == victim ? 1 : 0);
      EXPECT_FALSE((*a)["stalled"].get<bool>());
      // The final error is the last epoch line's, also for the restarted agent: it kept the data
      // generator's references in its state directory (the generator has left by then).
      json last;
      for (const auto& j : json_lines(logs / ("agent-" + std::to_string(k) + ".log")))
        if (j.value("event", "") == "epoch") last = j;
      ASSERT_TRUE(last.is_object());
      EXPECT_EQ(last["epoch"], E);
      ASSERT_TRUE(last.contains("sq_emp_error") && last["sq_emp_error"].is_number()) << last.dump();
      ASSERT_TRUE((*a)["sq_emp_error"].is_number()) << (*a)["sq_emp_error"];
      EXPECT_DOUBLE_EQ((*a)["sq_emp_error"].get<double>(), last["sq_emp_error"].get<double>());
    }
  };
  check(once_json({logs.string()}, s.dir, "once-logs"), "the logs folder");
  check(once_json({s.results().string()}, s.dir, "once-results"), "the results folder");
  // With the launcher's stderr too (its lines are also in logs/swarm.log, so each is read twice):
  // the restart it reports is the same one.
  check(once_json({logs.string(), s.log("swarm.err").string()}, s.dir, "once-with-launcher"), "logs + launcher");

  // (c) plot, from these logs alone.
  const fs::path png = s.dir / "monitor.png";
  const Result p = run({kMonitor, "plot", logs.string(), "-o", png.string()}, s.dir, "plot");
  ASSERT_EQ(p.code, 0) << p.err;
  EXPECT_TRUE(is_png(png));
  EXPECT_NE(p.out.find(std::to_string(s.cfg.algorithm.runs.size()) + " runs, " + std::to_string(K) + " agents, 1 restarts"),
            std::string::npos)
      << p.out;
  fs::remove_all(s.dir);
}

// (b) A live swarm: every agent shows, in its growing logs and on the DDS status topic.
TEST(MonitorSwarm, ALiveSwarmShowsEveryAgentInItsGrowingLogsAndOverDds) {
  const int K = 4;
  const test::SmallSwarm s = test::make_small_swarm("fdpe-mon", "live", K, 2000, 42, {true, ""});
  const fs::path logs = s.results() / "logs";
  fs::create_directories(logs);  // empty: the monitor must pick up the files that appear
  test::Process follower({kMonitor, logs.string(), "--interval", "0.2", "--stall-after", "120"},
                         s.log("follow.out").string(), s.log("follow.err").string());
  test::Process swarm({FDPE_SWARM_BIN, "up", s.yaml.string(), "--no-compare", "--no-progress"},
                      s.log("swarm.out").string(), s.log("swarm.err").string());
  auto running_agents = [&](const json& doc) {
    int n = 0;
    if (!doc.is_object()) return -1;
    for (const auto& a : doc["agents"])
      if (a["lines"].get<int>() > 0 && (a["state"] == "running" || a["state"] == "waiting") && a["epoch"].is_number())
        ++n;
    return n;
  };
  json doc;
  int attempt = 0;
  ASSERT_TRUE(test::wait_until(
      [&] {
        doc = once_json({logs.string()}, s.dir, "logs-" + std::to_string(attempt++));
        return running_agents(doc) == K;
      },
      240))
      << doc.dump(1) << swarm.err();
  EXPECT_EQ(doc["summary"]["agents"], K);
  EXPECT_EQ(doc["summary"]["alive"], K);
  ASSERT_TRUE(swarm.running()) << "the swarm ended before the monitor saw it over DDS: raise the epochs";
  ASSERT_TRUE(test::wait_until(
      [&] {
        doc = once_json({"--dds", s.yaml.string(), "--wait", "10"}, s.dir, "dds-" + std::to_string(attempt++));
        return running_agents(doc) == K;
      },
      240))
      << doc.dump(1);
  EXPECT_EQ(doc["summary"]["agents"], K);
  for (const auto& a : doc["agents"]) EXPECT_EQ(a["run"], s.cfg.algorithm.runs[0].name);
  ASSERT_TRUE(test::wait_until(
      [&] {
        const std::string out = follower.out();
        for (int k = 0; k < K; ++k)
          if (out.find("  agent " + std::to_string(k) + ": running") == std::string::npos) return false;
        return true;
      },
      120))
      << follower.out();
  // The end: stop the swarm (exit 5: its agents stop with exit 5; 0 if it finished meanwhile);
  // the follower sees every agent end.
  swarm.signal(SIGTERM);
  const int code = swarm.wait(300);
  EXPECT_TRUE(code == 5 || code == 0) << code << swarm.err();
  ASSERT_TRUE(test::wait_until(
      [&] {
        const std::string out = follower.out();
        for (int k = 0; k < K; ++k) {
          const std::string a = "  agent " + std::to_string(k) + ": ";
          if (out.find(a + "stopped") == std::string::npos && out.find(a + "finished") == std::string::npos) return false;
        }
        return true;
      },
      120))
      << follower.out();
  EXPECT_TRUE(follower.running());
  follower.signal(SIGTERM);
  EXPECT_EQ(follower.wait(60), 0) << follower.err();
  EXPECT_EQ(follower.err(), "");
  fs::remove_all(s.dir);
}

TEST(MonitorCli, FollowsFilesThatAppearAndGrowAndEndsWithZeroOnSigintAndSigterm) {
  for (const int sig : {SIGINT, SIGTERM}) {
    SCOPED_TRACE(sig == SIGINT ? "SIGINT" : "SIGTERM");
    const fs::path d = temp_dir("follow" + std::to_string(sig));
    test::Process mon({kMonitor, d.string(), "--interval", "0.1"}, (d / "mon.out").string(), (d / "mon.err").string());
    append(d / "agent-0.log", line(0, 0, "agent_start", {{"agents", 2}, {"start", 1}}));
    append(d / "agent-0.log", epoch(0, 0, 1, 0.5));
    auto shows = [&](const std::string& what) {
      return test::wait_until([&] { return mon.out().find(what) != std::string::npos; }, 60);
    };
    ASSERT_TRUE(shows("  agent 0: running, fast_diffusion 1/1 epoch 1/10")) << mon.out();
    append(d / "agent-1.log", "not json at all\n" + line(0, 1, "agent_start", {{"agents", 2}, {"start", 1}}));
    ASSERT_TRUE(shows("  agent 1: waiting_data")) << mon.out();
    append(d / "agent-0.log", epoch(0, 0, 10, 0.25));
    append(d / "agent-0.log", line(0, 0, "agent_end", {{"exit_code", 0}}));
    ASSERT_TRUE(shows("  agent 0: finished, fast_diffusion 1/1 epoch 10/10, sq_emp_error 2.500e-01")) << mon.out();
    ASSERT_TRUE(mon.running());
    mon.signal(sig);
    EXPECT_EQ(mon.wait(60), 0) << mon.err();
    EXPECT_EQ(mon.err(), "");
    fs::remove_all(d);
  }
}

TEST(MonitorCli, ReadsStdinCountsSkippedLinesAndReportsBadUsageWithExitCode2) {
  const fs::path d = temp_dir("cli");
  const fs::path log = d / "mixed.txt";
  append(log, line(3, 0, "agent_start", {{"agents", 1}, {"start", 1}}));
  append(log, "06:47:07.255 INFO  fdpe-agent[0] waiting for=x\n");
  append(log, epoch(2, 0, 3, 0.125));
  append(log, "garbage {\n");
  // stdin, as `journalctl -o cat -f | fdpe-monitor` would give it (here a file: --once reads to its end).
  for (const bool once : {true, false}) {
    runtime::SpawnOptions so;
    so.argv = {kMonitor, "--json"};
    if (once) so.argv.push_back("--once");
    so.stdin_path = log.string();
    so.stdout_path = (d / "stdin.out").string();
    so.stderr_path = (d / "stdin.err").string();
    auto child = runtime::Subprocess::spawn(so);
    const auto code = child.wait_for(60);
    ASSERT_TRUE(code) << "fdpe-monitor did not end at the end of its stdin";
    EXPECT_EQ(*code, 0) << test::Process::slurp(so.stderr_path);
    // Following: one JSON document per line and update; the last one is the end of the input.
    std::string text = test::Process::slurp(so.stdout_path);
    if (!once) {
      ASSERT_FALSE(text.empty());
      text = text.substr(text.rfind('\n', text.size() - 2) + 1);
    }
    const json j = json::parse(text);
    EXPECT_EQ(j["lines"], 4);
    EXPECT_EQ(j["skipped"], 2);
    ASSERT_EQ(j["agents"].size(), 1u);
    EXPECT_EQ(j["agents"][0]["state"], "running");
    EXPECT_EQ(j["agents"][0]["epoch"], 3);
    EXPECT_DOUBLE_EQ(j["agents"][0]["sq_emp_error"].get<double>(), 0.125);
  }
  // Bad usage: exit 2 and one line naming the problem.
  Result r = run({kMonitor, "--once", (d / "missing").string()}, d, "missing");
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(r.err, "fdpe-monitor: cannot read " + (d / "missing").string() + ": No such file or directory\n");
  r = run({kMonitor, "--once", "--dds", (d / "none.yaml").string()}, d, "dds-missing");
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_NE(r.err.find("none.yaml"), std::string::npos) << r.err;
  r = run({kMonitor, "--dds", (d / "none.yaml").string(), d.string()}, d, "dds-and-paths");
  EXPECT_EQ(r.code, 2) << r.err;
  r = run({kMonitor, "--interval", "-1", d.string()}, d, "bad-interval");
  EXPECT_EQ(r.code, 2) << r.err;
  fs::remove_all(d);
}

// (c) plot: a PNG from logs; clean one-line failures without input or without gnuplot.
TEST(MonitorCli, PlotWritesAPngAndFailsCleanlyWithoutInputOrGnuplot) {
  const fs::path d = temp_dir("plot");
  fs::create_directories(d / "logs");
  fs::create_directories(d / "empty");
  for (int k = 0; k < 3; ++k) {
    // Epochs 1 s apart (threshold: 10 s); agent 2 is silent for 20 s, then restarts.
    std::string text = line(51, k, "agent_start", {{"agents", 3}, {"start", 1}});
    for (int e = 1; e <= 10; ++e) text += epoch(50 - e, k, e, (k + 1.0) / e);
    if (k == 2) {
      text += line(20, k, "agent_start", {{"agents", 3}, {"start", 2}});
      text += epoch(19, k, 10, 0.2);
    }
    append(d / "logs" / ("agent-" + std::to_string(k) + ".log"), text);
  }
  const fs::path png = d / "fig.png";
  Result r = run({kMonitor, "plot", (d / "logs").string(), "-o", png.string()}, d, "plot");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(is_png(png));
  EXPECT_NE(r.out.find("1 runs, 3 agents, 1 restarts, 1 stalls"), std::string::npos) << r.out;

  const fs::path none = d / "none.png";
  r = run({kMonitor, "plot", (d / "empty").string(), "-o", none.string()}, d, "plot-empty");
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(r.err.rfind("fdpe-monitor: nothing to plot", 0), 0u) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(fs::exists(none));
  r = run({kMonitor, "plot", (d / "logs").string(), "-o", none.string()}, d, "plot-no-gnuplot", 120, {"PATH=/nonexistent"});
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(r.err.rfind("fdpe-monitor: gnuplot not found on PATH", 0), 0u) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(fs::exists(none));
  r = run({kMonitor, "plot", (d / "missing").string(), "-o", none.string()}, d, "plot-missing");
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(r.err, "fdpe-monitor: cannot read " + (d / "missing").string() + ": No such file or directory\n");
  r = run({kMonitor, "plot", "-o", none.string()}, d, "plot-no-paths");
  EXPECT_EQ(r.code, 2);
  fs::remove_all(d);
}
