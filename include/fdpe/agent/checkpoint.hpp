#pragma once
// What fdpe-agent persists in its state directory, and how it is encoded. The files themselves
// (format version, SHA-256, atomic durable writes, fallback to the previous generation) are
// runtime::CheckpointStore's; this is the payload inside (CBOR, docs/outputs.md).
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/core/problem.hpp"
#include "fdpe/core/runner.hpp"
#include "fdpe/net/protocol.hpp"
#include "fdpe/report/agent_results.hpp"

namespace fdpe::agent {

/// The complete state of one agent between rounds: enough to resume with the same bits.
struct AgentCheckpoint {
  std::uint64_t fingerprint = 0;  ///< of the configuration (config::canonical_text)
  std::string run_id;
  int agent = -1;
  /// scenario.kind dataset: problem::log_digest of the agent's log (its data is its file's, not
  /// the configuration's, so the fingerprint alone cannot tell an edited file); empty otherwise.
  std::string data_digest;
  bool complete = false;          ///< the end barrier passed: nothing is left to do
  core::RunnerPosition position;  ///< run and algorithm state (RNG streams, epoch, iteration, iterates)
  net::PeerProtocol::State exchange;  ///< own and received vectors of the retention window
  /// Results so far, the current run's included, without their thetas (encode ignores them;
  /// decode returns them empty): those are the first `journal_records` records of the results
  /// journal (agent/journal.hpp), `recorded[i]` of them run i's, and the journal's hash chain
  /// after them is `journal_chain`. So the checkpoint's size does not grow with the epochs.
  std::vector<report::AgentRunResult> runs;
  std::vector<std::uint64_t> recorded;  ///< one per run: its records in the journal
  std::uint64_t journal_records = 0;
  std::uint64_t journal_chain = 0;
};

/// CBOR with a schema number. decode throws core::StateError with a one-line reason.
std::vector<std::uint8_t> encode(const AgentCheckpoint& c);
AgentCheckpoint decode_checkpoint(const std::vector<std::uint8_t>& bytes);

/// The agent's own copy of its dataset (a robot keeps its data): CBOR, same file format.
struct DataCopy {
  std::uint64_t fingerprint = 0;
  std::string run_id;
  core::RawDataset data;
};
std::vector<std::uint8_t> encode(const DataCopy& d);
DataCopy decode_data_copy(const std::vector<std::uint8_t>& bytes);

}  // namespace fdpe::agent
