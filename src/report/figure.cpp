// Figure 1 through gnuplot: data files and a script are written next to the PNG, then gnuplot
// runs as a child process with its output captured in figure1.log.
#include <signal.h>

#include <algorithm>
#include <cmath>
#include <exception>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

#include "fdpe/report/report.hpp"
#include "fdpe/runtime/gnuplot.hpp"
#include "gnuplot_script.hpp"
#include "io.hpp"

namespace fdpe::report {

namespace {

namespace fs = std::filesystem;

using detail::gp_quote;
using detail::Series;
using detail::write_series;

std::string colour_of(core::AlgorithmKind k) {
  switch (k) {
    case core::AlgorithmKind::kFastDiffusion: return "#1f3fd6";  // blue
    case core::AlgorithmKind::kGtd2: return "#e8a200";           // yellow-orange
    case core::AlgorithmKind::kAlg2: return "#d62020";           // red
  }
  return "#333333";
}

std::vector<std::pair<double, double>> node_positions(const core::Graph& g) {
  const auto K = static_cast<std::size_t>(g.num_agents);
  if (g.positions.size() == K) return g.positions;
  // Explicit graphs carry no positions: agents on a circle, agent 0 at the top, clockwise.
  std::vector<std::pair<double, double>> p(K);
  const double pi = std::acos(-1.0);
  for (std::size_t k = 0; k < K; ++k) {
    const double a = pi / 2 - 2 * pi * static_cast<double>(k) / static_cast<double>(K == 0 ? 1 : K);
    p[k] = {0.5 + 0.45 * std::cos(a), 0.5 + 0.45 * std::sin(a)};
  }
  return p;
}

// Panel (a)'s data files, named relative to the results folder like every file of the script.
const std::string kNodesFile = "figure1_nodes.dat";
const std::string kEdgesFile = "figure1_edges.dat";

/// The note gnuplot draws in the middle of a panel that has nothing to plot.
std::string centred_note(const std::string& text) {
  return "set label 1 " + gp_quote(text) + " at graph 0.5, graph 0.5 center\n";
}

void append_xy(std::string& out, const std::pair<double, double>& p) {
  detail::append_double(out, p.first);
  out += ' ';
  detail::append_double(out, p.second);
}

void write_topology_data(const fs::path& dir, const core::Graph& g) {
  const auto pos = node_positions(g);
  std::string n = "# x y agent\n";
  for (std::size_t k = 0; k < pos.size(); ++k) {
    append_xy(n, pos[k]);
    n += ' ' + std::to_string(k) + '\n';
  }
  detail::write_file(dir / kNodesFile, n);
  std::string e = "# one edge per block: x y of both ends\n";
  for (const auto& [a, b] : g.edges()) {
    for (int v : {a, b}) {
      append_xy(e, pos[static_cast<std::size_t>(v)]);
      e += '\n';
    }
    e += '\n';
  }
  detail::write_file(dir / kEdgesFile, e);
}

/// Panels (b) and (c): one data file per run and metric.
struct CurveData {
  std::vector<Series> err, emp;
};

CurveData write_curve_data(const fs::path& dir, const std::vector<problem::RunResult>& runs) {
  CurveData d;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const std::string stem = "figure1_run" + std::to_string(i);
    d.err.push_back(write_series(dir / (stem + "_sq_error.dat"), runs[i], &problem::EpochMetrics::sq_error));
    d.emp.push_back(write_series(dir / (stem + "_sq_emp_error.dat"), runs[i], &problem::EpochMetrics::sq_emp_error));
  }
  return d;
}

/// ||theta_emp - theta_o||^2, the dotted level of panel (c): only when known and drawable on a log axis.
std::optional<double> empirical_gap(const ReportContext& ctx) {
  if (ctx.theta_o.size() == 0 || ctx.theta_o.size() != ctx.theta_emp.size()) return std::nullopt;
  const double gap = (ctx.theta_emp - ctx.theta_o).squaredNorm();
  if (!std::isfinite(gap) || gap <= 0.0) return std::nullopt;
  return gap;
}

/// How a run is drawn in both curve panels and named in the legend.
struct RunLook {
  std::string style, label;
};

/// Colour by algorithm, dash type counting the runs of the same algorithm.
std::vector<RunLook> run_looks(const std::vector<problem::RunResult>& runs) {
  std::vector<RunLook> looks(runs.size());
  std::map<core::AlgorithmKind, int> seen;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const problem::RunResult& r = runs[i];
    looks[i].style = "lw 2 dt " + std::to_string(1 + seen[r.kind]++) + " lc rgb '" + colour_of(r.kind) + "'";
    looks[i].label = r.name;
    if (r.diverged) looks[i].label += " (diverged, epoch " + std::to_string(r.diverged_epoch) + ")";
  }
  return looks;
}

