#include "fdpe/monitor/model.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <limits>
#include <set>

namespace fdpe::monitor {

namespace {

using nlohmann::json;
constexpr double kNever = -std::numeric_limits<double>::infinity();
constexpr std::size_t kEpochSamples = 512;
const double kNaN = std::numeric_limits<double>::quiet_NaN();

/// The agent's latest phase-relevant line, in the order an agent goes through them.
enum class Activity { kNone, kStarted, kWaitingData, kHaveData, kBarrier, kMatched, kRunning, kRunEnded, kWaiting, kEnded };

struct Rec {
  std::uint64_t lines = 0;
  double last_line = kNever;
  // starts
  double start_ts = kNever;
  int start = 0, max_start = 0, starts_seen = 0;
  double first_start_ts = std::numeric_limits<double>::infinity();  ///< the earliest agent_start read, and whether it resumed
  bool first_start_resumed = false;
  bool resumed = false;
  // the latest activity
  Activity act = Activity::kNone;
  double act_ts = kNever;
  std::string waiting_for;
  json waiting;
  // progress
  std::string run, algorithm;
  int run_index = -1, runs = 0;
  std::int64_t epoch = -1, epochs = 0;
  double progress_ts = kNever;
  double sq_emp = kNaN, sq = kNaN, ips = kNaN;
  // its end
  double end_ts = kNever;
  int exit_code = 0;
  std::string outcome;
  bool complete = false;
  std::string error;  ///< its last error line's event (and what it names)
  // the launcher's view
  int launcher_restarts = 0;
  double restarted_ts = kNever, killed_ts = kNever, proc_failed_ts = kNever, proc_done_ts = kNever,
         proc_stopped_ts = kNever;
  int restart_code = 0, proc_failed_code = 0, proc_stopped_code = 0;
  // the neighbours' view
  std::map<int, double> lost_by, recovered_by;  ///< reporter -> time of its latest line about it
  std::string lost_reason;
  double peer_failed_ts = kNever;
  int peer_failed_by = -1, peer_failed_cause = -1;
  // DDS
  std::uint64_t incarnation = 0;
  int new_incarnations = 0;
};

std::optional<int> int_field(const json& j, const char* key) {
  const auto it = j.find(key);
  if (it == j.end()) return std::nullopt;
  if (it->is_number_integer()) return it->get<int>();
  if (it->is_number_unsigned()) return static_cast<int>(it->get<std::uint64_t>());
  return std::nullopt;
}
std::optional<std::int64_t> int64_field(const json& j, const char* key) {
  const auto it = j.find(key);
  if (it == j.end() || !it->is_number_integer()) return std::nullopt;
  return it->get<std::int64_t>();
}
double number_field(const json& j, const char* key) {
  const auto it = j.find(key);
  return it != j.end() && it->is_number() ? it->get<double>() : kNaN;
}
std::string string_field(const json& j, const char* key) {
  const auto it = j.find(key);
  return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
}

std::string ids(const std::vector<int>& v) {
  std::string s;
  for (int k : v) s += (s.empty() ? "" : ",") + std::to_string(k);
  return s;
}

std::string seconds_text(double s) {
  char b[32];
  std::snprintf(b, sizeof b, s < 10 ? "%.1f s" : "%.0f s", s);
  return b;
}

/// "for neighbour_vectors: missing 3,4; rejoin 3 (lost 4.2 s)" from a waiting line.
std::string waiting_text(const std::string& what, const json& w) {
  std::string s = "for " + (what.empty() ? std::string("?") : what);
  std::vector<int> missing;
  if (const auto it = w.find("missing"); it != w.end() && it->is_array())
    for (const auto& m : *it)
      if (m.is_number_integer()) missing.push_back(m.get<int>());
  if (!missing.empty()) s += ": missing " + ids(missing);
  if (const auto it = w.find("rejoin"); it != w.end() && it->is_array() && !it->empty()) {
    std::string r;
    for (const auto& e : *it) {
      if (!e.is_object()) continue;
      const auto n = int_field(e, "neighbour");
      if (!n) continue;
      r += (r.empty() ? "" : ", ") + std::to_string(*n);
      const double lost = number_field(e, "lost_s");
      if (std::isfinite(lost)) r += " (lost " + seconds_text(lost) + ")";
    }
    if (!r.empty()) s += "; rejoin " + r;
  }
  const double waited = number_field(w, "waited_s");
  if (std::isfinite(waited)) s += "; waited " + seconds_text(waited);
  return s;
}

}  // namespace

const char* to_string(AgentState s) {
  switch (s) {
    case AgentState::kUnknown: return "unknown";
    case AgentState::kWaitingData: return "waiting_data";
    case AgentState::kStartBarrier: return "start_barrier";
    case AgentState::kRunning: return "running";
    case AgentState::kWaiting: return "waiting";
    case AgentState::kEndBarrier: return "end_barrier";
    case AgentState::kFinished: return "finished";
    case AgentState::kStopped: return "stopped";
    case AgentState::kFailed: return "failed";
    case AgentState::kLost: return "lost";
    case AgentState::kStalled: return "stalled";
    case AgentState::kRestarting: return "restarting";
  }
  return "unknown";
}

bool stands_out(AgentState s) {
  return s == AgentState::kFailed || s == AgentState::kLost || s == AgentState::kStalled || s == AgentState::kRestarting;
}

std::optional<double> parse_timestamp(std::string_view ts) {
  // YYYY-MM-DDTHH:MM:SS[.f...]Z
  if (ts.size() < 20) return std::nullopt;
  auto digits = [&](std::size_t at, std::size_t n, int* out) {
    int v = 0;
    for (std::size_t i = at; i < at + n; ++i) {
      if (ts[i] < '0' || ts[i] > '9') return false;
      v = v * 10 + (ts[i] - '0');
    }
    *out = v;
    return true;
  };
  int Y, M, D, h, m, s;
  if (!digits(0, 4, &Y) || ts[4] != '-' || !digits(5, 2, &M) || ts[7] != '-' || !digits(8, 2, &D) ||
      (ts[10] != 'T' && ts[10] != ' ') || !digits(11, 2, &h) || ts[13] != ':' || !digits(14, 2, &m) || ts[16] != ':' ||
      !digits(17, 2, &s))
    return std::nullopt;
  if (M < 1 || M > 12 || D < 1 || D > 31 || h > 23 || m > 59 || s > 60) return std::nullopt;
  std::size_t i = 19;
  double frac = 0.0;
  if (ts[i] == '.') {
    double scale = 0.1;
    ++i;
    const std::size_t first = i;
    for (; i < ts.size() && ts[i] >= '0' && ts[i] <= '9'; ++i, scale /= 10) frac += (ts[i] - '0') * scale;
    if (i == first) return std::nullopt;
  }
  if (i + 1 != ts.size() || ts[i] != 'Z') return std::nullopt;
  std::tm tm{};
  tm.tm_year = Y - 1900;
  tm.tm_mon = M - 1;
  tm.tm_mday = D;
  tm.tm_hour = h;
  tm.tm_min = m;
  tm.tm_sec = s;
  return static_cast<double>(timegm(&tm)) + frac;
}

std::string format_timestamp(double unix_s) {
  if (!std::isfinite(unix_s)) return "";
  double whole = std::floor(unix_s);
  long us = std::lround((unix_s - whole) * 1e6);
  if (us >= 1000000) {
    whole += 1;
    us -= 1000000;
  }
  const std::time_t t = static_cast<std::time_t>(whole);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%06ldZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                tm.tm_hour, tm.tm_min, tm.tm_sec, us);
  return buf;
}

