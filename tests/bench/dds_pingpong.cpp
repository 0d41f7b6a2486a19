// fdpe-dds-pingpong: latency of one CombineMessage of `dim` doubles between two DDS participants.
//
//   fdpe-dds-pingpong [--path exchange|raw|symmetric|raw-symmetric] [--samples N] [--warmup W] [--dim 6]
//                     [--mode process|thread] [--domain D] [--profiles file.xml]
//                     [--combine-protocol reliable|lockstep] [--best-effort]
//
// --path exchange (default): "ping" (agent 0) publishes and collects the echo that "pong"
//   (agent 1) publishes after collecting it, through DdsNeighbourExchange: the full path of an
//   FDPE agent (write, listener, queue, condition variable, collect). Reports round trips.
// --path raw: the same round trip on bare Fast DDS (DataWriter, DataReader, WaitSet), same wire
//   type and same combine QoS profiles (dds_raw_pingpong.cpp). Reports round trips.
// --path symmetric: the K=2 swarm pattern through the exchange: both sides publish round i,
//   then collect the other's round i. Reports the time per round (what an iteration of a K=2
//   swarm costs without the algorithm and the epoch-end work).
// --path raw-symmetric: the same K=2 round pattern on bare Fast DDS.
// --combine-protocol lockstep: the exchange paths with dds.combine_protocol: lockstep (vectors
//   BEST_EFFORT, re-sent by the protocol). --best-effort: the raw paths with the BEST_EFFORT
//   profiles of those vectors (fdpe_vectors_*), the floor of the lockstep protocol.
// --mode process (default) spawns the pong as a second process (this binary, --role pong);
// --mode thread runs it on a thread of this process (intraprocess delivery).
// Prints one JSON line: median, p90, p99, mean, min, max in microseconds.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <numeric>
#include <optional>
#include <sched.h>
#include <signal.h>
#include <string>
#include <thread>
#include <unistd.h>
#include <vector>

#include "fdpe/dds/exchange.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/subprocess.hpp"
#include "../support/process.hpp"
#include "dds_raw_pingpong.hpp"

