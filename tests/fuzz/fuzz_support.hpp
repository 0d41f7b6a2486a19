#pragma once
// Shared by the fuzzers and fuzz_seed_gen (docs/fuzzing.md): the receiving agent the wire and
// checkpoint fuzzers feed, so that the seeds fuzz_seed_gen writes are samples that agent accepts,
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
