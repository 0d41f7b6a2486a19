#include "swarm_app.hpp"

#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <memory>
#include <optional>
#include <sstream>

#include "fdpe/agent/state.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/netlab/netlab.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/supervisor.hpp"
#include "fdpe/security/security.hpp"
#include "fdpe/problem/scenario.hpp"
#include "results.hpp"
#include "swarm_observers.hpp"

namespace fdpe::services {

namespace {

namespace fs = std::filesystem;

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

namespace {

runtime::SupervisorOptions supervisor_options(const SwarmOptions& o) {
  runtime::SupervisorOptions s;
  s.restart.on_failure = o.restart_on_failure;
  s.restart.max_restarts = o.max_restarts;
  // Exit codes after which a restart cannot help: a bad config, a divergence, an integrity error
  // (and 5, a clean stop on request).
  s.restart.permanent_codes = {runtime::kExitBadConfig, runtime::kExitDiverged, runtime::kExitIntegrity,
                               runtime::kExitStopped};
  s.stop_timeout_s = o.stop_timeout_s;
  s.tick = std::chrono::milliseconds(250);  // progress and status refresh
  return s;
}

void check_before_start(const config::Config& cfg, const SwarmOptions& o) {
  // No DDS traffic leaves the host without a security decision (docs/security.md): checked
  // before any host or process exists (Fast DDS may start threads: after the signal mask).
  dds::check_security_decision(cfg.dds, o.hosts > 0 ? "fdpe-swarm up --hosts " + std::to_string(o.hosts) : "");
  // A reader of our output that goes away (a closed pipe) must not kill the launcher before it
  // has stopped its processes and removed its hosts: writes then fail with EPIPE instead.
  ::signal(SIGPIPE, SIG_IGN);
}

/// Where a session's files go, and what it runs.
struct Session {
  fs::path out;
  fs::path logs;
  std::string agent_bin;
  bool has_datagen = true;  ///< logged data (scenario.kind dataset): every agent reads its own file; there is no generator
  std::string datagen_bin;
  int pid_base = -1;        ///< >= 0: fixed RTPS participant ids from here
};

/// Finds the programs, creates the logs folder (with the launcher's own log) and clears what an
/// earlier session left behind, unless it is resumed.
Session prepare_session(const config::Config& cfg, const SwarmOptions& o) {
  const int K = cfg.swarm.agents;
  Session s;
  s.out = cfg.output.dir;
  s.logs = s.out / "logs";
  s.agent_bin = find_binary(o.agent_bin, "fdpe-agent", "agent");  // before touching `out`
  s.has_datagen = cfg.scenario.kind != config::ScenarioKind::kDataset;
  s.datagen_bin = s.has_datagen ? find_binary(o.datagen_bin, "fdpe-datagen", "datagen") : std::string();
  fs::create_directories(s.logs);
  // The launcher's own lines (kills, restarts, failures) beside the agents' logs, so that the
  // logs folder tells the whole story (fdpe-monitor reads it).
  runtime::add_log_file((s.logs / "swarm.log").string(), o.resume);
  fs::remove_all(s.out / "agents");
  if (!o.resume) fs::remove_all(s.out / "discovery");  // the servers' backups of an earlier session
  if (!o.resume) {
    // A new session: no agent may resume a checkpoint of an earlier one (each state directory is
    // locked while it is cleared, so a stray agent still running there is an error).
    for (int k = 0; k < K; ++k) agent::AgentState(config::state_dir_of(cfg, k)).discard();
  }
  s.pid_base = o.participant_id_base >= 0 ? o.participant_id_base : (K + 2 > 90 ? 0 : -1);
  return s;
}

/// The hosts (network namespaces) of --hosts.
void create_hosts(std::optional<netlab::Lab>& lab, const SwarmOptions& o) {
  for (const auto& n : netlab::Lab::remove_stale()) runtime::log_warn("stale_namespace_removed", {{"namespace", n}});
  netlab::LabOptions lo;
  lo.hosts = o.hosts;
  lo.loss_percent = o.loss_percent;
  lo.drop_multicast = o.drop_multicast;
  lab.emplace(lo);
  runtime::log_info("hosts_created", {{"hosts", o.hosts},
                                      {"namespaces", lab->name() + "-{sw,st,h0.." + std::to_string(o.hosts - 1) + "}"},
                                      {"subnet", "10.77.0.0/24"},
                                      {"station", netlab::Lab::station_address()},
                                      {"loss_percent", o.loss_percent},
                                      {"drop_multicast", o.drop_multicast}});
}

/// The arguments of every process.
std::vector<std::string> common_args(config::Config& cfg, const SwarmOptions& o, const Session& s, const netlab::Lab* lab) {
  std::vector<std::string> common = {"--config", o.config_path, "--out", s.out.string()};
  // Secure discovery across the hosts is unicast to every host's address (docs/security.md),
  // unless the config chose its peers or servers.
  if (lab && cfg.dds.security == config::DdsConfig::Security::kOn && cfg.dds.peers.empty() &&
      cfg.dds.discovery_servers.empty()) {
    std::string list = netlab::Lab::station_address();
    for (int h = 0; h < o.hosts; ++h) list += "," + netlab::Lab::address(h);
    std::stringstream in(list);
    for (std::string a; std::getline(in, a, ',');) cfg.dds.peers.push_back(a);
    common.insert(common.end(), {"--peers", list});
  }
  return common;
}

/// A process of the swarm: `argv` run in network namespace `host` ("" = this one), its output
/// (stdout and stderr) in `log`.
runtime::ChildSpec child_spec(std::string name, const std::vector<std::string>& argv, const fs::path& log,
                              const std::string& host, const netlab::Lab* lab) {
  runtime::ChildSpec c;
  c.name = std::move(name);
  c.spawn.argv = argv;
  if (lab && !host.empty()) {
    c.spawn.argv = lab->exec_prefix(host);
    c.spawn.argv.insert(c.spawn.argv.end(), argv.begin(), argv.end());
  }
  c.spawn.search_path = true;
  c.spawn.stdout_path = log.string();
  c.spawn.stderr_to_stdout = true;
  return c;
}

void require_discovery_server_on_path(const config::Config& cfg, const std::string& address) {
  bool found = false;
  if (const char* path = std::getenv("PATH")) {
    std::stringstream dirs(path);
    for (std::string d; std::getline(dirs, d, ':');)
      found = found || ::access((fs::path(d) / "fast-discovery-server").c_str(), X_OK) == 0;
  }
  if (!found)
    throw config::ConfigError(cfg.source + ": dds.discovery_servers lists " + address +
                              ", which fdpe-swarm would run, but fast-discovery-server is not on PATH "
                              "(Debian package fastdds-tools; or pass --discovery-server-bin)");
}

/// The Discovery Servers of dds.discovery_servers that live here (an address of the lab, or
/// 127.0.0.1 without one): started first, restarted like the others, stopped at the end.
std::vector<runtime::ChildSpec> discovery_servers(const config::Config& cfg, const SwarmOptions& o, const Session& s,
                                                  const netlab::Lab* lab) {
  std::vector<runtime::ChildSpec> servers;
  std::string first_address;
  for (std::size_t i = 0; i < cfg.dds.discovery_servers.size(); ++i) {
    const std::string& entry = cfg.dds.discovery_servers[i];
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
    const std::vector<std::string> argv = {
        o.discovery_server_bin.empty() ? std::string("fast-discovery-server") : o.discovery_server_bin,
        "-i", std::to_string(i), "-l", addr, "-p", port, "-b"};
    runtime::ChildSpec c = child_spec("discovery-server " + std::to_string(i), argv,
                                      s.logs / ("discovery-server-" + std::to_string(i) + ".log"), ns, lab);
    c.sidecar = true;
    // -b: a BACKUP server keeps its discovery database in files of its working folder and
    // reloads it when restarted. Without it a restarted server knows nobody: its clients
    // (still matched to the same server GUID) never send their endpoints again, and a client
    // that restarts later finds no neighbours through it (measured: the test of this).
    c.spawn.cwd = (s.out / "discovery" / ("server-" + std::to_string(i))).string();
    if (servers.empty()) first_address = addr;
    servers.push_back(std::move(c));
  }
  if (!servers.empty() && o.discovery_server_bin.empty()) require_discovery_server_on_path(cfg, first_address);
  return servers;
}

/// The supervisor's ids of the swarm's processes, in the order added: the data generator, agent
/// 0..K-1, the Discovery Servers.
struct SwarmChildren {
  std::optional<ChildId> datagen;
  std::vector<ChildId> agents;  ///< agents[k]: agent k
  std::vector<ChildId> servers;
};

SwarmChildren add_children(runtime::Supervisor& sup, config::Config& cfg, const SwarmOptions& o, const Session& s,
                           const netlab::Lab* lab) {
  const std::vector<std::string> common = common_args(cfg, o, s, lab);
  std::vector<runtime::ChildSpec> specs;
  if (s.has_datagen) {
    std::vector<std::string> argv = {s.datagen_bin};
    argv.insert(argv.end(), common.begin(), common.end());
    if (s.pid_base >= 0) argv.insert(argv.end(), {"--participant-id", std::to_string(s.pid_base)});
    specs.push_back(child_spec("fdpe-datagen", argv, s.logs / "datagen.log", lab ? lab->station() : "", lab));
  }
  for (int k = 0; k < cfg.swarm.agents; ++k) {
    std::vector<std::string> argv = {s.agent_bin, "--id", std::to_string(k)};
    argv.insert(argv.end(), common.begin(), common.end());
    if (s.pid_base >= 0) argv.insert(argv.end(), {"--participant-id", std::to_string(s.pid_base + 2 + k)});
    specs.push_back(child_spec("fdpe-agent " + std::to_string(k), argv, s.logs / ("agent-" + std::to_string(k) + ".log"),
                               lab ? lab->host(k % o.hosts) : "", lab));
  }
  std::vector<runtime::ChildSpec> servers = discovery_servers(cfg, o, s, lab);
  SwarmChildren ids;
  for (std::size_t i = 0; i < specs.size(); ++i) {
    const ChildId id = sup.add(std::move(specs[i]));
    if (s.has_datagen && i == 0)
      ids.datagen = id;
    else
      ids.agents.push_back(id);
  }
  for (auto& c : servers) ids.servers.push_back(sup.add(std::move(c)));
  return ids;
}

void announce_start(const config::Config& cfg, const SwarmOptions& o, const Session& s, const SwarmChildren& ids) {
  const int K = cfg.swarm.agents;
  runtime::log_info("swarm_started", {{"agents", K},
                                      {"logs", s.logs.string()},
                                      {"domain", cfg.dds.domain},
                                      {"restart", o.restart_on_failure ? "on-failure" : "no"},
                                      {"hosts", o.hosts},
                                      {"agents_per_host", o.hosts > 0 ? (K + o.hosts - 1) / o.hosts : K},
                                      {"discovery_servers_run_here", ids.servers.size()},
                                      {"chaos_kills", o.chaos_kills}});
  std::printf("fdpe-swarm: started %s%d agents on DDS domain %d (logs in %s/)\n", s.has_datagen ? "fdpe-datagen and " : "",
              K, cfg.dds.domain, s.logs.c_str());
  std::fflush(stdout);
}

/// The launcher's own participant and its reader of the agents' status topic.
struct StatusMonitor {
  std::unique_ptr<dds::Participant> participant;
  std::unique_ptr<dds::StatusSubscriber> statuses;
};

StatusMonitor open_status_monitor(const config::Config& cfg, const netlab::Lab* lab, int pid_base) {
  // On the station when there are hosts: the participant's sockets and threads are made there.
  std::optional<netlab::ScopedNetns> on_station;
  if (lab) on_station.emplace(lab->station());
  StatusMonitor m;
  m.participant = std::make_unique<dds::Participant>(cfg.dds, "fdpe-swarm-monitor", pid_base >= 0 ? pid_base + 1 : -1,
                                                     security::kMonitorIdentity);
  m.statuses = std::make_unique<dds::StatusSubscriber>(*m.participant, cfg.dds, cfg.swarm.run_id);
  return m;
}

/// What the swarm attaches to its supervisor (swarm_observers.hpp).
struct SwarmObservers {
  SwarmObservers(runtime::Supervisor& sup, const SwarmChildren& ids, dds::StatusSubscriber& statuses,
                 const config::Config& cfg, const SwarmOptions& o)
      : agents(sup, ids.agents, statuses, cfg),
        chaos(sup, agents, make_chaos_plan(o, cfg.swarm.agents, agents.total_progress())),
        progress(sup, agents, cfg, o.progress) {
    if (ids.datagen) datagen.emplace(sup, *ids.datagen, agents);
    // At each tick, in this order: a pending failure of the data generator is judged, the
    // statuses give progress and recoveries, a chaos kill may fall due, the progress line.
    if (datagen) sup.add_observer(*datagen);
    sup.add_observer(agents);
    sup.add_observer(chaos);
    sup.add_observer(progress);
  }
  AgentTracker agents;
  ChaosMonkey chaos;
  ProgressReport progress;
  std::optional<DatagenRule> datagen;
};

double seconds_lost(const SwarmObservers& obs, ChildId id) {
  const int k = obs.agents.agent_of(id);
  return k < 0 ? 0.0 : obs.agents.agents()[static_cast<std::size_t>(k)].lost_s;
}

/// How the processes ended.
struct Exits {
  bool all_ok = true;         ///< every process finished with 0 (but an ignored generator's error)
  bool child_failed = false;  ///< a failure of its own, not a stop the launcher asked for
};

/// Prints each process that did not finish (but those the launcher stopped).
Exits judge_exits(const runtime::Supervisor& sup, const SwarmChildren& ids, const SwarmObservers& obs) {
  Exits x;
  for (ChildId id = 0; id < sup.size(); ++id) {
    const auto& c = sup.child(id);
    const std::string& log = c.spec.spawn.stdout_path;
    if (c.code == 0 || (c.spec.sidecar && sup.sidecars_stopped())) continue;
    if (ids.datagen == id && obs.datagen->exit_ignored()) {
      std::printf("  %s exited %d after every agent had its data (ignored); last log line: %s\n", c.spec.name.c_str(),
                  c.code, runtime::last_log_line(log).c_str());
      continue;
    }
    x.all_ok = false;
    const bool stopped = sup.signals_seen() > 0 && (c.code == runtime::kExitStopped || c.code == 128 + SIGTERM ||
                                                    c.code == 128 + SIGKILL);
    if (stopped) continue;
    x.child_failed = true;
    std::printf("  %s exited %d; last log line: %s\n", c.spec.name.c_str(), c.code, runtime::last_log_line(log).c_str());
  }
  return x;
}

/// The launcher's part of summary.json ("extra"): exit codes, restarts, seconds lost, hosts.
nlohmann::json launcher_extra(const SwarmOptions& o, const runtime::Supervisor& sup, const SwarmObservers& obs) {
  nlohmann::json extra;
  extra["launcher"] = "fdpe-swarm";
  extra["exit_codes"] = nlohmann::json::object();
  extra["restarts"] = nlohmann::json::object();
  extra["seconds_lost"] = nlohmann::json::object();
  extra["hosts"] = o.hosts;
  extra["loss_percent"] = o.loss_percent;
  for (ChildId id = 0; id < sup.size(); ++id) {
    const auto& c = sup.child(id);
    if (c.spec.sidecar) {
      extra["discovery_server_restarts"][c.spec.name] = c.restarts;
      continue;
    }
    extra["exit_codes"][c.spec.name] = c.code;
    extra["restarts"][c.spec.name] = c.restarts;
    if (obs.agents.agent_of(id) >= 0) extra["seconds_lost"][c.spec.name] = seconds_lost(obs, id);
  }
  return extra;
}

void print_restarts(const runtime::Supervisor& sup, const SwarmObservers& obs) {
  int total_restarts = 0;
  double total_lost = 0.0;
  std::string detail;
  for (ChildId id = 0; id < sup.size(); ++id) {
    const auto& c = sup.child(id);
    total_restarts += c.restarts;
    total_lost += seconds_lost(obs, id);
    if (c.restarts == 0) continue;
    char buf[160];
    if (obs.agents.agent_of(id) >= 0)
      std::snprintf(buf, sizeof buf, "%s%s: %d (%.1f s lost)", detail.empty() ? "" : ", ", c.spec.name.c_str(), c.restarts,
                    seconds_lost(obs, id));
    else
      std::snprintf(buf, sizeof buf, "%s%s: %d", detail.empty() ? "" : ", ", c.spec.name.c_str(), c.restarts);
    detail += buf;
  }
  std::printf("  restarts: %d%s%s (%.1f s lost in all)\n", total_restarts, detail.empty() ? "" : " -- ", detail.c_str(),
              total_lost);
}

/// The results of `up`: every process's exit, the agents' results gathered and checked against
/// the simulator (results.hpp), the restarts; the launcher's exit code.
int report(const config::Config& cfg, const SwarmOptions& o, const problem::Scenario& sc, const Session& s,
           const runtime::Supervisor& sup, const SwarmChildren& ids, const SwarmObservers& obs) {
  const Exits exits = judge_exits(sup, ids, obs);
  char title[160];
  std::snprintf(title, sizeof title, "FDPE swarm: %d agent processes%s", cfg.swarm.agents,
                s.has_datagen ? " + fdpe-datagen" : " (each reading its own log)");
  const ResultsCheck checked = gather_and_report(cfg, sc, s.out, o.compare_with_simulator, exits.all_ok,
                                                 launcher_extra(o, sup, obs), title, /*strict=*/false);
  const bool all_ok = exits.all_ok && checked.all_read;
  print_restarts(sup, obs);
  std::printf("Results in %s/ (summary.json, final_theta.csv, curves/, %sdataset/, agents/, logs/)\n", s.out.c_str(),
              checked.plot_error.empty() && cfg.output.plot ? "figure1.png, " : "");
  std::fflush(stdout);
  if (exits.child_failed) return runtime::kExitChildFailed;
  if (sup.signals_seen() > 0 && !all_ok) return runtime::kExitStopped;
  if (!all_ok) return runtime::kExitChildFailed;
  return checked.identical ? runtime::kExitOk : runtime::kExitError;
}

}  // namespace

int SwarmApp::run() {
  // Declared before the supervisor, so removed after it: its children end before their hosts.
  std::optional<netlab::Lab> lab;
  // Blocks SIGINT/SIGTERM/SIGHUP and reads them from a signalfd: before any thread exists.
  runtime::Supervisor supervisor(supervisor_options(opts_));
  check_before_start(cfg_, opts_);
  const problem::Scenario sc = problem::build_scenario(cfg_);  // validates the config before anything starts
  const Session session = prepare_session(cfg_, opts_);
  if (opts_.hosts > 0) create_hosts(lab, opts_);
  const netlab::Lab* hosts = lab ? &*lab : nullptr;
  const SwarmChildren ids = add_children(supervisor, cfg_, opts_, session, hosts);
  supervisor.start();
  announce_start(cfg_, opts_, session, ids);
  const StatusMonitor monitor = open_status_monitor(cfg_, hosts, session.pid_base);
  SwarmObservers observers(supervisor, ids, *monitor.statuses, cfg_, opts_);
  supervisor.run();
  observers.progress.finish();
  if (observers.datagen) observers.datagen->settle();
  return report(cfg_, opts_, sc, session, supervisor, ids, observers);
}

}  // namespace fdpe::services
