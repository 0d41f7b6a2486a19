#pragma once
// One agent's state directory (agent.state_dir, systemd's StateDirectory=):
//
//   lock                         flock held while the agent runs (two processes never share it)
//   starts                       how many times the agent started (its incarnations count up)
//   checkpoints/checkpoint-*.bin the last two checkpoints (runtime::CheckpointStore)
//   data/checkpoint-*.bin        the agent's own copy of its dataset, kept on first receipt
//   results.journal              every recorded theta, appended (agent/journal.hpp)
//   references.json              theta_o and theta_emp as the data generator published them
//
// Thread safety: the agent thread uses it, except save_checkpoint(), which the checkpoint writer
// thread calls (one at a time).
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <vector>

#include "fdpe/agent/checkpoint.hpp"
#include "fdpe/agent/journal.hpp"
#include "fdpe/agent/references.hpp"
#include "fdpe/runtime/checkpoint_store.hpp"
#include "fdpe/runtime/state_dir.hpp"

namespace fdpe::agent {

class AgentState {
 public:
  /// Creates and locks `dir`. Throws std::runtime_error (one line) when another process holds
  /// it or it cannot be created.
  explicit AgentState(std::filesystem::path dir);

  const std::filesystem::path& dir() const { return dir_; }

  /// Counts this start durably and returns how many starts came before it (0 on the first).
  /// The count survives --fresh, so that incarnations only grow.
  std::uint32_t count_start();

  /// The newest checkpoint that is intact and decodes, with every file rejected on the way (a
  /// file that is intact but does not decode is reported with reason "undecodable").
  struct Loaded {
    std::optional<AgentCheckpoint> checkpoint;
    std::uint64_t generation = 0;
    struct Rejected {
      std::filesystem::path path;
      std::string reason;
      std::string detail;
    };
    std::vector<Rejected> rejected;
  };
  Loaded load_checkpoint();
  /// Syncs the results journal, then writes `c`. Returns the generation written. Any thread (the
  /// checkpoint writer's), while the agent thread appends to the journal.
  std::uint64_t save_checkpoint(const AgentCheckpoint& c);

  /// The dataset copy, if one is stored and intact (a damaged copy is reported in *problem and
  /// ignored: the data generator can send it again).
  std::optional<DataCopy> load_data(std::string* problem);
  void save_data(const DataCopy& d);

  /// The references (theta_o, theta_emp) kept from the data generator, so that an agent restarted
  /// after the generator has left still logs its errors. nullopt when none are stored, or they
  /// are of another configuration or run, or unreadable (the generator may send them again).
  std::optional<References> load_references(std::uint64_t fingerprint, const std::string& run_id);
  void save_references(std::uint64_t fingerprint, const std::string& run_id, const References& r);

  /// --fresh: removes the checkpoints, the dataset copy and the references and empties the
  /// results journal (not the start count).
  void discard();
  /// The results journal. Opened (not replayed) with the directory; see ResultsJournal.
  ResultsJournal& journal() { return *journal_; }

 private:
  std::filesystem::path dir_;
  runtime::StateDirLock lock_;
  std::unique_ptr<runtime::CheckpointStore> checkpoints_;
  std::unique_ptr<runtime::CheckpointStore> data_;
  std::unique_ptr<ResultsJournal> journal_;
};

}  // namespace fdpe::agent
