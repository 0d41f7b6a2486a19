#include "swarm_app.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>

#include "fdpe/dds/participant.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/sim/scenario.hpp"
#include "fdpe/sim/simulator.hpp"

extern char** environ;

namespace fdpe::services {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

struct Child {
  std::string name;
  int agent = -1;  ///< -1 for the data generator
  pid_t pid = -1;
  bool running = false;
  int code = -1;
  fs::path log;
};

fs::path self_dir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::current_path() : exe.parent_path();
}

/// A child that ended because the launcher stopped it: its own "stopped" code, or killed by the
/// SIGTERM/SIGKILL the launcher sent (before its handler was installed, or on a second signal).
bool stopped_by_launcher(int code) {
  return code == runtime::kExitStopped || code == 128 + SIGTERM || code == 128 + SIGKILL;
}

/// The sibling executable: next to fdpe-swarm (installed layout) or in ../<subdir>/ (build tree).
std::string find_binary(const std::string& given, const std::string& name, const std::string& subdir) {
  if (!given.empty()) {
    std::error_code ec;
    if (!fs::is_regular_file(given, ec))
      throw config::ConfigError("--" + subdir + "-bin " + given + ": not an executable file (not a regular file)");
    if (::access(given.c_str(), X_OK) != 0)
      throw config::ConfigError("--" + subdir + "-bin " + given + ": not an executable file (" + std::strerror(errno) + ")");
    return given;
  }
  const fs::path dir = self_dir();
  for (const fs::path& p : {dir / name, dir / ".." / subdir / name})
    if (fs::exists(p)) return fs::weakly_canonical(p).string();
  throw std::runtime_error("cannot find " + name + " next to fdpe-swarm (" + dir.string() + "); pass --" + subdir +
                           "-bin");
}

pid_t spawn(const std::vector<std::string>& argv, const fs::path& log) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&fa, STDOUT_FILENO, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, STDOUT_FILENO, STDERR_FILENO);
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  sigset_t none, dflt;
  sigemptyset(&none);
  sigemptyset(&dflt);
  sigaddset(&dflt, SIGINT);
  sigaddset(&dflt, SIGTERM);
  sigaddset(&dflt, SIGCHLD);
  posix_spawnattr_setsigmask(&attr, &none);  // the launcher blocks these; its children must not
  posix_spawnattr_setsigdefault(&attr, &dflt);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, argv[0].c_str(), &fa, &attr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  posix_spawnattr_destroy(&attr);
  if (rc != 0) throw std::runtime_error("cannot start " + argv[0] + ": " + std::strerror(rc));
  return pid;
}

std::string last_line(const fs::path& p) {
  std::ifstream f(p);
  std::string line, last;
  while (std::getline(f, line))
    if (!line.empty()) last = line;
  return last;
}

/// Agent k's results file, decoded.
struct AgentResult {
  struct Run {
    std::string name;
    std::vector<Eigen::VectorXd> theta_per_epoch;
    bool diverged = false;
    std::string error;
    double iterations_per_s = 0.0;
  };
  std::vector<Run> runs;
  int writer_matched = -1, reader_matched = -1, degree = -1;
};

AgentResult read_agent_result(const fs::path& p) {
  std::ifstream f(p);
  if (!f) throw std::runtime_error(p.string() + ": missing (the agent did not finish)");
  const auto j = nlohmann::json::parse(f);
  AgentResult a;
  a.writer_matched = j.at("writer_matched").get<int>();
  a.reader_matched = j.at("reader_matched").get<int>();
  a.degree = j.at("degree").get<int>();
  for (const auto& jr : j.at("runs")) {
    AgentResult::Run r;
    r.name = jr.at("name").get<std::string>();
    r.diverged = jr.at("diverged").get<bool>();
    r.error = jr.at("error").get<std::string>();
    r.iterations_per_s = jr.at("iterations_per_s").get<double>();
    for (const auto& th : jr.at("theta_hex_per_epoch")) {
      Eigen::VectorXd v(static_cast<Eigen::Index>(th.size()));
      for (std::size_t m = 0; m < th.size(); ++m)
        v(static_cast<Eigen::Index>(m)) = report::double_from_hex(th[m].get<std::string>());
      r.theta_per_epoch.push_back(std::move(v));
    }
    a.runs.push_back(std::move(r));
  }
  return a;
}

bool same_bits(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  if (a.size() != b.size()) return false;
  for (Eigen::Index i = 0; i < a.size(); ++i)
    if (report::double_hex(a(i)) != report::double_hex(b(i))) return false;
  return true;
}

}  // namespace

