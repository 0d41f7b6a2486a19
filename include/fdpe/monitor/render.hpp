#pragma once
// What fdpe-monitor prints from a Snapshot: the table (a terminal redraws it in place), the
// one-line network summary, the JSON document of --once --json, and the plain periodic lines for
// pipes and files (the summary plus the agents whose state changed). Pure functions of their
// arguments (ChangeTracker keeps the previous states); no I/O.
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "fdpe/monitor/model.hpp"

namespace fdpe::monitor {

struct TableStyle {
  /// ANSI colour: failed and lost red, stalled and restarting yellow, finished green. Without
  /// colour those rows carry a marker in the first column instead: '!' (failed, lost, stalled)
  /// and '~' (restarting).
  bool colour = false;
  /// At most this many agent rows (0 = all); the rest are summarised in one line, the agents
  /// that stand out first.
  int max_rows = 0;
  /// Cut every line to this many characters (0 = no limit; colour codes are not counted).
  int width = 0;
};

/// "fast_diffusion 1/3 epoch 120/1000 (slowest: agent 3) | mean sq_emp_error 1.234e-05 | alive 9/10,
/// finished 0, restarting 1 | restarts 1" and, when some are, the lost/stalled/failed counts.
std::string summary_line(const Snapshot& s);

/// The header, one row per agent (agent, state, run, epoch/E, sq_emp_error, iter/s, restarts,
/// time since its last line, detail), and the summary line; every line ends with '\n'.
std::string render_table(const Snapshot& s, const TableStyle& style = {});

/// The --once --json document (schema "fdpe-monitor/1", docs/monitoring.md): generated_at,
/// stall_after_s, lines, skipped, summary {...}, agents [...]. Unknown numbers are null.
nlohmann::json to_json(const Snapshot& s);
/// One agent's entry of the "agents" array.
nlohmann::json to_json(const AgentView& a);

/// The plain periodic output: each update() returns the summary line (prefixed by the time)
/// followed by one line for every agent whose state, run or detail changed since the previous
/// update (every agent the first time).
class ChangeTracker {
 public:
  std::string update(const Snapshot& s);

 private:
  std::map<int, std::string> last_;  ///< agent -> its state, run and detail last printed
};

}  // namespace fdpe::monitor
