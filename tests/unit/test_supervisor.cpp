// Unit tests of runtime::Supervisor with real child processes (/bin/sh). No test sleeps to
// synchronise: an observer waits for a condition (a child's "ready" file, a count of signals) on
// the supervisor's own ticks, and a test acts only once it holds. Children that must be stopped
// block in `exec sleep 1000`; a failing test still kills and reaps them (~Supervisor).
#include <gtest/gtest.h>

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/supervisor.hpp"

namespace {

namespace fs = std::filesystem;
namespace rt = fdpe::runtime;
using ChildId = rt::Supervisor::ChildId;
using Clock = rt::Supervisor::Clock;

std::string quoted(const fs::path& p) { return "'" + p.string() + "'"; }  // temp paths hold no quote

/// What the supervisor told its observer, in order, plus a hook run at every tick.
class Recorder : public rt::Supervisor::Observer {
 public:
  std::vector<std::string> events;  ///< "exited <id> <code>", "failed <id> <code> <restartable>", "restarting <id> <n>"
  std::function<void()> tick;       ///< called at every on_tick
  std::function<rt::Supervisor::FailureAction(ChildId)> decide;  ///< on_failed's answer (default: the policy)
  Clock::time_point deadline = Clock::time_point::max();
  int ticks = 0;

  void on_exited(ChildId id, const rt::Supervisor::Child& c, Clock::time_point) override {
    EXPECT_FALSE(c.running);
    events.push_back("exited " + std::to_string(id) + " " + std::to_string(c.code));
  }
  rt::Supervisor::FailureAction on_failed(ChildId id, const rt::Supervisor::Child& c, bool restartable,
                                          Clock::time_point) override {
    events.push_back("failed " + std::to_string(id) + " " + std::to_string(c.code) + " " + (restartable ? "1" : "0"));
    return decide ? decide(id) : rt::Supervisor::FailureAction::kApplyPolicy;
  }
  void on_restarting(ChildId id, const rt::Supervisor::Child& c, Clock::time_point) override {
    events.push_back("restarting " + std::to_string(id) + " " + std::to_string(c.restarts));
  }
  void on_tick(Clock::time_point) override {
    ++ticks;
    if (tick) tick();
  }
  Clock::time_point next_deadline() const override { return deadline; }
};

class Supervisor : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("fdpe-supervisor-test-" + std::to_string(::getpid()) + "-" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    rt::init_logging("test-supervisor", -1, "info", "json");
    rt::add_log_file((dir_ / "supervisor.log").string());
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }

  /// A child running `script` under /bin/sh, its output in <dir>/<name>.log.
  rt::ChildSpec child(const std::string& name, const std::string& script, bool sidecar = false) const {
    rt::ChildSpec s;
    s.name = name;
    s.spawn.argv = {"/bin/sh", "-c", script};
    s.spawn.stdout_path = (dir_ / (name + ".log")).string();
    s.spawn.stderr_to_stdout = true;
    s.sidecar = sidecar;
    return s;
  }
  /// A child that ignores SIGTERM, creates `ready` once the trap is in place, and blocks.
  rt::ChildSpec term_ignoring(const std::string& name, const fs::path& ready) const {
    // `exec` keeps one process: sleep inherits the ignored SIGTERM and nothing is left orphaned.
    return child(name, "trap '' TERM; : > " + quoted(ready) + "; exec /bin/sleep 1000");
  }

  /// The supervisor's log lines with this event.
  std::vector<nlohmann::json> logged(const std::string& event) const {
    std::vector<nlohmann::json> out;
    std::ifstream f(dir_ / "supervisor.log");
    for (std::string line; std::getline(f, line);) {
      const auto j = nlohmann::json::parse(line);
      if (j.value("event", "") == event) out.push_back(j);
    }
    return out;
  }

