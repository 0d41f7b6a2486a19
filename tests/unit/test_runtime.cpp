// Unit tests of runtime::Subprocess. Children that must be "ready" before the test acts write a
// line into a FIFO the test blocks on (poll, no sleep); long-running children are Subprocess
// objects (or guarded), so a failing test still kills and reaps everything it started.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <climits>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include "fdpe/version.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/subprocess.hpp"
#include "fdpe/runtime/teardown.hpp"

namespace {

namespace fs = std::filesystem;
using fdpe::runtime::SpawnOptions;
using fdpe::runtime::Subprocess;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

SpawnOptions sh(const std::string& script) {
  SpawnOptions o;
  o.argv = {"/bin/sh", "-c", script};
  return o;
}

SpawnOptions sleeper() {
  SpawnOptions o;
  o.argv = {"/bin/sleep", "1000"};  // a long-running child; the tests never wait for it to end
  return o;
}

std::string slurp(const fs::path& p) {
  std::ifstream f(p);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

std::string quoted(const fs::path& p) { return "'" + p.string() + "'"; }  // temp paths hold no quote

/// A named pipe that a child writes one line into once it is ready. The read end is opened
/// (non-blocking) before the child starts, so the child's open for writing never blocks; line()
/// then blocks in poll() until the line arrives.
class ReadyFifo {
 public:
  explicit ReadyFifo(fs::path path) : path_(std::move(path)) {
    if (::mkfifo(path_.c_str(), 0600) != 0) throw std::system_error(errno, std::generic_category(), "mkfifo");
    fd_ = ::open(path_.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd_ < 0) throw std::system_error(errno, std::generic_category(), "open fifo");
  }
  ~ReadyFifo() {
    ::close(fd_);
    ::unlink(path_.c_str());
  }
  ReadyFifo(const ReadyFifo&) = delete;
  ReadyFifo& operator=(const ReadyFifo&) = delete;
  const fs::path& path() const { return path_; }

  /// The first line written (without '\n'), or nullopt on timeout or when the writer closed first.
  std::optional<std::string> line(double timeout_s) {
    const auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                             std::chrono::duration<double>(timeout_s));
    for (;;) {
      char c[256];
      const ssize_t n = ::read(fd_, c, sizeof c);
      if (n > 0) {
        buf_.append(c, static_cast<std::size_t>(n));
        const auto nl = buf_.find('\n');
        if (nl != std::string::npos) return buf_.substr(0, nl);
        continue;
      }
      if (n < 0 && errno != EAGAIN && errno != EINTR) return std::nullopt;
      const auto left = std::chrono::ceil<std::chrono::milliseconds>(deadline - Clock::now()).count();
      if (left <= 0) return std::nullopt;
      pollfd p{fd_, POLLIN, 0};
      const int r = ::poll(&p, 1, static_cast<int>(std::min<long long>(left, INT_MAX)));
      if (r == 0) return std::nullopt;
      if (r > 0 && (p.revents & POLLIN) == 0) return std::nullopt;  // writer gone without a line
    }
  }

 private:
  fs::path path_;
  int fd_ = -1;
  std::string buf_;
};

/// Kills and reaps a raw PID on scope exit (children not owned by a Subprocess).
struct PidGuard {
  pid_t pid = -1;
  ~PidGuard() {
    if (pid > 0) {
      ::kill(pid, SIGKILL);
      int st = 0;
      ::waitpid(pid, &st, 0);
    }
  }
};

/// A field of /proc/<pid>/status holding a hex signal mask (SigBlk, SigIgn).
std::uint64_t proc_signal_mask(pid_t pid, const std::string& field) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind(field + ":", 0) == 0) return std::stoull(line.substr(field.size() + 1), nullptr, 16);
  ADD_FAILURE() << "no " << field << " in /proc/" << pid << "/status";
  return 0;
}
constexpr std::uint64_t bit(int sig) { return std::uint64_t{1} << (sig - 1); }

class RuntimeSubprocess : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() / ("fdpe-runtime-test-" + std::to_string(::getpid()) + "-" + info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }
  fs::path dir_;
};

TEST_F(RuntimeSubprocess, ReportsTheExitStatusAndCachesIt) {
  SpawnOptions o;
  o.argv = {"sh", "-c", "exit 7"};
  o.search_path = true;
  Subprocess p = Subprocess::spawn(o);
  EXPECT_GT(p.pid(), 0);
  EXPECT_EQ(p.wait(), 7);
  EXPECT_EQ(p.exit_code(), 7);
  EXPECT_FALSE(p.signalled());
  EXPECT_FALSE(p.running());
  EXPECT_EQ(p.poll(), 7);
  // Reaped: never signalled again, stop() returns the cached code at once.
  p.signal(SIGKILL);
  EXPECT_EQ(p.stop(30), 7);
  EXPECT_EQ(p.wait_for(30), 7);
}

