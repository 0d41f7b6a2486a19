#include "fdpe/monitor/plot.hpp"

#include <signal.h>
#include <stdlib.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <system_error>

#include "fdpe/runtime/gnuplot.hpp"

namespace fdpe::monitor {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// gnuplot single-quoted string: '' for a quote, nothing else is special.
std::string quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) {
    if (c == '\'') q += '\'';
    q += c;
  }
  return q + "'";
}

std::string num(double v) {
  char b[40];
  std::snprintf(b, sizeof b, "%.17g", v);
  return b;
}

void write_text(const fs::path& p, const std::string& text) {
  std::ofstream o(p);
  o << text;
  if (!o.flush()) throw std::runtime_error("cannot write " + p.string());
}

/// A temporary folder, removed with its files when the object goes.
struct TempDir {
  fs::path path;
  TempDir() {
    const char* tmp = std::getenv("TMPDIR");
    std::string templ = (fs::path(tmp != nullptr && *tmp ? tmp : "/tmp") / "fdpe-monitor-plot-XXXXXX").string();
    if (::mkdtemp(templ.data()) == nullptr) throw std::runtime_error("cannot create a temporary folder " + templ);
    path = templ;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

// Distinct colours for up to 12 agents; more agents are drawn in one grey.
const char* const kAgentColours[] = {"#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860",
                                     "#da8bc3", "#8c8c8c", "#ccb974", "#64b5cd", "#2f4b7c", "#a05195"};

}  // namespace

bool PlotData::empty() const {
  for (const auto& r : runs)
    for (const auto& [k, pts] : r.agents)
      if (!pts.empty()) return false;
  return true;
}

struct PlotCollector::Impl {
  std::optional<double> stall_after;
  double min_stall = 10.0;
  SilenceEstimator silence;
  struct Run {
    std::string name, algorithm;
    std::map<int, std::map<std::int64_t, double>> agents;
  };
  std::vector<Run> runs;
  std::map<int, std::vector<double>> line_ts;                     ///< agent -> its lines' times
  std::map<int, std::vector<std::pair<double, int>>> starts;      ///< agent -> (ts, 1 if it resumed a checkpoint) of its agent_starts
  std::vector<std::pair<int, double>> kills;                      ///< (agent, ts)
  int K = 0, max_id = -1;
  double first = 0.0, last = 0.0;
  bool any_ts = false;
  std::uint64_t lines = 0, skipped = 0;

