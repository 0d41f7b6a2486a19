// One process of the multi-process exchange test (test_dds_exchange): an agent that runs
// publish/collect rounds over DdsNeighbourExchange with deterministic vectors, checks every
// received vector bit for bit against the sender's formula, and writes a JSON summary.
//
//   dds_exchange_peer --domain D --agent k --neighbours 0,2 --runs 1 --epochs 2 --iterations 100
//                     --run-id ID --out result.json [--skip-match] [--die-after R] ...
//
// Exit codes: 0 success, 2 bad arguments, 3 timeout or peer lost, 4 stopped, 5 other error.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdint>
#include <cstring>
#include <fstream>
#include <iostream>
#include <signal.h>
#include <sstream>
#include <string>
#include <unistd.h>
#include <vector>

#include "fdpe/dds/exchange.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/runtime/log.hpp"

namespace {

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

/// The vector agent `agent` sends for `tag`: pseudo-random doubles, plus a few -0.0 and
/// subnormals, so that any rounding or text round trip would show.
std::vector<double> make_phi(int agent, const fdpe::core::IterationTag& t, int dim) {
  std::vector<double> v(static_cast<std::size_t>(dim));
  for (int j = 0; j < dim; ++j) {
    const std::uint64_t h =
        splitmix64((static_cast<std::uint64_t>(agent) << 48) ^ (static_cast<std::uint64_t>(t.run) << 40) ^
                   (static_cast<std::uint64_t>(t.epoch) << 24) ^ (static_cast<std::uint64_t>(t.iteration) << 8) ^
                   static_cast<std::uint64_t>(j));
    double x = (static_cast<double>(h >> 11) * 0x1p-53 - 0.5) * (1.0 + agent) * 1e3;
    if (j == 0 && t.iteration % 17 == 0) x = -0.0;
    if (j == 1 && t.iteration % 19 == 0) x = 4.9406564584124654e-324;
    v[static_cast<std::size_t>(j)] = x;
  }
  return v;
}

struct Fnv {
  std::uint64_t h = 1469598103934665603ULL;
  void add(const double* p, std::size_t n) {
    const auto* b = reinterpret_cast<const unsigned char*>(p);
    for (std::size_t i = 0; i < n * sizeof(double); ++i) {
      h ^= b[i];
      h *= 1099511628211ULL;
    }
  }
  std::string hex() const {
    std::ostringstream os;
    os << std::hex << h;
    return os.str();
  }
};

std::vector<int> parse_ids(const std::string& s) {
  std::vector<int> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(std::stoi(item));
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"FDPE DDS exchange test peer"};
  fdpe::config::DdsConfig cfg;
  int agent = 0, runs = 1, epochs = 1, iterations = 10, dim = 6, die_after = -1, participant_id = -1;
  std::string neighbours_arg, run_id = "peer-test", out_path;
  bool skip_match = false;
  app.add_option("--domain", cfg.domain)->required();
  app.add_option("--agent", agent)->required();
  app.add_option("--neighbours", neighbours_arg, "comma-separated ascending ids");
  app.add_option("--runs", runs);
  app.add_option("--epochs", epochs);
  app.add_option("--iterations", iterations);
  app.add_option("--dim", dim);
  app.add_option("--run-id", run_id);
  app.add_option("--out", out_path)->required();
  app.add_option("--profiles", cfg.profiles_file);
  app.add_option("--participant-profile", cfg.participant_profile);
  app.add_option("--participant-id", participant_id, "fixed RTPS participant id (default: automatic)");
  app.add_option("--start-timeout", cfg.start_timeout_s);
  app.add_option("--iteration-timeout", cfg.iteration_timeout_s);
  app.add_option("--end-timeout", cfg.end_timeout_s);
  app.add_option("--log-interval", cfg.log_interval_s);
  app.add_option("--liveliness-lease", cfg.liveliness_lease_s);
  app.add_option("--heartbeat-ms", cfg.heartbeat_ms);
  app.add_flag("--skip-match", skip_match, "do not wait for matching before the first round");
  app.add_option("--die-after", die_after, "SIGKILL itself after this many rounds (peer-loss test)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }

  fdpe::runtime::init_logging("dds_exchange_peer", agent, "info");
  nlohmann::json result = {{"agent", agent}, {"status", "error"}};
  auto write_result = [&] {
    std::ofstream f(out_path);
    f << result.dump() << "\n";
  };
  int code = 5;
  try {
    const std::vector<int> neighbours = parse_ids(neighbours_arg);
    fdpe::dds::Participant participant(cfg, "fdpe-peer-" + std::to_string(agent), participant_id);
    fdpe::dds::DdsNeighbourExchange ex(participant, cfg, run_id, agent, neighbours, dim);
    result["degree"] = ex.degree();
    if (!skip_match && !ex.wait_matched(cfg.start_timeout_s)) {
      result["status"] = "matching_timeout";
      result["writer_matched"] = ex.writer_matched();
      result["reader_matched"] = ex.reader_matched();
      write_result();
      return 3;
    }
    result["writer_matched"] = ex.writer_matched();
    result["reader_matched"] = ex.reader_matched();

    Fnv sent;
    std::vector<Fnv> received(neighbours.size());
    std::uint64_t rounds = 0, mismatches = 0;
    std::vector<const double*> got;
    std::string status = "ok";
    for (int r = 0; r < runs && status == "ok"; ++r) {
      for (int e = 0; e < epochs && status == "ok"; ++e) {
        for (int i = 0; i < iterations; ++i) {
          const fdpe::core::IterationTag tag{static_cast<std::uint32_t>(r), e, i};
          const std::vector<double> phi = make_phi(agent, tag, dim);
          ex.publish(tag, phi);
          sent.add(phi.data(), phi.size());
          const auto st = ex.collect(tag, got);
          if (st != fdpe::core::ExchangeStatus::kOk) {
            status = st == fdpe::core::ExchangeStatus::kTimeout    ? "timeout"
                     : st == fdpe::core::ExchangeStatus::kPeerLost ? "peer_lost"
                                                                   : "stopped";
            result["failed_at"] = tag.str();
            break;
          }
          for (std::size_t n = 0; n < neighbours.size(); ++n) {
            const std::vector<double> want = make_phi(neighbours[n], tag, dim);
            if (std::memcmp(want.data(), got[n], want.size() * sizeof(double)) != 0) ++mismatches;
            received[n].add(got[n], static_cast<std::size_t>(dim));
          }
          ++rounds;
          if (die_after >= 0 && rounds >= static_cast<std::uint64_t>(die_after)) raise(SIGKILL);
        }
      }
    }
    result["rounds"] = rounds;
    result["mismatches"] = mismatches;
    result["sent"] = sent.hex();
    nlohmann::json rec = nlohmann::json::object();
    for (std::size_t n = 0; n < neighbours.size(); ++n) rec[std::to_string(neighbours[n])] = received[n].hex();
    result["received"] = rec;
    if (status == "ok") result["acknowledged"] = ex.wait_acknowledged(cfg.end_timeout_s);
    const auto c = ex.counters();
    result["counters"] = {{"published", c.published},
                          {"accepted", c.accepted},
                          {"stale", c.stale},
                          {"duplicates", c.duplicates},
                          {"rejected", c.rejected}};
    result["status"] = status;
    code = status == "ok" ? 0 : status == "stopped" ? 4 : 3;
  } catch (const std::exception& e) {
    result["error"] = e.what();
    fdpe::runtime::log_error("peer_failed", {{"error", e.what()}});
    code = 5;
  }
  write_result();
  return code;
}