namespace {

using fdpe::core::ExchangeStatus;
using fdpe::core::IterationTag;

struct Options {
  fdpe::config::DdsConfig cfg;
  int samples = 10000;
  int warmup = 500;
  int dim = 6;
  std::string run_id;
  std::string path = "exchange";
  bool best_effort = false;  ///< raw paths: the BEST_EFFORT profiles of the lockstep vectors
};

IterationTag tag_of(int i) { return IterationTag{0, 0, i}; }

/// One session of warmup + samples rounds between agents `me` and `1 - me`.
fdpe::dds::ExchangeSession session_of(const Options& o, int me) {
  fdpe::dds::ExchangeSession s;
  s.agent = me;
  s.neighbours = {1 - me};
  s.dim = o.dim;
  s.run_id = o.run_id;
  s.incarnation = fdpe::net::make_incarnation(0, static_cast<std::uint32_t>(getpid()));
  s.fingerprint = 1;
  s.schedule = fdpe::core::RoundSchedule{1, 1, o.warmup + o.samples};
  return s;
}

fdpe::bench::RawOptions raw_options(const Options& o) {
  fdpe::bench::RawOptions r;
  r.domain = o.cfg.domain;
  r.profiles = o.cfg.profiles_file;
  r.best_effort = o.best_effort;
  r.run_id = o.run_id;
  r.samples = o.samples;
  r.warmup = o.warmup;
  r.dim = o.dim;
  r.timeout_s = o.cfg.start_timeout_s;
  return r;
}

/// The K=2 pattern: publish round i, collect the other side's round i. Returns the duration of
/// each round after the warmup (collect-to-collect), or empty on failure.
std::vector<double> run_symmetric(const Options& o, int me) {
  fdpe::dds::Participant p(o.cfg, me == 0 ? "fdpe-sym-0" : "fdpe-sym-1");
  fdpe::dds::DdsNeighbourExchange ex(p, o.cfg, session_of(o, me));
  if (ex.start(tag_of(0)) != ExchangeStatus::kOk) return {};
  std::vector<double> phi(static_cast<std::size_t>(o.dim));
  std::vector<double> rounds;
  rounds.reserve(static_cast<std::size_t>(o.samples));
  const std::vector<const double*>* got = nullptr;
  auto last = std::chrono::steady_clock::now();
  for (int i = 0; i < o.warmup + o.samples; ++i) {
    for (int j = 0; j < o.dim; ++j) phi[static_cast<std::size_t>(j)] = i + 0.001 * j + me;
    ex.publish(tag_of(i), phi);
    if (ex.collect(tag_of(i), got) != ExchangeStatus::kOk) return {};
    if ((*got)[0][0] != i + (1 - me)) return {};
    const auto now = std::chrono::steady_clock::now();
    if (i >= o.warmup) rounds.push_back(std::chrono::duration<double, std::micro>(now - last).count());
    last = now;
  }
  if (ex.finish() != ExchangeStatus::kOk) return {};
  return rounds;
}

int run_pong(const Options& o) {
  if (o.path == "raw") return fdpe::bench::raw_pong(raw_options(o));
  if (o.path == "raw-symmetric") return fdpe::bench::raw_symmetric(raw_options(o), 1).empty() ? 3 : 0;
  if (o.path == "symmetric") return run_symmetric(o, 1).empty() ? 3 : 0;
  fdpe::dds::Participant p(o.cfg, "fdpe-pong");
  fdpe::dds::DdsNeighbourExchange ex(p, o.cfg, session_of(o, 1));
  if (ex.start(tag_of(0)) != ExchangeStatus::kOk) return 3;
  const std::vector<const double*>* got = nullptr;
  std::vector<double> echo(static_cast<std::size_t>(o.dim));
  for (int i = 0; i < o.warmup + o.samples; ++i) {
    if (ex.collect(tag_of(i), got) != ExchangeStatus::kOk) return 3;
    std::copy((*got)[0], (*got)[0] + o.dim, echo.begin());
    ex.publish(tag_of(i), echo);
  }
  return ex.finish() == ExchangeStatus::kOk ? 0 : 3;
}

/// Round trips in microseconds, or empty on failure.
std::vector<double> run_ping(const Options& o) {
  if (o.path == "raw") return fdpe::bench::raw_ping(raw_options(o));
  if (o.path == "raw-symmetric") return fdpe::bench::raw_symmetric(raw_options(o), 0);
  if (o.path == "symmetric") return run_symmetric(o, 0);
  fdpe::dds::Participant p(o.cfg, "fdpe-ping");
  fdpe::dds::DdsNeighbourExchange ex(p, o.cfg, session_of(o, 0));
  if (ex.start(tag_of(0)) != ExchangeStatus::kOk) return {};
  std::vector<double> phi(static_cast<std::size_t>(o.dim));
  std::vector<double> rtt;
  rtt.reserve(static_cast<std::size_t>(o.samples));
  const std::vector<const double*>* got = nullptr;
  for (int i = 0; i < o.warmup + o.samples; ++i) {
    for (int j = 0; j < o.dim; ++j) phi[static_cast<std::size_t>(j)] = i + 0.001 * j;
    const auto t0 = std::chrono::steady_clock::now();
    ex.publish(tag_of(i), phi);
    if (ex.collect(tag_of(i), got) != ExchangeStatus::kOk) return {};
    const auto t1 = std::chrono::steady_clock::now();
    if ((*got)[0][0] != phi[0]) return {};
    if (i >= o.warmup) rtt.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
  }
  ex.finish();
  return rtt;
}

/// The CPUs this process may use (a container or a cpuset may allow CPUs 2 and 3 only).
std::vector<int> allowed_cpus() {
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  std::vector<int> cpus;
  if (sched_getaffinity(0, sizeof(allowed), &allowed) != 0) {
    std::perror("fdpe-dds-pingpong: sched_getaffinity");
    return cpus;
  }
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(c, &allowed)) cpus.push_back(c);
  return cpus;
}

