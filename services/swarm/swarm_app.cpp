#include "swarm_app.hpp"

#include <poll.h>
#include <signal.h>
#include <sys/signalfd.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <sstream>

#include "fdpe/agent/state.hpp"
#include "fdpe/core/rng.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/netlab/netlab.hpp"
#include "fdpe/report/agent_results.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/report/value_file.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/subprocess.hpp"
#include "fdpe/security/security.hpp"
#include "fdpe/problem/dataset.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"

namespace fdpe::services {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_between(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

fs::path self_dir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::current_path() : exe.parent_path();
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

std::string last_line(const fs::path& p) {
  std::ifstream f(p);
  std::string line, last;
  while (std::getline(f, line))
    if (!line.empty()) last = line;
  return last;
}

bool same_bits(const Eigen::VectorXd& a, const std::vector<double>& b) {
  if (static_cast<std::size_t>(a.size()) != b.size()) return false;
  for (Eigen::Index i = 0; i < a.size(); ++i)
    if (report::double_hex(a(i)) != report::double_hex(b[static_cast<std::size_t>(i)])) return false;
  return true;
}

/// Exit codes after which a restart cannot help: a bad config, a divergence, an integrity error
/// (and 5, a clean stop on request).
bool permanent(int code) {
  return code == runtime::kExitBadConfig || code == runtime::kExitDiverged || code == runtime::kExitIntegrity ||
         code == runtime::kExitStopped;
}

/// An agent's status state after it has its data (any state after waiting for it). Agents keep a
/// copy in their state directory, so from then on the data generator is no longer needed.
bool has_data(const std::string& state) { return !state.empty() && state != "waiting_data" && state != "no_data"; }

/// How long a data generator's error exit waits for every agent to report its data before it
/// fails the swarm: status samples trail the generator's own view of the confirmations.
constexpr double kDatagenGraceS = 10.0;

/// One process the launcher runs, restarts and reaps.
struct Child {
  std::string name;
  int agent = -1;  ///< -1 for the data generator and the Discovery Servers
  bool server = false;  ///< a Discovery Server: runs until the launcher stops it
  std::string host;     ///< network namespace (--hosts), "" = this one
  fs::path cwd;         ///< working folder, "" = the launcher's
  std::vector<std::string> argv;
  fs::path log;
  std::optional<runtime::Subprocess> proc;
  bool running = false;
  int code = -1;
  int restarts = 0;
  // Recovery of the last restart: from the death to the first status of a new incarnation past
  // the progress at death (a late sample of the dead process must not count).
  std::optional<Clock::time_point> died_at;
  std::int64_t progress_at_death = -1;
  std::uint64_t incarnation = 0;       ///< of the last status seen from this agent
  std::uint64_t dead_incarnation = 0;  ///< the incarnation that died
  double lost_s = 0.0;
  std::vector<double> recoveries_s;
};

/// Blocks SIGINT/SIGTERM/SIGHUP for the whole process and reads them from a signalfd, so that the
/// launcher's single thread waits on signals and child exits (pidfds) in one poll().
class SignalFd {
 public:
  SignalFd() {
    sigemptyset(&set_);
    sigaddset(&set_, SIGINT);
    sigaddset(&set_, SIGTERM);
    sigaddset(&set_, SIGHUP);  // a closed terminal stops the swarm like Ctrl-C (and removes its hosts)
    pthread_sigmask(SIG_BLOCK, &set_, nullptr);
    fd_ = ::signalfd(-1, &set_, SFD_CLOEXEC | SFD_NONBLOCK);
    if (fd_ < 0) throw std::runtime_error(std::string("signalfd: ") + std::strerror(errno));
  }
  ~SignalFd() { ::close(fd_); }
  SignalFd(const SignalFd&) = delete;
  SignalFd& operator=(const SignalFd&) = delete;
  int fd() const { return fd_; }
  /// The next pending signal, or 0.
  int take() {
    signalfd_siginfo si{};
    return ::read(fd_, &si, sizeof si) == static_cast<ssize_t>(sizeof si) ? static_cast<int>(si.ssi_signo) : 0;
  }

 private:
  sigset_t set_{};
  int fd_ = -1;
};

/// The kill plan of --chaos-kills: who, and at what progress (run * epochs + epoch) of the
/// victim, drawn from the seed; the moment within the epoch is drawn when the point is reached.
struct ChaosPlan {
  struct Kill {
    int agent;
    std::int64_t at_progress;
    double delay_fraction;  ///< of the victim's last epoch duration, after it reached at_progress
  };
  std::vector<Kill> kills;
};

ChaosPlan make_chaos_plan(const SwarmOptions& o, int K, std::int64_t total_progress) {
  ChaosPlan plan;
  core::Rng rng(o.chaos_seed);
  std::vector<int> pool = o.chaos_agents;
  if (pool.empty())
    for (int k = 0; k < K; ++k) pool.push_back(k);
  for (int i = 0; i < o.chaos_kills; ++i) {
    ChaosPlan::Kill k;
    k.agent = pool[static_cast<std::size_t>(rng.below(pool.size()))];
    // Spread over the session, away from its very start and end.
    k.at_progress = static_cast<std::int64_t>(std::floor((0.1 + 0.75 * rng.uniform01()) * static_cast<double>(total_progress)));
    k.delay_fraction = rng.uniform01();
    plan.kills.push_back(k);
  }
  std::sort(plan.kills.begin(), plan.kills.end(), [](const auto& a, const auto& b) { return a.at_progress < b.at_progress; });
  return plan;
}

/// What gather_and_report() found.
struct ResultsCheck {
  bool all_read = true;   ///< every agent's results file was read (and, when strict, is this run's, finished)
  bool identical = true;  ///< every run's final thetas are the simulator's (when compared)
  std::string plot_error;
};

/// Reads the K agents' results files (<out>/agents/agent-<k>.json), compares every run's final
/// thetas with the in-process simulator (when `compare` and `all_ok`: every process finished and
/// every file was read), writes the results folder as fdpe-sim does (summary.json with `extra`,
/// curves, final_theta.csv, Figure 1) and prints the summary table under `title`. `strict`
/// (fdpe-swarm check, results from elsewhere): every file must be of this run_id, say exit code 0
/// and hold every configured run with all its epochs.
ResultsCheck gather_and_report(const config::Config& cfg, const problem::Scenario& sc, const fs::path& out, bool compare,
                               bool all_ok, nlohmann::json extra, const std::string& title, bool strict) {
  const int K = cfg.swarm.agents;
  ResultsCheck out_check;
  std::vector<std::optional<report::AgentResults>> agents(static_cast<std::size_t>(K));
  for (int k = 0; k < K; ++k) {
    try {
      agents[static_cast<std::size_t>(k)] = report::read_agent_results(out / "agents" / ("agent-" + std::to_string(k) + ".json"));
    } catch (const std::exception& e) {
      std::printf("  agent %d: %s\n", k, e.what());
      all_ok = false;
      out_check.all_read = false;
      continue;
    }
    if (!strict) continue;  // `up` knows its children's exit codes and has reported them
    // `check`: results from elsewhere must be this swarm's, finished, with every run.
    const auto& a = *agents[static_cast<std::size_t>(k)];
    std::string problem;
    if (a.run_id != cfg.swarm.run_id)
      problem = "belongs to run_id " + a.run_id + ", not " + cfg.swarm.run_id;
    else if (a.exit_code != 0)
      problem = "says exit code " + std::to_string(a.exit_code) + " (not finished)";
    else if (a.runs.size() != cfg.algorithm.runs.size())
      problem = "has " + std::to_string(a.runs.size()) + " runs, the config " + std::to_string(cfg.algorithm.runs.size());
    else
      for (std::size_t r = 0; r < a.runs.size() && problem.empty(); ++r) {
        // A run the stopping rule ended early has its stopping epoch's epochs.
        const std::int64_t want = a.runs[r].stopped_epoch >= 0 ? a.runs[r].stopped_epoch : cfg.algorithm.epochs;
        if (a.runs[r].name != cfg.algorithm.runs[r].name || a.runs[r].epochs_completed() != want)
          problem = "run " + std::to_string(r) + " is " + a.runs[r].name + " with " +
                    std::to_string(a.runs[r].epochs_completed()) + " epochs, the config's " +
                    cfg.algorithm.runs[r].name + " has " + std::to_string(want);
      }
    if (!problem.empty()) {
      std::printf("  agent %d: its results file %s\n", k, problem.c_str());
      all_ok = false;
      out_check.all_read = false;
    }
  }
  std::vector<problem::RunResult> results;
  std::vector<std::size_t> result_run;  // results[i] is configured run result_run[i]
  int matched_ok = 0;
  for (const auto& a : agents)
    matched_ok += (a && a->degree >= 0 && a->writer_matched == a->degree && a->reader_matched == a->degree) ? 1 : 0;
  extra["agents_matched_exactly_their_degree"] = matched_ok;
  for (std::size_t r = 0; r < cfg.algorithm.runs.size(); ++r) {
    problem::RunResult rr;
    rr.name = cfg.algorithm.runs[r].name;
    rr.kind = cfg.algorithm.runs[r].kind;
    // The steps the agents derive (auto: from the edges they agree on, which are the minimum of
    // the edges this launcher computes from the same data; the bit-for-bit check confirms it).
    const config::RunConfig& rc = cfg.algorithm.runs[r];
    rr.steps = rc.auto_steps && sc.step_edges ? problem::resolve_steps(rc, *sc.step_edges, cfg.q()).steps : rc.steps;
    rr.auto_steps = rc.auto_steps;
    std::size_t epochs = std::numeric_limits<std::size_t>::max();
    double rate = 0.0;
    for (const auto& a : agents) {
      if (!a || a->runs.size() <= r) {
        epochs = 0;
        continue;
      }
      const auto& ar = a->runs[r];
      epochs = std::min(epochs, ar.theta_per_epoch.size());
      if (&a == &agents.front()) {  // every agent votes the same: agent 0 speaks for the run
        rr.stopped_epoch = ar.stopped_epoch;
        rr.votes_decided = std::isfinite(ar.last_change);
        rr.last_change = ar.last_change;
        rr.last_agree = ar.last_agree;
      }
      rr.diverged = rr.diverged || ar.diverged;
      if (ar.diverged && rr.error.empty()) rr.error = ar.error;
      rate += ar.iterations_per_s() / K;
    }
    if (epochs == 0 || epochs == std::numeric_limits<std::size_t>::max()) continue;
    for (std::size_t e = 0; e < epochs; ++e) {
      std::vector<Eigen::VectorXd> th;
      for (const auto& a : agents) th.push_back(Eigen::Map<const Eigen::VectorXd>(a->runs[r].theta_per_epoch[e].data(),
                                                                                  static_cast<Eigen::Index>(a->runs[r].theta_per_epoch[e].size())));
      rr.curve.push_back(problem::epoch_metrics(static_cast<std::int64_t>(e), th, sc.theta_o, sc.empirical.theta));
    }
    for (const auto& a : agents) {
      const auto& th = a->runs[r].theta_per_epoch[epochs - 1];
      rr.final_theta.push_back(Eigen::Map<const Eigen::VectorXd>(th.data(), static_cast<Eigen::Index>(th.size())));
    }
    problem::detect_error_growth(rr, cfg.algorithm.divergence_growth);
    extra["iterations_per_s"][rr.name] = rate;
    results.push_back(std::move(rr));
    result_run.push_back(r);
  }

  // ---- bit-for-bit check against the in-process simulator -------------------------------------
  if (compare && all_ok) {
    if (results.size() != cfg.algorithm.runs.size()) out_check.identical = false;  // a run nobody recorded
    for (std::size_t i = 0; i < results.size(); ++i) {
      const std::size_t r = result_run[i];
      const auto ref = sim::run_simulation(sc, cfg, cfg.algorithm.runs[r], static_cast<std::uint32_t>(r));
      int mismatched = 0;
      for (int k = 0; k < K; ++k)
        mismatched += same_bits(ref.final_theta[static_cast<std::size_t>(k)],
                                agents[static_cast<std::size_t>(k)]->runs[r].theta_per_epoch.back())
                          ? 0
                          : 1;
      extra["bit_identical_to_simulator"][results[i].name] = mismatched == 0;
      out_check.identical = out_check.identical && mismatched == 0;
      if (mismatched) runtime::log_error("simulator_mismatch", {{"run", results[i].name}, {"agents_differing", mismatched}});
    }
  }

  config::Config report_cfg = cfg;
  // fdpe-datagen already wrote dataset/; logged data (dataset) is the agents' own files.
  report_cfg.output.export_dataset = false;
  // The scenario gives summary.json its finite_mdp block, as fdpe-sim's; no dataset export.
  report::ReportContext ctx = report::make_report_context(report_cfg, sc);
  ctx.extra = extra;
  std::string plot_error;
  report::write_results(out, ctx, results, &plot_error);
  if (!plot_error.empty()) runtime::log_warn("plot_failed", {{"error", plot_error}});
  if (cfg.scenario.kind == config::ScenarioKind::kDataset && !results.empty())
    report::write_value_file(out / "value.json", report::network_value_function(cfg, results));

  std::printf("%s, %zu edges; %d/%d writers matched exactly their degree\n", title.c_str(),
              sc.net.graph.edges().size(), matched_ok, K);
  std::printf("  %-16s %8s %14s %14s %14s %12s %s\n", "algorithm", "epochs", "sq_emp_error", "sq_error", "disagreement",
              "iter/s/agent", compare ? "same bits as fdpe-sim" : "");
  for (const auto& r : results) {
    const auto& mm = r.curve.back();
    const bool same = extra.contains("bit_identical_to_simulator") && extra["bit_identical_to_simulator"].value(r.name, false);
    std::printf("  %-16s %8lld %14.4e %14.4e %14.4e %12.0f %s%s\n", r.name.c_str(), static_cast<long long>(mm.epoch),
                mm.sq_emp_error, mm.sq_error, mm.disagreement, extra["iterations_per_s"].value(r.name, 0.0),
                !compare || !all_ok ? "" : same ? "yes" : "NO",
                r.diverged ? "  DIVERGED" : "");
  }
  out_check.plot_error = plot_error;
  return out_check;
}

}  // namespace

SwarmApp::SwarmApp(config::Config cfg, SwarmOptions opts) : cfg_(std::move(cfg)), opts_(std::move(opts)) {
  if (!opts_.results_dir.empty()) cfg_.output.dir = opts_.results_dir;
  config::check_dds_files(cfg_);
  if (opts_.chaos_kills < 0) throw config::ConfigError("--chaos-kills must be >= 0 (got " + std::to_string(opts_.chaos_kills) + ")");
  if (opts_.chaos_kills > 0 && !opts_.restart_on_failure)
    throw config::ConfigError("--chaos-kills needs --restart on-failure (a killed agent must be restarted)");
  if (opts_.max_restarts < 0) throw config::ConfigError("--max-restarts must be >= 0 (got " + std::to_string(opts_.max_restarts) + ")");
  if (!(opts_.stop_timeout_s > 0)) throw config::ConfigError("--stop-timeout must be > 0");
  if (opts_.hosts < 0 || opts_.hosts > 253)
    throw config::ConfigError("--hosts must be in 1..253 (got " + std::to_string(opts_.hosts) + ")");
  if (opts_.hosts == 0 && (opts_.loss_percent != 0.0 || opts_.drop_multicast))
    throw config::ConfigError("--loss and --drop-multicast need --hosts N (they act on the hosts' links)");
  if (!(opts_.loss_percent >= 0.0 && opts_.loss_percent < 100.0))
    throw config::ConfigError("--loss must be in [0, 100) percent (got " + std::to_string(opts_.loss_percent) + ")");
  if (opts_.hosts > 0) {
    const auto& d = cfg_.dds;
    const bool loopback_profile = d.participant_profile == "fdpe_participant" || d.participant_profile == "fdpe_participant_shm";
    if (d.profiles_file.empty() ? d.interfaces == config::DdsConfig::Interfaces::kLoopback : loopback_profile)
      throw config::ConfigError(
          cfg_.source + ": --hosts " + std::to_string(opts_.hosts) + " needs DDS on every interface, and " +
          (d.profiles_file.empty() ? std::string("dds.interfaces is loopback: set dds.interfaces: all")
                                   : "dds.participant_profile " + d.participant_profile +
                                         " is loopback-only: use fdpe_participant_lan"));
  }
  for (int a : opts_.chaos_agents)
    if (a < 0 || a >= cfg_.swarm.agents)
      throw config::ConfigError("--chaos-agents: " + std::to_string(a) + " is not an agent of this swarm (0.." +
                                std::to_string(cfg_.swarm.agents - 1) + ")");
}

int SwarmApp::run() {
  SignalFd signals;  // before any thread exists
  // No DDS traffic leaves the host without a security decision (docs/security.md): checked
  // before any host or process exists (Fast DDS may start threads: after the signal mask).
  dds::check_security_decision(cfg_.dds, opts_.hosts > 0 ? "fdpe-swarm up --hosts " + std::to_string(opts_.hosts) : "");
  // A reader of our output that goes away (a closed pipe) must not kill the launcher before it
  // has stopped its processes and removed its hosts: writes then fail with EPIPE instead.
  ::signal(SIGPIPE, SIG_IGN);
  const int K = cfg_.swarm.agents;
  const problem::Scenario sc = problem::build_scenario(cfg_);  // validates the config before anything starts
  const fs::path out = cfg_.output.dir;
  const fs::path logs = out / "logs";
  const std::string agent_bin = find_binary(opts_.agent_bin, "fdpe-agent", "agent");  // before touching `out`
  // Logged data (scenario.kind dataset): every agent reads its own file; there is no generator.
  const bool has_datagen = cfg_.scenario.kind != config::ScenarioKind::kDataset;
  const std::size_t first_agent = has_datagen ? 1 : 0;  // children[first_agent + k] is agent k
  const std::string datagen_bin = has_datagen ? find_binary(opts_.datagen_bin, "fdpe-datagen", "datagen") : std::string();
  fs::create_directories(logs);
  // The launcher's own lines (kills, restarts, failures) beside the agents' logs, so that the
  // logs folder tells the whole story (fdpe-monitor reads it).
  runtime::add_log_file((logs / "swarm.log").string(), opts_.resume);
  fs::remove_all(out / "agents");
  if (!opts_.resume) fs::remove_all(out / "discovery");  // the servers' backups of an earlier session
  if (!opts_.resume) {
    // A new session: no agent may resume a checkpoint of an earlier one (each state directory is
    // locked while it is cleared, so a stray agent still running there is an error).
    for (int k = 0; k < K; ++k) agent::AgentState(config::state_dir_of(cfg_, k)).discard();
  }
  const int pid_base = opts_.participant_id_base >= 0 ? opts_.participant_id_base : (K + 2 > 90 ? 0 : -1);
  const std::int64_t E = cfg_.algorithm.epochs;
  const std::int64_t total_progress = static_cast<std::int64_t>(cfg_.algorithm.runs.size()) * E;

  // ---- the hosts (network namespaces), when asked for ------------------------------------------
  std::optional<netlab::Lab> lab;
  if (opts_.hosts > 0) {
    for (const auto& n : netlab::Lab::remove_stale()) runtime::log_warn("stale_namespace_removed", {{"namespace", n}});
    netlab::LabOptions lo;
    lo.hosts = opts_.hosts;
    lo.loss_percent = opts_.loss_percent;
    lo.drop_multicast = opts_.drop_multicast;
    lab.emplace(lo);
    runtime::log_info("hosts_created", {{"hosts", opts_.hosts},
                                        {"namespaces", lab->name() + "-{sw,st,h0.." + std::to_string(opts_.hosts - 1) + "}"},
                                        {"subnet", "10.77.0.0/24"},
                                        {"station", netlab::Lab::station_address()},
                                        {"loss_percent", opts_.loss_percent},
                                        {"drop_multicast", opts_.drop_multicast}});
  }

  std::vector<Child> children;
  std::vector<std::string> common = {"--config", opts_.config_path, "--out", out.string()};
  // Secure discovery across the hosts is unicast to every host's address (docs/security.md),
  // unless the config chose its peers or servers.
  if (lab && cfg_.dds.security == config::DdsConfig::Security::kOn && cfg_.dds.peers.empty() &&
      cfg_.dds.discovery_servers.empty()) {
    std::string list = netlab::Lab::station_address();
    for (int h = 0; h < opts_.hosts; ++h) list += "," + netlab::Lab::address(h);
    std::stringstream in(list);
    for (std::string a; std::getline(in, a, ',');) cfg_.dds.peers.push_back(a);
    common.insert(common.end(), {"--peers", list});
  }
  if (has_datagen) {
    Child c;
    c.name = "fdpe-datagen";
    if (lab) c.host = lab->station();
    c.log = logs / "datagen.log";
    c.argv = {datagen_bin};
    c.argv.insert(c.argv.end(), common.begin(), common.end());
    if (pid_base >= 0) c.argv.insert(c.argv.end(), {"--participant-id", std::to_string(pid_base)});
    children.push_back(std::move(c));
  }
  for (int k = 0; k < K; ++k) {
    Child c;
    c.name = "fdpe-agent " + std::to_string(k);
    c.agent = k;
    c.log = logs / ("agent-" + std::to_string(k) + ".log");
    c.argv = {agent_bin, "--id", std::to_string(k)};
    if (lab) c.host = lab->host(k % opts_.hosts);
    c.argv.insert(c.argv.end(), common.begin(), common.end());
    if (pid_base >= 0) c.argv.insert(c.argv.end(), {"--participant-id", std::to_string(pid_base + 2 + k)});
    children.push_back(std::move(c));
  }
  // The Discovery Servers of dds.discovery_servers that live here (an address of the lab, or
  // 127.0.0.1 without one): started first, restarted like the others, stopped at the end.
  std::vector<Child> servers;
  for (std::size_t i = 0; i < cfg_.dds.discovery_servers.size(); ++i) {
    const std::string& entry = cfg_.dds.discovery_servers[i];
    const auto colon = entry.find(':');
    const std::string addr = entry.substr(0, colon);
    const std::string port = colon == std::string::npos ? "11811" : entry.substr(colon + 1);
    std::string ns;
    if (lab) {
      ns = lab->namespace_of(addr);
      if (ns.empty()) continue;
    } else if (addr != "127.0.0.1") {
      continue;
    }
    Child c;
    c.name = "discovery-server " + std::to_string(i);
    c.server = true;
    c.host = ns;
    c.log = logs / ("discovery-server-" + std::to_string(i) + ".log");
    // -b: a BACKUP server keeps its discovery database in files of its working folder and
    // reloads it when restarted. Without it a restarted server knows nobody: its clients
    // (still matched to the same server GUID) never send their endpoints again, and a client
    // that restarts later finds no neighbours through it (measured: the test of this).
    c.cwd = out / "discovery" / ("server-" + std::to_string(i));
    c.argv = {opts_.discovery_server_bin.empty() ? std::string("fast-discovery-server") : opts_.discovery_server_bin,
              "-i", std::to_string(i), "-l", addr, "-p", port, "-b"};
    servers.push_back(std::move(c));
  }
  if (!servers.empty() && opts_.discovery_server_bin.empty()) {
    bool found = false;
    if (const char* path = std::getenv("PATH")) {
      std::stringstream dirs(path);
      for (std::string d; std::getline(dirs, d, ':');)
        found = found || ::access((fs::path(d) / "fast-discovery-server").c_str(), X_OK) == 0;
    }
    if (!found)
      throw config::ConfigError(cfg_.source + ": dds.discovery_servers lists " + servers.front().argv[4] +
                                ", which fdpe-swarm would run, but fast-discovery-server is not on PATH "
                                "(Debian package fastdds-tools; or pass --discovery-server-bin)");
  }
  children.insert(children.end(), std::make_move_iterator(servers.begin()), std::make_move_iterator(servers.end()));
  // A restart appends to the process's log, so that one file tells its whole story.
  auto launch = [&](Child& c, bool append) {
    runtime::SpawnOptions so;
    so.argv = c.argv;
    if (lab && !c.host.empty()) {
      so.argv = lab->exec_prefix(c.host);
      so.argv.insert(so.argv.end(), c.argv.begin(), c.argv.end());
    }
    so.search_path = true;
    if (!c.cwd.empty()) {
      fs::create_directories(c.cwd);
      so.cwd = c.cwd.string();
    }
    so.stdout_path = c.log.string();
    so.stderr_to_stdout = true;
    so.append = append;
    c.proc.emplace(runtime::Subprocess::spawn(so));
    c.running = true;
    c.code = -1;
  };
  // Stops every running child: SIGTERM, then SIGKILL for those still there after the grace.
  auto terminate_all = [&](int sig) {
    for (auto& c : children)
      if (c.running) c.proc->signal(sig);
  };
  try {
    for (auto& c : children)  // Discovery Servers first: their clients find them at once
      if (c.server) launch(c, false);
    for (auto& c : children)
      if (!c.server) launch(c, false);
  } catch (...) {
    // Start-up failed half-way: stop and reap what runs, then report the error.
    std::vector<std::string> names;
    for (auto& c : children)
      if (c.running) {
        c.proc->stop(opts_.stop_timeout_s);
        c.running = false;
        names.push_back(c.name);
      }
    runtime::log_warn("start_failed", {{"stopped", names}});
    throw;
  }
  runtime::log_info("swarm_started", {{"agents", K},
                                      {"logs", logs.string()},
                                      {"domain", cfg_.dds.domain},
                                      {"restart", opts_.restart_on_failure ? "on-failure" : "no"},
                                      {"hosts", opts_.hosts},
                                      {"agents_per_host", opts_.hosts > 0 ? (K + opts_.hosts - 1) / opts_.hosts : K},
                                      {"discovery_servers_run_here", servers.size()},
                                      {"chaos_kills", opts_.chaos_kills}});
  std::printf("fdpe-swarm: started %s%d agents on DDS domain %d (logs in %s/)\n", has_datagen ? "fdpe-datagen and " : "", K,
              cfg_.dds.domain, logs.c_str());
  std::fflush(stdout);

  // On the station when there are hosts: the participant's sockets and threads are made there.
  std::optional<netlab::ScopedNetns> on_station;
  if (lab) on_station.emplace(lab->station());
  dds::Participant monitor(cfg_.dds, "fdpe-swarm-monitor", pid_base >= 0 ? pid_base + 1 : -1, security::kMonitorIdentity);
  dds::StatusSubscriber statuses(monitor, cfg_.dds, cfg_.swarm.run_id);
  on_station.reset();

  ChaosPlan plan = make_chaos_plan(opts_, K, total_progress);
  std::size_t next_kill = 0;
  constexpr auto kNever = Clock::time_point::max();
  Clock::time_point kill_at = kNever;  // when the next chaos kill falls due
  int waiting_recovery = -1;  // the last victim, until it has recovered
  std::map<int, std::pair<std::int64_t, Clock::time_point>> last_progress;  // agent -> (progress, when it changed)
  std::map<int, double> epoch_s;                                              // agent -> last epoch's duration

  const bool tty = opts_.progress && isatty(STDOUT_FILENO);
  auto last_print = Clock::now();
  int signals_seen = 0;
  bool failed = false;  // a process failed for good: the rest are being stopped
  Clock::time_point escalate_at = kNever;  // when a stop turns into SIGKILL
  auto running_count = [&] {
    int n = 0;
    for (const auto& c : children) n += c.running ? 1 : 0;
    return n;
  };
  // The swarm's own processes (Discovery Servers run until they are stopped).
  auto swarm_running = [&] {
    int n = 0;
    for (const auto& c : children) n += c.running && !c.server ? 1 : 0;
    return n;
  };
  bool servers_stopped = false;
  Clock::time_point datagen_failed_at = kNever;  // the generator exited with an error, not yet judged
  bool datagen_exit_ignored = false;              // ... and every agent had its data
  auto begin_stop = [&](const char* why) {
    if (escalate_at != kNever) return;
    terminate_all(SIGTERM);
    escalate_at = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(opts_.stop_timeout_s));
    runtime::log_info("stopping", {{"reason", why}, {"running", running_count()}, {"sigkill_after_s", opts_.stop_timeout_s}});
  };
  // An agent has its data when its status says so, or when it exited 0 (an agent already
  // complete, resumed, exits before it publishes any status).
  auto agents_with_data = [&] {
    const auto& m = statuses.latest();
    int n = 0;
    for (int k = 0; k < K; ++k) {
      const Child& a = children[first_agent + static_cast<std::size_t>(k)];
      const auto it = m.find(k);
      n += (!a.running && a.code == 0) || (it != m.end() && has_data(it->second.state));
    }
    return n;
  };
  // Settles a pending generator failure: ignored when every agent has its data, else (once
  // `final`) the swarm fails.
  auto judge_datagen = [&](bool final) {
    Child& g = children.front();
    const int with = agents_with_data();
    if (with == K) {
      runtime::log_warn("datagen_exit_ignored", {{"process", g.name},
                                                 {"exit_code", g.code},
                                                 {"reason", "every agent has its data (and keeps a copy in its state directory)"},
                                                 {"log", g.log.string()},
                                                 {"last_line", last_line(g.log)}});
      datagen_failed_at = kNever;
      datagen_exit_ignored = true;
    } else if (final) {
      runtime::log_error("process_failed", {{"process", g.name},
                                            {"exit_code", g.code},
                                            {"restarts", g.restarts},
                                            {"log", g.log.string()},
                                            {"last_line", last_line(g.log)},
                                            {"agents_without_data", K - with}});
      datagen_failed_at = kNever;
      failed = true;
      if (running_count() > 0) begin_stop("process_failed");
    }
  };
  // What the launcher waits for, every 10 x dds.log_interval_s (at least 10 s): the progress line
  // shows the details; this line is for logs and for runs with --no-progress.
  const auto log_interval = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(std::max(10 * cfg_.dds.log_interval_s, 10.0)));
  auto next_waiting_log = Clock::now() + log_interval;

  while (running_count() > 0) {
    if (swarm_running() == 0 && !servers_stopped) {
      servers_stopped = true;  // the swarm is done: its Discovery Servers are no longer needed
      for (auto& c : children)
        if (c.running && c.server) c.proc->signal(SIGTERM);
      escalate_at = std::min(escalate_at, Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                                           std::chrono::duration<double>(opts_.stop_timeout_s)));
    }
    // ---- wait: a signal, a child's exit, or the next timer ----------------------------------
    std::vector<pollfd> fds{{signals.fd(), POLLIN, 0}};
    std::vector<Child*> owners{nullptr};
    for (auto& c : children)
      if (c.running && c.proc->pidfd() >= 0) {
        fds.push_back({c.proc->pidfd(), POLLIN, 0});
        owners.push_back(&c);
      }
    auto until = Clock::now() + std::chrono::milliseconds(250);  // progress and status refresh
    until = std::min({until, kill_at, escalate_at});
    const auto wait_ms = std::max<long long>(
        0, std::chrono::duration_cast<std::chrono::milliseconds>(until - Clock::now()).count());
    if (::poll(fds.data(), fds.size(), static_cast<int>(wait_ms)) < 0 && errno != EINTR)
      throw std::runtime_error(std::string("poll: ") + std::strerror(errno));

    // ---- signals: the first stops everything (SIGKILL after the grace), a second kills at once --
    for (int sig = signals.take(); sig != 0; sig = signals.take()) {
      ++signals_seen;
      runtime::log_warn("signal", {{"signal", sig}, {"action", signals_seen == 1 ? "forwarding SIGTERM" : "SIGKILL"}});
      if (signals_seen == 1) {
        begin_stop("signal");
      } else {
        terminate_all(SIGKILL);
      }
    }
    const auto now = Clock::now();
    if (now >= escalate_at && running_count() > 0) {
      std::vector<std::string> names;
      for (auto& c : children)
        if (c.running) names.push_back(c.name);
      runtime::log_warn("escalating", {{"to", "SIGKILL"}, {"still_running", names}, {"after_s", opts_.stop_timeout_s}});
      terminate_all(SIGKILL);
      escalate_at = kNever - std::chrono::hours(1);  // once (and no second stop)
    }

    // ---- reap, and restart or fail ----------------------------------------------------------
    for (auto& c : children) {
      if (!c.running) continue;
      const auto code = c.proc->poll();
      if (!code) continue;
      c.running = false;
      c.code = *code;
      const bool stopping = signals_seen > 0 || failed || servers_stopped;
      if (c.code == 0) {
        // A restarted agent that finished before the status poll saw its new incarnation (a kill
        // near the end): it recovered, at the latest by now.
        if (c.agent >= 0 && c.died_at) {
          const double down = seconds_between(*c.died_at, now);
          c.lost_s += down;
          c.recoveries_s.push_back(down);
          runtime::log_info("recovered", {{"process", c.name}, {"down_s", down}, {"progress", total_progress}, {"at_exit", true}});
          c.died_at.reset();
          c.progress_at_death = -1;
          if (waiting_recovery == c.agent) waiting_recovery = -1;
        }
        runtime::log_info("process_done", {{"process", c.name}});
        continue;
      }
      if (stopping) {
        runtime::log_info("process_stopped", {{"process", c.name}, {"exit_code", c.code}});
        continue;
      }
      const bool restartable = opts_.restart_on_failure && !permanent(c.code) && c.restarts < opts_.max_restarts;
      // The data generator gave up (for example its wait for confirmations timed out on a loaded
      // host, issue 11) after it had delivered: if every agent has its data, nothing is missing,
      // and a restart would only wait for confirmations again. Their statuses may trail the
      // generator's own view by a moment: then decided below, within kDatagenGraceS.
      if (has_datagen && &c == &children.front() && (!restartable || agents_with_data() == K)) {
        datagen_failed_at = now;
        continue;
      }
      if (restartable) {
        ++c.restarts;
        runtime::log_warn("process_restarted", {{"process", c.name},
                                                {"exit_code", c.code},
                                                {"restart", c.restarts},
                                                {"max_restarts", opts_.max_restarts},
                                                {"log", c.log.string()}});
        if (c.agent >= 0) {
          c.died_at = c.died_at.value_or(now);
          const auto it = last_progress.find(c.agent);
          if (c.progress_at_death < 0) c.progress_at_death = it == last_progress.end() ? -1 : it->second.first;
          c.dead_incarnation = c.incarnation;
        }
        launch(c, true);
        continue;
      }
      runtime::log_error("process_failed", {{"process", c.name},
                                            {"exit_code", c.code},
                                            {"restarts", c.restarts},
                                            {"log", c.log.string()},
                                            {"last_line", last_line(c.log)}});
      // Fail fast: the rest would only wait for the missing peer until their timeouts.
      failed = true;
      begin_stop("process_failed");
    }

    // ---- a data generator that exited with an error: does every agent have its data? ----------
    if (datagen_failed_at != kNever && !failed && signals_seen == 0)
      judge_datagen(seconds_between(datagen_failed_at, now) > kDatagenGraceS);

    // ---- progress from the status topic: recoveries, chaos, the progress line -----------------
    const auto& m = statuses.latest();
    for (const auto& [k, s] : m) {
      if (k < 0 || k >= K) continue;
      const std::int64_t p = (s.state == "done" || s.state == "finished") ? total_progress
                                                                         : static_cast<std::int64_t>(s.run) * E + s.epoch;
      Child& c = children[first_agent + static_cast<std::size_t>(k)];
      auto it = last_progress.find(k);
      if (it == last_progress.end() || it->second.first != p) {
        // The epoch's duration: the mean since the last change, within one incarnation (not
        // across a kill and its restart, and not only when statuses come one epoch apart: a
        // stale figure would delay the next chaos kill past the end of the session).
        if (it != last_progress.end() && p > it->second.first && s.incarnation == c.incarnation)
          epoch_s[k] = seconds_between(it->second.second, now) / static_cast<double>(p - it->second.first);
        last_progress[k] = {p, now};
      }
      c.incarnation = s.incarnation;
      if (c.died_at && c.running && s.incarnation != c.dead_incarnation && p > c.progress_at_death &&
          s.state != "waiting_data") {
        const double down = seconds_between(*c.died_at, now);
        c.lost_s += down;
        c.recoveries_s.push_back(down);
        runtime::log_info("recovered", {{"process", c.name}, {"down_s", down}, {"progress", p}});
        c.died_at.reset();
        c.progress_at_death = -1;
        if (waiting_recovery == k) waiting_recovery = -1;
      }
    }
    if (escalate_at == kNever && next_kill < plan.kills.size() && waiting_recovery < 0) {
      const auto& kill = plan.kills[next_kill];
      Child& victim = children[first_agent + static_cast<std::size_t>(kill.agent)];
      const auto it = last_progress.find(kill.agent);
      if (kill_at == kNever && victim.running && it != last_progress.end() && it->second.first >= kill.at_progress &&
          it->second.first < total_progress) {
        const double epoch = epoch_s.count(kill.agent) ? epoch_s[kill.agent] : 0.05;
        kill_at = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(kill.delay_fraction * epoch));
      }
      if (kill_at != kNever && now >= kill_at) {
        kill_at = kNever;
        ++next_kill;
        if (victim.running) {
          runtime::log_warn("chaos_kill", {{"process", victim.name},
                                           {"kill", next_kill},
                                           {"of", plan.kills.size()},
                                           {"progress", it == last_progress.end() ? -1 : it->second.first}});
          victim.died_at = now;
          victim.progress_at_death = it == last_progress.end() ? -1 : it->second.first;
          victim.proc->signal(SIGKILL);
          waiting_recovery = kill.agent;
        }
      }
    }
    if (now >= next_waiting_log) {
      next_waiting_log = now + log_interval;
      std::vector<std::string> names;
      for (const auto& c : children)
        if (c.running && names.size() < 20) names.push_back(c.name);
      runtime::log_info("waiting", {{"for", "processes"}, {"running", running_count()}, {"first_running", names}});
    }
    if (opts_.progress && now - last_print > std::chrono::milliseconds(tty ? 250 : 2000)) {
      last_print = now;
      std::int64_t slow_run = std::numeric_limits<std::int64_t>::max(), slow_epoch = 0;
      int slow_agent = -1, reporting = 0, err_n = 0;
      double err = 0.0;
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
      int restarts = 0;
      for (const auto& c : children) restarts += c.restarts;
      char line[320];
      std::snprintf(line, sizeof line,
                    "[%s] slowest agent %d at epoch %lld/%lld, mean sq_emp_error %.3e, %d/%d agents reporting, %d "
                    "processes running, %d restarts",
                    run_name.c_str(), slow_agent, static_cast<long long>(slow_epoch), static_cast<long long>(E),
                    err_n ? err / err_n : std::nan(""), reporting, K, running_count(), restarts);
      if (tty)
        std::printf("\r\033[K%s", line);
      else
        std::printf("%s\n", line);
      std::fflush(stdout);
    }
  }
  if (tty) std::printf("\n");
  // Every process is gone with the generator's failure still pending (it is often the last to
  // exit): settle it now, counting the agents that exited 0.
  if (datagen_failed_at != kNever && signals_seen == 0) judge_datagen(true);

  // ---- gather -------------------------------------------------------------------------------
  bool all_ok = true;
  bool child_failed = false;  // a failure of its own, not a stop the launcher asked for
  for (const auto& c : children)
    if (c.code != 0 && !(c.server && servers_stopped)) {
      if (has_datagen && &c == &children.front() && datagen_exit_ignored) {
        std::printf("  %s exited %d after every agent had its data (ignored); last log line: %s\n", c.name.c_str(), c.code,
                    last_line(c.log).c_str());
        continue;
      }
      all_ok = false;
      const bool stopped = signals_seen > 0 && (c.code == runtime::kExitStopped || c.code == 128 + SIGTERM ||
                                                c.code == 128 + SIGKILL);
      if (stopped) continue;
      child_failed = true;
      std::printf("  %s exited %d; last log line: %s\n", c.name.c_str(), c.code, last_line(c.log).c_str());
    }
  nlohmann::json extra;
  extra["launcher"] = "fdpe-swarm";
  extra["exit_codes"] = nlohmann::json::object();
  extra["restarts"] = nlohmann::json::object();
  extra["seconds_lost"] = nlohmann::json::object();
  extra["hosts"] = opts_.hosts;
  extra["loss_percent"] = opts_.loss_percent;
  for (const auto& c : children) {
    if (c.server) {
      extra["discovery_server_restarts"][c.name] = c.restarts;
      continue;
    }
    extra["exit_codes"][c.name] = c.code;
    extra["restarts"][c.name] = c.restarts;
    if (c.agent >= 0) extra["seconds_lost"][c.name] = c.lost_s;
  }
  char title[160];
  std::snprintf(title, sizeof title, "FDPE swarm: %d agent processes%s", K, has_datagen ? " + fdpe-datagen" : " (each reading its own log)");
  const ResultsCheck checked =
      gather_and_report(cfg_, sc, out, opts_.compare_with_simulator, all_ok, extra, title, /*strict=*/false);
  all_ok = all_ok && checked.all_read;
  const bool identical = checked.identical;
  const std::string& plot_error = checked.plot_error;
  int total_restarts = 0;
  double total_lost = 0.0;
  std::string detail;
  for (const auto& c : children) {
    total_restarts += c.restarts;
    total_lost += c.lost_s;
    if (c.restarts == 0) continue;
    char buf[160];
    if (c.agent >= 0)
      std::snprintf(buf, sizeof buf, "%s%s: %d (%.1f s lost)", detail.empty() ? "" : ", ", c.name.c_str(), c.restarts, c.lost_s);
    else
      std::snprintf(buf, sizeof buf, "%s%s: %d", detail.empty() ? "" : ", ", c.name.c_str(), c.restarts);
    detail += buf;
  }
  std::printf("  restarts: %d%s%s (%.1f s lost in all)\n", total_restarts, detail.empty() ? "" : " -- ", detail.c_str(),
              total_lost);
  std::printf("Results in %s/ (summary.json, final_theta.csv, curves/, %sdataset/, agents/, logs/)\n", out.c_str(),
              plot_error.empty() && cfg_.output.plot ? "figure1.png, " : "");
  std::fflush(stdout);
  if (child_failed) return runtime::kExitChildFailed;
  if (signals_seen > 0 && !all_ok) return runtime::kExitStopped;
  if (!all_ok) return runtime::kExitChildFailed;
  return identical ? runtime::kExitOk : runtime::kExitError;
}