  static rt::SupervisorOptions options(bool on_failure, int max_restarts = 5, std::vector<int> permanent = {}) {
    rt::SupervisorOptions o;
    o.restart.on_failure = on_failure;
    o.restart.max_restarts = max_restarts;
    o.restart.permanent_codes = std::move(permanent);
    o.tick = std::chrono::milliseconds(20);
    return o;
  }

  fs::path dir_;
};

TEST(SupervisorRestartPolicy, RestartsFailuresButNotPermanentCodesAndAtMostMaxRestarts) {
  rt::RestartPolicy p;
  p.on_failure = true;
  p.max_restarts = 2;
  p.permanent_codes = {2, 5};
  EXPECT_TRUE(p.restarts(3, 0));
  EXPECT_TRUE(p.restarts(128 + SIGKILL, 1));
  EXPECT_FALSE(p.restarts(3, 2));  // the limit
  EXPECT_FALSE(p.restarts(2, 0));
  EXPECT_FALSE(p.restarts(5, 0));
  p.on_failure = false;
  EXPECT_FALSE(p.restarts(3, 0));
}

TEST_F(Supervisor, RestartsAFailingChildUpToMaxRestartsThenFailsForGood) {
  rt::Supervisor sup(options(true, 2));
  Recorder rec;
  sup.add_observer(rec);
  const ChildId id = sup.add(child("flaky", "echo started; exit 3"));
  sup.start();
  sup.run();
  EXPECT_EQ(sup.child(id).code, 3);
  EXPECT_EQ(sup.child(id).restarts, 2);
  EXPECT_FALSE(sup.child(id).running);
  EXPECT_TRUE(sup.failed());
  EXPECT_EQ(rec.events, (std::vector<std::string>{"exited 0 3", "failed 0 3 1", "restarting 0 1", "exited 0 3",
                                                  "failed 0 3 1", "restarting 0 2", "exited 0 3", "failed 0 3 0"}));
  EXPECT_GT(rec.ticks, 0);
  // A restart appends to the child's log: one file tells its whole story.
  std::ifstream f(dir_ / "flaky.log");
  int lines = 0;
  for (std::string l; std::getline(f, l);) lines += l == "started" ? 1 : 0;
  EXPECT_EQ(lines, 3);
  const auto restarted = logged("process_restarted");
  ASSERT_EQ(restarted.size(), 2u);
  EXPECT_EQ(restarted[1]["process"], "flaky");
  EXPECT_EQ(restarted[1]["exit_code"], 3);
  EXPECT_EQ(restarted[1]["restart"], 2);
  EXPECT_EQ(restarted[1]["max_restarts"], 2);
  const auto failed = logged("process_failed");
  ASSERT_EQ(failed.size(), 1u);
  EXPECT_EQ(failed[0]["restarts"], 2);
  EXPECT_EQ(failed[0]["last_line"], "started");
  EXPECT_EQ(failed[0]["log"], (dir_ / "flaky.log").string());
}

TEST_F(Supervisor, APermanentCodeIsNotRestartedAndStopsTheOthers) {
  rt::Supervisor sup(options(true, 5, {2, 4}));
  Recorder rec;
  sup.add_observer(rec);
  const ChildId bad = sup.add(child("bad-config", "exit 2"));
  const ChildId other = sup.add(child("other", "exec /bin/sleep 1000"));
  sup.start();
  sup.run();
  EXPECT_EQ(sup.child(bad).code, 2);
  EXPECT_EQ(sup.child(bad).restarts, 0);
  EXPECT_TRUE(sup.failed());
  // Fail fast: the other child got SIGTERM, and its exit during the stop is no failure of its own.
  EXPECT_EQ(sup.child(other).code, 128 + SIGTERM);
  EXPECT_EQ(sup.child(other).restarts, 0);
  EXPECT_EQ(rec.events, (std::vector<std::string>{"exited 0 2", "failed 0 2 0", "exited 1 143"}));
  const auto stopping = logged("stopping");
  ASSERT_EQ(stopping.size(), 1u);
  EXPECT_EQ(stopping[0]["reason"], "process_failed");
  ASSERT_EQ(logged("process_stopped").size(), 1u);
  EXPECT_EQ(logged("process_stopped")[0]["process"], "other");
}