AgentView::AgentView() : sq_emp_error(kNaN), sq_error(kNaN), iterations_per_s(kNaN), since_last_line_s(kNaN) {}
Summary::Summary() : mean_sq_emp_error(kNaN) {}

int agent_of_process(const std::string& p) {
  static const std::string prefix = "fdpe-agent ";
  if (p.compare(0, prefix.size(), prefix) != 0 || p.size() == prefix.size()) return -1;
  int k = 0;
  for (std::size_t i = prefix.size(); i < p.size(); ++i) {
    if (p[i] < '0' || p[i] > '9' || k > 1000000) return -1;
    k = k * 10 + (p[i] - '0');
  }
  return k;
}

std::optional<json> parse_line(std::string_view line, bool* empty) {
  while (!line.empty() && (line.back() == '\n' || line.back() == '\r' || line.back() == ' ' || line.back() == '\t'))
    line.remove_suffix(1);
  while (!line.empty() && (line.front() == ' ' || line.front() == '\t')) line.remove_prefix(1);
  if (empty != nullptr) *empty = line.empty();
  const std::size_t brace = line.find('{');
  if (brace == std::string_view::npos) return std::nullopt;
  json j = json::parse(line.substr(brace), nullptr, /*allow_exceptions=*/false);
  // A line cut short by a killed writer and continued by the next process's first line: the
  // object that starts later and runs to the end of the line (nested objects never do).
  std::size_t at = brace;
  for (int tries = 0; j.is_discarded() && tries < 256; ++tries) {
    at = line.find("{\"", at + 1);
    if (at == std::string_view::npos) break;
    j = json::parse(line.substr(at), nullptr, /*allow_exceptions=*/false);
    if (!j.is_discarded() && (!j.is_object() || !j.contains("event"))) j = json(json::value_t::discarded);
  }
  if (j.is_discarded() || !j.is_object()) return std::nullopt;
  const auto ev = j.find("event");
  if (ev == j.end() || !ev->is_string()) return std::nullopt;
  return j;
}

