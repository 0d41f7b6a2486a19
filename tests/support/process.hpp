#pragma once
// Child processes for integration tests: fdpe::runtime::Subprocess with stdout/stderr to files,
// a wait with a deadline (on the child's pidfd, not a fixed sleep), and a kill on destruction so
// a failing test never leaves processes behind. Every deadline here is multiplied by
// time_scale() (slower sanitizer builds, docs/sanitizers.md).
#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "fdpe/runtime/subprocess.hpp"

// The build's default time scale (CMake FDPE_TEST_TIME_SCALE: 1, or more in sanitizer builds).
#ifndef FDPE_TEST_TIME_SCALE_DEFAULT
#define FDPE_TEST_TIME_SCALE_DEFAULT 1
#endif

namespace fdpe::test {

/// How many times slower than a plain build this one runs: the environment's FDPE_TEST_TIME_SCALE
/// (a number > 0), else the build's default. Process::wait and wait_until multiply their deadlines
/// by it, and so do the helpers that write service timeouts into test configs.
/// Throws std::runtime_error on a malformed FDPE_TEST_TIME_SCALE.
inline double time_scale() {
  static const double scale = [] {
    const char* e = std::getenv("FDPE_TEST_TIME_SCALE");
    if (e == nullptr || *e == '\0') return static_cast<double>(FDPE_TEST_TIME_SCALE_DEFAULT);
    char* end = nullptr;
    const double v = std::strtod(e, &end);
    if (*end != '\0' || !(v > 0))
      throw std::runtime_error("FDPE_TEST_TIME_SCALE must be a number > 0 (got \"" + std::string(e) + "\")");
    return v;
  }();
  return scale;
}

/// seconds, scaled by time_scale().
inline double scaled(double seconds) { return seconds * time_scale(); }

class Process {
 public:
  /// Starts argv (argv[0] a path) with stdin from /dev/null, stdout into out_path and stderr into
  /// err_path (both truncated), and extra_env ("KEY=VALUE", overriding the parent's KEY).
  /// Throws std::runtime_error ("cannot start <argv0>: <reason>").
  Process(const std::vector<std::string>& argv, const std::string& out_path, const std::string& err_path,
          const std::vector<std::string>& extra_env = {})
      : child_(runtime::Subprocess::spawn(options(argv, out_path, err_path, extra_env))),
        out_(out_path),
        err_(err_path) {}

  pid_t pid() const { return child_.pid(); }
  void signal(int sig) { child_.signal(sig); }

  /// Waits until the child exits or the deadline (timeout_s x time_scale()) passes. Returns the exit
  /// code, 128+signal for a signalled child, or -1 on timeout (the child is then killed; later
  /// calls return -1 too).
  int wait(double timeout_s) {
    if (timed_out_) return -1;
    if (const auto code = child_.wait_for(scaled(timeout_s))) return *code;
    child_.signal(SIGKILL);
    child_.wait();
    timed_out_ = true;
    return -1;
  }
  bool running() { return child_.running(); }
  std::string out() const { return slurp(out_); }
  std::string err() const { return slurp(err_); }

  static std::string slurp(const std::string& path) {
    std::ifstream f(path);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
  }

 private:
  static runtime::SpawnOptions options(const std::vector<std::string>& argv, const std::string& out_path,
                                       const std::string& err_path, const std::vector<std::string>& extra_env) {
    runtime::SpawnOptions o;
    o.argv = argv;
    o.env = extra_env;
    o.stdout_path = out_path;
    o.stderr_path = err_path;
    return o;
  }

  runtime::Subprocess child_;  // kill_on_destroy: SIGKILLed and reaped if still running
  bool timed_out_ = false;
  std::string out_, err_;
};

/// Polls cond() with a short backoff until it holds or the deadline (timeout_s x time_scale())
/// passes.
template <typename F>
bool wait_until(F cond, double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(scaled(timeout_s));
  auto backoff = std::chrono::milliseconds(1);
  while (!cond()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(backoff);  // poll backoff between checks of the condition
    backoff = std::min(backoff * 2, std::chrono::milliseconds(50));
  }
  return true;
}

/// A DDS domain id that no other test process on this host holds: an exclusive flock on
/// /tmp/fdpe-dds-domain-<d>.lock, kept until this process exits (the fd is never closed), so
/// parallel ctest runs never share a domain. The search starts at a PID-derived domain (plus
/// `salt`); each call takes a further domain. Domains 100..219 keep every port below 65535.
inline int unique_domain(int salt = 0) {
  constexpr int kFirst = 100, kCount = 120;
  const int start = static_cast<int>((static_cast<unsigned>(getpid()) + static_cast<unsigned>(salt)) % kCount);
  for (int i = 0; i < kCount; ++i) {
    const int d = kFirst + (start + i) % kCount;
    const std::string path = "/tmp/fdpe-dds-domain-" + std::to_string(d) + ".lock";
    const int fd = ::open(path.c_str(), O_RDONLY | O_CREAT | O_CLOEXEC, 0666);  // flock needs no write access
    if (fd < 0) continue;
    if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return d;  // the lock lives as long as this process
    ::close(fd);
  }
  throw std::runtime_error("no free DDS test domain in 100..219 (all locked by other test processes)");
}

/// How far an agent's log says it got: the largest run_index x epochs + epoch of its `epoch`
/// lines (the epochs computed over all runs so far, when each run has `epochs` epochs), 0 when
/// none. Counting the lines would not do: agent.epoch_log_interval_s leaves most epochs unlogged.
inline long long epochs_reached(const std::string& log_text) {
  long long best = 0;
  std::istringstream in(log_text);
  for (std::string line; std::getline(in, line);) {
    if (line.find("\"event\":\"epoch\"") == std::string::npos) continue;
    auto number = [&](const std::string& key) -> long long {
      const auto at = line.find("\"" + key + "\":");
      return at == std::string::npos ? -1 : std::atoll(line.c_str() + at + key.size() + 3);
    };
    const long long e = number("epoch"), E = number("epochs"), r = number("run_index");
    if (e >= 0 && E >= 0 && r >= 0) best = std::max(best, r * E + e);
  }
  return best;
}

}  // namespace fdpe::test