namespace {
/// Copies agents/agent-<k>.* of each folder in `from` into <into>/agents/, for the agents whose
/// results file `into` lacks: each agent of a systemd swarm writes its own folder
/// (/var/lib/fdpe/agent-<k>/results), readable by root and that agent alone.
void gather_agent_files(int K, const fs::path& into, const std::vector<std::string>& from) {
  fs::create_directories(into / "agents");
  for (int k = 0; k < K; ++k) {
    const std::string base = "agent-" + std::to_string(k);
    if (fs::exists(into / "agents" / (base + ".json"))) continue;
    for (const auto& dir : from) {
      const fs::path src = fs::path(dir) / "agents";
      if (!fs::exists(src / (base + ".json"))) continue;
      for (const auto& e : fs::directory_iterator(src)) {
        const std::string name = e.path().filename().string();
        if (name == base + ".json" || name.rfind(base + ".", 0) == 0)
          fs::copy_file(e.path(), into / "agents" / name, fs::copy_options::overwrite_existing);
      }
      runtime::log_info("results_gathered", {{"agent", k}, {"from", src.string()}});
      break;
    }
  }
}
}  // namespace

int check_results(const config::Config& cfg, const std::string& results_dir, const std::vector<std::string>& more) {
  if (!more.empty()) gather_agent_files(cfg.swarm.agents, results_dir, more);
  // Logged data lives on the robots: where this host cannot read every agent's file, there is no
  // reference (theta_emp) and no simulation to compare with, and the report says so.
  std::optional<problem::Scenario> with_data;
  std::string no_reference;
  try {
    with_data = problem::build_scenario(cfg);
  } catch (const problem::DatasetError& e) {
    if (cfg.scenario.kind != config::ScenarioKind::kDataset) throw;
    no_reference = e.what();
    runtime::log_warn("no_reference", {{"reason", no_reference}, {"consequence", "no theta_emp, no bit check against fdpe-sim"}});
    std::printf("  no reference: this host cannot read every agent's log (%s)\n", no_reference.c_str());
  }
  const problem::Scenario sc = with_data ? std::move(*with_data) : problem::network_only(cfg);
  nlohmann::json extra;
  extra["launcher"] = "fdpe-swarm check";
  if (!no_reference.empty()) extra["no_reference"] = no_reference;
  char title[200];
  std::snprintf(title, sizeof title, "FDPE swarm results in %s: %d agents", results_dir.c_str(), cfg.swarm.agents);
  const ResultsCheck c = gather_and_report(cfg, sc, results_dir, no_reference.empty(), true, extra, title, /*strict=*/true);
  std::printf("Report in %s/ (summary.json, final_theta.csv, curves/%s)\n", results_dir.c_str(),
              c.plot_error.empty() && cfg.output.plot ? ", figure1.png" : "");
  std::fflush(stdout);
  if (!c.all_read) return runtime::kExitChildFailed;
  return c.identical ? runtime::kExitOk : runtime::kExitError;
}

}  // namespace fdpe::services
