#pragma once
// Child processes: the one way FDPE spawns, waits for and stops a program (gnuplot for Figure 1,
// the processes of the integration tests, ...). posix_spawn underneath, a Linux pidfd for waits
// with a deadline, and a destructor that never leaves a running child behind.
//
// Exit codes follow one convention everywhere: WEXITSTATUS for a child that exited, 128 + the
// signal number for a child that a signal terminated (what a shell reports as $?).
#include <sys/types.h>

#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace fdpe::runtime {

/// What to run and how. Defaults written next to the fields.
struct SpawnOptions {
  std::vector<std::string> argv;  ///< argv[0] is the program (a path unless search_path); not empty
  bool search_path = false;       ///< look argv[0] up on the parent's PATH (posix_spawnp)
  /// Extra "KEY=VALUE" entries. Each replaces the parent's KEY (every copy of it) or is added;
  /// the rest of the parent's environment is inherited. PATH lookup (search_path) uses the
  /// parent's PATH, not one set here.
  std::vector<std::string> env;
  std::string stdin_path = "/dev/null";  ///< opened read-only as stdin; empty = inherit
  std::string stdout_path;               ///< created (mode 0644) as stdout; empty = inherit
  std::string stderr_path;               ///< created (mode 0644) as stderr; empty = inherit
  bool stderr_to_stdout = false;         ///< stderr is a copy of the child's stdout (2>&1)
  bool append = false;                   ///< open stdout_path/stderr_path with O_APPEND, not O_TRUNC
  /// The child's working folder; empty = the parent's. Redirection paths are opened in the
  /// parent's folder; a relative argv[0] is looked up in `cwd` (give an absolute one). A folder
  /// that cannot be entered fails spawn() like a missing program.
  std::string cwd;
  /// The child starts with an empty signal mask and default dispositions for SIGINT, SIGTERM,
  /// SIGCHLD, SIGPIPE, SIGUSR1 and SIGUSR2, even if the calling thread blocks or the process
  /// ignores them (e.g. runtime::StopSignals blocks SIGINT/SIGTERM). false = inherit both.
  bool reset_signals = true;
  bool kill_on_destroy = true;  ///< the destructor SIGKILLs and reaps a child still running
};

/// The exit code of a waitpid() status: WEXITSTATUS(status) if the child exited, 128 + WTERMSIG
/// if a signal terminated it, -1 for anything else (a stopped/continued report, which waitpid
/// without WUNTRACED/WCONTINUED never returns).
int exit_code_from_status(int wait_status);

/// One child process, owned: it is reaped by this object and by nothing else.
///
/// The child is reaped at most once, by poll(), wait_for(), wait(), stop(), running() or the
/// destructor; its exit code is then cached. A child already reaped is never signalled again
/// (signal() and stop() do nothing to it), so a recycled PID can never be hit. While a child is
/// not reaped its PID cannot be reused, which is what makes signal() safe.
///
/// REQUIRES: nothing else in the process reaps this child: no wait()/waitpid(-1, ...) loop and
/// SIGCHLD not set to SIG_IGN (the kernel then reaps children itself). If the child was reaped
/// elsewhere anyway, poll(), wait_for(), wait() and stop() throw std::system_error (ECHILD) and
/// the object counts as finished (never signalled again, exit_code() stays empty).
///
/// Thread safety: none within one object: use a Subprocess from one thread at a time (guard it
/// with a mutex otherwise). Distinct objects are independent, and spawn() may run on several
/// threads at once: every descriptor it opens is close-on-exec, so a concurrent spawn never
/// inherits another's redirections. spawn() reads `environ`: no setenv()/putenv() meanwhile.
///
/// Move-only. A moved-from object holds no child: pid() is -1, pidfd() -1, running() false,
/// signal() does nothing and poll()/wait_for()/wait()/stop() throw std::logic_error.
class Subprocess {
 public:
  /// Starts opts.argv with the redirections, environment and signal set-up of `opts`. Returns
  /// once the child runs the program (posix_spawn's vfork semantics), so a failed exec is
  /// reported here and not as an exit status: a missing or non-executable program throws.
  /// posix_spawnp (search_path) may instead, on C libraries other than glibc >= 2.24, start a
  /// child that exits with status 127 when the program is not found: callers that explain
  /// failures should treat exit code 127 as "is it installed?".
  /// Throws std::invalid_argument for an empty argv, an env entry without '=', or stderr_path
  /// together with stderr_to_stdout; std::system_error (a std::runtime_error) when a redirection
  /// cannot be opened or the program cannot be started. code() is the errno value and what() is
  /// one line: "cannot start <argv0>: <strerror>", or "cannot start <argv0>: <path>: <strerror>"
  /// for a redirection. No child is left behind on any error.
  static Subprocess spawn(const SpawnOptions& opts);

