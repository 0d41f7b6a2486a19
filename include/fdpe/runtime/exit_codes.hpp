#pragma once
// Exit codes shared by every FDPE service (documented in docs/operations.md and each --help).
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
}  // namespace fdpe::runtime