// ---- SilenceEstimator -------------------------------------------------------------------------

void SilenceEstimator::observe(int agent, double ts, const std::string& event, const json& line) {
  Last& l = last_[agent];
  if (event == "waiting") {
    const std::string what = string_field(line, "for");
    const double waited = number_field(line, "waited_s");
    // Consecutive waiting lines of one wait are log_interval_s apart at least (a freeze makes a
    // gap longer): the smallest difference is the interval.
    if (std::isfinite(waited) && what == l.waiting_for && l.waited_s >= 0 && waited > l.waited_s) {
      const double d = waited - l.waited_s;
      if (waiting_interval_s_ <= 0 || d < waiting_interval_s_) waiting_interval_s_ = d;
    }
    l.waiting_for = what;
    l.waited_s = std::isfinite(waited) ? waited : -1.0;
  } else if (event == "epoch") {
    const std::string run = string_field(line, "run");
    const auto e = int64_field(line, "epoch");
    if (e && run == l.run && *e == l.epoch + 1 && ts > l.epoch_ts) {
      const double d = ts - l.epoch_ts;
      if (epoch_s_.size() < kEpochSamples) {
        epoch_s_.push_back(d);
      } else {
        epoch_s_[next_] = d;
        next_ = (next_ + 1) % kEpochSamples;
      }
    }
    l.run = run;
    l.epoch = e ? *e : -1;
    l.epoch_ts = ts;
  }
}

double SilenceEstimator::threshold(double min_s) const {
  double t = min_s;
  if (waiting_interval_s_ > 0) t = std::max(t, 3 * waiting_interval_s_);
  if (!epoch_s_.empty()) {
    std::vector<double> v = epoch_s_;
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    t = std::max(t, 3 * v[v.size() / 2]);
  }
  return t;
}

// ---- SwarmModel -------------------------------------------------------------------------------

