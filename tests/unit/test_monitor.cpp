// Unit tests of fdpe_monitor: the log-line model (states, restarts, stalls with an injected
// clock, skipped lines), the renderers, the follower (growth, truncation, replacement, new
// files) and the plot extraction. No processes, no DDS.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "fdpe/monitor/follower.hpp"
#include "fdpe/monitor/model.hpp"
#include "fdpe/monitor/plot.hpp"
#include "fdpe/monitor/render.hpp"
#include "fdpe/runtime/log.hpp"

using namespace fdpe::monitor;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

constexpr double T0 = 1.8e9;  // 2027-01-15: every time below is T0 + seconds

/// One agent log line as fdpe-agent writes it.
std::string agent_line(double t, int agent, const std::string& event, json fields = json::object(),
                       const std::string& level = "info") {
  fields["ts"] = format_timestamp(T0 + t);
  fields["level"] = level;
  fields["service"] = "fdpe-agent";
  fields["agent"] = agent;
  fields["event"] = event;
  return fields.dump();
}

std::string launcher_line(double t, const std::string& event, json fields) {
  fields["ts"] = format_timestamp(T0 + t);
  fields["level"] = "warn";
  fields["service"] = "fdpe-swarm";
  fields["agent"] = nullptr;
  fields["event"] = event;
  return fields.dump();
}

std::string epoch_line(double t, int agent, const std::string& run, int run_index, int epoch, int epochs, double err) {
  return agent_line(t, agent, "epoch",
                    {{"run", run}, {"run_index", run_index}, {"epoch", epoch}, {"epochs", epochs},
                     {"sq_emp_error", err}, {"sq_error", err * 2}, {"iterations_per_s", 1000.0 + epoch},
                     {"theta", {1.0, 2.0, 3.0}}});
}

std::string start_line(double t, int agent, int start, int K = 3) {
  json f = {{"agents", K}, {"runs", 2}, {"start", start}, {"incarnation", 100 + start}};
  if (start > 1) f["resumed_from"] = {{"checkpoint", 4}, {"complete", false}, {"at", {{"run", 0}, {"epoch", 4}}}};
  return agent_line(t, agent, "agent_start", f);
}

const AgentView& agent(const Snapshot& s, int k) {
  for (const auto& a : s.agents)
    if (a.agent == k) return a;
  throw std::runtime_error("agent " + std::to_string(k) + " not in the snapshot");
}

AgentState state_at(const SwarmModel& m, int k, double t) { return agent(m.snapshot(T0 + t), k).state; }