  /// Runs fn in a forked child of this process (no exec), for work that must not be able to take
  /// the caller down: a library that may crash on hostile input. The child starts with the signal
  /// set-up of SpawnOptions::reset_signals, runs fn and exits with its return value (1 when it
  /// throws; it never returns into the caller's code). `name` names it in messages.
  /// REQUIRES: the child needs nothing another thread holds (locks, half-written state): only
  /// what fn touches itself. glibc's malloc is safe to use in it.
  /// Throws std::system_error when fork fails.
  static Subprocess fork_call(const std::string& name, const std::function<int()>& fn);

  ~Subprocess();  ///< kill_on_destroy and still running: SIGKILL, then reap. Never throws.
  Subprocess(Subprocess&& other) noexcept;
  Subprocess& operator=(Subprocess&& other) noexcept;  ///< disposes of the current child first, as the destructor
  Subprocess(const Subprocess&) = delete;
  Subprocess& operator=(const Subprocess&) = delete;

  /// The child's PID (valid as long as this object has not reaped it), -1 when moved from.
  pid_t pid() const;
  /// A pidfd (pidfd_open) that becomes readable (POLLIN) when the child exits, so a caller can
  /// poll() several children at once; reap with poll() afterwards. -1 if the kernel refused
  /// pidfd_open (before Linux 5.3, or seccomp). Owned by this object (close-on-exec): do not close it.
  int pidfd() const;

  /// Non-blocking reap: the exit code once the child has exited, nullopt while it runs.
  std::optional<int> poll();
  /// Blocks until the child exits or timeout_s passes (<= 0: check once): the exit code, or
  /// nullopt on timeout, the child then still running. The wait is a poll() on the pidfd; only
  /// when there is no pidfd does it fall back to waitpid(WNOHANG) with a 1..50 ms backoff.
  std::optional<int> wait_for(double timeout_s);
  /// Blocks until the child exits: its exit code.
  int wait();
  /// Sends `sig` to a child not yet reaped; does nothing once it has been reaped.
  void signal(int sig);
  /// Whether the child still runs (reaps it if it has exited). Never throws.
  bool running();
  /// SIGTERM, up to grace_s for the child to exit, then SIGKILL and reap. Returns the exit code
  /// (128 + SIGKILL when it had to be killed); at once if the child has already exited.
  int stop(double grace_s);

  /// The cached exit code once reaped, else nullopt. Does not reap.
  std::optional<int> exit_code() const;
  /// Once reaped: whether a signal terminated the child (exit code 128 + signal), as opposed
  /// to an exit with a status above 128.
  bool signalled() const;

 private:
  Subprocess() = default;
  void dispose() noexcept;
  void require_child(const char* what) const;
  void record(int wait_status);
  [[noreturn]] void lost(int err);

  pid_t pid_ = -1;
  int pidfd_ = -1;
  bool reaped_ = false;  // by this object, or lost to someone else's waitpid
  bool signalled_ = false;
  bool kill_on_destroy_ = true;
  std::optional<int> code_;
  std::string name_;  // argv[0], for messages
};

}  // namespace fdpe::runtime