namespace {

/// What an agent's record tells without judging it: its progress, restarts and last line.
AgentView recorded_view(int id, const Rec& r, int runs_seen, double now) {
  AgentView v;
  v.agent = id;
  v.run = r.run;
  v.algorithm = r.algorithm;
  v.run_index = r.run_index;
  v.runs = r.runs > 0 ? r.runs : runs_seen;
  v.epoch = r.epoch;
  v.epochs = r.epochs;
  v.sq_emp_error = r.sq_emp;
  v.sq_error = r.sq;
  v.iterations_per_s = r.ips;
  v.start = r.start;
  v.lines = r.lines;
  // Not from agent_start.start: the start count of a state directory survives sessions and
  // --fresh. The agent_start lines read, one more if the first of them already resumed a
  // checkpoint (a restart before these logs begin, or an fdpe-swarm --resume session).
  v.restarts = std::max({0, r.starts_seen - 1 + (r.first_start_resumed ? 1 : 0), r.launcher_restarts,
                         r.new_incarnations});
  if (r.lines > 0) {
    v.last_line = r.last_line;
    v.since_last_line_s = now - r.last_line;
  }
  return v;
}

void set_state(AgentView& v, AgentState s, std::string detail) {
  v.state = s;
  v.detail = std::move(detail);
}

std::string exit_text(int code) {
  return code > 128 ? "killed by signal " + std::to_string(code - 128) : "exit code " + std::to_string(code);
}

/// Its incarnation ended: the launcher may have restarted it, or given up.
void judge_ended(const Rec& r, double relaunched, AgentView& v) {
  if (r.proc_failed_ts >= r.end_ts) {
    v.exit_code = r.proc_failed_code;
    set_state(v, AgentState::kFailed,
              exit_text(r.proc_failed_code) + ", not restarted" + (r.error.empty() ? "" : "; " + r.error));
  } else if (relaunched > r.end_ts) {
    set_state(v, AgentState::kRestarting, exit_text(r.exit_code) + ", restarted by the launcher");
  } else {
    v.exit_code = r.exit_code;
    if (r.exit_code == 0)
      set_state(v, AgentState::kFinished, r.complete ? "already complete" : "");
    else if (r.exit_code == 5)
      set_state(v, AgentState::kStopped, "stopped on request");
    else
      set_state(v, AgentState::kFailed, exit_text(r.exit_code) + (r.outcome.empty() ? "" : " (" + r.outcome + ")") +
                                            (r.error.empty() ? "" : "; " + r.error));
  }
}

/// The launcher's lines about its process, then a neighbour's peer_failed, when newer than its
/// current incarnation (or its last line). Returns whether one of them decided the state.
bool judge_by_launcher_or_peer(const Rec& r, double relaunched, AgentView& v) {
  const double life = r.start_ts;
  if (r.proc_failed_ts != kNever && r.proc_failed_ts > life) {
    v.exit_code = r.proc_failed_code;
    set_state(v, AgentState::kFailed, exit_text(r.proc_failed_code) + " (process_failed)");
  } else if (r.proc_done_ts != kNever && r.proc_done_ts > life) {
    v.exit_code = 0;
    set_state(v, AgentState::kFinished, "");
  } else if (r.proc_stopped_ts != kNever && r.proc_stopped_ts > life) {
    v.exit_code = r.proc_stopped_code;
    set_state(v, AgentState::kStopped, exit_text(r.proc_stopped_code) + " (process_stopped)");
  } else if (relaunched != kNever && relaunched > life) {
    set_state(v, AgentState::kRestarting, r.killed_ts >= r.restarted_ts && r.killed_ts != kNever
                                              ? "killed (chaos_kill), waiting for its restart"
                                              : exit_text(r.restart_code) + ", restarted by the launcher");
  } else if (r.peer_failed_ts != kNever && r.peer_failed_ts > r.last_line) {
    set_state(v, AgentState::kFailed,
              "reported failed by agent " + std::to_string(r.peer_failed_by) +
                  (r.peer_failed_cause >= 0 ? " (cause: agent " + std::to_string(r.peer_failed_cause) + ")" : ""));
  } else {
    return false;
  }
  return true;
}

/// The neighbours whose peer_lost about it is newer than its last line and than their own
/// recovery report, and the time of the newest of those reports.
struct LostReports {
  std::vector<int> by;
  double latest = kNever;
};

LostReports lost_reports(const Rec& r) {
  LostReports lost;
  for (const auto& [by, t] : r.lost_by) {
    const auto rec = r.recovered_by.find(by);
    if (t > r.last_line && (rec == r.recovered_by.end() || t > rec->second)) {
      lost.by.push_back(by);
      lost.latest = std::max(lost.latest, t);
    }
  }
  return lost;
}

/// The phase its latest activity line shows (`runs`: how many runs it computes).
std::pair<AgentState, std::string> phase_of(const Rec& r, int runs) {
  switch (r.act) {
    case Activity::kNone:
    case Activity::kStarted: return {AgentState::kWaitingData, ""};
    case Activity::kWaitingData: return {AgentState::kWaitingData, waiting_text(r.waiting_for, r.waiting)};
    case Activity::kHaveData: return {AgentState::kStartBarrier, "handshake with its neighbours"};
    case Activity::kBarrier: return {AgentState::kStartBarrier, waiting_text(r.waiting_for, r.waiting)};
    case Activity::kMatched:
    case Activity::kRunning: return {AgentState::kRunning, ""};
    case Activity::kRunEnded:
      if (runs > 0 && r.run_index + 1 >= runs) return {AgentState::kEndBarrier, "every run computed"};
      return {AgentState::kRunning, "between runs"};
    case Activity::kWaiting: return {AgentState::kWaiting, waiting_text(r.waiting_for, r.waiting)};
    case Activity::kEnded: return {AgentState::kFinished, ""};
  }
  return {AgentState::kUnknown, ""};
}

/// No end and no other process's word: its own lines, its neighbours' peer_lost and its silence.
void judge_by_own_lines(const Rec& r, double now, double threshold, bool silent, AgentView& v) {
  const LostReports lost = lost_reports(r);
  v.lost_reported_by = lost.by;
  const bool early = r.act == Activity::kNone || r.act == Activity::kStarted || r.act == Activity::kWaitingData ||
                     r.act == Activity::kHaveData || r.act == Activity::kBarrier;
  const auto [s, d] = phase_of(r, v.runs);
  if (r.lines == 0 && lost.by.empty()) {
    set_state(v, AgentState::kUnknown, "no lines yet");
  } else if ((r.starts_seen > 1 || r.new_incarnations > 0 || r.resumed) && early && !silent) {
    // Not start > 1: earlier sessions count too.
    set_state(v, AgentState::kRestarting,
              "start " + std::to_string(r.start) + ": " + to_string(s) + (d.empty() ? "" : ", " + d));
  } else if (!lost.by.empty()) {
    set_state(v, AgentState::kLost,
              "peer_lost from " + ids(lost.by) + (r.lost_reason.empty() ? "" : " (" + r.lost_reason + ")") + " " +
                  seconds_text(now - lost.latest) + " ago");
  } else if (silent) {
    set_state(v, AgentState::kStalled, "no line for " + seconds_text(v.since_last_line_s) + " (threshold " +
                                           seconds_text(threshold) + "); last " + to_string(s));
  } else {
    set_state(v, s, d);
  }
}

/// A process that runs: any phase of a run, and a restart whose new incarnation has begun.
bool alive(AgentState s, bool silent, double life, double relaunched) {
  switch (s) {
    case AgentState::kWaitingData:
    case AgentState::kStartBarrier:
    case AgentState::kRunning:
    case AgentState::kWaiting:
    case AgentState::kEndBarrier: return true;
    case AgentState::kRestarting: return !silent && life != kNever && life >= relaunched;
    default: return false;
  }
}

}  // namespace

