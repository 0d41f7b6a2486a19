#pragma once
// Logged data for scenario.kind: dataset (docs/datasets.md): each agent reads its own transitions
// from a file on its own host, a CSV file with a header or an HDF5 file in the Minari episode
// layout, and converts them into its LocalDataset with the configured features and importance
// weights. Nothing leaves the host: the agents exchange only their combine vectors.
//
// Errors: every function here throws DatasetError, one line naming the file, the row (CSV) or
// the episode and step (HDF5), and the column, e.g.
//   data/agent-3.csv:17: column mu: must be > 0 (got 0)
// DatasetError is a core::Error, so the services exit with 2 (bad input) on it.
//
// HDF5 files are read in a child process (runtime::Subprocess::fork_call): libhdf5 can crash or
// hang on a malformed file, and a crash there must not take the agent down. The child streams
// the episodes to the parent through a pipe; a child that dies or stays silent for
// kHdf5SilenceS is reported as a malformed file.
//
// Thread safety: the functions share no state. read_agent_log forks for HDF5 files: call it
// before starting threads that hold locks the child could need (glibc's malloc is fork-safe).
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/core/logged.hpp"

namespace fdpe::problem {

class DatasetError : public core::InvalidArgument {
 public:
  using core::InvalidArgument::InvalidArgument;
};

/// A child reading an HDF5 file that sends nothing for this long is taken to hang.
inline constexpr double kHdf5SilenceS = 60.0;

/// Where each sample of a log came from, for messages: CSV line numbers (1-based, the header is
/// line 1), or HDF5 episodes (their names and first samples).
struct LogOrigin {
  std::string file;
  std::vector<std::uint64_t> lines;  ///< CSV: the line of sample n
  struct Episode {
    std::string name;
    std::size_t first = 0;  ///< its first sample
  };
  std::vector<Episode> episodes;     ///< HDF5, in sample order
  /// "file:line" or "file: episode_3 step 5" for sample n.
  std::string where(std::size_t n) const;
};

/// One agent's log, as read.
struct AgentLog {
  core::LoggedData data;
  LogOrigin origin;
  std::size_t episodes = 0;  ///< HDF5: episodes read (CSV: 0)
};

/// The CSV columns one agent reads (from scenario.dataset), and whose rows it takes.
struct CsvLayout {
  int agent = 0;
  std::string agent_column;  ///< empty = none
  bool fleet = false;        ///< rows of other agents are skipped (else they are refused)
  std::vector<std::string> state, action, next_state, x, x_next;
  std::string reward, terminal, truncated;            ///< reward required; the others empty = not read
  std::string behaviour_prob, target_prob, log_ratio, xi;  ///< empty = not read
};
/// The layout of agent `id` under cfg (the columns its weights and features need).
CsvLayout csv_layout(const config::Config& cfg, int id);

/// A streaming CSV log parser: feed() the file in pieces of any size, then finish(). Exact: a
/// number is parsed with std::from_chars, so a double written with %.17g reads back to the same
/// bits. Fields are separated by commas; a header name or a field may be quoted ("..."); a line
/// may end with \r\n; empty lines are skipped. Booleans (terminal, truncated) are 0/1, true/false
/// (any case) or 0.0/1.0. NaN and infinities are read as such (the conversion refuses them, with
/// the row). Throws DatasetError naming `file`, the line and the column.
class CsvLogParser {
 public:
  CsvLogParser(CsvLayout layout, std::string file);
  ~CsvLogParser();
  CsvLogParser(const CsvLogParser&) = delete;
  CsvLogParser& operator=(const CsvLogParser&) = delete;
  void feed(const char* data, std::size_t n);
  /// The file's size, when known: the columns are reserved for about as many rows at once (an
  /// estimate from the first row), instead of growing.
  void expect_bytes(std::size_t n);
  /// The rows taken; refuses a file without a header or without any row for this agent.
  AgentLog finish();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Named numeric columns of a CSV file with a header (fdpe-value's states): rows x names,
/// row-major, and each row's line. Parsed as the logs are (exact, quotes, \r\n, empty lines).
/// Throws DatasetError naming the file, the line and the column.
struct CsvColumns {
  std::vector<double> values;
  std::vector<std::uint64_t> lines;
  std::size_t rows() const { return lines.size(); }
};
CsvColumns read_csv_columns(const std::string& path, const std::vector<std::string>& names);

/// Reads agent `id`'s log (scenario.dataset of cfg: its own file, or its rows of a fleet file).
/// Throws DatasetError: a missing or unreadable file, a missing column, a ragged row, a value
/// that is not a number, an empty file, a per-agent file whose agent column names another agent,
/// an HDF5 file that is not in the Minari layout, truncated or corrupted.
AgentLog read_agent_log(const config::Config& cfg, int id);

/// SHA-256 (64 hex digits) of a log's values, in a fixed order, independent of the file's format
/// and of the rows of other agents: what an agent's checkpoint records of its data.
std::string log_digest(const core::LoggedData& log);

/// The conversion of scenario.dataset (features, gamma, weights, target policy).
core::LogConversion log_conversion(const config::Config& cfg);

/// read_agent_log, then core::to_local_dataset, with a bad value's SampleError relocated to its
/// file, row or episode, and column (a DatasetError).
struct LoadedLog {
  core::LocalDataset data;
  core::ImportanceDiagnostics importance;
  core::LogSummary summary;
  std::string file;
  std::string digest;
  std::size_t episodes = 0;
};
LoadedLog load_agent_log(const config::Config& cfg, int id);

}  // namespace fdpe::problem
