#pragma once
// Shared by the fuzzers and fuzz_seed_gen (docs/fuzzing.md): the receiving agent the wire and
// checkpoint fuzzers feed, so that the seeds fuzz_seed_gen writes are samples that agent accepts,
// the CSV layouts and conversions fuzz_csv_log reads its inputs with (the same for its seeds),
// and quiet logging. Header-only; every fuzzer is one translation unit plus this.
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include <unistd.h>

#include "fdpe/agent/checkpoint.hpp"
#include "fdpe/config/config.hpp"
#include "fdpe/core/exchange.hpp"
#include "fdpe/net/protocol.hpp"
#include "fdpe/problem/dataset.hpp"
#include "fdpe/runtime/log.hpp"

namespace fdpe::fuzz {

/// The receiving agent: agent 0 of the built-in default configuration (docs/config.md), with
/// three neighbours, as fdpe-agent --id 0 would be. Its run_id and fingerprint are the ones a
/// genuine sender of that configuration puts in every message.
inline constexpr int kAgent = 0;
inline const std::vector<int>& neighbours() {
  static const std::vector<int> n{1, 2, 3};
  return n;
}
/// The neighbour that sends the seed samples.
inline constexpr int kSender = 1;
/// Features of the AUV scenario (config::ScenarioConfig "auv_lqr"): phi has 2 x 3 entries.
inline constexpr int kFeatures = 3;

struct Identity {
  config::Config cfg;
  net::PeerIdentity self;
  core::RoundSchedule schedule;
};

inline const Identity& identity() {
  static const Identity id = [] {
    Identity i;
    i.cfg = config::default_config();
    i.self.agent = kAgent;
    i.self.run_id = i.cfg.swarm.run_id;
    i.self.incarnation = net::make_incarnation(1, 0);
    i.self.fingerprint = config::fingerprint_of(config::canonical_text(i.cfg));
    i.schedule.runs = static_cast<std::uint32_t>(i.cfg.algorithm.runs.size());
    i.schedule.epochs = i.cfg.algorithm.epochs;
    i.schedule.iterations = i.cfg.scenario.samples() / i.cfg.algorithm.minibatch;
    i.schedule.agreement = 3;  // agreement rounds (mu_theta: auto): tags with epoch -1 are rounds too
    return i;
  }();
  return id;
}

/// A transport that drops what the protocol sends (the fuzzers look at the receiving side only).
class NullTransport final : public net::PeerTransport {
 public:
  void send(const net::PeerMessage&) override {}
};

/// fuzz_csv_log's first layout: a fleet file read as agent 1, with a column for every role of
/// the probabilities mode (scenario.dataset, config.hpp).
inline problem::CsvLayout csv_fleet_layout() {
  problem::CsvLayout L;
  L.agent = 1;
  L.agent_column = "agent";
  L.fleet = true;
  L.state = {"y", "z"};
  L.action = {"a"};
  L.next_state = {"y2", "z2"};
  L.reward = "r";
  L.terminal = "done";
  L.truncated = "cut";
  L.behaviour_prob = "mu";
  L.target_prob = "pi";
  return L;
}
/// Its conversion: quadratic features of [y, z], gamma 0.9, weights pi / mu, discrete actions.
inline core::LogConversion csv_fleet_conversion() {
  core::LogConversion c;
  c.features.kind = core::FeatureKind::kQuadratic;
  c.features.state_dim = 2;
  c.gamma = 0.9;
  c.weights = core::WeightSource::kProbabilities;
  c.discrete_actions = true;
  return c;
}
/// The second layout: precomputed features, as the export's features.csv has them
/// (agent,n,x_0..x_2,x_next_0..x_next_2,r,xi), in agent 0's own file (rows of another agent are
/// refused).
inline problem::CsvLayout csv_columns_layout() {
  problem::CsvLayout L;
  L.agent = 0;
  L.agent_column = "agent";
  L.fleet = false;
  L.x = {"x_0", "x_1", "x_2"};
  L.x_next = {"x_next_0", "x_next_1", "x_next_2"};
  L.reward = "r";
  L.xi = "xi";
  return L;
}
/// Its conversion: the columns as features, xi taken as it is.
inline core::LogConversion csv_columns_conversion() {
  core::LogConversion c;
  c.features.kind = core::FeatureKind::kColumns;
  c.features.columns = 3;
  c.gamma = 0.9;
  c.weights = core::WeightSource::kXi;
  return c;
}
/// The state columns fuzz_csv_log reads with problem::read_csv_columns (fdpe-value's reader).
inline const std::vector<std::string>& csv_value_columns() {
  static const std::vector<std::string> names{"y", "z"};
  return names;
}

/// Once per process: only errors reach stderr (a rejected sample logs a warning, and libFuzzer
/// runs millions of them), as JSON.
inline void quiet_logging() {
  static const bool done = [] {
    runtime::init_logging("fuzz", kAgent, "error", "json");
    return true;
  }();
  (void)done;
}

/// A scratch folder of this process for fuzzers that must go through files: in /dev/shm when
/// there is one (no disk I/O per input), else in $TMPDIR or /tmp. Left behind at exit (a
/// libFuzzer crash gives no chance to clean up); the name holds the pid.
inline std::filesystem::path scratch_dir(const std::string& name) {
  std::error_code ec;
  const char* tmp = std::getenv("TMPDIR");
  const std::filesystem::path base = std::filesystem::is_directory("/dev/shm", ec) ? std::filesystem::path("/dev/shm")
                                     : tmp != nullptr && *tmp != '\0'             ? std::filesystem::path(tmp)
                                                                                   : std::filesystem::path("/tmp");
  std::filesystem::path d = base / ("fdpe-" + name + "-" + std::to_string(::getpid()));
  std::filesystem::create_directories(d);
  return d;
}

}  // namespace fdpe::fuzz