struct SwarmModel::Impl {
  ModelOptions opts;
  std::map<int, Rec> recs;
  std::vector<std::string> run_order;  ///< run names by index, as the lines tell them
  int K = 0;
  std::uint64_t lines = 0, skipped = 0;
  std::string datagen;
  double datagen_ts = kNever;
  SilenceEstimator silence;

  int run_index_of(const std::string& name, std::optional<int> given) {
    if (given && *given >= 0 && *given < 10000) {
      if (run_order.size() <= static_cast<std::size_t>(*given)) run_order.resize(static_cast<std::size_t>(*given) + 1);
      run_order[static_cast<std::size_t>(*given)] = name;
      return *given;
    }
    for (std::size_t i = 0; i < run_order.size(); ++i)
      if (run_order[i] == name) return static_cast<int>(i);
    for (std::size_t i = 0; i < run_order.size(); ++i)  // a gap left by an index given earlier
      if (run_order[i].empty()) {
        run_order[i] = name;
        return static_cast<int>(i);
      }
    run_order.push_back(name);
    return static_cast<int>(run_order.size()) - 1;
  }

  void agent_line(int id, const std::string& event, const json& j, double ts) {
    Rec& r = recs[id];
    ++r.lines;
    r.last_line = std::max(r.last_line, ts);
    silence.observe(id, ts, event, j);
    bool newest = ts >= r.act_ts;
    auto act = [&](Activity a) {
      if (!newest) return false;
      r.act = a;
      r.act_ts = ts;
      return true;
    };
    const std::string level = string_field(j, "level");
    if (event == "agent_start") {
      ++r.starts_seen;
      const int start = int_field(j, "start").value_or(r.starts_seen);
      r.max_start = std::max(r.max_start, start);
      if (ts < r.first_start_ts) {
        r.first_start_ts = ts;
        r.first_start_resumed = j.contains("resumed_from");
      }
      if (const auto k = int_field(j, "agents")) K = std::max(K, *k);
      if (ts >= r.start_ts) {
        r.start_ts = ts;
        r.start = start;
        r.resumed = j.contains("resumed_from");
        if (const auto runs = int_field(j, "runs")) r.runs = *runs;
      }
      act(Activity::kStarted);
    } else if (event == "data_received" || event == "data_loaded") {
      act(Activity::kHaveData);
    } else if (event == "waiting") {
      const std::string what = string_field(j, "for");
      const Activity a = what == "trajectory" ? Activity::kWaitingData
                         : what == "neighbour_handshake" ? Activity::kBarrier
                                                          : Activity::kWaiting;
      if (act(a)) {
        r.waiting_for = what;
        r.waiting = j;
      }
    } else if (event == "neighbours_matched") {
      act(Activity::kMatched);
    } else if (event == "run_start" || event == "epoch" || event == "run_end") {
      const std::string run = string_field(j, "run");
      if (ts >= r.progress_ts && !run.empty()) {
        r.progress_ts = ts;
        if (run != r.run) {
          r.run = run;
          r.algorithm.clear();
          r.sq_emp = r.sq = r.ips = kNaN;
        }
        r.run_index = run_index_of(run, int_field(j, "run_index"));
        if (const auto runs = int_field(j, "runs")) r.runs = *runs;
        if (const auto E = int64_field(j, "epochs")) r.epochs = *E;
        if (event == "run_start") {
          const std::string alg = string_field(j, "algorithm");
          if (!alg.empty()) r.algorithm = alg;
          r.epoch = 0;
          if (const auto at = j.find("resumed_at"); at != j.end() && at->is_object())
            r.epoch = int64_field(*at, "epoch").value_or(0);
        } else if (event == "epoch") {
          if (const auto e = int64_field(j, "epoch")) r.epoch = *e;
          r.sq_emp = number_field(j, "sq_emp_error");
          r.sq = number_field(j, "sq_error");
          r.ips = number_field(j, "iterations_per_s");
        } else if (r.epochs > 0) {
          r.epoch = r.epochs;
        }
      }
      act(event == "run_end" ? Activity::kRunEnded : Activity::kRunning);
    } else if (event == "agent_end" || event == "already_complete") {
      if (ts >= r.end_ts) {
        r.end_ts = ts;
        r.complete = event == "already_complete";
        r.exit_code = r.complete ? 0 : int_field(j, "exit_code").value_or(1);
        r.outcome = string_field(j, "outcome");
      }
      act(Activity::kEnded);
    } else if (event == "peer_lost" || event == "peer_recovered" || event == "peer_rejoined" || event == "peer_failed") {
      const auto n = int_field(j, "neighbour");
      if (n && *n >= 0 && *n < 1000000) {
        Rec& o = recs[*n];
        if (event == "peer_lost") {
          o.lost_by[id] = std::max(o.lost_by.count(id) ? o.lost_by[id] : kNever, ts);
          o.lost_reason = string_field(j, "reason");
        } else if (event == "peer_failed") {
          if (ts >= o.peer_failed_ts) {
            o.peer_failed_ts = ts;
            o.peer_failed_by = id;
            o.peer_failed_cause = int_field(j, "cause").value_or(-1);
          }
        } else {
          o.recovered_by[id] = std::max(o.recovered_by.count(id) ? o.recovered_by[id] : kNever, ts);
        }
      }
    }
    if (level == "error" && event != "peer_failed") {
      std::string e = event;
      const std::string what = string_field(j, "for");
      if (!what.empty()) e += " for " + what;
      if (const auto n = int_field(j, "neighbour"); n && *n >= 0) e += " (neighbour " + std::to_string(*n) + ")";
      r.error = e;
    }
  }