TEST_F(RuntimeSubprocess, SignalledChildGives128PlusTheSignal) {
  Subprocess self_killed = Subprocess::spawn(sh("kill -KILL $$"));
  EXPECT_EQ(self_killed.wait(), 128 + SIGKILL);
  EXPECT_TRUE(self_killed.signalled());

  Subprocess s = Subprocess::spawn(sleeper());
  s.signal(SIGTERM);
  EXPECT_EQ(s.wait_for(60), 128 + SIGTERM);
  EXPECT_TRUE(s.signalled());
  // A child that exits with a status above 128 is not "signalled".
  Subprocess e = Subprocess::spawn(sh("exit 130"));
  EXPECT_EQ(e.wait(), 130);
  EXPECT_FALSE(e.signalled());
}

TEST_F(RuntimeSubprocess, WaitForTimesOutAndTheChildKeepsRunning) {
  Subprocess s = Subprocess::spawn(sleeper());
  const auto t0 = Clock::now();
  EXPECT_EQ(s.wait_for(0.2), std::nullopt);
  EXPECT_GE(seconds_since(t0), 0.19);
  EXPECT_TRUE(s.running());
  EXPECT_EQ(s.poll(), std::nullopt);
  EXPECT_EQ(s.wait_for(0), std::nullopt);
  EXPECT_EQ(s.wait_for(-1), std::nullopt);
  EXPECT_EQ(::kill(s.pid(), 0), 0);
  EXPECT_EQ(s.stop(60), 128 + SIGTERM);
}

TEST_F(RuntimeSubprocess, WaitForReturnsAsSoonAsTheChildExits) {
  // A long timeout must not delay an exit that happens at once (the wait is on the pidfd).
  Subprocess p = Subprocess::spawn(sh("exit 3"));
  const auto t0 = Clock::now();
  EXPECT_EQ(p.wait_for(600), 3);
  EXPECT_LT(seconds_since(t0), 30.0);
}

TEST_F(RuntimeSubprocess, StopEscalatesToSigkillWhenTermIsIgnored) {
  ReadyFifo ready(dir_ / "ready.fifo");
  // `exec` keeps one process: sleep inherits the ignored SIGTERM and nothing is left orphaned.
  Subprocess p =
      Subprocess::spawn(sh("trap '' TERM; echo ready > " + quoted(ready.path()) + "; exec /bin/sleep 1000"));
  ASSERT_EQ(ready.line(60), "ready");  // the trap is in place
  const auto t0 = Clock::now();
  EXPECT_EQ(p.stop(0.3), 128 + SIGKILL);
  EXPECT_GE(seconds_since(t0), 0.29);  // the grace period was granted before SIGKILL
  EXPECT_TRUE(p.signalled());
  EXPECT_FALSE(p.running());
  EXPECT_EQ(p.stop(0.3), 128 + SIGKILL);  // cached; nothing signalled
}

TEST_F(RuntimeSubprocess, StopOfAChildThatHonoursTermNeedsNoKill) {
  ReadyFifo ready(dir_ / "ready.fifo");
  // The shell runs its trap once the current `sleep 1` ends (that sleep is waited for, not orphaned).
  Subprocess p =
      Subprocess::spawn(sh("trap 'exit 9' TERM; echo ready > " + quoted(ready.path()) + "; while :; do sleep 1; done"));
  ASSERT_EQ(ready.line(60), "ready");
  EXPECT_EQ(p.stop(60), 9);
}

