#include "fdpe/runtime/subprocess.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <climits>
#include <cmath>
#include <stdexcept>
#include <system_error>
#include <thread>
#include <utility>

extern char** environ;

namespace fdpe::runtime {

namespace {

// A descriptor owned by spawn() until the child has its copy.
struct Fd {
  int fd = -1;
  Fd() = default;
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  ~Fd() {
    if (fd >= 0) ::close(fd);
  }
};

[[noreturn]] void throw_errno(int err, const std::string& what) {
  throw std::system_error(err, std::generic_category(), what);
}

// Opens `path` close-on-exec at a descriptor >= 3, so that dup2 onto 0, 1, 2 in the child can
// never overwrite another redirection's source (the parent may have closed its stdin).
void open_redirect(Fd& out, const std::string& path, int flags, const std::string& argv0) {
  int fd = -1;
  do fd = ::open(path.c_str(), flags | O_CLOEXEC, 0644);
  while (fd < 0 && errno == EINTR);
  if (fd < 0) throw_errno(errno, "cannot start " + argv0 + ": " + path);
  if (fd < 3) {
    const int high = ::fcntl(fd, F_DUPFD_CLOEXEC, 3);
    const int err = errno;
    ::close(fd);
    if (high < 0) throw_errno(err, "cannot start " + argv0 + ": " + path);
    fd = high;
  }
  out.fd = fd;
}

std::string env_key(const std::string& entry) { return entry.substr(0, entry.find('=')); }

// RAII for the posix_spawn attribute objects.
struct FileActions {
  posix_spawn_file_actions_t fa;
  bool ok = false;
  FileActions() { ok = posix_spawn_file_actions_init(&fa) == 0; }
  ~FileActions() {
    if (ok) posix_spawn_file_actions_destroy(&fa);
  }
};
struct Attr {
  posix_spawnattr_t attr;
  bool ok = false;
  Attr() { ok = posix_spawnattr_init(&attr) == 0; }
  ~Attr() {
    if (ok) posix_spawnattr_destroy(&attr);
  }
};

int open_pidfd(pid_t pid) {
#ifdef SYS_pidfd_open
  const long fd = ::syscall(SYS_pidfd_open, pid, 0);  // the pidfd is always close-on-exec
  return fd < 0 ? -1 : static_cast<int>(fd);
#else
  (void)pid;
  return -1;
#endif
}

}  // namespace

int exit_code_from_status(int wait_status) {
  if (WIFEXITED(wait_status)) return WEXITSTATUS(wait_status);
  if (WIFSIGNALED(wait_status)) return 128 + WTERMSIG(wait_status);
  return -1;  // stopped/continued: not a final status (waitpid without WUNTRACED never gives one)
}

Subprocess Subprocess::spawn(const SpawnOptions& opts) {
  if (opts.argv.empty() || opts.argv.front().empty())
    throw std::invalid_argument("Subprocess::spawn: argv is empty (argv[0] must name the program)");
  const std::string& argv0 = opts.argv.front();
  if (opts.stderr_to_stdout && !opts.stderr_path.empty())
    throw std::invalid_argument("Subprocess::spawn(" + argv0 + "): stderr_path and stderr_to_stdout are exclusive");
  for (const auto& e : opts.env)
    if (e.find('=') == std::string::npos || e.front() == '=')
      throw std::invalid_argument("Subprocess::spawn(" + argv0 + "): env entry '" + e + "' is not KEY=VALUE");

  const int wflags = O_WRONLY | O_CREAT | (opts.append ? O_APPEND : O_TRUNC);
  Fd in, out, err;
  if (!opts.stdin_path.empty()) open_redirect(in, opts.stdin_path, O_RDONLY, argv0);
  if (!opts.stdout_path.empty()) open_redirect(out, opts.stdout_path, wflags, argv0);
  if (!opts.stderr_path.empty()) open_redirect(err, opts.stderr_path, wflags, argv0);

  FileActions fa;
  if (!fa.ok) throw_errno(ENOMEM, "cannot start " + argv0);
  int rc = 0;
  if (in.fd >= 0 && rc == 0) rc = posix_spawn_file_actions_adddup2(&fa.fa, in.fd, STDIN_FILENO);
  if (out.fd >= 0 && rc == 0) rc = posix_spawn_file_actions_adddup2(&fa.fa, out.fd, STDOUT_FILENO);
  if (err.fd >= 0 && rc == 0) rc = posix_spawn_file_actions_adddup2(&fa.fa, err.fd, STDERR_FILENO);
  if (opts.stderr_to_stdout && rc == 0) rc = posix_spawn_file_actions_adddup2(&fa.fa, STDOUT_FILENO, STDERR_FILENO);
  // After the redirections: relative redirection paths were opened above, in the parent's folder.
  if (!opts.cwd.empty() && rc == 0) rc = posix_spawn_file_actions_addchdir_np(&fa.fa, opts.cwd.c_str());
  if (rc != 0) throw_errno(rc, "cannot start " + argv0);

  Attr attr;
  if (!attr.ok) throw_errno(ENOMEM, "cannot start " + argv0);
  if (opts.reset_signals) {
    sigset_t none, dflt;
    sigemptyset(&none);
    sigemptyset(&dflt);
    for (int s : {SIGINT, SIGTERM, SIGCHLD, SIGPIPE, SIGUSR1, SIGUSR2}) sigaddset(&dflt, s);
    posix_spawnattr_setsigmask(&attr.attr, &none);
    posix_spawnattr_setsigdefault(&attr.attr, &dflt);
    posix_spawnattr_setflags(&attr.attr, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  }

  std::vector<char*> args;
  args.reserve(opts.argv.size() + 1);
  for (const auto& a : opts.argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);

  // The environment: the parent's, with every copy of an overridden key dropped (glibc's getenv
  // returns the first match, so appending alone would not override).
  std::vector<std::string> env_store;
  std::vector<char*> envp;
  char** child_env = environ;
  if (!opts.env.empty()) {
    std::vector<std::string> keys;
    for (const auto& e : opts.env) keys.push_back(env_key(e));
    for (char** e = environ; e != nullptr && *e != nullptr; ++e) {
      std::string entry(*e);
      if (std::find(keys.begin(), keys.end(), env_key(entry)) == keys.end()) env_store.push_back(std::move(entry));
    }
    for (std::size_t i = 0; i < opts.env.size(); ++i) {
      // A key given twice in opts.env: the last one wins.
      if (std::find(keys.begin() + static_cast<std::ptrdiff_t>(i) + 1, keys.end(), keys[i]) == keys.end())
        env_store.push_back(opts.env[i]);
    }
    for (auto& e : env_store) envp.push_back(e.data());
    envp.push_back(nullptr);
    child_env = envp.data();
  }

  pid_t pid = -1;
  rc = opts.search_path ? posix_spawnp(&pid, argv0.c_str(), &fa.fa, &attr.attr, args.data(), child_env)
                        : posix_spawn(&pid, argv0.c_str(), &fa.fa, &attr.attr, args.data(), child_env);
  if (rc != 0) throw_errno(rc, "cannot start " + argv0);

  Subprocess p;
  p.pid_ = pid;
  p.pidfd_ = open_pidfd(pid);  // the child is not reaped yet, so this is the child, even if it already exited
  p.kill_on_destroy_ = opts.kill_on_destroy;
  p.name_ = argv0;
  return p;
}

Subprocess Subprocess::fork_call(const std::string& name, const std::function<int()>& fn) {
  const pid_t pid = ::fork();
  if (pid < 0) throw_errno(errno, "cannot start " + name);
  if (pid == 0) {
    sigset_t none;
    sigemptyset(&none);
    ::sigprocmask(SIG_SETMASK, &none, nullptr);
    for (int s : {SIGINT, SIGTERM, SIGCHLD, SIGPIPE, SIGUSR1, SIGUSR2}) ::signal(s, SIG_DFL);
    int code = 1;
    try {
      code = fn();
    } catch (...) {
      code = 1;
    }
    ::_exit(code);
  }
  Subprocess p;
  p.pid_ = pid;
  p.pidfd_ = open_pidfd(pid);
  p.kill_on_destroy_ = true;
  p.name_ = name;
  return p;
}

Subprocess::~Subprocess() { dispose(); }

Subprocess::Subprocess(Subprocess&& other) noexcept
    : pid_(std::exchange(other.pid_, -1)),
      pidfd_(std::exchange(other.pidfd_, -1)),
      reaped_(std::exchange(other.reaped_, false)),
      signalled_(std::exchange(other.signalled_, false)),
      kill_on_destroy_(other.kill_on_destroy_),
      code_(std::exchange(other.code_, std::nullopt)),
      name_(std::move(other.name_)) {}

Subprocess& Subprocess::operator=(Subprocess&& other) noexcept {
  if (this != &other) {
    dispose();
    pid_ = std::exchange(other.pid_, -1);
    pidfd_ = std::exchange(other.pidfd_, -1);
    reaped_ = std::exchange(other.reaped_, false);
    signalled_ = std::exchange(other.signalled_, false);
    kill_on_destroy_ = other.kill_on_destroy_;
    code_ = std::exchange(other.code_, std::nullopt);
    name_ = std::move(other.name_);
  }
  return *this;
}

void Subprocess::dispose() noexcept {
  if (pid_ > 0 && !reaped_) {
    int st = 0;
    if (kill_on_destroy_) {
      ::kill(pid_, SIGKILL);
      while (::waitpid(pid_, &st, 0) < 0 && errno == EINTR) {
      }
    } else {
      // Left running on purpose; but one that has already exited need not stay a zombie.
      while (::waitpid(pid_, &st, WNOHANG) < 0 && errno == EINTR) {
      }
    }
  }
  if (pidfd_ >= 0) ::close(pidfd_);
  pid_ = -1;
  pidfd_ = -1;
  reaped_ = false;
  code_.reset();
}

void Subprocess::require_child(const char* what) const {
  if (pid_ <= 0) throw std::logic_error(std::string("Subprocess::") + what + " on an object that holds no child");
}

void Subprocess::record(int wait_status) {
  reaped_ = true;
  signalled_ = WIFSIGNALED(wait_status);
  code_ = exit_code_from_status(wait_status);
}

void Subprocess::lost(int err) {
  reaped_ = true;  // whatever happened, this PID is no longer ours to signal
  throw_errno(err, "waitpid on " + name_ + " (pid " + std::to_string(pid_) + ")");
}

pid_t Subprocess::pid() const { return pid_; }
int Subprocess::pidfd() const { return pidfd_; }
std::optional<int> Subprocess::exit_code() const { return code_; }
bool Subprocess::signalled() const { return signalled_; }

std::optional<int> Subprocess::poll() {
  require_child("poll");
  if (reaped_) {
    if (!code_) lost(ECHILD);
    return code_;
  }
  int st = 0;
  pid_t r = 0;
  do r = ::waitpid(pid_, &st, WNOHANG);
  while (r < 0 && errno == EINTR);
  if (r == 0) return std::nullopt;
  if (r < 0) lost(errno);
  record(st);
  return code_;
}

std::optional<int> Subprocess::wait_for(double timeout_s) {
  require_child("wait_for");
  if (auto c = poll()) return c;
  // Clamped so that the deadline cannot overflow the clock (1e9 s is about 31 years).
  const double t = std::isfinite(timeout_s) ? std::clamp(timeout_s, 0.0, 1e9) : (timeout_s > 0 ? 1e9 : 0.0);
  const auto deadline =
      std::chrono::steady_clock::now() + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                             std::chrono::duration<double>(t));
  auto backoff = std::chrono::milliseconds(1);
  for (;;) {
    const auto left = deadline - std::chrono::steady_clock::now();
    if (left <= std::chrono::steady_clock::duration::zero()) return poll();
    if (pidfd_ >= 0) {
      const auto ms = std::chrono::ceil<std::chrono::milliseconds>(left).count();
      pollfd p{pidfd_, POLLIN, 0};
      const int r = ::poll(&p, 1, static_cast<int>(std::min<long long>(ms, INT_MAX)));
      if (r > 0 && (p.revents & POLLNVAL) != 0) {
        pidfd_ = -1;  // closed behind our back (not ours to close again): use the fallback below
      } else if (r < 0 && errno != EINTR && errno != EAGAIN && errno != ENOMEM) {
        ::close(pidfd_);  // an unusable pidfd: carry on with the fallback below
        pidfd_ = -1;
      }
    } else {
      std::this_thread::sleep_for(
          std::min<std::chrono::steady_clock::duration>(backoff, left));  // fallback only: no pidfd to wait on
      backoff = std::min(backoff * 2, std::chrono::milliseconds(50));
    }
    if (auto c = poll()) return c;
  }
}

int Subprocess::wait() {
  require_child("wait");
  if (auto c = poll()) return *c;
  int st = 0;
  pid_t r = 0;
  do r = ::waitpid(pid_, &st, 0);
  while (r < 0 && errno == EINTR);
  if (r < 0) lost(errno);
  record(st);
  return *code_;
}

void Subprocess::signal(int sig) {
  if (pid_ > 0 && !reaped_) ::kill(pid_, sig);
}

bool Subprocess::running() {
  if (pid_ <= 0 || reaped_) return false;
  try {
    return !poll().has_value();
  } catch (const std::system_error&) {
    return false;  // reaped elsewhere: gone either way
  }
}

int Subprocess::stop(double grace_s) {
  require_child("stop");
  if (auto c = poll()) return *c;
  signal(SIGTERM);
  if (auto c = wait_for(grace_s)) return *c;
  signal(SIGKILL);
  return wait();
}

}  // namespace fdpe::runtime