std::string figure_title(const config::Config* cfg) {
  std::string title = "Fast Diffusion for Policy Evaluation";
  if (cfg != nullptr) {
    title += " — " + cfg->swarm.run_id + ": K = " + std::to_string(cfg->swarm.agents) +
             ", N = " + std::to_string(cfg->scenario.samples()) + ", B = " + std::to_string(cfg->algorithm.minibatch) +
             ", seed " + std::to_string(cfg->swarm.seed);
    if (cfg->topology.seed) title += " (graph seed " + std::to_string(*cfg->topology.seed) + ")";
  }
  return title;
}

void open_script(std::ostream& s, const config::Config* cfg, const PlotOptions& opts) {
  s << "# Generated by fdpe_report (plot_figure1). File names are relative to the results folder:\n"
    << "# re-run with  cd <results> && gnuplot figure1.gp\n"
    << detail::png_preamble(opts.width, opts.height, "figure1.png");
  // Explicit margins in screen coordinates: the plot areas line up whatever the tick labels need,
  // and one legend for both curve panels sits in the strip below them.
  s << "set multiplot title " << gp_quote(figure_title(cfg)) << " noenhanced\n"
    << "set tmargin at screen 0.86\n";
}

void topology_panel(std::ostream& s, const std::optional<core::Graph>& graph) {
  const int K = graph ? graph->num_agents : 0;
  std::string ta = "(a) network topology";
  if (graph) {
    ta += " (K = " + std::to_string(K) + ", " + std::to_string(graph->edges().size()) + " edges";
    if (graph->positions.size() != static_cast<std::size_t>(K)) ta += ", drawn on a circle";
    ta += ")";
  }
  s << "set lmargin at screen 0.02\nset rmargin at screen 0.32\nset bmargin at screen 0.08\n"
    << "set title " << gp_quote(ta) << " noenhanced\n"
    << "set size ratio -1\nunset key\nunset xtics\nunset ytics\nunset grid\n"
    << "set xrange [-0.05:1.05]\nset yrange [-0.05:1.05]\n";
  if (graph && K > 0) {
    s << "plot " << gp_quote(kEdgesFile) << " using 1:2 with lines lc rgb '#8a8a8a' lw 1, \\\n     "
      << gp_quote(kNodesFile) << " using 1:2 with points pt 7 ps " << (K > 60 ? "0.9" : "1.4") << " lc rgb '#1f3fd6'";
    if (K <= 40)
      s << ", \\\n     " << gp_quote(kNodesFile)
        << " using 1:2:3 with labels offset 0.9,0.9 font ',9' tc rgb '#444444'";
    s << "\n";
  } else {
    s << centred_note("topology not available") << "plot -1 notitle\nunset label 1\n";
  }
}

/// The axes both curve panels share: epochs on x, the errors on a log y axis.
void curve_axes(std::ostream& s, const std::vector<problem::RunResult>& runs) {
  double max_epoch = 1.0;
  for (const auto& r : runs)
    if (!r.curve.empty()) max_epoch = std::max(max_epoch, static_cast<double>(r.curve.back().epoch));
  s << "set bmargin at screen 0.24\nset size noratio\nset xtics\nset ytics\nset mxtics\nset grid xtics ytics lc rgb '#dddddd'\n"
    << "set logscale y\nset format y '10^{%L}'\nset xlabel 'epoch'\n"
    << "set xrange [0:" << format_double(max_epoch) << "]\nset yrange [*:*]\nset offsets 0, 0, graph 0.04, graph 0.04\n";
}

/// A cross where the curve of a diverged run stops: its own data file, and the plot item.
std::string stop_marker(const Series& se, core::AlgorithmKind kind) {
  fs::path stop = se.file;
  stop.replace_extension(".stop.dat");
  detail::write_file(stop, format_double(se.last_epoch) + " " + format_double(se.last_value) + "\n");
  return gp_quote(stop.filename()) + " using 1:2 with points pt 2 ps 2.5 lw 2 lc rgb '" + colour_of(kind) + "' notitle";
}

/// Panel (b) or (c): one curve per run that has points, and `level` as a dotted line.
void curve_panel(std::ostream& s, const std::string& title, const std::string& ylabel,
                 const std::vector<problem::RunResult>& runs, const std::vector<RunLook>& looks,
                 const std::vector<Series>& series, std::optional<double> level) {
  s << "set title " << gp_quote(title) << " enhanced\nset ylabel " << gp_quote(ylabel) << " enhanced\n";
  std::vector<std::string> items;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const Series& se = series[i];
    if (se.points == 0) continue;
    items.push_back(gp_quote(se.file.filename()) + " using 1:2 with " + (se.points > 1 ? "lines " : "points pt 7 ") +
                    looks[i].style + " notitle");
    if (runs[i].diverged) items.push_back(stop_marker(se, runs[i].kind));
  }
  if (level) items.push_back(format_double(*level) + " with lines dt 3 lw 2.5 lc rgb '#000000' notitle");
  if (items.empty()) {
    s << centred_note("no finite positive values");
    items.push_back("[0:1] [1:10] -1 notitle");
  }
  s << "plot ";
  for (std::size_t i = 0; i < items.size(); ++i) s << (i ? ", \\\n     " : "") << items[i];
  s << "\nunset label 1\n";
}

