#pragma once
// The transport seam. An agent publishes its vector for one (run, epoch, iteration) and then
// collects its neighbours' vectors for the same tag. The simulator implements this in memory;
// fdpe_dds implements it over Fast DDS. Pure interface: no I/O here.
#include <cstdint>
#include <string>
#include <vector>

namespace fdpe::core {

/// Identifies one exchange round. `run` numbers the algorithm runs of one swarm session.
struct IterationTag {
  std::uint32_t run = 0;
  std::int64_t epoch = 0;
  std::int32_t iteration = 0;
  bool operator==(const IterationTag& o) const {
    return run == o.run && epoch == o.epoch && iteration == o.iteration;
  }
  bool operator!=(const IterationTag& o) const { return !(*this == o); }
  /// Strict order: run, then epoch, then iteration.
  bool operator<(const IterationTag& o) const {
    if (run != o.run) return run < o.run;
    if (epoch != o.epoch) return epoch < o.epoch;
    return iteration < o.iteration;
  }
  std::string str() const {
    return "run " + std::to_string(run) + " epoch " + std::to_string(epoch) + " iteration " +
           std::to_string(iteration);
  }
};

enum class ExchangeStatus {
  kOk,        ///< every neighbour's vector for the tag is in
  kTimeout,   ///< the wait exceeded its limit
  kStopped,   ///< stop() was requested
  kPeerLost,  ///< a neighbour lost liveliness and cannot deliver
};

/// One agent's endpoint of the exchange. Not thread-safe: one agent thread drives it.
class NeighbourExchange {
 public:
  virtual ~NeighbourExchange() = default;
  /// The neighbours whose vectors collect() returns, ascending.
  virtual const std::vector<int>& neighbours() const = 0;
  /// Sends this agent's vector for `tag` to every neighbour.
  virtual void publish(const IterationTag& tag, const std::vector<double>& phi) = 0;
  /// Waits until the vector of every neighbour for exactly `tag` is in, then sets out[i] to
  /// neighbours()[i]'s vector. Pointers stay valid until the next collect(). Vectors of later
  /// tags that arrive early are kept for their own round; older and duplicate ones are dropped.
  virtual ExchangeStatus collect(const IterationTag& tag, std::vector<const double*>& out) = 0;
};

}  // namespace fdpe::core