TEST_F(RuntimeSubprocess, EnvOverridesAndAddsToTheParentsEnvironment) {
  struct Unset {
    ~Unset() {
      ::unsetenv("FDPE_RT_TEST_KEEP");
      ::unsetenv("FDPE_RT_TEST_OVERRIDE");
    }
  } unset;
  ASSERT_EQ(::setenv("FDPE_RT_TEST_KEEP", "kept", 1), 0);
  ASSERT_EQ(::setenv("FDPE_RT_TEST_OVERRIDE", "parent", 1), 0);
  SpawnOptions o = sh(
      "printf '%s|%s|%s|%s' \"$FDPE_RT_TEST_KEEP\" \"$FDPE_RT_TEST_OVERRIDE\" \"$FDPE_RT_TEST_NEW\" "
      "\"$(env | grep -c '^FDPE_RT_TEST_OVERRIDE=')\"");
  o.env = {"FDPE_RT_TEST_OVERRIDE=child", "FDPE_RT_TEST_NEW=first", "FDPE_RT_TEST_NEW=new"};
  o.stdout_path = (dir_ / "env.out").string();
  Subprocess p = Subprocess::spawn(o);
  ASSERT_EQ(p.wait(), 0);
  EXPECT_EQ(slurp(dir_ / "env.out"), "kept|child|new|1");  // one copy of the key, the last value

  o.env = {"NOT_A_PAIR"};
  EXPECT_THROW(Subprocess::spawn(o), std::invalid_argument);
}

TEST_F(RuntimeSubprocess, RedirectsStdoutAndStderrToSeparateFiles) {
  SpawnOptions o = sh("echo out; echo err >&2");
  o.stdout_path = (dir_ / "out.log").string();
  o.stderr_path = (dir_ / "err.log").string();
  std::ofstream(dir_ / "out.log") << "stale content that must go\n";
  ASSERT_EQ(Subprocess::spawn(o).wait(), 0);
  EXPECT_EQ(slurp(dir_ / "out.log"), "out\n");
  EXPECT_EQ(slurp(dir_ / "err.log"), "err\n");
}

TEST_F(RuntimeSubprocess, StderrToStdoutAndAppend) {
  const fs::path log = dir_ / "both.log";
  SpawnOptions o = sh("echo one; echo two >&2");
  o.stdout_path = log.string();
  o.stderr_to_stdout = true;
  ASSERT_EQ(Subprocess::spawn(o).wait(), 0);
  EXPECT_EQ(slurp(log), "one\ntwo\n");

  o.argv = {"/bin/sh", "-c", "echo three >&2"};
  o.append = true;
  ASSERT_EQ(Subprocess::spawn(o).wait(), 0);
  EXPECT_EQ(slurp(log), "one\ntwo\nthree\n");

  o.argv = {"/bin/sh", "-c", "echo four"};
  o.append = false;
  ASSERT_EQ(Subprocess::spawn(o).wait(), 0);
  EXPECT_EQ(slurp(log), "four\n");

  o.stderr_path = (dir_ / "err.log").string();  // both at once is a contradiction
  EXPECT_THROW(Subprocess::spawn(o), std::invalid_argument);
}

TEST_F(RuntimeSubprocess, StdinIsDevNullByDefaultOrAFile) {
  SpawnOptions o = sh("cat; echo end");
  o.stdout_path = (dir_ / "out.log").string();
  ASSERT_EQ(Subprocess::spawn(o).wait_for(60), 0);  // cat sees EOF at once
  EXPECT_EQ(slurp(dir_ / "out.log"), "end\n");

  std::ofstream(dir_ / "in.txt") << "hello\n";
  o.stdin_path = (dir_ / "in.txt").string();
  ASSERT_EQ(Subprocess::spawn(o).wait_for(60), 0);
  EXPECT_EQ(slurp(dir_ / "out.log"), "hello\nend\n");
}

TEST_F(RuntimeSubprocess, CwdIsTheChildsFolderWhileRedirectionsStayInTheParents) {
  fs::create_directories(dir_ / "work");
  SpawnOptions o = sh("pwd; echo x > made-here");
  o.cwd = (dir_ / "work").string();
  o.stdout_path = (dir_ / "pwd.out").string();
  ASSERT_EQ(Subprocess::spawn(o).wait(), 0);
  EXPECT_EQ(slurp(dir_ / "pwd.out"), fs::canonical(dir_ / "work").string() + "\n");
  EXPECT_TRUE(fs::exists(dir_ / "work" / "made-here"));
  o.cwd = (dir_ / "no-such-folder").string();
  EXPECT_THROW(Subprocess::spawn(o), std::system_error);
}