  void launcher_line(const std::string& event, const json& j, double ts) {
    if (event == "swarm_started") {
      if (const auto k = int_field(j, "agents")) K = std::max(K, *k);
      return;
    }
    const int id = agent_of_process(string_field(j, "process"));
    if (id < 0) return;
    Rec& r = recs[id];
    if (event == "process_restarted") {
      // Its `restart` field, not a count of lines: the same line may be read twice (logs/swarm.log
      // and the launcher's stderr).
      r.launcher_restarts = std::max(r.launcher_restarts, int_field(j, "restart").value_or(r.launcher_restarts + 1));
      if (ts >= r.restarted_ts) {
        r.restarted_ts = ts;
        r.restart_code = int_field(j, "exit_code").value_or(0);
      }
    } else if (event == "chaos_kill") {
      r.killed_ts = std::max(r.killed_ts, ts);
    } else if (event == "process_failed") {
      r.proc_failed_ts = std::max(r.proc_failed_ts, ts);
      r.proc_failed_code = int_field(j, "exit_code").value_or(1);
    } else if (event == "process_done") {
      r.proc_done_ts = std::max(r.proc_done_ts, ts);
    } else if (event == "process_stopped") {
      r.proc_stopped_ts = std::max(r.proc_stopped_ts, ts);
      r.proc_stopped_code = int_field(j, "exit_code").value_or(5);
    }
  }