TEST_F(Supervisor, AChildKilledByASignalIsRestartedAndMayThenFinish) {
  rt::Supervisor sup(options(true));
  const fs::path once = dir_ / "killed-once";
  const ChildId id = sup.add(child("killed", "if [ -e " + quoted(once) + " ]; then exit 0; fi; : > " + quoted(once) +
                                                 "; kill -9 $$"));
  sup.start();
  sup.run();
  EXPECT_EQ(sup.child(id).code, 0);
  EXPECT_EQ(sup.child(id).restarts, 1);
  EXPECT_FALSE(sup.failed());
  ASSERT_EQ(logged("process_restarted").size(), 1u);
  EXPECT_EQ(logged("process_restarted")[0]["exit_code"], 128 + SIGKILL);
  EXPECT_EQ(logged("process_done").size(), 1u);
}

TEST_F(Supervisor, WithoutOnFailureAFailureIsFinal) {
  rt::Supervisor sup(options(false));
  Recorder rec;
  sup.add_observer(rec);
  const ChildId id = sup.add(child("once", "exit 3"));
  sup.start();
  sup.run();
  EXPECT_EQ(sup.child(id).restarts, 0);
  EXPECT_TRUE(sup.failed());
  EXPECT_EQ(rec.events, (std::vector<std::string>{"exited 0 3", "failed 0 3 0"}));
}

TEST_F(Supervisor, StopForwardsSigtermAndEscalatesToSigkillAfterTheTimeout) {
  auto o = options(false);
  o.stop_timeout_s = 0.2;
  rt::Supervisor sup(o);
  const fs::path ready = dir_ / "ready";
  const ChildId stubborn = sup.add(term_ignoring("stubborn", ready));
  const ChildId polite = sup.add(child("polite", "exec /bin/sleep 1000"));
  Recorder rec;
  rec.tick = [&] {
    if (!sup.stopping() && fs::exists(ready)) sup.stop("test");  // the trap is in place
  };
  sup.add_observer(rec);
  sup.start();
  sup.run();
  EXPECT_EQ(sup.child(polite).code, 128 + SIGTERM);
  EXPECT_EQ(sup.child(stubborn).code, 128 + SIGKILL);
  EXPECT_FALSE(sup.failed());
  const auto stopping = logged("stopping");
  ASSERT_EQ(stopping.size(), 1u);
  EXPECT_EQ(stopping[0]["reason"], "test");
  EXPECT_EQ(stopping[0]["running"], 2);
  EXPECT_EQ(stopping[0]["sigkill_after_s"], 0.2);
  const auto escalating = logged("escalating");
  ASSERT_EQ(escalating.size(), 1u);
  EXPECT_EQ(escalating[0]["to"], "SIGKILL");
  EXPECT_EQ(escalating[0]["still_running"], nlohmann::json::array({"stubborn"}));
  EXPECT_EQ(logged("process_stopped").size(), 2u);
}

