#pragma once
// Exit codes shared by every FDPE service (documented in docs/operations.md and each --help),
// and the one mapping from an exception to them that every main uses.
#include <exception>

#include "fdpe/core/errors.hpp"

namespace fdpe::runtime {
enum ExitCode : int {
  kExitOk = 0,           ///< finished
  kExitError = 1,        ///< unexpected internal or I/O error
  kExitBadConfig = 2,    ///< bad command line or configuration (one-line message on stderr)
  kExitTimeout = 3,      ///< a peer was lost or a wait timed out (message says what was awaited)
  kExitDiverged = 4,     ///< an iterate diverged (message names the epoch and suggests smaller steps)
  kExitStopped = 5,      ///< stopped by SIGINT/SIGTERM before completion; state is consistent
  kExitChildFailed = 6,  ///< fdpe-swarm: one or more launched processes failed
  kExitIntegrity = 7,    ///< fdpe-agent: a neighbour's re-sent vector differs from the one received before
};

/// Where a service was when an exception ended it.
enum class Stage {
  kStarting,  ///< building the service from its command line, config, state and data: nothing ran yet
  kRunning,   ///< running
};

/// What an exception that ends a service means (docs/operations.md, "Exit codes"), the one
/// mapping every main uses: a core::DivergenceError is kExitDiverged; any other failure while
/// starting, and every other core::Error (bad input: a config, dataset, state, credential, path
/// or option value; config::ConfigError, problem::DatasetError, security::CredentialsError,
/// monitor::PathError, ... derive from it) is kExitBadConfig; anything else is kExitError.
inline int exit_code_of(const std::exception& e, Stage stage) noexcept {
  if (dynamic_cast<const core::DivergenceError*>(&e) != nullptr) return kExitDiverged;
  if (stage == Stage::kStarting || dynamic_cast<const core::Error*>(&e) != nullptr) return kExitBadConfig;
  return kExitError;
}
}  // namespace fdpe::runtime