TEST_F(RuntimeSubprocess, MissingProgramIsAOneLineError) {
  SpawnOptions o;
  o.argv = {"/nonexistent/fdpe-no-such-program", "--flag"};
  try {
    Subprocess::spawn(o);
    FAIL() << "spawn of a missing program succeeded";
  } catch (const std::system_error& e) {
    EXPECT_STREQ(e.what(), "cannot start /nonexistent/fdpe-no-such-program: No such file or directory");
    EXPECT_EQ(e.code(), std::errc::no_such_file_or_directory);
  }
  // Through PATH: an error, or (other C libraries) a child that exits 127.
  o.argv = {"fdpe-no-such-program-on-path"};
  o.search_path = true;
  try {
    Subprocess p = Subprocess::spawn(o);
    EXPECT_EQ(p.wait_for(60), 127);
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "cannot start fdpe-no-such-program-on-path: No such file or directory");
  }
  // A redirection that cannot be opened names its path.
  SpawnOptions r;
  r.argv = {"/bin/true"};
  r.stdout_path = (dir_ / "no-such-dir" / "out.log").string();
  try {
    Subprocess::spawn(r);
    FAIL() << "spawn with an unopenable stdout succeeded";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), "cannot start /bin/true: " + r.stdout_path + ": No such file or directory");
  }
  EXPECT_THROW(Subprocess::spawn(SpawnOptions{}), std::invalid_argument);
}

TEST_F(RuntimeSubprocess, DestructorKillsAndReapsARunningChild) {
  pid_t pid = -1;
  int watch = -1;  // our own pidfd, to see the exit after the object is gone
  {
    Subprocess s = Subprocess::spawn(sleeper());
    pid = s.pid();
    if (s.pidfd() >= 0) watch = ::fcntl(s.pidfd(), F_DUPFD_CLOEXEC, 0);
  }
  int st = 0;
  EXPECT_EQ(::waitpid(pid, &st, WNOHANG), -1);  // already reaped: no longer our child
  EXPECT_EQ(errno, ECHILD);
  if (watch >= 0) {
    pollfd p{watch, POLLIN, 0};
    EXPECT_EQ(::poll(&p, 1, 0), 1);  // exited
    ::close(watch);
  }
}

TEST_F(RuntimeSubprocess, WithoutKillOnDestroyTheChildOutlivesTheObject) {
  PidGuard guard;  // the test kills and reaps it itself, even when an expectation fails
  {
    SpawnOptions o = sleeper();
    o.kill_on_destroy = false;
    Subprocess s = Subprocess::spawn(o);
    guard.pid = s.pid();
  }
  int st = 0;
  EXPECT_EQ(::waitpid(guard.pid, &st, WNOHANG), 0);  // still running, still our child
}

TEST_F(RuntimeSubprocess, ResetSignalsGivesTheChildDefaultsEvenIfTheParentBlocksOrIgnores) {
  // This thread blocks SIGTERM and SIGUSR1 and the process ignores SIGPIPE, as a daemon might.
  sigset_t block, old_mask;
  sigemptyset(&block);
  sigaddset(&block, SIGTERM);
  sigaddset(&block, SIGUSR1);
  ASSERT_EQ(pthread_sigmask(SIG_BLOCK, &block, &old_mask), 0);
  struct sigaction ign {}, old_pipe {};
  ign.sa_handler = SIG_IGN;
  sigemptyset(&ign.sa_mask);
  ASSERT_EQ(::sigaction(SIGPIPE, &ign, &old_pipe), 0);
  struct Restore {
    sigset_t mask;
    struct sigaction pipe;
    ~Restore() {
      ::sigaction(SIGPIPE, &pipe, nullptr);
      pthread_sigmask(SIG_SETMASK, &mask, nullptr);
    }
  } restore{old_mask, old_pipe};

  // spawn() returns after the exec, so /proc shows the program's own start-up state.
  Subprocess reset = Subprocess::spawn(sleeper());
  EXPECT_EQ(proc_signal_mask(reset.pid(), "SigBlk") & (bit(SIGTERM) | bit(SIGUSR1)), 0u);
  EXPECT_EQ(proc_signal_mask(reset.pid(), "SigIgn") & bit(SIGPIPE), 0u);
  reset.signal(SIGTERM);
  EXPECT_EQ(reset.wait_for(60), 128 + SIGTERM);

  SpawnOptions o = sleeper();
  o.reset_signals = false;
  Subprocess inherit = Subprocess::spawn(o);
  EXPECT_EQ(proc_signal_mask(inherit.pid(), "SigBlk") & bit(SIGTERM), bit(SIGTERM));
  EXPECT_EQ(proc_signal_mask(inherit.pid(), "SigIgn") & bit(SIGPIPE), bit(SIGPIPE));
  EXPECT_EQ(inherit.stop(0.2), 128 + SIGKILL);  // SIGTERM stays pending; only SIGKILL ends it
}