fs::path temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("fdpe-monitor-" + name + "-" + std::to_string(getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

void append(const fs::path& p, const std::string& text) {
  std::ofstream o(p, std::ios::app);
  o << text;
}

struct Collected {
  std::vector<std::string> lines;
  LogFollower::Sink sink() {
    return [this](std::string_view l, const std::string&) { lines.emplace_back(l); };
  }
  std::vector<std::string> take() { return std::exchange(lines, {}); }
};

}  // namespace

// ---- the parser -----------------------------------------------------------------------------

TEST(MonitorModel, GarbageTextAndForeignLinesAreSkippedAndCountedNeverFatal) {
  SwarmModel m;
  // A text-format line (--log-format text) of a real line, whose fields hold JSON objects.
  const json real = json::parse(agent_line(1, 0, "waiting",
                                           {{"for", "neighbour_vectors"}, {"missing", {1}},
                                            {"rejoin", {{{"neighbour", 1}, {"lost_s", 2.5}}}}}));
  const std::string text = fdpe::runtime::text_line(real, false);
  ASSERT_NE(text.find("waiting"), std::string::npos);
  ASSERT_NE(text.find('{'), std::string::npos);  // it does contain JSON, which must not be taken for a line
  const std::vector<std::string> bad = {"hello world", "{not json", "[1,2,3]", R"({"no_event":1})",
                                        R"({"event":42})", text, "\x01\xff\xfe{", "{\"ts\":\"2027-01-15T"};
  for (const auto& l : bad) EXPECT_FALSE(m.feed(l, T0)) << l;
  EXPECT_FALSE(m.feed("", T0));
  EXPECT_FALSE(m.feed("   \r\n", T0));
  EXPECT_EQ(m.lines(), bad.size());  // empty lines are not lines
  EXPECT_EQ(m.skipped(), bad.size());
  EXPECT_TRUE(m.snapshot(T0).agents.empty());

  EXPECT_TRUE(m.feed(start_line(1, 0, 1) + "\n", T0));
  EXPECT_TRUE(m.feed("fdpe-agent-1  | " + start_line(1, 1, 1), T0));  // docker-compose's prefix
  EXPECT_TRUE(m.feed(R"({"event":"scenario","service":"fdpe-sim","agent":null})", T0));  // JSON, of no agent
  EXPECT_EQ(m.lines(), bad.size() + 3);
  EXPECT_EQ(m.skipped(), bad.size());
  const Snapshot s = m.snapshot(T0 + 2);
  EXPECT_EQ(s.skipped, bad.size());
  EXPECT_EQ(s.summary.seen, 2);
  EXPECT_EQ(s.summary.agents, 3);  // K from agent_start
  EXPECT_EQ(agent(s, 2).state, AgentState::kUnknown);
}

TEST(MonitorModel, ALineCutByAKillAndContinuedByTheNextProcessStillCounts) {
  SwarmModel m;
  const std::string cut = agent_line(1, 0, "epoch").substr(0, 40);
  EXPECT_TRUE(m.feed(cut + start_line(2, 0, 2), T0));
  EXPECT_EQ(agent(m.snapshot(T0 + 2), 0).start, 2);
  EXPECT_EQ(m.skipped(), 0u);
}

TEST(MonitorModel, TimestampsRoundTripAndMalformedOnesAreRejected) {
  const double t = 1765783496.440344;
  EXPECT_EQ(format_timestamp(t), "2025-12-15T07:24:56.440344Z");
  ASSERT_TRUE(parse_timestamp("2025-12-15T07:24:56.440344Z"));
  EXPECT_NEAR(*parse_timestamp("2025-12-15T07:24:56.440344Z"), t, 1e-6);
  EXPECT_NEAR(*parse_timestamp("2025-12-15T07:24:56Z"), 1765783496.0, 1e-9);
  for (const char* bad : {"", "2025-12-15", "2025-12-15T07:24:56", "2025-13-15T07:24:56Z", "2025-12-15T07:24:56.Z",
                          "2025-12-15T07:24:56.1Zx", "yesterday"})
    EXPECT_FALSE(parse_timestamp(bad)) << bad;
}

TEST(MonitorModel, AnAgentGoesThroughEveryStateOfItsLife) {
  SwarmModel m;
  m.feed(start_line(0, 0, 1), T0);
  EXPECT_EQ(state_at(m, 0, 1), AgentState::kWaitingData);
  m.feed(agent_line(2, 0, "waiting", {{"for", "trajectory"}, {"waited_s", 2.0}, {"writers_matched", 0}}), T0);
  EXPECT_EQ(state_at(m, 0, 2), AgentState::kWaitingData);
  EXPECT_NE(agent(m.snapshot(T0 + 2), 0).detail.find("trajectory"), std::string::npos);
  m.feed(agent_line(3, 0, "data_received", {{"samples", 60}}), T0);
  EXPECT_EQ(state_at(m, 0, 3), AgentState::kStartBarrier);
  m.feed(agent_line(5, 0, "waiting", {{"for", "neighbour_handshake"}, {"missing", {1, 2}}, {"waited_s", 2.0}}), T0);
  EXPECT_EQ(state_at(m, 0, 5), AgentState::kStartBarrier);
  EXPECT_NE(agent(m.snapshot(T0 + 5), 0).detail.find("missing 1,2"), std::string::npos);
  m.feed(agent_line(6, 0, "neighbours_matched", {{"neighbours", {1, 2}}}), T0);
  EXPECT_EQ(state_at(m, 0, 6), AgentState::kRunning);
  m.feed(agent_line(6, 0, "run_start", {{"run", "fd"}, {"algorithm", "fast_diffusion"}, {"epochs", 10}, {"run_index", 0},
                                        {"runs", 2}}),
         T0);
  m.feed(epoch_line(7, 0, "fd", 0, 1, 10, 0.5), T0);
  {
    const AgentView a = agent(m.snapshot(T0 + 7), 0);
    EXPECT_EQ(a.state, AgentState::kRunning);
    EXPECT_EQ(a.run, "fd");
    EXPECT_EQ(a.algorithm, "fast_diffusion");
    EXPECT_EQ(a.run_index, 0);
    EXPECT_EQ(a.runs, 2);
    EXPECT_EQ(a.epoch, 1);
    EXPECT_EQ(a.epochs, 10);
    EXPECT_DOUBLE_EQ(a.sq_emp_error, 0.5);
    EXPECT_DOUBLE_EQ(a.iterations_per_s, 1001.0);
    EXPECT_TRUE(a.alive);
  }
  m.feed(agent_line(9, 0, "waiting",
                    {{"for", "neighbour_vectors"}, {"missing", {2}}, {"waited_s", 2.0},
                     {"rejoin", {{{"neighbour", 2}, {"lost_s", 3.5}, {"rejoin_timeout_s", 60}}}}}),
         T0);
  {
    const AgentView a = agent(m.snapshot(T0 + 9), 0);
    EXPECT_EQ(a.state, AgentState::kWaiting);
    EXPECT_NE(a.detail.find("neighbour_vectors"), std::string::npos) << a.detail;
    EXPECT_NE(a.detail.find("missing 2"), std::string::npos) << a.detail;
    EXPECT_NE(a.detail.find("rejoin 2"), std::string::npos) << a.detail;
  }
  m.feed(epoch_line(10, 0, "fd", 0, 10, 10, 0.25), T0);
  m.feed(agent_line(10, 0, "run_end", {{"run", "fd"}, {"epochs", 10}}), T0);
  EXPECT_EQ(state_at(m, 0, 10), AgentState::kRunning);  // another run follows
  m.feed(epoch_line(11, 0, "gtd2", 1, 10, 10, 0.125), T0);
  m.feed(agent_line(11, 0, "run_end", {{"run", "gtd2"}, {"epochs", 10}}), T0);
  EXPECT_EQ(state_at(m, 0, 11), AgentState::kEndBarrier);
  m.feed(agent_line(12, 0, "agent_end", {{"exit_code", 0}, {"outcome", "completed"}}), T0);
  {
    const AgentView a = agent(m.snapshot(T0 + 1000), 0);  // finished agents never stall
    EXPECT_EQ(a.state, AgentState::kFinished);
    EXPECT_FALSE(a.stalled);
    EXPECT_FALSE(a.alive);
    EXPECT_EQ(a.exit_code, 0);
    EXPECT_EQ(a.run, "gtd2");
    EXPECT_EQ(a.epoch, 10);
    EXPECT_DOUBLE_EQ(a.sq_emp_error, 0.125);  // the last epoch line's
    EXPECT_EQ(a.restarts, 0);
  }
}

TEST(MonitorModel, StallDetectionFollowsTheInjectedClock) {
  SwarmModel m;  // default: derived, at least 10 s
  m.feed(start_line(0, 0, 1), T0);
  m.feed(agent_line(0, 0, "neighbours_matched"), T0);
  m.feed(epoch_line(1, 0, "fd", 0, 1, 10, 0.5), T0);
  EXPECT_DOUBLE_EQ(m.stall_threshold(), 10.0);
  EXPECT_EQ(state_at(m, 0, 5), AgentState::kRunning);
  EXPECT_EQ(state_at(m, 0, 10.9), AgentState::kRunning);
  const AgentView late = agent(m.snapshot(T0 + 11.5), 0);
  EXPECT_EQ(late.state, AgentState::kStalled);
  EXPECT_TRUE(late.stalled);
  EXPECT_FALSE(late.alive);
  EXPECT_NEAR(late.since_last_line_s, 10.5, 1e-6);
  EXPECT_EQ(m.snapshot(T0 + 11.5).summary.stalled, 1);
  // A new line ends the stall.
  m.feed(epoch_line(12, 0, "fd", 0, 2, 10, 0.4), T0);
  EXPECT_EQ(state_at(m, 0, 12.5), AgentState::kRunning);

  // A fixed threshold.
  ModelOptions o;
  o.stall_after_s = 3.0;
  SwarmModel fixed(o);
  fixed.feed(start_line(0, 0, 1), T0);
  EXPECT_EQ(state_at(fixed, 0, 2.9), AgentState::kWaitingData);
  EXPECT_EQ(state_at(fixed, 0, 3.1), AgentState::kStalled);

  // Derived from the logs: waiting lines 5 s apart (dds.log_interval_s = 5) allow 15 s.
  SwarmModel slow;
  slow.feed(start_line(0, 0, 1), T0);
  for (int i = 1; i <= 3; ++i)
    slow.feed(agent_line(5.0 * i, 0, "waiting", {{"for", "trajectory"}, {"waited_s", 5.0 * i}}), T0);
  EXPECT_DOUBLE_EQ(slow.stall_threshold(), 15.0);
  EXPECT_EQ(state_at(slow, 0, 15 + 14), AgentState::kWaitingData);
  EXPECT_EQ(state_at(slow, 0, 15 + 16), AgentState::kStalled);
  // ... and epochs of 8 s allow 24 s.
  for (int e = 1; e <= 5; ++e) slow.feed(epoch_line(20 + 8.0 * e, 0, "fd", 0, e, 10, 1.0), T0);
  EXPECT_DOUBLE_EQ(slow.stall_threshold(), 24.0);
}

// The start count of a state directory grows over sessions (and survives --fresh): an agent whose
// only agent_start says start 14 has not restarted in the logs being read.
TEST(MonitorModel, TheStartCountOfEarlierSessionsIsNoRestart) {
  SwarmModel m;
  m.feed(agent_line(0, 0, "agent_start", {{"agents", 3}, {"runs", 2}, {"start", 14}, {"incarnation", 114}}), T0);
  m.feed(agent_line(0.5, 0, "neighbours_matched"), T0);
  EXPECT_EQ(agent(m.snapshot(T0 + 1), 0).restarts, 0);
  m.feed(start_line(2, 0, 15), T0);  // one restart in these logs
  EXPECT_EQ(agent(m.snapshot(T0 + 3), 0).restarts, 1);
}

TEST(MonitorModel, RestartsAreCountedOnceFromTheAgentAndTheLauncherInAnyOrder) {
  const std::vector<std::string> agent_lines = {
      start_line(0, 1, 1), agent_line(0.5, 1, "neighbours_matched"), epoch_line(1, 1, "fd", 0, 1, 10, 0.5),
      epoch_line(2, 1, "fd", 0, 2, 10, 0.4),
      // killed at 2.5; the launcher restarts it; it resumes from its checkpoint
      start_line(3, 1, 2), agent_line(3.1, 1, "data_loaded"),
      agent_line(3.5, 1, "waiting", {{"for", "neighbour_handshake"}, {"missing", {0}}, {"waited_s", 0.4}})};
  const std::vector<std::string> launcher = {
      launcher_line(2.5, "chaos_kill", {{"process", "fdpe-agent 1"}, {"kill", 1}, {"of", 1}}),
      launcher_line(2.6, "process_restarted", {{"process", "fdpe-agent 1"}, {"exit_code", 137}, {"restart", 1}})};
  for (const bool launcher_first : {false, true}) {
    SCOPED_TRACE(launcher_first ? "launcher log first" : "agent log first");
    SwarmModel m;
    auto feed_all = [&](const std::vector<std::string>& v, std::size_t n) {
      for (std::size_t i = 0; i < n && i < v.size(); ++i) m.feed(v[i], T0);
    };
    if (launcher_first) {
      feed_all(launcher, 2);
      feed_all(agent_lines, 4);
    } else {
      feed_all(agent_lines, 4);
      feed_all(launcher, 1);
      EXPECT_EQ(state_at(m, 1, 2.55), AgentState::kRestarting);  // killed, not back yet
      EXPECT_NE(agent(m.snapshot(T0 + 2.55), 1).detail.find("chaos_kill"), std::string::npos);
      feed_all({launcher[1]}, 1);
    }
    EXPECT_EQ(state_at(m, 1, 2.7), AgentState::kRestarting);
    EXPECT_FALSE(agent(m.snapshot(T0 + 2.7), 1).alive);
    EXPECT_EQ(agent(m.snapshot(T0 + 2.7), 1).restarts, 1);
    for (std::size_t i = 4; i < agent_lines.size(); ++i) m.feed(agent_lines[i], T0);
    {
      const AgentView a = agent(m.snapshot(T0 + 4), 1);
      EXPECT_EQ(a.state, AgentState::kRestarting) << a.detail;
      EXPECT_TRUE(a.alive);
      EXPECT_EQ(a.start, 2);
      EXPECT_NE(a.detail.find("start 2"), std::string::npos) << a.detail;
      EXPECT_EQ(a.restarts, 1);  // one restart: agent_start 2 and process_restarted 1 are the same
    }
    m.feed(agent_line(4.5, 1, "neighbours_matched"), T0);
    m.feed(epoch_line(5, 1, "fd", 0, 3, 10, 0.3), T0);
    const Snapshot s = m.snapshot(T0 + 5);
    EXPECT_EQ(agent(s, 1).state, AgentState::kRunning);
    EXPECT_EQ(agent(s, 1).restarts, 1);
    EXPECT_EQ(s.summary.restarts, 1);
  }
  // Without the launcher's log, and only a start that resumed a checkpoint: one restart at least
  // (its start count, 3, also counts earlier sessions, so it is not used).
  SwarmModel m;
  m.feed(start_line(0, 0, 3), T0);
  EXPECT_EQ(agent(m.snapshot(T0), 0).restarts, 1);
  EXPECT_EQ(state_at(m, 0, 1), AgentState::kRestarting);
  // Two starts in one log (an operator's restart by hand, start counts reset by --fresh).
  SwarmModel twice;
  twice.feed(start_line(0, 0, 1), T0);
  twice.feed(start_line(5, 0, 1), T0);
  EXPECT_EQ(agent(twice.snapshot(T0 + 5), 0).restarts, 1);
}

TEST(MonitorModel, LostFailedAndStoppedAgents) {
  SwarmModel m;
  for (int k = 0; k < 3; ++k) {
    m.feed(start_line(0, k, 1), T0);
    m.feed(agent_line(0.5, k, "neighbours_matched"), T0);
    m.feed(epoch_line(1, k, "fd", 0, 1, 10, 0.5), T0);
  }
  // Agent 2 goes silent; its neighbours report it lost.
  m.feed(agent_line(6, 0, "peer_lost", {{"neighbour", 2}, {"reason", "liveliness_lost"}, {"waiting_for_rejoin_s", 60}},
                    "warn"),
         T0);
  m.feed(agent_line(6.2, 1, "peer_lost", {{"neighbour", 2}, {"reason", "liveliness_lost"}}, "warn"), T0);
  {
    const Snapshot s = m.snapshot(T0 + 7);
    const AgentView& a = agent(s, 2);
    EXPECT_EQ(a.state, AgentState::kLost);
    EXPECT_EQ(a.lost_reported_by, (std::vector<int>{0, 1}));
    EXPECT_NE(a.detail.find("peer_lost from 0,1 (liveliness_lost)"), std::string::npos) << a.detail;
    EXPECT_EQ(s.summary.lost, 1);
    EXPECT_EQ(s.summary.alive, 2);
    EXPECT_TRUE(stands_out(a.state));
  }
  // It comes back (a freeze ended): recovered at both, and it speaks again.
  m.feed(agent_line(8, 0, "peer_recovered", {{"neighbour", 2}, {"lost_s", 2.0}}), T0);
  EXPECT_EQ(state_at(m, 2, 8.1), AgentState::kLost);  // agent 1 has not seen it yet
  m.feed(agent_line(8.2, 1, "peer_recovered", {{"neighbour", 2}, {"lost_s", 2.0}}), T0);
  EXPECT_EQ(state_at(m, 2, 8.3), AgentState::kRunning);
  m.feed(epoch_line(9, 2, "fd", 0, 2, 10, 0.4), T0);
  EXPECT_EQ(state_at(m, 2, 9), AgentState::kRunning);

  // Failures: an exit code, the launcher giving up, a neighbour's report; and a stop.
  m.feed(agent_line(10, 0, "exchange_failed", {{"for", "neighbour_vectors"}, {"neighbour", 2}}, "error"), T0);
  m.feed(agent_line(10.1, 0, "agent_end", {{"exit_code", 3}, {"outcome", "peer_lost"}}), T0);
  {
    const AgentView a = agent(m.snapshot(T0 + 11), 0);
    EXPECT_EQ(a.state, AgentState::kFailed);
    EXPECT_EQ(a.exit_code, 3);
    EXPECT_NE(a.detail.find("exit code 3"), std::string::npos) << a.detail;
    EXPECT_NE(a.detail.find("exchange_failed for neighbour_vectors"), std::string::npos) << a.detail;
  }
  m.feed(launcher_line(10.2, "process_restarted", {{"process", "fdpe-agent 0"}, {"exit_code", 3}, {"restart", 1}}), T0);
  EXPECT_EQ(state_at(m, 0, 11), AgentState::kRestarting);
  m.feed(launcher_line(10.3, "process_failed", {{"process", "fdpe-agent 1"}, {"exit_code", 139}, {"restarts", 5}}), T0);
  EXPECT_EQ(state_at(m, 1, 11), AgentState::kFailed);
  EXPECT_NE(agent(m.snapshot(T0 + 11), 1).detail.find("signal 11"), std::string::npos);
  m.feed(agent_line(10.4, 2, "peer_failed", {{"neighbour", 1}, {"cause", 1}}, "error"), T0);
  m.feed(agent_line(11, 2, "agent_end", {{"exit_code", 5}, {"outcome", "stopped"}}), T0);
  EXPECT_EQ(state_at(m, 2, 12), AgentState::kStopped);
  EXPECT_EQ(m.snapshot(T0 + 12).summary.stopped, 1);

  SwarmModel r;  // a neighbour's peer_failed about an agent that says nothing more
  r.feed(start_line(0, 0, 1), T0);
  r.feed(agent_line(1, 1, "peer_failed", {{"neighbour", 0}, {"cause", 0}}, "error"), T0);
  EXPECT_EQ(state_at(r, 0, 1.5), AgentState::kFailed);
}

TEST(MonitorModel, SummaryNamesTheSlowestAgentAndTheMeanError) {
  SwarmModel m;
  m.feed(start_line(0, 0, 1, 4), T0);
  m.feed(epoch_line(1, 0, "gtd2", 1, 5, 10, 1.0), T0);
  m.feed(epoch_line(1, 1, "fd", 0, 9, 10, 3.0), T0);
  m.feed(epoch_line(1, 2, "gtd2", 1, 2, 10, 2.0), T0);
  const Snapshot s = m.snapshot(T0 + 2);
  EXPECT_EQ(s.summary.agents, 4);
  EXPECT_EQ(s.summary.seen, 3);
  EXPECT_EQ(s.summary.slowest_agent, 1);  // run 0 is behind run 1 whatever the epoch
  EXPECT_EQ(s.summary.slowest_run, "fd");
  EXPECT_EQ(s.summary.slowest_epoch, 9);
  EXPECT_EQ(s.summary.slowest_epochs, 10);
  EXPECT_DOUBLE_EQ(s.summary.mean_sq_emp_error, 2.0);
  EXPECT_EQ(s.summary.error_agents, 3);
  EXPECT_EQ(s.summary.alive, 3);
  ASSERT_EQ(s.agents.size(), 4u);
  EXPECT_EQ(s.agents[3].state, AgentState::kUnknown);
  const std::string line = summary_line(s);
  EXPECT_NE(line.find("fd 1/"), std::string::npos) << line;
  EXPECT_NE(line.find("epoch 9/10 (slowest: agent 1)"), std::string::npos) << line;
  EXPECT_NE(line.find("mean sq_emp_error 2.000e+00"), std::string::npos) << line;
  EXPECT_NE(line.find("alive 3/4"), std::string::npos) << line;
}

TEST(MonitorModel, DdsStatusesGiveTheSameStatesRestartsAndRates) {
  ModelOptions o;
  o.agents = 2;
  SwarmModel m(o);
  StatusUpdate u;
  u.agent = 0;
  u.incarnation = 7;
  u.run = "fd";
  u.algorithm = "fast_diffusion";
  u.runs = 1;
  u.epochs = 10;
  u.iterations_per_epoch = 30;
  u.state = "waiting_data";
  u.ts = T0;
  u.sq_emp_error = u.sq_error = std::nan("");
  m.feed_status(u, T0);
  EXPECT_EQ(state_at(m, 0, 0), AgentState::kWaitingData);
  EXPECT_EQ(state_at(m, 1, 0), AgentState::kUnknown);
  u.state = "running";
  u.epoch = 1;
  u.ts = T0 + 1;
  u.sq_emp_error = 0.5;
  m.feed_status(u, T0);
  u.epoch = 3;
  u.ts = T0 + 2;
  m.feed_status(u, T0);
  {
    const AgentView a = agent(m.snapshot(T0 + 2), 0);
    EXPECT_EQ(a.state, AgentState::kRunning);
    EXPECT_DOUBLE_EQ(a.iterations_per_s, 60.0);  // 2 epochs of 30 iterations in 1 s
    EXPECT_EQ(a.restarts, 0);
  }
  u.incarnation = 8;  // restarted
  u.state = "data_received";
  u.ts = T0 + 4;
  m.feed_status(u, T0);
  EXPECT_EQ(state_at(m, 0, 4), AgentState::kRestarting);
  EXPECT_EQ(agent(m.snapshot(T0 + 4), 0).restarts, 1);
  u.state = "done";
  u.epoch = 10;
  u.ts = T0 + 5;
  m.feed_status(u, T0);
  EXPECT_EQ(state_at(m, 0, 100), AgentState::kFinished);
}

// ---- the renderers --------------------------------------------------------------------------

TEST(MonitorRender, JsonHasEveryFieldAndTheTableMarksWhatStandsOut) {
  SwarmModel m;
  m.feed(start_line(0, 0, 1), T0);
  m.feed(epoch_line(1, 0, "fd", 0, 4, 10, 0.5), T0);
  m.feed(start_line(0, 1, 1), T0);
  m.feed(agent_line(1, 1, "agent_end", {{"exit_code", 4}, {"outcome", "diverged"}}), T0);
  m.feed(start_line(0, 2, 2), T0);
  m.feed("garbage", T0);
  const Snapshot s = m.snapshot(T0 + 2);
  const json j = to_json(s);
  EXPECT_EQ(j["schema"], "fdpe-monitor/1");
  EXPECT_EQ(j["skipped"], 1);
  EXPECT_EQ(j["lines"], 6);
  EXPECT_EQ(j["summary"]["agents"], 3);
  EXPECT_EQ(j["summary"]["failed"], 1);
  EXPECT_EQ(j["summary"]["restarts"], 1);
  ASSERT_EQ(j["agents"].size(), 3u);
  const json& a0 = j["agents"][0];
  for (const char* key : {"agent", "state", "detail", "alive", "stalled", "run", "algorithm", "run_index", "runs", "epoch",
                          "epochs", "sq_emp_error", "sq_error", "iterations_per_s", "restarts", "start", "exit_code",
                          "lines", "last_line", "since_last_line_s", "lost_reported_by"})
    EXPECT_TRUE(a0.contains(key)) << key;
  EXPECT_EQ(a0["state"], "running");
  EXPECT_EQ(a0["epoch"], 4);
  EXPECT_EQ(a0["epochs"], 10);
  EXPECT_DOUBLE_EQ(a0["sq_emp_error"].get<double>(), 0.5);
  EXPECT_EQ(a0["last_line"], format_timestamp(T0 + 1));
  EXPECT_TRUE(j["agents"][1]["sq_emp_error"].is_null());  // NaN -> null
  EXPECT_EQ(j["agents"][1]["state"], "failed");
  EXPECT_EQ(j["agents"][1]["exit_code"], 4);
  EXPECT_EQ(j["agents"][2]["state"], "restarting");
  EXPECT_NO_THROW({
    const json parsed = json::parse(j.dump());
    EXPECT_EQ(parsed, j);
  });

  const std::string plain = render_table(s);
  EXPECT_EQ(plain.find('\033'), std::string::npos);
  EXPECT_NE(plain.find("\n  0     running"), std::string::npos) << plain;
  EXPECT_NE(plain.find("\n! 1     failed"), std::string::npos) << plain;
  EXPECT_NE(plain.find("\n~ 2     restarting"), std::string::npos) << plain;
  EXPECT_NE(plain.find("1 lines skipped"), std::string::npos) << plain;
  TableStyle colour;
  colour.colour = true;
  const std::string coloured = render_table(s, colour);
  EXPECT_NE(coloured.find("\033[31m  1     failed"), std::string::npos) << coloured;
  EXPECT_NE(coloured.find("\033[33m  2     restarting"), std::string::npos) << coloured;
  // Limited rows: the failed and restarting agents are kept, the rest summarised.
  TableStyle few;
  few.max_rows = 2;
  const std::string cut = render_table(s, few);
  EXPECT_EQ(cut.find("running"), std::string::npos) << cut;
  EXPECT_NE(cut.find("... and 1 more agents"), std::string::npos) << cut;
}

TEST(MonitorRender, PlainUpdatesPrintTheSummaryAndOnlyTheAgentsThatChanged) {
  SwarmModel m;
  ChangeTracker t;
  m.feed(start_line(0, 0, 1, 2), T0);
  m.feed(start_line(0, 1, 1, 2), T0);
  const std::string first = t.update(m.snapshot(T0 + 1));
  EXPECT_NE(first.find("agent 0: waiting_data"), std::string::npos) << first;
  EXPECT_NE(first.find("agent 1: waiting_data"), std::string::npos) << first;
  const std::string same = t.update(m.snapshot(T0 + 2));
  EXPECT_EQ(std::count(same.begin(), same.end(), '\n'), 1) << same;  // the summary only
  m.feed(agent_line(2, 1, "neighbours_matched"), T0);
  const std::string changed = t.update(m.snapshot(T0 + 3));
  EXPECT_EQ(std::count(changed.begin(), changed.end(), '\n'), 2) << changed;
  EXPECT_NE(changed.find("  agent 1: running"), std::string::npos) << changed;
}

// ---- the follower ---------------------------------------------------------------------------

TEST(MonitorFollower, FollowsGrowthTruncationReplacementAndFilesThatAppearLater) {
  const fs::path d = temp_dir("follow");
  const fs::path a = d / "agent-0.log";
  append(a, "one\ntwo\nthr");
  append(d / "notes.txt", "not a log\n");
  LogFollower f({d.string()});
  Collected c;
  EXPECT_EQ(f.read(c.sink()), 2u);
  EXPECT_EQ(c.take(), (std::vector<std::string>{"one", "two"}));  // the partial line waits
  EXPECT_EQ(f.read(c.sink()), 0u);
  append(a, "ee\nfour\n");
  f.read(c.sink());
  EXPECT_EQ(c.take(), (std::vector<std::string>{"three", "four"}));
  // Truncated and rewritten: read again from its start.
  { std::ofstream(a, std::ios::trunc) << "new\n"; }
  f.read(c.sink());
  EXPECT_EQ(c.take(), (std::vector<std::string>{"new"}));
  // Replaced (rotation): the old file's rest first, then the new one from its start.
  append(a, "last of old\n");
  { std::ofstream(d / "next.tmp") << "first of new\nsecond of new\n"; }
  fs::rename(d / "next.tmp", a);
  f.read(c.sink());
  EXPECT_EQ(c.take(), (std::vector<std::string>{"last of old", "first of new", "second of new"}));
  // A file that appears later in the folder.
  append(d / "agent-1.log", "hello from 1\n");
  f.read(c.sink());
  EXPECT_EQ(c.take(), (std::vector<std::string>{"hello from 1"}));
  EXPECT_EQ(f.files().size(), 2u);
  // Removed, then back.
  fs::remove(d / "agent-1.log");
  EXPECT_EQ(f.read(c.sink()), 0u);
  append(d / "agent-1.log", "back\n");
  f.read(c.sink());
  EXPECT_EQ(c.take(), (std::vector<std::string>{"back"}));
  EXPECT_FALSE(f.exhausted());
  fs::remove_all(d);
}

TEST(MonitorFollower, OnceDeliversTheLastLineWithoutNewlineAndAResultsFolderHasItsLogs) {
  const fs::path d = temp_dir("once");
  fs::create_directories(d / "logs");
  append(d / "logs" / "agent-0.log", "a\nb");
  append(d / "summary.json", "{}\n");
  LogFollower::Options o;
  o.follow = false;
  LogFollower f({d.string()}, o);
  Collected c;
  f.read(c.sink());
  EXPECT_EQ(c.take(), (std::vector<std::string>{"a", "b"}));
  fs::remove_all(d);
}

TEST(MonitorFollower, UnreadablePathsAreNamedAndWakeEndsAWait) {
  try {
    LogFollower f({"/nonexistent/fdpe/agent-0.log"});
    FAIL() << "no PathError";
  } catch (const PathError& e) {
    EXPECT_EQ(std::string(e.what()), "cannot read /nonexistent/fdpe/agent-0.log: No such file or directory");
  }
  const fs::path d = temp_dir("wake");
  LogFollower f({d.string()});
  f.wake();
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(f.wait(30));
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5));
  // A change in the folder wakes a wait (inotify) long before its timeout.
  append(d / "agent-0.log", "x\n");
  const auto t1 = std::chrono::steady_clock::now();
  EXPECT_TRUE(f.wait(30));
  EXPECT_LT(std::chrono::steady_clock::now() - t1, std::chrono::seconds(5));
  fs::remove_all(d);
}

