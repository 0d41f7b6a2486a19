#pragma once
// Typed errors thrown by fdpe_core. Every message names the offending value, so a caller can
// print e.what() as a one-line diagnostic without adding context of its own.
#include <cstdint>
#include <stdexcept>
#include <string>

namespace fdpe::core {

/// Base of every error thrown by the core.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Invalid argument or invariant violation (dimension mismatch, bad parameter, ...).
class InvalidArgument : public Error {
 public:
  using Error::Error;
};

/// A graph or combination matrix that does not satisfy the requirements (Assumption 2, ...).
class TopologyError : public Error {
 public:
  using Error::Error;
};

/// A serialised agent state that cannot be restored (wrong magic, version, sizes, algorithm).
class StateError : public Error {
 public:
  using Error::Error;
};

/// An iterate became non-finite or its norm exploded. Carries where it happened.
class DivergenceError : public Error {
 public:
  DivergenceError(int agent, std::int64_t epoch, double norm, const std::string& algorithm);
  int agent() const noexcept { return agent_; }
  std::int64_t epoch() const noexcept { return epoch_; }
  double norm() const noexcept { return norm_; }

 private:
  int agent_;
  std::int64_t epoch_;
  double norm_;
};

/// Throws InvalidArgument(msg) when cond is false. For checked numeric/shape invariants.
inline void ensure(bool cond, const std::string& msg) {
  if (!cond) throw InvalidArgument(msg);
}

}  // namespace fdpe::core