  Run& run(const std::string& name, std::optional<int> index) {
    for (auto& r : runs)
      if (r.name == name) return r;
    if (index && *index >= 0 && *index < 10000) {
      // Runs seen out of order: the index decides the place.
      if (runs.size() <= static_cast<std::size_t>(*index)) runs.resize(static_cast<std::size_t>(*index) + 1);
      if (runs[static_cast<std::size_t>(*index)].name.empty()) {
        runs[static_cast<std::size_t>(*index)].name = name;
        return runs[static_cast<std::size_t>(*index)];
      }
    }
    for (auto& r : runs)
      if (r.name.empty()) {
        r.name = name;
        return r;
      }
    runs.push_back(Run{name, "", {}});
    return runs.back();
  }
};

PlotCollector::PlotCollector(std::optional<double> stall_after_s, double min_stall_s) : impl_(std::make_unique<Impl>()) {
  impl_->stall_after = stall_after_s;
  impl_->min_stall = min_stall_s;
}
PlotCollector::~PlotCollector() = default;

bool PlotCollector::feed(std::string_view line) {
  auto& m = *impl_;
  bool empty = false;
  const auto parsed = parse_line(line, &empty);
  if (empty) return false;
  ++m.lines;
  if (!parsed) {
    ++m.skipped;
    return false;
  }
  const json& j = *parsed;
  const std::string event = j["event"].get<std::string>();
  std::optional<double> ts;
  if (const auto t = j.find("ts"); t != j.end() && t->is_string()) ts = parse_timestamp(t->get<std::string>());
  if (ts) {
    if (!m.any_ts || *ts < m.first) m.first = *ts;
    if (!m.any_ts || *ts > m.last) m.last = *ts;
    m.any_ts = true;
  }
  auto str = [&](const char* key) {
    const auto it = j.find(key);
    return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
  };
  auto integer = [&](const json& o, const char* key) -> std::optional<std::int64_t> {
    const auto it = o.find(key);
    if (it == o.end() || !it->is_number_integer()) return std::nullopt;
    return it->get<std::int64_t>();
  };
  const std::string service = str("service");
  if (service == "fdpe-swarm") {
    if (event == "swarm_started")
      if (const auto k = integer(j, "agents")) m.K = std::max(m.K, static_cast<int>(*k));
    if ((event == "chaos_kill" || event == "process_failed") && ts) {
      const int a = agent_of_process(str("process"));
      if (a >= 0) m.kills.emplace_back(a, *ts);
    }
    return true;
  }
  const auto agent = integer(j, "agent");
  if (service == "fdpe-datagen" || !agent || *agent < 0 || *agent >= 1000000) return true;
  const int id = static_cast<int>(*agent);
  m.max_id = std::max(m.max_id, id);
  if (ts) {
    m.line_ts[id].push_back(*ts);
    m.silence.observe(id, *ts, event, j);
  }
  if (event == "agent_start") {
    if (const auto k = integer(j, "agents")) m.K = std::max(m.K, static_cast<int>(*k));
    // Whether it resumed a checkpoint: the start count itself also counts earlier sessions.
    if (ts) m.starts[id].emplace_back(*ts, j.contains("resumed_from") ? 1 : 0);
  } else if (event == "run_start" || event == "epoch") {
    const std::string name = str("run");
    if (name.empty()) return true;
    const auto idx = integer(j, "run_index");
    auto& r = m.run(name, idx ? std::optional<int>(static_cast<int>(*idx)) : std::nullopt);
    if (event == "run_start") {
      if (r.algorithm.empty()) r.algorithm = str("algorithm");
      return true;
    }
    const auto e = integer(j, "epoch");
    const auto v = j.find("sq_emp_error");
    if (e && v != j.end() && v->is_number()) {
      const double d = v->get<double>();
      if (std::isfinite(d) && d > 0) r.agents[id][*e] = d;
    }
  }
  return true;
}

PlotData PlotCollector::data() const {
  const auto& m = *impl_;
  PlotData d;
  d.lines = m.lines;
  d.skipped = m.skipped;
  d.agents = std::max(m.K, m.max_id + 1);
  d.first_ts = m.first;
  d.duration_s = m.any_ts ? m.last - m.first : 0.0;
  d.stall_after_s = m.stall_after ? *m.stall_after : m.silence.threshold(m.min_stall);
  for (const auto& r : m.runs) {
    if (r.name.empty()) continue;
    PlotRun pr;
    pr.name = r.name;
    pr.algorithm = r.algorithm;
    std::map<std::int64_t, std::pair<double, int>> sum;
    for (const auto& [k, pts] : r.agents) {
      auto& out = pr.agents[k];
      for (const auto& [e, v] : pts) {
        out.emplace_back(e, v);
        auto& s = sum[e];
        s.first += v;
        ++s.second;
      }
    }
    for (const auto& [e, s] : sum) pr.mean.emplace_back(e, s.first / s.second);
    d.runs.push_back(std::move(pr));
  }
  for (auto [k, ts] : m.line_ts) {
    std::sort(ts.begin(), ts.end());
    for (std::size_t i = 1; i < ts.size(); ++i)
      if (ts[i] - ts[i - 1] > d.stall_after_s) d.stalls.push_back({k, ts[i - 1] - m.first, ts[i] - ts[i - 1]});
  }
  for (auto [k, st] : m.starts) {
    std::sort(st.begin(), st.end());
    for (std::size_t i = 0; i < st.size(); ++i)
      if (i > 0 || st[i].second != 0) d.restarts.push_back({k, st[i].first - m.first, 0.0});
  }
  for (const auto& [k, t] : m.kills) d.kills.push_back({k, t - m.first, 0.0});
  return d;
}

std::string plot_png(const PlotData& data, const fs::path& png, const PlotOptions& opts) {
  if (data.empty())
    return "nothing to plot: no epoch line with a finite sq_emp_error > 0 among " + std::to_string(data.lines) +
           " lines (" + std::to_string(data.skipped) + " not JSON log lines)";
  try {
    TempDir tmp;
    const fs::path out = fs::absolute(png);
    const int K = std::max(1, data.agents);
    const std::size_t panels = data.runs.size() + 1;
    const std::size_t cols = panels == 1 ? 1 : 2, rows = (panels + cols - 1) / cols;
    std::ostringstream s;
    s << "# fdpe-monitor plot\nset encoding utf8\n"
      << "if (strstrt(GPVAL_TERMINALS, 'pngcairo') > 0) {\n"
      << "  set terminal pngcairo size " << opts.width << "," << opts.panel_height * static_cast<int>(rows)
      << " enhanced font 'Sans,10'\n"
      << "} else {\n  set terminal png size " << opts.width << "," << opts.panel_height * static_cast<int>(rows) << "\n}\n"
      << "set output " << quote(out.string()) << "\n"
      << "set multiplot layout " << rows << "," << cols << " title " << quote(opts.title) << " noenhanced\n"
      << "set grid xtics ytics lc rgb '#dddddd'\nset key outside right top vertical font ',9' noenhanced\n";
    const bool few = K <= static_cast<int>(sizeof kAgentColours / sizeof kAgentColours[0]);
    for (std::size_t i = 0; i < data.runs.size(); ++i) {
      const PlotRun& r = data.runs[i];
      std::vector<std::string> items;
      bool titled = false;
      for (const auto& [k, pts] : r.agents) {
        if (pts.empty()) continue;
        const fs::path f = tmp.path / ("run" + std::to_string(i) + "_agent" + std::to_string(k) + ".dat");
        std::string text;
        for (const auto& [e, v] : pts) text += std::to_string(e) + " " + num(v) + "\n";
        write_text(f, text);
        std::string colour = few ? kAgentColours[static_cast<std::size_t>(k) % 12] : "#b0b0b0";
        std::string title = few ? "agent " + std::to_string(k) : titled ? "" : "each agent";
        titled = true;
        items.push_back(quote(f.string()) + " using 1:2 with " + (pts.size() > 1 ? "lines" : "points pt 7") +
                        " lw 1 lc rgb '" + colour + "' " + (title.empty() ? "notitle" : "title " + quote(title)));
      }
      if (!r.mean.empty()) {
        const fs::path f = tmp.path / ("run" + std::to_string(i) + "_mean.dat");
        std::string text;
        for (const auto& [e, v] : r.mean) text += std::to_string(e) + " " + num(v) + "\n";
        write_text(f, text);
        items.push_back(quote(f.string()) + " using 1:2 with " + (r.mean.size() > 1 ? "lines" : "points pt 7") +
                        " lw 2.5 dt 2 lc rgb '#000000' title 'mean over agents'");
      }
      std::string title = "run " + r.name;
      if (!r.algorithm.empty() && r.algorithm != r.name) title += " (" + r.algorithm + ")";
      title += ": squared empirical error, " + std::to_string(r.agents.size()) + " agents";
      s << "set title " << quote(title) << " noenhanced\n"
        << "set logscale y\nset format y '10^{%L}'\nset xlabel 'epoch'\n"
        << "set ylabel 'sq_emp_error  ||θ_k − θ_emp||²' noenhanced\nset xrange [*:*]\nset yrange [*:*]\nset ytics auto\n";
      if (items.empty()) {
        s << "set label 1 'no finite positive values' at graph 0.5, graph 0.5 center\nplot [0:1] [1:10] -1 notitle\nunset label 1\n";
        continue;
      }
      s << "plot ";
      for (std::size_t k = 0; k < items.size(); ++k) s << (k ? ", \\\n     " : "") << items[k];
      s << "\n";
    }
    // The events panel.
    auto events_file = [&](const std::string& name, const std::vector<PlotEvent>& ev, bool with_duration) {
      std::string text;
      for (const auto& e : ev)
        text += num(e.t) + " " + std::to_string(e.agent) + (with_duration ? " " + num(e.duration) : std::string()) + "\n";
      const fs::path f = tmp.path / name;
      write_text(f, text);
      return f;
    };
    std::vector<std::string> items;
    if (!data.stalls.empty())
      items.push_back(quote(events_file("stalls.dat", data.stalls, true).string()) +
                      " using 1:2:3:(0) with vectors nohead lw 6 lc rgb '#d62020' title " +
                      quote("stall (no line for > " + num(std::round(data.stall_after_s * 10) / 10) + " s)"));
    if (!data.restarts.empty())
      items.push_back(quote(events_file("restarts.dat", data.restarts, false).string()) +
                      " using 1:2 with points pt 7 ps 1.6 lc rgb '#1f3fd6' title 'restart (agent_start after the first)'");
    if (!data.kills.empty())
      items.push_back(quote(events_file("kills.dat", data.kills, false).string()) +
                      " using 1:2 with points pt 2 ps 2 lw 2 lc rgb '#000000' title 'killed or failed (launcher)'");
    const double span = data.duration_s > 0 ? data.duration_s : 1.0;
    s << "set title " << quote("restarts and stalls: " + std::to_string(data.restarts.size()) + " restarts, " +
                               std::to_string(data.stalls.size()) + " stalls") << " noenhanced\n"
      << "unset logscale y\nset format y '%g'\nset xlabel 'wall-clock seconds since the first line'\nset ylabel 'agent'\n"
      << "set xrange [0:" << num(span) << "]\nset yrange [-0.5:" << num(K - 0.5) << "]\n"
      << (K <= 25 ? "set ytics 1\n" : "set ytics auto\n");
    if (items.empty()) {
      s << "set label 1 'no restarts or stalls' at graph 0.5, graph 0.5 center\nplot -1 notitle\nunset label 1\n";
    } else {
      s << "plot ";
      for (std::size_t k = 0; k < items.size(); ++k) s << (k ? ", \\\n     " : "") << items[k];
      s << "\n";
    }
    s << "unset multiplot\nset output\n";
    const fs::path script = tmp.path / "plot.gp", log = tmp.path / "gnuplot.log";
    write_text(script, s.str());

    std::error_code ec;
    fs::remove(out, ec);  // a stale figure must not pass for a new one
    if (const std::string failed = runtime::run_gnuplot(opts.gnuplot, {}, script, log, opts.timeout_s);
        !failed.empty())
      return failed;
    if (!fs::exists(out, ec) || fs::file_size(out, ec) == 0) {
      const std::string t = runtime::file_tail(log, 300);
      return "gnuplot wrote no " + out.string() + (t.empty() ? "" : ": " + t);
    }
    return {};
  } catch (const std::exception& e) {
    return e.what();
  }
}

}  // namespace fdpe::monitor