TEST_F(RuntimeSubprocess, PidfdsLetACallerWaitForSeveralChildren) {
  Subprocess quick = Subprocess::spawn(sh("exit 5"));
  Subprocess slow = Subprocess::spawn(sleeper());
  if (quick.pidfd() < 0 || slow.pidfd() < 0) GTEST_SKIP() << "pidfd_open is not available here";
  pollfd fds[2] = {{quick.pidfd(), POLLIN, 0}, {slow.pidfd(), POLLIN, 0}};
  ASSERT_EQ(::poll(fds, 2, 60000), 1);
  EXPECT_NE(fds[0].revents & POLLIN, 0);
  EXPECT_EQ(fds[1].revents, 0);
  EXPECT_EQ(quick.poll(), 5);
  EXPECT_TRUE(slow.running());
}

TEST_F(RuntimeSubprocess, MoveTransfersTheChild) {
  Subprocess a = Subprocess::spawn(sleeper());
  const pid_t pid = a.pid();
  Subprocess b = std::move(a);
  EXPECT_EQ(b.pid(), pid);
  EXPECT_TRUE(b.running());
  EXPECT_EQ(a.pid(), -1);  // NOLINT(bugprone-use-after-move): the moved-from state is specified
  EXPECT_EQ(a.pidfd(), -1);
  EXPECT_FALSE(a.running());
  a.signal(SIGKILL);  // no child: nothing happens
  EXPECT_THROW(a.poll(), std::logic_error);
  EXPECT_TRUE(b.running());

  Subprocess c = Subprocess::spawn(sleeper());
  const pid_t replaced = c.pid();
  c = std::move(b);  // c's own child is killed and reaped first
  EXPECT_EQ(c.pid(), pid);
  int st = 0;
  EXPECT_EQ(::waitpid(replaced, &st, WNOHANG), -1);
  EXPECT_EQ(errno, ECHILD);
  EXPECT_EQ(c.stop(60), 128 + SIGTERM);
}

}  // namespace

// ---- log formats: JSON off a terminal, readable text on one ----------------------------------

// A teardown that never ends (here: a thread that blocks forever on a mutex its owner holds, as
// Fast DDS's delete_datawriter did) ends the process with the decided exit code.
TEST(TeardownDeadline, AStuckTeardownEndsTheProcessWithItsExitCode) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(
      {
        std::mutex held;
        std::lock_guard<std::mutex> owner(held);
        fdpe::runtime::TeardownDeadline d;
        d.arm(0.2, 3, "a test teardown");
        std::lock_guard<std::mutex> stuck(held);  // never returns: the hang
      },
      ::testing::ExitedWithCode(3), "");
}

// Destroyed in time, it never fires: its destructor joins the watcher, so had the watcher not
// been disarmed, the join would wait for it to _Exit(3) and the child would not exit 0.
TEST(TeardownDeadline, AFinishedTeardownDisarmsItAndTheProcessGoesOn) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(
      {
        { fdpe::runtime::TeardownDeadline d;
          d.arm(0.2, 3, "a test teardown");
        }
        std::exit(0);
      },
      ::testing::ExitedWithCode(0), "");
}

TEST(LogFormat, TheTextLineShowsTimeLevelServiceAgentEventAndEveryFieldAsKeyEqualsValue) {
  const auto line = nlohmann::json::parse(
      R"({"ts":"2026-12-15T04:56:56.440344Z","level":"warn","service":"fdpe-agent","agent":3,"event":"peer_lost",)"
      R"("neighbour":5,"reason":"liveliness_lost","hint":"is it up?","tag":{"run":1,"epoch":2},"empty":""})");
  const std::string t = fdpe::runtime::text_line(line, false);
  EXPECT_EQ(t.rfind("04:56:56.440 WARN  fdpe-agent[3] peer_lost ", 0), 0u) << t;
  EXPECT_NE(t.find(" neighbour=5"), std::string::npos) << t;
  EXPECT_NE(t.find(" reason=liveliness_lost"), std::string::npos) << t;
  EXPECT_NE(t.find(" hint=\"is it up?\""), std::string::npos) << t;  // spaces: quoted
  EXPECT_NE(t.find(" tag={\"epoch\":2,\"run\":1}"), std::string::npos) << t;
  EXPECT_NE(t.find(" empty=\"\""), std::string::npos) << t;
  EXPECT_EQ(t.find('\n'), std::string::npos);
  auto odd = line;
  odd["detail"] = "two\nlines";
  odd["bytes"] = std::string("bad \xff utf8");
  const std::string o = fdpe::runtime::text_line(odd, false);  // must not throw on invalid UTF-8
  EXPECT_NE(o.find(" detail=\"two\\nlines\""), std::string::npos) << o;  // escaped: still one line
  EXPECT_EQ(o.find('\n'), std::string::npos) << o;
  const std::string c = fdpe::runtime::text_line(line, true);
  EXPECT_NE(c.find("\033[33mWARN \033[0m"), std::string::npos) << c;  // yellow on a terminal
  auto no_agent = line;
  no_agent["agent"] = nullptr;
  EXPECT_NE(fdpe::runtime::text_line(no_agent, false).find(" fdpe-agent peer_lost"), std::string::npos);
}

