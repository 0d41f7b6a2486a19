#pragma once
// Raw Fast DDS ping-pong (bare DataWriter/DataReader, no FDPE exchange); see dds_raw_pingpong.cpp.
#include <string>
#include <vector>

namespace fdpe::bench {

struct RawOptions {
  int domain = 0;
  std::string profiles;  ///< XML file with fdpe_participant and fdpe_combine_{writer,reader}
  std::string run_id;
  int samples = 10000;
  int warmup = 500;
  int dim = 6;
  double timeout_s = 30;
  /// The lockstep vectors' profiles (fdpe_vectors_{writer,reader}: BEST_EFFORT, VOLATILE)
  /// instead of fdpe_combine_{writer,reader}: the bare floor of dds.combine_protocol: lockstep.
  bool best_effort = false;
};

/// Echoes warmup + samples vectors, then waits for their acknowledgment. Returns 0, or 3 on timeout.
int raw_pong(const RawOptions& o);

/// Round trips in microseconds of the last `samples` of warmup + samples pings; empty on failure.
std::vector<double> raw_ping(const RawOptions& o);

/// The K=2 round pattern on bare Fast DDS: side `me` (0 or 1) writes round i, then takes the
/// other side's round i. Durations of the rounds after the warmup in microseconds; empty on failure.
std::vector<double> raw_symmetric(const RawOptions& o, int me);

}  // namespace fdpe::bench
