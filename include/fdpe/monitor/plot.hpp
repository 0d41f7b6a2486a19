#pragma once
// `fdpe-monitor plot`: a figure drawn from the logs alone. PlotCollector extracts, line by line,
// every agent's squared empirical error per epoch and run (`epoch` lines), its restarts
// (agent_start after its first, or with start > 1), its stalls (gaps between two of its lines
// longer than the stall threshold) and the launcher's kills and failures; plot_png() draws them
// with gnuplot: one panel per run (every agent's curve and their mean against the epoch, log y
// axis) and one panel of the restarts, stalls and kills against the wall-clock seconds since
// the first line.
//
// Thread safety: none within one collector; plot_png() shares no state.
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "fdpe/monitor/model.hpp"

namespace fdpe::monitor {

struct PlotRun {
  std::string name, algorithm;
  /// agent -> (epoch, sq_emp_error), by epoch; only finite values > 0 (what a log axis shows).
  /// An epoch logged twice (recomputed after a restart) keeps its last value.
  std::map<int, std::vector<std::pair<std::int64_t, double>>> agents;
  /// (epoch, mean over the agents that have a value at that epoch).
  std::vector<std::pair<std::int64_t, double>> mean;
};

struct PlotEvent {
  int agent = 0;
  double t = 0.0;         ///< seconds since the first line
  double duration = 0.0;  ///< stalls: the gap's length
};

struct PlotData {
  std::vector<PlotRun> runs;  ///< by run index
  std::vector<PlotEvent> restarts, stalls, kills;
  int agents = 0;             ///< K (highest id + 1, or agent_start's "agents")
  double first_ts = 0.0;      ///< Unix seconds of the first line
  double duration_s = 0.0;    ///< last line - first line
  double stall_after_s = 0.0;
  std::uint64_t lines = 0, skipped = 0;
  /// Whether there is no curve to draw (no epoch line with a finite sq_emp_error > 0).
  bool empty() const;
};

class PlotCollector {
 public:
  /// `stall_after_s`: fixed threshold (--stall-after); unset: derived as SwarmModel does.
  explicit PlotCollector(std::optional<double> stall_after_s = std::nullopt, double min_stall_s = 10.0);
  ~PlotCollector();
  PlotCollector(const PlotCollector&) = delete;
  PlotCollector& operator=(const PlotCollector&) = delete;
  /// One log line; the same acceptance rules as SwarmModel::feed (lines without a valid "ts" give
  /// curves but no events). Returns whether it was used. Never throws on bad input.
  bool feed(std::string_view line);
  PlotData data() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct PlotOptions {
  std::string gnuplot = "gnuplot";  ///< looked up on PATH when it has no '/'
  int width = 1400;                 ///< pixels
  int panel_height = 460;           ///< pixels per row of panels
  std::string title;                ///< above the panels (e.g. the paths plotted)
  double timeout_s = 120.0;         ///< gnuplot is killed after this long
};

/// Writes `png` (its data and script go to a temporary folder, removed afterwards). Returns an
/// empty string on success, else one line: "nothing to plot: ..." when data.empty(), "gnuplot
/// not found on PATH (install gnuplot-nox)", or gnuplot's failure with the end of its output.
/// Never throws.
std::string plot_png(const PlotData& data, const std::filesystem::path& png, const PlotOptions& opts = {});

}  // namespace fdpe::monitor