SwarmApp::SwarmApp(config::Config cfg, SwarmOptions opts) : cfg_(std::move(cfg)), opts_(std::move(opts)) {
  if (!opts_.results_dir.empty()) cfg_.output.dir = opts_.results_dir;
  config::check_dds_files(cfg_);
}

int SwarmApp::run() {
  // Signals are handled synchronously in the wait loop below; block them before any thread exists.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGCHLD);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);

  const int K = cfg_.swarm.agents;
  const sim::Scenario sc = sim::build_scenario(cfg_);  // validates the config before anything starts
  const fs::path out = cfg_.output.dir;
  const fs::path logs = out / "logs";
  const std::string agent_bin = find_binary(opts_.agent_bin, "fdpe-agent", "agent");  // before touching `out`
  const std::string datagen_bin = find_binary(opts_.datagen_bin, "fdpe-datagen", "datagen");
  fs::create_directories(logs);
  fs::remove_all(out / "agents");
  const int pid_base = opts_.participant_id_base >= 0 ? opts_.participant_id_base : (K + 2 > 90 ? 0 : -1);

  std::vector<Child> children;
  // If start-up fails half-way (a spawn or the monitor participant throws), the processes already
  // started must not be left behind: stop them, wait for them, then report the error.
  struct StartGuard {
    std::vector<Child>& children;
    bool armed = true;
    ~StartGuard() {
      if (!armed) return;
      std::vector<std::string> names;
      for (auto& c : children)
        if (c.running) {
          ::kill(c.pid, SIGTERM);
          names.push_back(c.name);
        }
      const auto deadline = Clock::now() + std::chrono::seconds(10);
      for (auto& c : children) {
        while (c.running) {
          int st = 0;
          const pid_t p = ::waitpid(c.pid, &st, WNOHANG);
          if (p == c.pid || p < 0) {
            c.running = false;
          } else if (Clock::now() > deadline) {
            ::kill(c.pid, SIGKILL);
            ::waitpid(c.pid, &st, 0);
            c.running = false;
          } else {
            timespec ts{0, 10000000};  // poll backoff while the child shuts down
            nanosleep(&ts, nullptr);
          }
        }
      }
      try {
        runtime::log_warn("start_failed", {{"stopped", names}});  // every one of them has been reaped
      } catch (...) {  // a destructor during unwinding must not throw
      }
    }
  } start_guard{children};
  auto launch = [&](Child c, std::vector<std::string> argv) {
    c.pid = spawn(argv, c.log);
    c.running = true;
    children.push_back(std::move(c));
  };
  std::vector<std::string> common = {"--config", opts_.config_path, "--out", out.string()};
  {
    Child c;
    c.name = "fdpe-datagen";
    c.log = logs / "datagen.log";
    std::vector<std::string> argv = {datagen_bin};
    argv.insert(argv.end(), common.begin(), common.end());
    if (pid_base >= 0) argv.insert(argv.end(), {"--participant-id", std::to_string(pid_base)});
    launch(c, argv);
  }
  for (int k = 0; k < K; ++k) {
    Child c;
    c.name = "fdpe-agent " + std::to_string(k);
    c.agent = k;
    c.log = logs / ("agent-" + std::to_string(k) + ".log");
    std::vector<std::string> argv = {agent_bin, "--id", std::to_string(k)};
    argv.insert(argv.end(), common.begin(), common.end());
    if (pid_base >= 0) argv.insert(argv.end(), {"--participant-id", std::to_string(pid_base + 2 + k)});
    launch(c, argv);
  }
  runtime::log_info("swarm_started", {{"agents", K}, {"logs", logs.string()}, {"domain", cfg_.dds.domain}});
  std::printf("fdpe-swarm: started fdpe-datagen and %d agents on DDS domain %d (logs in %s/)\n", K, cfg_.dds.domain,
              logs.c_str());
  std::fflush(stdout);

  dds::Participant monitor(cfg_.dds, "fdpe-swarm-monitor", pid_base >= 0 ? pid_base + 1 : -1);
  dds::StatusSubscriber statuses(monitor, cfg_.dds, cfg_.swarm.run_id);

  const bool tty = opts_.progress && isatty(STDOUT_FILENO);
  auto last_print = Clock::now();
  int signals_seen = 0;
  bool failed = false;
  auto running_count = [&] {
    int n = 0;
    for (const auto& c : children) n += c.running ? 1 : 0;
    return n;
  };
  auto signal_all = [&](int sig) {
    for (auto& c : children)
      if (c.running) ::kill(c.pid, sig);
  };
  // What the launcher waits for, every 10 x dds.log_interval_s (at least 10 s): the progress line
  // shows the details; this line is for logs and for runs with --no-progress.
  const auto log_interval = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(std::max(10 * cfg_.dds.log_interval_s, 10.0)));
  auto next_waiting_log = Clock::now() + log_interval;
  while (running_count() > 0) {
    timespec ts{0, 250000000};
    siginfo_t info;
    const int sig = sigtimedwait(&set, &info, &ts);
    if (sig == SIGINT || sig == SIGTERM) {
      ++signals_seen;
      runtime::log_warn("signal", {{"signal", sig}, {"action", signals_seen == 1 ? "forwarding SIGTERM" : "SIGKILL"}});
      signal_all(signals_seen == 1 ? SIGTERM : SIGKILL);
    }
    for (;;) {  // reap every child that exited
      int st = 0;
      const pid_t p = ::waitpid(-1, &st, WNOHANG);
      if (p <= 0) break;
      for (auto& c : children)
        if (c.pid == p && c.running) {
          c.running = false;
          c.code = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
          if (stopped_by_launcher(c.code) && (signals_seen > 0 || failed)) {
            runtime::log_info("process_stopped", {{"process", c.name}, {"exit_code", c.code}});
          } else if (c.code != 0) {
            runtime::log_error("process_failed", {{"process", c.name}, {"exit_code", c.code}, {"log", c.log.string()}});
            if (!failed && signals_seen == 0) {
              // Fail fast: the rest would only wait for the missing peer until their timeouts.
              failed = true;
              signal_all(SIGTERM);
            }
          }
        }
    }
    const auto now = Clock::now();
    if (now >= next_waiting_log) {
      next_waiting_log = now + log_interval;
      std::vector<std::string> names;
      for (const auto& c : children)
        if (c.running && names.size() < 20) names.push_back(c.name);
      runtime::log_info("waiting", {{"for", "processes"}, {"running", running_count()}, {"first_running", names}});
    }
    if (opts_.progress && now - last_print > std::chrono::milliseconds(tty ? 250 : 2000)) {
      last_print = now;
      const auto& m = statuses.latest();
      std::int64_t slow_run = std::numeric_limits<std::int64_t>::max(), slow_epoch = 0;
      int slow_agent = -1, reporting = 0;
      double err = 0.0;
      int err_n = 0;
      for (const auto& [k, s] : m) {
        ++reporting;
        const std::int64_t key = static_cast<std::int64_t>(s.run) * (1LL << 40) + s.epoch;
        if (key < slow_run) {
          slow_run = key;
          slow_agent = k;
          slow_epoch = s.epoch;
        }
        if (std::isfinite(s.sq_emp_error)) {
          err += s.sq_emp_error;
          ++err_n;
        }
      }
      std::string run_name = "-";
      if (slow_agent >= 0) {
        const auto r = m.at(slow_agent).run;
        if (r < cfg_.algorithm.runs.size()) run_name = cfg_.algorithm.runs[r].name;
      }
      char line[256];
      std::snprintf(line, sizeof line, "[%s] slowest agent %d at epoch %lld/%lld, mean sq_emp_error %.3e, %d/%d agents reporting, %d processes running",
                    run_name.c_str(), slow_agent, static_cast<long long>(slow_epoch),
                    static_cast<long long>(cfg_.algorithm.epochs), err_n ? err / err_n : std::nan(""), reporting, K,
                    running_count());
      if (tty)
        std::printf("\r\033[K%s", line);
      else
        std::printf("%s\n", line);
      std::fflush(stdout);
    }
  }
  start_guard.armed = false;  // every child has been reaped
  if (tty) std::printf("\n");

  // ---- gather -------------------------------------------------------------------------------
  bool all_ok = true;
  bool child_failed = false;  // a failure of its own, not a stop the launcher asked for
  for (const auto& c : children)
    if (c.code != 0) {
      all_ok = false;
      if (stopped_by_launcher(c.code) && signals_seen > 0) continue;  // stopped on request
      child_failed = true;
      std::printf("  %s exited %d; last log line: %s\n", c.name.c_str(), c.code, last_line(c.log).c_str());
    }
  std::vector<AgentResult> agents;
  for (int k = 0; k < K; ++k) {
    try {
      agents.push_back(read_agent_result(out / "agents" / ("agent-" + std::to_string(k) + ".json")));
    } catch (const std::exception& e) {
      std::printf("  agent %d: %s\n", k, e.what());
      all_ok = false;
      agents.emplace_back();
    }
  }
  std::vector<sim::RunResult> results;
  nlohmann::json extra;
  extra["launcher"] = "fdpe-swarm";
  extra["exit_codes"] = nlohmann::json::object();
  for (const auto& c : children) extra["exit_codes"][c.name] = c.code;
  int matched_ok = 0;
  for (int k = 0; k < K; ++k) {
    const auto& a = agents[static_cast<std::size_t>(k)];
    matched_ok += (a.degree >= 0 && a.writer_matched == a.degree && a.reader_matched == a.degree) ? 1 : 0;
  }
  extra["agents_matched_exactly_their_degree"] = matched_ok;
  for (std::size_t r = 0; r < cfg_.algorithm.runs.size(); ++r) {
    sim::RunResult rr;
    rr.name = cfg_.algorithm.runs[r].name;
    rr.kind = cfg_.algorithm.runs[r].kind;
    std::size_t epochs = std::numeric_limits<std::size_t>::max();
    double rate = 0.0;
    for (const auto& a : agents) {
      if (a.runs.size() <= r) {
        epochs = 0;
        continue;
      }
      epochs = std::min(epochs, a.runs[r].theta_per_epoch.size());
      rr.diverged = rr.diverged || a.runs[r].diverged;
      if (a.runs[r].diverged && rr.error.empty()) rr.error = a.runs[r].error;
      rate += a.runs[r].iterations_per_s / K;
    }
    if (epochs == 0 || epochs == std::numeric_limits<std::size_t>::max()) continue;
    for (std::size_t e = 0; e < epochs; ++e) {
      std::vector<Eigen::VectorXd> th;
      for (const auto& a : agents) th.push_back(a.runs[r].theta_per_epoch[e]);
      rr.curve.push_back(sim::epoch_metrics(static_cast<std::int64_t>(e), th, sc.theta_o, sc.empirical.theta));
    }
    for (const auto& a : agents) rr.final_theta.push_back(a.runs[r].theta_per_epoch[epochs - 1]);
    extra["iterations_per_s"][rr.name] = rate;
    results.push_back(std::move(rr));
  }

  // ---- bit-for-bit check against the in-process simulator -------------------------------------
  bool identical = true;
  if (opts_.compare_with_simulator && all_ok) {
    for (std::size_t r = 0; r < results.size(); ++r) {
      const auto ref = sim::run_simulation(sc, cfg_, cfg_.algorithm.runs[r], static_cast<std::uint32_t>(r));
      int mismatched = 0;
      for (int k = 0; k < K; ++k)
        mismatched += same_bits(ref.final_theta[static_cast<std::size_t>(k)],
                                results[r].final_theta[static_cast<std::size_t>(k)])
                          ? 0
                          : 1;
      extra["bit_identical_to_simulator"][results[r].name] = mismatched == 0;
      identical = identical && mismatched == 0;
      if (mismatched) runtime::log_error("simulator_mismatch", {{"run", results[r].name}, {"agents_differing", mismatched}});
    }
  }

  config::Config report_cfg = cfg_;
  report_cfg.output.export_dataset = false;  // fdpe-datagen already wrote dataset/
  report::ReportContext ctx = report::make_report_context(report_cfg, sc);
  ctx.scenario = nullptr;
  ctx.extra = extra;
  std::string plot_error;
  report::write_results(out, ctx, results, &plot_error);
  if (!plot_error.empty()) runtime::log_warn("plot_failed", {{"error", plot_error}});

  std::printf("FDPE swarm: %d agent processes + fdpe-datagen, %zu edges; %d/%d writers matched exactly their degree\n",
              K, sc.net.graph.edges().size(), matched_ok, K);
  std::printf("  %-16s %8s %14s %14s %14s %12s %s\n", "algorithm", "epochs", "sq_emp_error", "sq_error", "disagreement",
              "iter/s/agent", opts_.compare_with_simulator ? "same bits as fdpe-sim" : "");
  for (const auto& r : results) {
    const auto& m = r.curve.back();
    const bool same = extra.contains("bit_identical_to_simulator") && extra["bit_identical_to_simulator"].value(r.name, false);
    std::printf("  %-16s %8lld %14.4e %14.4e %14.4e %12.0f %s%s\n", r.name.c_str(), static_cast<long long>(m.epoch),
                m.sq_emp_error, m.sq_error, m.disagreement, extra["iterations_per_s"].value(r.name, 0.0),
                !opts_.compare_with_simulator || !all_ok ? "" : same ? "yes" : "NO",
                r.diverged ? "  DIVERGED" : "");
  }
  std::printf("Results in %s/ (summary.json, final_theta.csv, curves/, %sdataset/, agents/, logs/)\n", out.c_str(),
              plot_error.empty() && cfg_.output.plot ? "figure1.png, " : "");
  std::fflush(stdout);
  if (child_failed) return runtime::kExitChildFailed;
  if (signals_seen > 0 && !all_ok) return runtime::kExitStopped;
  if (!all_ok) return runtime::kExitChildFailed;
  return identical ? runtime::kExitOk : runtime::kExitError;
}

}  // namespace fdpe::services