/// Pins this process (threads created later inherit it) to `cpu`.
void pin_to_cpu(int cpu) {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  if (sched_setaffinity(0, sizeof(set), &set) != 0) std::perror("fdpe-dds-pingpong: sched_setaffinity");
}

double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const auto hi = std::min(lo + 1, v.size() - 1);
  return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"FDPE DDS ping-pong round-trip benchmark"};
  Options o;
  o.cfg.domain = -1;  // default: a domain no other test process holds (unique_domain)
  o.cfg.start_timeout_s = 30;
  o.cfg.iteration_timeout_s = 10;
  o.cfg.end_timeout_s = 10;
  std::string role = "ping", mode = "process", log_level = "warn";
  app.add_option("--path", o.path, "exchange | raw | symmetric | raw-symmetric")
      ->check(CLI::IsMember({"exchange", "raw", "symmetric", "raw-symmetric"}));
  app.add_option("--samples", o.samples)->check(CLI::PositiveNumber);
  app.add_option("--warmup", o.warmup)->check(CLI::NonNegativeNumber);
  app.add_option("--dim", o.dim)->check(CLI::Range(1, 1024));
  app.add_option("--domain", o.cfg.domain, "DDS domain (default: a free one, locked like the tests' domains)")
      ->check(CLI::Range(0, 232));
  app.add_option("--profiles", o.cfg.profiles_file,
                 "Fast DDS XML profiles (default: built-in QoS; --path raw: the source tree's config/dds/fdpe-profiles.xml)");
  app.add_option("--mode", mode, "process | thread")->check(CLI::IsMember({"process", "thread"}));
  app.add_option("--role", role, "internal: ping | pong")->check(CLI::IsMember({"ping", "pong"}));
  app.add_option("--run-id", o.run_id);
  app.add_option("--log-level", log_level);
  std::string protocol = "reliable";
  app.add_option("--combine-protocol", protocol, "exchange paths: dds.combine_protocol (reliable | lockstep)")
      ->check(CLI::IsMember({"reliable", "lockstep"}));
  app.add_flag("--best-effort", o.best_effort,
               "raw paths: BEST_EFFORT, VOLATILE (profiles fdpe_vectors_*), the bare floor of the lockstep protocol");
  std::string rounds_out;
  app.add_option("--rounds-out", rounds_out, "also write every measured round (ping side), one per line in microseconds, to this file");
  bool pin = false;
  app.add_flag("--pin", pin,
               "pin ping (and all its threads) to the first CPU it may use and pong to the second (--mode process)");
  int pin_cpu = -1;
  app.add_option("--pin-cpu", pin_cpu, "internal: the CPU the pong pins itself to (--pin)")->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);
  if (o.cfg.domain < 0) o.cfg.domain = fdpe::test::unique_domain();
  o.cfg.combine_protocol = protocol == "lockstep" ? fdpe::config::DdsConfig::CombineProtocol::kLockstep
                                                  : fdpe::config::DdsConfig::CombineProtocol::kReliable;
  if (o.run_id.empty()) o.run_id = "pingpong-" + std::to_string(getpid());
  if ((o.path == "raw" || o.path == "raw-symmetric") && o.cfg.profiles_file.empty()) o.cfg.profiles_file = FDPE_DDS_PROFILES;
  fdpe::runtime::init_logging("fdpe-dds-pingpong", role == "pong" ? 1 : 0, log_level);

  try {
    if (role == "pong") {
      if (pin_cpu >= 0) pin_to_cpu(pin_cpu);
      return run_pong(o);
    }
    // The ping chooses both CPUs among those it may use before it pins itself (the pong would
    // inherit the ping's single CPU): the first for the ping, the second (modulo) for the pong.
    const std::vector<int> cpus = pin ? allowed_cpus() : std::vector<int>{};
    if (!cpus.empty()) pin_to_cpu(cpus[0]);

    std::optional<fdpe::runtime::Subprocess> child;
    std::thread pong_thread;
    int pong_rc = 0;
    if (mode == "process") {
      std::vector<std::string> args = {argv[0],        "--role",   "pong",      "--path", o.path,
                                       "--samples",    std::to_string(o.samples),
                                       "--warmup",     std::to_string(o.warmup),
                                       "--dim",        std::to_string(o.dim),
                                       "--domain",     std::to_string(o.cfg.domain),
                                       "--run-id",     o.run_id,
                                       "--log-level",  log_level};
      if (!cpus.empty()) args.insert(args.end(), {"--pin-cpu", std::to_string(cpus[1 % cpus.size()])});
      args.insert(args.end(), {"--combine-protocol", protocol});
      if (o.best_effort) args.push_back("--best-effort");
      if (!o.cfg.profiles_file.empty()) {
        args.push_back("--profiles");
        args.push_back(o.cfg.profiles_file);
      }
      args[0] = "/proc/self/exe";
      fdpe::runtime::SpawnOptions so;
      so.argv = args;
      so.stdin_path.clear();  // inherit stdout/stderr too: the pong's errors show in the same terminal
      try {
        child.emplace(fdpe::runtime::Subprocess::spawn(so));
      } catch (const std::exception& e) {
        std::cerr << "fdpe-dds-pingpong: " << e.what() << "\n";
        return 1;
      }
    } else {
      pong_thread = std::thread([&] { pong_rc = run_pong(o); });
    }
    std::vector<double> rtt;
    try {
      rtt = run_ping(o);
    } catch (...) {  // never leave the pong behind: the Subprocess kills and reaps it (process), or let it time out (thread)
      if (pong_thread.joinable()) pong_thread.join();
      throw;
    }
    if (child) {
      if (rtt.empty()) child->signal(SIGKILL);
      pong_rc = child->wait();
    }
    if (pong_thread.joinable()) pong_thread.join();
    if (rtt.empty() || pong_rc != 0) {
      std::cerr << "fdpe-dds-pingpong: " << o.path << " ping-pong failed (pong exit " << pong_rc << ")\n";
      return 3;
    }
    if (!rounds_out.empty()) {
      std::ofstream f(rounds_out);
      for (double r : rtt) f << r << "\n";
      if (!f) {
        std::cerr << "fdpe-dds-pingpong: cannot write " << rounds_out << "\n";
        return 1;
      }
    }
    const double mean = std::accumulate(rtt.begin(), rtt.end(), 0.0) / static_cast<double>(rtt.size());
    nlohmann::json out = {{"bench", "dds_pingpong"},
                          {"path", o.path},
                          {"measures", o.path == "symmetric" || o.path == "raw-symmetric" ? "round" : "round_trip"},
                          {"mode", mode == "process" ? "cross_process" : "intraprocess"},
                          {"qos", o.cfg.profiles_file.empty() ? "built-in" : o.cfg.profiles_file},
                          {"samples", rtt.size()},
                          {"dim", o.dim},
                          {"payload_bytes", 8 * o.dim},
                          {"median_us", quantile(rtt, 0.5)},
                          {"p90_us", quantile(rtt, 0.9)},
                          {"p99_us", quantile(rtt, 0.99)},
                          {"mean_us", mean},
                          {"min_us", *std::min_element(rtt.begin(), rtt.end())},
                          {"max_us", *std::max_element(rtt.begin(), rtt.end())}};
    std::cout << out.dump() << std::endl;
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "fdpe-dds-pingpong: " << e.what() << "\n";
    return 1;
  }
}