TEST_F(Supervisor, ASignalForwardsSigtermAndASecondOneKillsAtOnce) {
  auto o = options(true);
  o.stop_timeout_s = 1000;  // the escalation would come too late: only the second signal ends the test
  rt::Supervisor sup(o);    // blocks SIGINT/SIGTERM/SIGHUP: kill() below only queues them for its signalfd
  const fs::path ready = dir_ / "ready";
  const ChildId stubborn = sup.add(term_ignoring("stubborn", ready));
  const ChildId polite = sup.add(child("polite", "exec /bin/sleep 1000"));
  bool first_sent = false, second_sent = false;
  Recorder rec;
  rec.tick = [&] {
    if (!first_sent && fs::exists(ready)) {
      first_sent = true;
      ::kill(::getpid(), SIGTERM);
    }
    // Only once the first one was taken: a pending signal sent again is not queued twice.
    if (!second_sent && sup.signals_seen() == 1 && !sup.child(polite).running) {
      second_sent = true;
      ::kill(::getpid(), SIGINT);
    }
  };
  sup.add_observer(rec);
  sup.start();
  sup.run();
  EXPECT_EQ(sup.signals_seen(), 2);
  EXPECT_EQ(sup.child(polite).code, 128 + SIGTERM);
  EXPECT_EQ(sup.child(stubborn).code, 128 + SIGKILL);
  EXPECT_EQ(sup.child(stubborn).restarts, 0);  // exits during a stop are never restarted
  EXPECT_TRUE(logged("escalating").empty());
  const auto signals = logged("signal");
  ASSERT_EQ(signals.size(), 2u);
  EXPECT_EQ(signals[0]["signal"], SIGTERM);
  EXPECT_EQ(signals[0]["action"], "forwarding SIGTERM");
  EXPECT_EQ(signals[1]["signal"], SIGINT);
  EXPECT_EQ(signals[1]["action"], "SIGKILL");
  ASSERT_EQ(logged("stopping").size(), 1u);
  EXPECT_EQ(logged("stopping")[0]["reason"], "signal");
}

TEST_F(Supervisor, AHeldFailureIsNeitherRestartedNorFailedUntilTheObserverSettlesIt) {
  rt::Supervisor sup(options(true));
  const ChildId held = sup.add(child("held", "exit 3"));
  const ChildId other = sup.add(child("other", "exec /bin/sleep 1000"));
  Recorder rec;
  rec.decide = [&](ChildId id) {
    return id == held ? rt::Supervisor::FailureAction::kHold : rt::Supervisor::FailureAction::kApplyPolicy;
  };
  bool settled = false;
  rec.tick = [&] {
    if (!settled && !sup.child(held).running && sup.child(held).code == 3) {
      settled = true;
      EXPECT_FALSE(sup.failed());
      EXPECT_FALSE(sup.stopping());
      EXPECT_TRUE(sup.child(other).running);
      sup.fail("held_failure");
    }
  };
  sup.add_observer(rec);
  sup.start();
  sup.run();
  EXPECT_TRUE(settled);
  EXPECT_EQ(sup.child(held).restarts, 0);
  EXPECT_TRUE(sup.failed());
  EXPECT_EQ(sup.child(other).code, 128 + SIGTERM);
  EXPECT_TRUE(logged("process_restarted").empty());
  EXPECT_TRUE(logged("process_failed").empty());  // the observer's to log
  ASSERT_EQ(logged("stopping").size(), 1u);
  EXPECT_EQ(logged("stopping")[0]["reason"], "held_failure");
}

TEST_F(Supervisor, AHeldFailureLeftAloneFailsNothing) {
  rt::Supervisor sup(options(true));
  const ChildId held = sup.add(child("held", "exit 3"));
  sup.add(child("fine", "exit 0"));
  Recorder rec;
  rec.decide = [](ChildId) { return rt::Supervisor::FailureAction::kHold; };
  sup.add_observer(rec);
  sup.start();
  sup.run();
  EXPECT_FALSE(sup.failed());
  EXPECT_EQ(sup.child(held).restarts, 0);
  EXPECT_FALSE(sup.stopping());
}

TEST_F(Supervisor, ASidecarIsStoppedOnceEveryOtherChildHasExited) {
  rt::Supervisor sup(options(true));
  const ChildId sidecar = sup.add(child("sidecar", "exec /bin/sleep 1000", /*sidecar=*/true));
  const ChildId main = sup.add(child("main", "exit 0"));
  Recorder rec;
  sup.add_observer(rec);
  sup.start();
  sup.run();
  EXPECT_EQ(sup.child(main).code, 0);
  EXPECT_TRUE(sup.sidecars_stopped());
  EXPECT_EQ(sup.child(sidecar).code, 128 + SIGTERM);
  EXPECT_EQ(sup.child(sidecar).restarts, 0);  // its exit is a stop, not a failure
  EXPECT_FALSE(sup.failed());
  ASSERT_EQ(logged("process_stopped").size(), 1u);
  EXPECT_EQ(logged("process_stopped")[0]["process"], "sidecar");
  EXPECT_TRUE(logged("stopping").empty());
}