struct LegendEntry {
  std::string style, text;
  bool enhanced;
};

/// Every run drawn in (b) or (c), then the dotted level of (c).
std::vector<LegendEntry> legend_entries(const std::vector<RunLook>& looks, const CurveData& data,
                                        std::optional<double> gap) {
  std::vector<LegendEntry> legend;
  for (std::size_t i = 0; i < looks.size(); ++i)
    if (data.err[i].points > 0 || data.emp[i].points > 0) legend.push_back({looks[i].style, looks[i].label, false});
  if (gap) legend.push_back({"lw 2.5 dt 3 lc rgb '#000000'", "||θ^o_{emp} − θ^o||^2 (dotted, in (c))", true});
  return legend;
}

// gnuplot stacks a key placed outside the graph into one column, so the shared legend is drawn
// by hand: a line sample (arrow without head) and a label per entry, in rows under (b) and (c).
void shared_legend(std::ostream& s, const std::vector<LegendEntry>& legend, int width_px) {
  const double left = 0.395, right = 0.985, sample = 0.025, char_w = 8.0 / width_px;
  std::vector<std::vector<std::pair<const LegendEntry*, double>>> rows(1);
  double x = 0.0;
  for (const auto& e : legend) {
    const double w = sample + 0.006 + char_w * static_cast<double>(e.text.size()) + 0.02;
    if (x > 0.0 && x + w > right - left) {
      rows.emplace_back();
      x = 0.0;
    }
    rows.back().push_back({&e, w});
    x += w;
  }
  int tag = 100;
  for (std::size_t r = 0; r < rows.size(); ++r) {
    double width = 0.0;
    for (const auto& it : rows[r]) width += it.second;
    double xx = left + (right - left - width) / 2;
    const double y = 0.06 - 0.045 * static_cast<double>(r) + 0.0225 * static_cast<double>(rows.size() - 1);
    for (const auto& [e, w] : rows[r]) {
      ++tag;
      s << "set arrow " << tag << " from screen " << format_double(xx) << ", screen " << format_double(y)
        << " to screen " << format_double(xx + sample) << ", screen " << format_double(y) << " nohead " << e->style
        << "\n"
        << "set label " << tag << " " << gp_quote(e->text) << " at screen " << format_double(xx + sample + 0.006)
        << ", screen " << format_double(y) << " left " << (e->enhanced ? "enhanced" : "noenhanced") << "\n";
      xx += w;
    }
  }
}

std::string build_and_write(const fs::path& dir, const ReportContext& ctx, const std::vector<problem::RunResult>& runs,
                            const PlotOptions& opts, fs::path* script_out) {
  detail::ensure_directory(dir);
  if (ctx.graph) write_topology_data(dir, *ctx.graph);
  const CurveData data = write_curve_data(dir, runs);
  const std::optional<double> gap = empirical_gap(ctx);
  const std::vector<RunLook> looks = run_looks(runs);

  std::ostringstream s;
  open_script(s, ctx.cfg, opts);
  topology_panel(s, ctx.graph);
  curve_axes(s, runs);
  s << "set lmargin at screen 0.395\nset rmargin at screen 0.6575\n";
  curve_panel(s, "(b) squared error", "mean_k ||θ_k − θ^o||^2", runs, looks, data.err, std::nullopt);
  s << "set lmargin at screen 0.7225\nset rmargin at screen 0.985\n";
  shared_legend(s, legend_entries(looks, data, gap), opts.width);
  curve_panel(s, "(c) squared empirical error", "mean_k ||θ_k − θ^o_{emp}||^2", runs, looks, data.emp, gap);
  s << "unset multiplot\nset output\n";

  const fs::path script = dir / "figure1.gp";
  detail::write_file(script, s.str());
  *script_out = script;
  return {};
}

}  // namespace

bool plot_figure1(const fs::path& out_dir, const ReportContext& ctx, const std::vector<problem::RunResult>& runs,
                  std::string* message, const PlotOptions& opts) {
  auto fail = [&](const std::string& m) {
    if (message != nullptr) *message = "figure1: " + m;
    return false;
  };
  try {
    // Absolute: gnuplot changes into the folder before it reads the script.
    const fs::path dir = fs::absolute(out_dir);
    fs::path script;
    const std::string err = build_and_write(dir, ctx, runs, opts, &script);
    if (!err.empty()) return fail(err);
    const fs::path png = dir / "figure1.png";
    std::error_code ec;
    fs::remove(png, ec);  // a stale PNG must not pass for a fresh one
    const std::string run = detail::run_gnuplot_in(opts.gnuplot, dir, script, dir / "figure1.log");
    if (!run.empty()) return fail(run);
    if (!fs::exists(png, ec) || fs::file_size(png, ec) == 0)
      return fail("gnuplot exited 0 but wrote no " + png.string() + " (see " + (dir / "figure1.log").string() + ")");
    if (message != nullptr) message->clear();
    return true;
  } catch (const std::exception& e) {
    return fail(e.what());
  } catch (...) {
    return fail("unknown error");
  }
}

}  // namespace fdpe::report