// ---- the plot data --------------------------------------------------------------------------

TEST(MonitorPlot, ExtractsCurvesMeansRestartsStallsAndKills) {
  PlotCollector c(12.0);
  // Agent 0's state directory has started 7 times in earlier sessions: not a restart here.
  c.feed(agent_line(0, 0, "agent_start", {{"agents", 2}, {"runs", 2}, {"start", 7}, {"incarnation", 107}}));
  c.feed(start_line(0, 1, 1, 2));
  c.feed(agent_line(0.1, 0, "run_start", {{"run", "fd"}, {"algorithm", "fast_diffusion"}, {"run_index", 0}}));
  for (int e = 1; e <= 3; ++e) {
    c.feed(epoch_line(e, 0, "fd", 0, e, 3, 1.0 / e));
    c.feed(epoch_line(e, 1, "fd", 0, e, 3, 3.0 / e));
  }
  c.feed(epoch_line(4, 0, "gtd2", 1, 1, 3, 0.0));              // not positive: not on a log axis
  c.feed(epoch_line(4, 1, "gtd2", 1, 1, 3, std::nan("")));     // null in JSON
  c.feed(epoch_line(5, 1, "gtd2", 1, 2, 3, 0.5));
  c.feed(launcher_line(5.5, "chaos_kill", {{"process", "fdpe-agent 1"}}));
  c.feed(start_line(6, 1, 2, 2));                                // the restart
  c.feed(epoch_line(40, 1, "gtd2", 1, 2, 3, 0.25));              // 34 s without a line: a stall
  c.feed(epoch_line(41, 0, "gtd2", 1, 2, 3, 0.125));
  c.feed("not json");
  const PlotData d = c.data();
  EXPECT_EQ(d.lines, 17u);
  EXPECT_EQ(d.skipped, 1u);
  EXPECT_EQ(d.agents, 2);
  EXPECT_DOUBLE_EQ(d.duration_s, 41.0);
  ASSERT_EQ(d.runs.size(), 2u);
  EXPECT_EQ(d.runs[0].name, "fd");
  EXPECT_EQ(d.runs[0].algorithm, "fast_diffusion");
  ASSERT_EQ(d.runs[0].agents.at(1).size(), 3u);
  EXPECT_DOUBLE_EQ(d.runs[0].agents.at(1)[2].second, 1.0);
  ASSERT_EQ(d.runs[0].mean.size(), 3u);
  EXPECT_DOUBLE_EQ(d.runs[0].mean[0].second, 2.0);
  EXPECT_EQ(d.runs[1].name, "gtd2");
  ASSERT_EQ(d.runs[1].agents.at(1).size(), 1u);  // epoch 2 logged twice: the last value kept
  EXPECT_DOUBLE_EQ(d.runs[1].agents.at(1)[0].second, 0.25);
  ASSERT_EQ(d.runs[1].mean.size(), 1u);
  EXPECT_DOUBLE_EQ(d.runs[1].mean[0].second, (0.25 + 0.125) / 2);
  ASSERT_EQ(d.restarts.size(), 1u);
  EXPECT_EQ(d.restarts[0].agent, 1);
  EXPECT_DOUBLE_EQ(d.restarts[0].t, 6.0);
  ASSERT_EQ(d.stalls.size(), 2u);  // agent 1: 6 -> 40; agent 0: 5 ... its gap 4 -> 41
  for (const auto& s : d.stalls) EXPECT_GT(s.duration, 12.0);
  ASSERT_EQ(d.kills.size(), 1u);
  EXPECT_EQ(d.kills[0].agent, 1);
  EXPECT_FALSE(d.empty());
}

TEST(MonitorPlot, NothingToPlotIsACleanError) {
  PlotCollector c;
  c.feed("garbage");
  c.feed(start_line(0, 0, 1));
  const PlotData d = c.data();
  EXPECT_TRUE(d.empty());
  const fs::path png = fs::temp_directory_path() / ("fdpe-monitor-empty-" + std::to_string(getpid()) + ".png");
  const std::string err = plot_png(d, png);
  EXPECT_EQ(err.rfind("nothing to plot:", 0), 0u) << err;
  EXPECT_FALSE(fs::exists(png));
}