TEST_F(Supervisor, AChildAnObserverKillsIsHandledAsAnyOtherExit) {
  rt::Supervisor sup(options(true, 1));
  const ChildId victim = sup.add(child("victim", "exec /bin/sleep 1000"));
  Recorder rec;
  bool killed = false;
  rec.tick = [&] {
    if (!killed) {
      killed = true;
      sup.signal(victim, SIGKILL);
    } else if (sup.child(victim).restarts == 1 && !sup.stopping()) {
      sup.stop("enough");
    }
  };
  sup.add_observer(rec);
  sup.start();
  sup.run();
  EXPECT_EQ(sup.child(victim).restarts, 1);
  EXPECT_EQ(sup.child(victim).code, 128 + SIGTERM);
  ASSERT_GE(rec.events.size(), 3u);
  EXPECT_EQ(rec.events[0], "exited 0 137");
  EXPECT_EQ(rec.events[1], "failed 0 137 1");
  EXPECT_EQ(rec.events[2], "restarting 0 1");
  sup.signal(victim, SIGKILL);  // reaped: nothing is signalled
}

TEST_F(Supervisor, AnObserversDeadlineWakesTheLoop) {
  auto o = options(false);
  o.tick = std::chrono::hours(1);  // only the deadline (or a child's exit) can wake the loop
  rt::Supervisor sup(o);
  const ChildId id = sup.add(child("sleeper", "exec /bin/sleep 1000"));
  Recorder rec;
  rec.deadline = Clock::now();
  rec.tick = [&] {
    rec.deadline = Clock::time_point::max();
    sup.stop("deadline");
  };
  sup.add_observer(rec);
  sup.start();
  sup.run();
  EXPECT_EQ(sup.child(id).code, 128 + SIGTERM);
  EXPECT_GE(rec.ticks, 1);
}

TEST_F(Supervisor, StartCreatesTheWorkingFolder) {
  rt::Supervisor sup(options(false));
  rt::ChildSpec s = child("in-cwd", ": > here");
  s.spawn.cwd = (dir_ / "a" / "b").string();
  const ChildId id = sup.add(std::move(s));
  sup.start();
  sup.run();
  EXPECT_EQ(sup.child(id).code, 0);
  EXPECT_TRUE(fs::exists(dir_ / "a" / "b" / "here"));
}

TEST_F(Supervisor, AFailedStartStopsWhatItStartedAndRethrows) {
  rt::Supervisor sup(options(true));
  const ChildId started = sup.add(child("started", "exec /bin/sleep 1000"));
  rt::ChildSpec missing;
  missing.name = "missing";
  missing.spawn.argv = {(dir_ / "no-such-program").string()};
  sup.add(std::move(missing));
  EXPECT_THROW(sup.start(), std::runtime_error);
  EXPECT_FALSE(sup.child(started).running);
  EXPECT_EQ(sup.running_count(), 0);
  const auto failed = logged("start_failed");
  ASSERT_EQ(failed.size(), 1u);
  EXPECT_EQ(failed[0]["stopped"], nlohmann::json::array({"started"}));
}

TEST(SupervisorLastLogLine, IsTheLastNonEmptyLineOrEmpty) {
  const fs::path p = fs::temp_directory_path() / ("fdpe-last-line-" + std::to_string(::getpid()));
  std::ofstream(p) << "one\ntwo\n\n";
  EXPECT_EQ(rt::last_log_line(p.string()), "two");
  fs::remove(p);
  EXPECT_EQ(rt::last_log_line(p.string()), "");
}

}  // namespace
