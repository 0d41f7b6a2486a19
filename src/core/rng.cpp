#include "fdpe/core/rng.hpp"

#include <cmath>

namespace fdpe::core {

std::uint64_t splitmix64(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

Rng::Rng(std::uint64_t seed) {
  std::uint64_t sm = seed;
  for (auto& w : s_) w = splitmix64(sm);
}

Rng Rng::stream(std::uint64_t seed, std::int64_t agent, StreamPurpose purpose) {
  // Mix the three identifiers through SplitMix64 one after the other: distinct triples give
  // unrelated 64-bit seeds, and the seed then expands into the full state.
  std::uint64_t h = seed;
  std::uint64_t mixed = splitmix64(h);
  h = mixed ^ static_cast<std::uint64_t>(agent + 1) * 0xD1B54A32D192ED03ULL;
  mixed = splitmix64(h);
  h = mixed ^ static_cast<std::uint64_t>(purpose) * 0xAEF17502108EF2D9ULL;
  return Rng(splitmix64(h));
}

double Rng::uniform01() { return static_cast<double>(next_u64() >> 11) * 0x1.0p-53; }

double Rng::uniform(double lo, double hi) { return lo + (hi - lo) * uniform01(); }

double Rng::normal() {
  double u, v, s;
  do {
    u = 2.0 * uniform01() - 1.0;
    v = 2.0 * uniform01() - 1.0;
    s = u * u + v * v;
  } while (s >= 1.0 || s == 0.0);
  return u * std::sqrt(-2.0 * std::log(s) / s);
}

void Rng::permutation(std::size_t n, std::vector<std::uint32_t>& out) {
  out.resize(n);
  for (std::size_t i = 0; i < n; ++i) out[i] = static_cast<std::uint32_t>(i);
  for (std::size_t i = n; i > 1; --i) {
    const std::size_t j = static_cast<std::size_t>(below(i));
    std::swap(out[i - 1], out[j]);
  }
}

}  // namespace fdpe::core
