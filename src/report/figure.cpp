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
#include "fdpe/runtime/subprocess.hpp"
#include "io.hpp"

namespace fdpe::report {

namespace {

namespace fs = std::filesystem;

// gnuplot single-quoted string: no escapes except '' for a quote.
std::string gp_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) {
    if (c == '\'') q += '\'';
    q += c;
  }
  return q + "'";
}

std::string gp_quote(const fs::path& p) { return gp_quote(p.string()); }

std::string colour_of(core::AlgorithmKind k) {
  switch (k) {
    case core::AlgorithmKind::kFastDiffusion: return "#1f3fd6";  // blue
    case core::AlgorithmKind::kGtd2: return "#e8a200";           // yellow-orange
    case core::AlgorithmKind::kAlg2: return "#d62020";           // red
  }
  return "#333333";
}

struct Series {
  fs::path file;
  std::size_t points = 0;
  double last_epoch = 0.0, last_value = 0.0;
};

// epoch/value pairs with value finite and > 0 (the log axis cannot show the others).
Series write_series(const fs::path& file, const sim::RunResult& r, double sim::EpochMetrics::*field) {
  Series s;
  s.file = file;
  std::string out = "# epoch value (" + r.name + ")\n";
  for (const auto& m : r.curve) {
    const double v = m.*field;
    if (!std::isfinite(v) || !(v > 0.0)) continue;
    out += std::to_string(m.epoch);
    out += ' ';
    detail::append_double(out, v);
    out += '\n';
    ++s.points;
    s.last_epoch = static_cast<double>(m.epoch);
    s.last_value = v;
  }
  detail::write_file(file, out);
  return s;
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

std::string read_head(const fs::path& file, std::size_t max_chars) {
  std::ifstream in(file);
  std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (s.size() > max_chars) s = s.substr(s.size() - max_chars);  // the end holds the error
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

// Runs `exe script` with stdin from /dev/null and stdout+stderr into log. Returns an empty
// string on success, else what went wrong.
std::string run_gnuplot(const std::string& exe, const fs::path& dir, const fs::path& script, const fs::path& log) {
  runtime::SpawnOptions so;
  // The script names its files relative to the results folder, so the folder stays relocatable.
  so.argv = {exe, "-e", "cd " + gp_quote(dir), script.string()};
  so.search_path = true;
  so.stdout_path = log.string();
  so.stderr_to_stdout = true;
  std::optional<runtime::Subprocess> child;
  try {
    child.emplace(runtime::Subprocess::spawn(so));
  } catch (const std::system_error& e) {
    if (e.code() == std::errc::no_such_file_or_directory)
      return "gnuplot not found ('" + exe + "' is not on PATH; install gnuplot-nox)";
    return e.what();
  }
  // A figure takes about a second; a gnuplot that hangs (e.g. a broken terminal driver) must not
  // hold the run's results hostage: give it kGnuplotTimeoutS, then kill it and report that.
  constexpr double kGnuplotTimeoutS = 120;
  const std::optional<int> code = child->wait_for(kGnuplotTimeoutS);
  if (!code) {
    child->signal(SIGKILL);
    child->wait();
    return "gnuplot did not finish within 120 s and was killed (see " + log.string() + ")";
  }
  if (*code == 0) return {};
  std::string what = child->signalled() ? "was killed by signal " + std::to_string(*code - 128)
                                        : "exited with status " + std::to_string(*code);
  // posix_spawnp may report a missing executable through the child's exit status 127.
  if (*code == 127 && !child->signalled()) what += " (is '" + exe + "' installed?)";
  const std::string tail = read_head(log, 400);
  return "gnuplot " + what + (tail.empty() ? std::string() : ": " + tail) + " (see " + log.string() + ")";
}

std::string build_and_write(const fs::path& dir, const ReportContext& ctx, const std::vector<sim::RunResult>& runs,
                            const PlotOptions& opts, fs::path* script_out) {
  detail::ensure_directory(dir);
  const config::Config* cfg = ctx.cfg;

  // Panel (a) data.
  const fs::path nodes = dir / "figure1_nodes.dat", edges = dir / "figure1_edges.dat";
  int K = 0;
  if (ctx.graph) {
    const core::Graph& g = *ctx.graph;
    K = g.num_agents;
    const auto pos = node_positions(g);
    std::string n = "# x y agent\n";
    for (std::size_t k = 0; k < pos.size(); ++k) {
      detail::append_double(n, pos[k].first);
      n += ' ';
      detail::append_double(n, pos[k].second);
      n += ' ' + std::to_string(k) + '\n';
    }
    detail::write_file(nodes, n);
    std::string e = "# one edge per block: x y of both ends\n";
    for (const auto& [a, b] : g.edges()) {
      for (int v : {a, b}) {
        detail::append_double(e, pos[static_cast<std::size_t>(v)].first);
        e += ' ';
        detail::append_double(e, pos[static_cast<std::size_t>(v)].second);
        e += '\n';
      }
      e += '\n';
    }
    detail::write_file(edges, e);
  }

  // Panels (b) and (c) data: one file per run and metric.
  std::vector<Series> err, emp;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const std::string stem = "figure1_run" + std::to_string(i);
    err.push_back(write_series(dir / (stem + "_sq_error.dat"), runs[i], &sim::EpochMetrics::sq_error));
    emp.push_back(write_series(dir / (stem + "_sq_emp_error.dat"), runs[i], &sim::EpochMetrics::sq_emp_error));
  }
  double gap = NAN;
  if (ctx.theta_o.size() > 0 && ctx.theta_o.size() == ctx.theta_emp.size())
    gap = (ctx.theta_emp - ctx.theta_o).squaredNorm();

  std::ostringstream s;
  s << "# Generated by fdpe_report (plot_figure1). File names are relative to the results folder:\n"
    << "# re-run with  cd <results> && gnuplot figure1.gp\n"
    << "set encoding utf8\n"
    << "if (strstrt(GPVAL_TERMINALS, 'pngcairo') > 0) {\n"
    << "  set terminal pngcairo size " << opts.width << "," << opts.height
    << " enhanced font 'Sans,12' linewidth 1.5\n"
    << "} else {\n"
    << "  set terminal png size " << opts.width << "," << opts.height << " enhanced\n"
    << "}\n"
    << "set output 'figure1.png'\n";
  std::string title = "Fast Diffusion for Policy Evaluation";
  if (cfg != nullptr) {
    title += " — " + cfg->swarm.run_id + ": K = " + std::to_string(cfg->swarm.agents) +
             ", N = " + std::to_string(cfg->scenario.auv.samples) + ", B = " + std::to_string(cfg->algorithm.minibatch) +
             ", seed " + std::to_string(cfg->swarm.seed);
    if (cfg->topology.seed) title += " (graph seed " + std::to_string(*cfg->topology.seed) + ")";
  }
  // Explicit margins in screen coordinates: the plot areas line up whatever the tick labels need,
  // and one legend for both curve panels sits in the strip below them.
  s << "set multiplot title " << gp_quote(title) << " noenhanced\n"
    << "set tmargin at screen 0.86\n";

  // (a) topology
  std::string ta = "(a) network topology";
  if (ctx.graph) {
    ta += " (K = " + std::to_string(K) + ", " + std::to_string(ctx.graph->edges().size()) + " edges";
    if (ctx.graph->positions.size() != static_cast<std::size_t>(K)) ta += ", drawn on a circle";
    ta += ")";
  }
  s << "set lmargin at screen 0.02\nset rmargin at screen 0.32\nset bmargin at screen 0.08\n"
    << "set title " << gp_quote(ta) << " noenhanced\n"
    << "set size ratio -1\nunset key\nunset xtics\nunset ytics\nunset grid\n"
    << "set xrange [-0.05:1.05]\nset yrange [-0.05:1.05]\n";
  if (ctx.graph && K > 0) {
    s << "plot " << gp_quote(edges.filename()) << " using 1:2 with lines lc rgb '#8a8a8a' lw 1, \\\n     "
      << gp_quote(nodes.filename()) << " using 1:2 with points pt 7 ps " << (K > 60 ? "0.9" : "1.4")
      << " lc rgb '#1f3fd6'";
    if (K <= 40)
      s << ", \\\n     " << gp_quote(nodes.filename())
        << " using 1:2:3 with labels offset 0.9,0.9 font ',9' tc rgb '#444444'";
    s << "\n";
  } else {
    s << "set label 1 'topology not available' at graph 0.5, graph 0.5 center\n"
      << "plot -1 notitle\nunset label 1\n";
  }

  // (b), (c) curves
  double max_epoch = 1.0;
  for (const auto& r : runs)
    if (!r.curve.empty()) max_epoch = std::max(max_epoch, static_cast<double>(r.curve.back().epoch));
  s << "set bmargin at screen 0.24\nset size noratio\nset xtics\nset ytics\nset mxtics\nset grid xtics ytics lc rgb '#dddddd'\n"
    << "set logscale y\nset format y '10^{%L}'\nset xlabel 'epoch'\n"
    << "set xrange [0:" << format_double(max_epoch) << "]\nset yrange [*:*]\nset offsets 0, 0, graph 0.04, graph 0.04\n";

  // Line style of each run: colour by algorithm, dash type counting runs of the same algorithm.
  std::vector<std::string> style(runs.size()), label(runs.size());
  {
    std::map<core::AlgorithmKind, int> seen;
    for (std::size_t i = 0; i < runs.size(); ++i) {
      const sim::RunResult& r = runs[i];
      style[i] = "lw 2 dt " + std::to_string(1 + seen[r.kind]++) + " lc rgb '" + colour_of(r.kind) + "'";
      label[i] = r.name;
      if (r.diverged) label[i] += " (diverged, epoch " + std::to_string(r.diverged_epoch) + ")";
    }
  }

  auto panel = [&](const std::string& ttl, const std::string& ylabel, const std::vector<Series>& ser, bool with_gap) {
    s << "set title " << gp_quote(ttl) << " enhanced\nset ylabel " << gp_quote(ylabel) << " enhanced\n";
    std::vector<std::string> items;
    for (std::size_t i = 0; i < runs.size(); ++i) {
      const Series& se = ser[i];
      if (se.points == 0) continue;
      items.push_back(gp_quote(se.file.filename()) + " using 1:2 with " +
                      (se.points > 1 ? "lines " : "points pt 7 ") + style[i] + " notitle");
      if (runs[i].diverged) {
        // A cross where the curve stops.
        fs::path stop = se.file;
        stop.replace_extension(".stop.dat");
        detail::write_file(stop, format_double(se.last_epoch) + " " + format_double(se.last_value) + "\n");
        items.push_back(gp_quote(stop.filename()) + " using 1:2 with points pt 2 ps 2.5 lw 2 lc rgb '" +
                        colour_of(runs[i].kind) + "' notitle");
      }
    }
    if (with_gap && std::isfinite(gap) && gap > 0.0)
      items.push_back(format_double(gap) + " with lines dt 3 lw 2.5 lc rgb '#000000' notitle");
    if (items.empty()) {
      s << "set label 1 'no finite positive values' at graph 0.5, graph 0.5 center\n";
      items.push_back("[0:1] [1:10] -1 notitle");
    }
    s << "plot ";
    for (std::size_t i = 0; i < items.size(); ++i) s << (i ? ", \\\n     " : "") << items[i];
    s << "\nunset label 1\n";
  };
  s << "set lmargin at screen 0.395\nset rmargin at screen 0.6575\n";
  panel("(b) squared error", "mean_k ||θ_k − θ^o||^2", err, false);
  s << "set lmargin at screen 0.7225\nset rmargin at screen 0.985\n";
  // gnuplot stacks a key placed outside the graph into one column, so the shared legend is drawn
  // by hand: a line sample (arrow without head) and a label per entry, in rows under (b) and (c).
  struct Entry {
    std::string style, text;
    bool enhanced;
  };
  std::vector<Entry> legend;
  for (std::size_t i = 0; i < runs.size(); ++i)
    if (err[i].points > 0 || emp[i].points > 0) legend.push_back({style[i], label[i], false});
  if (std::isfinite(gap) && gap > 0.0)
    legend.push_back({"lw 2.5 dt 3 lc rgb '#000000'", "||θ^o_{emp} − θ^o||^2 (dotted, in (c))", true});
  {
    const double left = 0.395, right = 0.985, sample = 0.025, char_w = 8.0 / opts.width;
    std::vector<std::vector<std::pair<const Entry*, double>>> rows(1);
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
          << " to screen " << format_double(xx + sample) << ", screen " << format_double(y) << " nohead "
          << e->style << "\n"
          << "set label " << tag << " " << gp_quote(e->text) << " at screen " << format_double(xx + sample + 0.006)
          << ", screen " << format_double(y) << " left " << (e->enhanced ? "enhanced" : "noenhanced") << "\n";
        xx += w;
      }
    }
  }
  panel("(c) squared empirical error", "mean_k ||θ_k − θ^o_{emp}||^2", emp, true);
  s << "unset multiplot\nset output\n";

  const fs::path script = dir / "figure1.gp";
  detail::write_file(script, s.str());
  *script_out = script;
  return {};
}

}  // namespace

bool plot_figure1(const fs::path& out_dir, const ReportContext& ctx, const std::vector<sim::RunResult>& runs,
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
    const std::string run = run_gnuplot(opts.gnuplot, dir, script, dir / "figure1.log");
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
