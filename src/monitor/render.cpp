#include "fdpe/monitor/render.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <regex>
#include <set>
#include <vector>

namespace fdpe::monitor {

namespace {

using nlohmann::json;

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

std::string sci(double v) { return std::isfinite(v) ? fmt("%.3e", v) : "-"; }

std::string ago(double s) {
  if (!std::isfinite(s)) return "-";
  if (s < 0) s = 0;
  if (s < 10) return fmt("%.1fs", s);
  if (s < 120) return fmt("%.0fs", s);
  if (s < 7200) return fmt("%.0fm", s / 60);
  if (s < 172800) return fmt("%.0fh", s / 3600);
  return fmt("%.0fd", s / 86400);
}

std::string run_text(const std::string& run, int index, int runs) {
  if (run.empty()) return "-";
  if (index < 0) return run;
  return run + " " + std::to_string(index + 1) + "/" + (runs > 0 ? std::to_string(runs) : std::string("?"));
}

std::string epoch_text(std::int64_t epoch, std::int64_t epochs) {
  if (epoch < 0) return "-";
  return std::to_string(epoch) + "/" + (epochs > 0 ? std::to_string(epochs) : std::string("?"));
}

const char* colour_of(AgentState s) {
  switch (s) {
    case AgentState::kFailed:
    case AgentState::kLost: return "\033[31m";  // red
    case AgentState::kStalled:
    case AgentState::kRestarting: return "\033[33m";  // yellow
    case AgentState::kFinished: return "\033[32m";    // green
    case AgentState::kUnknown: return "\033[2m";      // dim
    default: return "";
  }
}

char marker_of(const AgentView& a) {
  if (a.state == AgentState::kRestarting) return '~';
  if (stands_out(a.state) || a.stalled) return '!';
  return ' ';
}

std::string cut(std::string s, int width) {
  if (width > 0 && s.size() > static_cast<std::size_t>(width)) s.resize(static_cast<std::size_t>(width));
  return s;
}

json number_or_null(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

std::string utc_clock(double unix_s) {
  const std::time_t t = static_cast<std::time_t>(unix_s);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[32];
  std::snprintf(b, sizeof b, "%02d:%02d:%02d", tm.tm_hour, tm.tm_min, tm.tm_sec);
  return b;
}

}  // namespace

std::string summary_line(const Snapshot& s) {
  const Summary& m = s.summary;
  std::string out;
  if (m.slowest_agent >= 0) {
    if (m.finished == m.agents && m.agents > 0)
      out = "all finished";
    else
      out = run_text(m.slowest_run, m.slowest_run_index, s.agents.empty() ? 0 : s.agents[0].runs) + " epoch " +
            epoch_text(m.slowest_epoch, m.slowest_epochs) + " (slowest: agent " + std::to_string(m.slowest_agent) + ")";
  } else {
    out = "no agent lines yet";
  }
  out += " | mean sq_emp_error " + sci(m.mean_sq_emp_error);
  out += " | alive " + std::to_string(m.alive) + "/" + std::to_string(m.agents) + ", finished " + std::to_string(m.finished);
  if (m.restarting) out += ", restarting " + std::to_string(m.restarting);
  if (m.lost) out += ", lost " + std::to_string(m.lost);
  if (m.stalled) out += ", stalled " + std::to_string(m.stalled);
  if (m.failed) out += ", failed " + std::to_string(m.failed);
  if (m.stopped) out += ", stopped " + std::to_string(m.stopped);
  out += " | restarts " + std::to_string(m.restarts);
  return out;
}

std::string render_table(const Snapshot& s, const TableStyle& style) {
  std::string out;
  char row[512];
  std::snprintf(row, sizeof row, "  %-5s %-13s %-20s %-11s %12s %9s %8s %6s  %s", "agent", "state", "run", "epoch",
                "sq_emp_error", "iter/s", "restarts", "last", "detail");
  out += cut(row, style.width) + "\n";
  // Which rows: all, or those that stand out first, then by id.
  std::vector<const AgentView*> rows;
  for (const auto& a : s.agents) rows.push_back(&a);
  std::size_t hidden = 0;
  if (style.max_rows > 0 && rows.size() > static_cast<std::size_t>(style.max_rows)) {
    std::stable_partition(rows.begin(), rows.end(), [](const AgentView* a) { return stands_out(a->state) || a->stalled; });
    hidden = rows.size() - static_cast<std::size_t>(style.max_rows);
    rows.resize(static_cast<std::size_t>(style.max_rows));
    std::sort(rows.begin(), rows.end(), [](const AgentView* a, const AgentView* b) { return a->agent < b->agent; });
  }
  for (const AgentView* a : rows) {
    std::snprintf(row, sizeof row, "%c %-5d %-13s %-20s %-11s %12s %9s %8d %6s  %s", style.colour ? ' ' : marker_of(*a),
                  a->agent, to_string(a->state), run_text(a->run, a->run_index, a->runs).c_str(),
                  epoch_text(a->epoch, a->epochs).c_str(), sci(a->sq_emp_error).c_str(),
                  std::isfinite(a->iterations_per_s) ? fmt("%.0f", a->iterations_per_s).c_str() : "-", a->restarts,
                  ago(a->since_last_line_s).c_str(), a->detail.c_str());
    const char* on = style.colour ? colour_of(a->state) : "";
    if (style.colour && a->stalled && !*on) on = "\033[33m";
    out += std::string(on) + cut(row, style.width) + (*on ? "\033[0m" : "") + "\n";
  }
  if (hidden > 0) out += cut("  ... and " + std::to_string(hidden) + " more agents", style.width) + "\n";
  std::string tail = summary_line(s);
  if (s.skipped > 0) tail += " | " + std::to_string(s.skipped) + " lines skipped";
  out += cut(tail, style.width) + "\n";
  return out;
}

json to_json(const AgentView& a) {
  json j;
  j["agent"] = a.agent;
  j["state"] = to_string(a.state);
  j["detail"] = a.detail;
  j["alive"] = a.alive;
  j["stalled"] = a.stalled;
  j["run"] = a.run.empty() ? json(nullptr) : json(a.run);
  j["algorithm"] = a.algorithm.empty() ? json(nullptr) : json(a.algorithm);
  j["run_index"] = a.run_index >= 0 ? json(a.run_index) : json(nullptr);
  j["runs"] = a.runs > 0 ? json(a.runs) : json(nullptr);
  j["epoch"] = a.epoch >= 0 ? json(a.epoch) : json(nullptr);
  j["epochs"] = a.epochs > 0 ? json(a.epochs) : json(nullptr);
  j["sq_emp_error"] = number_or_null(a.sq_emp_error);
  j["sq_error"] = number_or_null(a.sq_error);
  j["iterations_per_s"] = number_or_null(a.iterations_per_s);
  j["restarts"] = a.restarts;
  j["start"] = a.start > 0 ? json(a.start) : json(nullptr);
  j["exit_code"] = a.exit_code ? json(*a.exit_code) : json(nullptr);
  j["lines"] = a.lines;
  j["last_line"] = a.lines > 0 ? json(format_timestamp(a.last_line)) : json(nullptr);
  j["since_last_line_s"] = number_or_null(a.since_last_line_s);
  j["lost_reported_by"] = a.lost_reported_by;
  return j;
}

json to_json(const Snapshot& s) {
  json j;
  j["schema"] = "fdpe-monitor/1";
  j["generated_at"] = format_timestamp(s.now);
  j["stall_after_s"] = s.stall_after_s;
  j["lines"] = s.lines;
  j["skipped"] = s.skipped;
  const Summary& m = s.summary;
  json sum;
  sum["agents"] = m.agents;
  sum["seen"] = m.seen;
  sum["alive"] = m.alive;
  sum["finished"] = m.finished;
  sum["failed"] = m.failed;
  sum["stopped"] = m.stopped;
  sum["lost"] = m.lost;
  sum["stalled"] = m.stalled;
  sum["restarting"] = m.restarting;
  sum["restarts"] = m.restarts;
  sum["mean_sq_emp_error"] = number_or_null(m.mean_sq_emp_error);
  sum["error_agents"] = m.error_agents;
  if (m.slowest_agent >= 0)
    sum["slowest"] = {{"agent", m.slowest_agent},
                      {"run", m.slowest_run.empty() ? json(nullptr) : json(m.slowest_run)},
                      {"run_index", m.slowest_run_index >= 0 ? json(m.slowest_run_index) : json(nullptr)},
                      {"epoch", m.slowest_epoch >= 0 ? json(m.slowest_epoch) : json(nullptr)},
                      {"epochs", m.slowest_epochs > 0 ? json(m.slowest_epochs) : json(nullptr)}};
  else
    sum["slowest"] = nullptr;
  sum["datagen"] = s.datagen.empty() ? json(nullptr) : json(s.datagen);
  j["summary"] = sum;
  j["agents"] = json::array();
  for (const auto& a : s.agents) j["agents"].push_back(to_json(a));
  return j;
}

std::string ChangeTracker::update(const Snapshot& s) {
  std::string out = utc_clock(s.now) + " " + summary_line(s) + "\n";
  for (const auto& a : s.agents) {
    // Durations in the detail ("waited 6.0 s", "3.1 s ago") change at every update: not a change.
    static const std::regex duration("[0-9.]+ s\\b");
    const std::string key = std::string(to_string(a.state)) + "|" + a.run + "|" + std::regex_replace(a.detail, duration, "");
    auto it = last_.find(a.agent);
    if (it != last_.end() && it->second == key) continue;
    last_[a.agent] = key;
    char row[512];
    std::snprintf(row, sizeof row, "%c agent %d: %s, %s epoch %s, sq_emp_error %s, restarts %d, last line %s ago%s%s",
                  marker_of(a), a.agent, to_string(a.state), run_text(a.run, a.run_index, a.runs).c_str(),
                  epoch_text(a.epoch, a.epochs).c_str(), sci(a.sq_emp_error).c_str(), a.restarts,
                  ago(a.since_last_line_s).c_str(), a.detail.empty() ? "" : ": ", a.detail.c_str());
    out += row;
    out += "\n";
  }
  return out;
}

}  // namespace fdpe::monitor
