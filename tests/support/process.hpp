#pragma once
// Child processes for integration tests: spawn with stdout/stderr to files, wait with a deadline
// (polling waitpid with a short backoff; the wait is on the child's exit, not a fixed sleep),
// and kill on destruction so a failing test never leaves processes behind.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/file.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace fdpe::test {

class Process {
 public:
  Process(const std::vector<std::string>& argv, const std::string& out_path, const std::string& err_path,
          const std::vector<std::string>& extra_env = {})
      : out_(out_path), err_(err_path) {
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&fa, STDERR_FILENO, err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&fa, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    std::vector<std::string> env_store;
    for (char** e = environ; *e; ++e) env_store.emplace_back(*e);
    for (const auto& e : extra_env) env_store.push_back(e);
    std::vector<char*> envp;
    for (auto& e : env_store) envp.push_back(e.data());
    envp.push_back(nullptr);
    const int rc = posix_spawn(&pid_, argv.at(0).c_str(), &fa, nullptr, args.data(), envp.data());
    posix_spawn_file_actions_destroy(&fa);
    if (rc != 0) throw std::runtime_error("cannot spawn " + argv[0]);
  }
  ~Process() {
    if (pid_ > 0 && !exited_) {
      ::kill(pid_, SIGKILL);
      int st;
      ::waitpid(pid_, &st, 0);
    }
  }
  Process(const Process&) = delete;
  Process& operator=(const Process&) = delete;

  pid_t pid() const { return pid_; }
  void signal(int sig) { ::kill(pid_, sig); }

  /// Waits until the child exits or the deadline passes. Returns the exit code, 128+signal for a
  /// signalled child, or -1 on timeout (the child is then killed).
  int wait(double timeout_s) {
    if (exited_) return code_;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    auto backoff = std::chrono::milliseconds(1);
    for (;;) {
      int st = 0;
      const pid_t r = ::waitpid(pid_, &st, WNOHANG);
      if (r == pid_) {
        exited_ = true;
        code_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
        return code_;
      }
      if (std::chrono::steady_clock::now() > deadline) {
        ::kill(pid_, SIGKILL);
        ::waitpid(pid_, &st, 0);
        exited_ = true;
        code_ = -1;
        return code_;
      }
      std::this_thread::sleep_for(backoff);  // poll backoff while waiting for the child's exit
      backoff = std::min(backoff * 2, std::chrono::milliseconds(50));
    }
  }
  bool running() {
    if (exited_) return false;
    int st = 0;
    const pid_t r = ::waitpid(pid_, &st, WNOHANG);
    if (r == pid_) {
      exited_ = true;
      code_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      return false;
    }
    return true;
  }
  std::string out() const { return slurp(out_); }
  std::string err() const { return slurp(err_); }

  static std::string slurp(const std::string& path) {
    std::ifstream f(path);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
  }

 private:
  pid_t pid_ = -1;
  bool exited_ = false;
  int code_ = -1;
  std::string out_, err_;
};

/// Polls cond() with a short backoff until it holds or the deadline passes.
template <typename F>
bool wait_until(F cond, double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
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

}  // namespace fdpe::test