TEST(LogFormat, ALogFileGetsEveryLineAsJsonWhateverTheFormat) {
  const auto path = std::filesystem::temp_directory_path() / ("fdpe-logfile-" + std::to_string(getpid()) + ".log");
  fdpe::runtime::init_logging("fdpe-test", 4, "info", "text");
  fdpe::runtime::add_log_file(path.string());
  fdpe::runtime::log_info("to_file", {{"k", 1}});
  fdpe::runtime::log_debug("below_the_level");
  std::ifstream f(path);
  std::string line, extra;
  ASSERT_TRUE(std::getline(f, line));
  EXPECT_FALSE(std::getline(f, extra)) << extra;
  const auto j = nlohmann::json::parse(line);
  EXPECT_EQ(j["event"], "to_file");
  EXPECT_EQ(j["service"], "fdpe-test");
  EXPECT_EQ(j["agent"], 4);
  EXPECT_EQ(j["k"], 1);
  std::filesystem::remove(path);
}

// Which build is running: the first line a service writes carries its version and commit, and
// only the first (and the first of a log file it adds).
TEST(LogFormat, TheFirstLineOfAServiceNamesItsBuildAndOnlyTheFirst) {
  fdpe::runtime::init_logging("test-runtime", 2, "info", "json");
  testing::internal::CaptureStderr();
  fdpe::runtime::log_info("first");
  fdpe::runtime::log_info("second");
  std::istringstream lines(testing::internal::GetCapturedStderr());
  std::string a, b;
  ASSERT_TRUE(std::getline(lines, a));
  ASSERT_TRUE(std::getline(lines, b));
  const auto ja = nlohmann::json::parse(a), jb = nlohmann::json::parse(b);
  EXPECT_EQ(ja["event"], "first");
  EXPECT_EQ(ja["version"], fdpe::version());
  EXPECT_EQ(ja["commit"], fdpe::commit());
  EXPECT_FALSE(jb.contains("version")) << b;
  EXPECT_FALSE(jb.contains("commit")) << b;
  const auto path = std::filesystem::temp_directory_path() / ("fdpe-first-line-" + std::to_string(getpid()) + ".log");
  fdpe::runtime::add_log_file(path.string());
  testing::internal::CaptureStderr();
  fdpe::runtime::log_info("third");
  fdpe::runtime::log_info("fourth");
  (void)testing::internal::GetCapturedStderr();
  std::ifstream f(path);
  std::string c, d;
  ASSERT_TRUE(std::getline(f, c));
  ASSERT_TRUE(std::getline(f, d));
  EXPECT_EQ(nlohmann::json::parse(c)["version"], fdpe::version()) << c;
  EXPECT_FALSE(nlohmann::json::parse(d).contains("version")) << d;
  std::filesystem::remove(path);
}

TEST(LogFormat, AutoIsJsonOffATerminalAndTextIsText) {
  for (const std::string format : {"auto", "json", "text"}) {
    fdpe::runtime::init_logging("test-runtime", 7, "info", format);
    testing::internal::CaptureStderr();  // a pipe, not a terminal
    fdpe::runtime::log_info("probe", {{"x", 1}});
    const std::string out = testing::internal::GetCapturedStderr();
    if (format == "text") {
      // The first line after init_logging also names the build (commit=..., version=...).
      EXPECT_NE(out.find("INFO  test-runtime[7] probe commit="), std::string::npos) << out;
      EXPECT_NE(out.find(" x=1"), std::string::npos) << out;
      EXPECT_EQ(out.find('{'), std::string::npos) << out;
    } else {
      const auto j = nlohmann::json::parse(out);  // one JSON object
      EXPECT_EQ(j["event"], "probe") << format;
      EXPECT_EQ(j["agent"], 7);
    }
  }
  fdpe::runtime::init_logging("test-runtime", -1, "info", "auto");
}