  AgentView view(int id, const Rec& r, double now, double threshold) const {
    AgentView v = recorded_view(id, r, static_cast<int>(run_order.size()), now);
    const bool silent = r.lines > 0 && v.since_last_line_s > threshold;
    const double relaunched = std::max(r.restarted_ts, r.killed_ts);
    // The most final word decides: the end of its current incarnation, then the launcher's and
    // its neighbours' lines about it, and only then what its own lines and its silence show.
    if (r.end_ts != kNever && r.end_ts >= r.start_ts)
      judge_ended(r, relaunched, v);
    else if (!judge_by_launcher_or_peer(r, relaunched, v))
      judge_by_own_lines(r, now, threshold, silent, v);
    const bool over =
        v.state == AgentState::kFinished || v.state == AgentState::kStopped || v.state == AgentState::kFailed;
    v.stalled = silent && !over;
    v.alive = alive(v.state, silent, r.start_ts, relaunched);
    return v;
  }
};

SwarmModel::SwarmModel(ModelOptions opts) : impl_(std::make_unique<Impl>()) {
  impl_->opts = opts;
  impl_->K = std::max(0, opts.agents);
}
SwarmModel::~SwarmModel() = default;
SwarmModel::SwarmModel(SwarmModel&&) noexcept = default;
SwarmModel& SwarmModel::operator=(SwarmModel&&) noexcept = default;

std::uint64_t SwarmModel::lines() const { return impl_->lines; }
std::uint64_t SwarmModel::skipped() const { return impl_->skipped; }

double SwarmModel::stall_threshold() const {
  if (impl_->opts.stall_after_s) return *impl_->opts.stall_after_s;
  return impl_->silence.threshold(impl_->opts.min_stall_s);
}

bool SwarmModel::feed(std::string_view line, double now) {
  bool empty = false;
  const auto j = parse_line(line, &empty);
  if (empty) return false;
  if (!j) {
    ++impl_->lines;
    ++impl_->skipped;
    return false;
  }
  return feed_json(*j, now);
}

bool SwarmModel::feed_json(const json& j, double now) {
  auto& m = *impl_;
  ++m.lines;
  if (!j.is_object()) {
    ++m.skipped;
    return false;
  }
  const auto ev = j.find("event");
  if (ev == j.end() || !ev->is_string()) {
    ++m.skipped;
    return false;
  }
  const std::string event = ev->get<std::string>();
  double ts = now;
  if (const auto t = j.find("ts"); t != j.end() && t->is_string())
    if (const auto p = parse_timestamp(t->get<std::string>())) ts = *p;
  const std::string service = string_field(j, "service");
  if (service == "fdpe-swarm") {
    m.launcher_line(event, j, ts);
    return true;
  }
  if (service == "fdpe-datagen") {
    if (ts >= m.datagen_ts) {
      m.datagen_ts = ts;
      m.datagen = event;
    }
    return true;
  }
  const auto agent = int_field(j, "agent");
  if (!agent || *agent < 0 || *agent >= 1000000) return true;  // a JSON log line, of no agent
  m.agent_line(*agent, event, j, ts);
  return true;
}

