#pragma once
// Portable, deterministic random numbers. Nothing here uses <random>'s distributions, whose
// output differs between standard libraries: the generator is xoshiro256** and the uniform,
// normal and permutation transforms are written out below, so every platform draws the same
// numbers from the same seed.
#include <array>
#include <cstdint>
#include <vector>

namespace fdpe::core {

/// What a random stream is used for. Streams are derived from (seed, agent, purpose), never
/// shared, so the data generator, each agent and the simulator draw identical numbers in any
/// process start order.
enum class StreamPurpose : std::uint64_t {
  kTopology = 1,
  kData = 2,
  kPermutation = 3,
  kInitialPoint = 4,
  kModel = 5,  ///< a scenario's shared model (finite MDP: rewards, target policy, features)
};

/// SplitMix64 step: used for seeding and for mixing stream identifiers.
std::uint64_t splitmix64(std::uint64_t& state);

/// xoshiro256** 1.0 (Blackman & Vigna). Not thread-safe; copyable; state is 4 words.
class Rng {
 public:
  using State = std::array<std::uint64_t, 4>;

  /// Seeds the 256-bit state from one 64-bit value through SplitMix64.
  explicit Rng(std::uint64_t seed = 0);
  /// The independent stream for (seed, agent, purpose). agent < 0 denotes "global" (topology).
  static Rng stream(std::uint64_t seed, std::int64_t agent, StreamPurpose purpose);

  std::uint64_t next_u64();
  /// Uniform on [0, 1) with 53 random bits.
  double uniform01();
  /// Uniform on [lo, hi).
  double uniform(double lo, double hi);
  /// Uniform integer on [0, n), n > 0, unbiased (rejection sampling).
  std::uint64_t below(std::uint64_t n);
  /// Standard normal by Marsaglia's polar method (uses only sqrt and log). The second variate
  /// of each pair is discarded so that the state stays exactly four words.
  double normal();
  /// Normal with mean m and standard deviation s.
  double normal(double m, double s) { return m + s * normal(); }
  /// Fisher-Yates shuffle of 0..n-1 into out (resized to n).
  void permutation(std::size_t n, std::vector<std::uint32_t>& out);

  const State& state() const noexcept { return s_; }
  void set_state(const State& s) noexcept { s_ = s; }
  bool operator==(const Rng& o) const noexcept { return s_ == o.s_; }

 private:
  State s_{};
};

// Inline: the permutation of every epoch draws J of these per agent, in the simulator's hot path.
inline std::uint64_t Rng::next_u64() {
  auto rotl = [](std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); };
  const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
  const std::uint64_t t = s_[1] << 17;
  s_[2] ^= s_[0];
  s_[3] ^= s_[1];
  s_[1] ^= s_[2];
  s_[0] ^= s_[3];
  s_[2] ^= t;
  s_[3] = rotl(s_[3], 45);
  return result;
}

inline std::uint64_t Rng::below(std::uint64_t n) {
  // Lemire's multiply-and-reject: unbiased, and a division only on the rare rejection path.
  __extension__ using u128 = unsigned __int128;
  std::uint64_t x = next_u64();
  u128 m = static_cast<u128>(x) * n;
  std::uint64_t low = static_cast<std::uint64_t>(m);
  if (low < n) {
    const std::uint64_t threshold = (0 - n) % n;
    while (low < threshold) {
      x = next_u64();
      m = static_cast<u128>(x) * n;
      low = static_cast<std::uint64_t>(m);
    }
  }
  return static_cast<std::uint64_t>(m >> 64);
}

}  // namespace fdpe::core