void SwarmModel::feed_status(const StatusUpdate& s, double now) {
  auto& m = *impl_;
  if (s.agent < 0 || s.agent >= 1000000) return;
  Rec& r = m.recs[s.agent];
  const double ts = s.ts > 0 ? s.ts : now;
  if (r.incarnation == 0 || s.incarnation != r.incarnation) {
    if (r.incarnation != 0) ++r.new_incarnations;
    r.incarnation = s.incarnation;
    r.start_ts = ts;
    r.start = r.new_incarnations + 1;
    r.max_start = std::max(r.max_start, r.start);
    r.act = Activity::kStarted;
    r.act_ts = ts;
  }
  ++r.lines;
  ++m.lines;
  const double previous_ts = r.progress_ts;
  const std::int64_t previous_epoch = r.epoch;
  const int previous_run = r.run_index;
  r.last_line = std::max(r.last_line, ts);
  r.run = s.run;
  r.algorithm = s.algorithm;
  r.run_index = m.run_index_of(s.run, s.run_index);
  r.runs = s.runs;
  r.epoch = s.epoch;
  r.epochs = s.epochs;
  r.sq_emp = s.sq_emp_error;
  r.sq = s.sq_error;
  r.progress_ts = ts;
  if (s.iterations_per_epoch > 0 && previous_run == r.run_index && s.epoch > previous_epoch && ts > previous_ts &&
      previous_ts != kNever)
    r.ips = static_cast<double>(s.epoch - previous_epoch) * s.iterations_per_epoch / (ts - previous_ts);
  Activity a = Activity::kRunning;
  if (s.state == "waiting_data") a = Activity::kWaitingData;
  else if (s.state == "data_received") a = Activity::kHaveData;
  else if (s.state == "finished") a = Activity::kRunEnded, r.run_index = std::max(r.run_index, s.runs - 1);
  else if (s.state == "done" || s.state == "stopped" || s.state == "failed" || s.state == "no_data") {
    a = Activity::kEnded;
    r.end_ts = ts;
    r.exit_code = s.state == "done" ? 0 : s.state == "stopped" ? 5 : s.state == "no_data" ? 3 : 1;
    r.outcome = s.state;
  }
  r.act = a;
  r.act_ts = ts;
  m.K = std::max(m.K, m.opts.agents);
}

Snapshot SwarmModel::snapshot(double now) const {
  const auto& m = *impl_;
  Snapshot snap;
  snap.now = now;
  snap.stall_after_s = stall_threshold();
  snap.lines = m.lines;
  snap.skipped = m.skipped;
  snap.datagen = m.datagen;
  int K = m.K;
  if (!m.recs.empty()) K = std::max(K, m.recs.rbegin()->first + 1);
  static const Rec kNone;
  Summary& sum = snap.summary;
  sum.agents = K;
  double err = 0.0;
  std::pair<std::int64_t, std::int64_t> slowest{std::numeric_limits<std::int64_t>::max(), 0};
  for (int k = 0; k < K; ++k) {
    const auto it = m.recs.find(k);
    AgentView v = m.view(k, it == m.recs.end() ? kNone : it->second, now, snap.stall_after_s);
    if (v.lines > 0) ++sum.seen;
    sum.alive += v.alive ? 1 : 0;
    sum.finished += v.state == AgentState::kFinished ? 1 : 0;
    sum.failed += v.state == AgentState::kFailed ? 1 : 0;
    sum.stopped += v.state == AgentState::kStopped ? 1 : 0;
    sum.lost += v.state == AgentState::kLost ? 1 : 0;
    sum.stalled += v.stalled ? 1 : 0;
    sum.restarting += v.state == AgentState::kRestarting ? 1 : 0;
    sum.restarts += v.restarts;
    if (std::isfinite(v.sq_emp_error)) {
      err += v.sq_emp_error;
      ++sum.error_agents;
    }
    if (v.lines > 0) {
      const std::pair<std::int64_t, std::int64_t> key =
          v.state == AgentState::kFinished ? std::pair<std::int64_t, std::int64_t>{std::numeric_limits<std::int64_t>::max() - 1, 0}
                                           : std::pair<std::int64_t, std::int64_t>{v.run_index, v.epoch};
      if (key < slowest) {
        slowest = key;
        sum.slowest_agent = k;
        sum.slowest_run = v.run;
        sum.slowest_run_index = v.run_index;
        sum.slowest_epoch = v.epoch;
        sum.slowest_epochs = v.epochs;
      }
    }
    snap.agents.push_back(std::move(v));
  }
  if (sum.error_agents > 0) sum.mean_sq_emp_error = err / sum.error_agents;
  return snap;
}

}  // namespace fdpe::monitor
