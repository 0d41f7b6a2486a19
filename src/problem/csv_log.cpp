// The CSV log reader (problem/dataset.hpp). Built for speed as well as for messages: a line is
// split once into field spans, only the columns the layout reads are parsed, and numbers go
// through std::from_chars (exact, no locale).
#include <algorithm>
#include <cerrno>
#include <charconv>
#include <fstream>
#include <cmath>
#include <cstring>
#include <limits>
#include <map>

#include "fdpe/problem/dataset.hpp"

namespace fdpe::problem {

namespace {

/// What a column feeds.
enum class Role : std::uint8_t {
  kIgnore,
  kAgent,
  kState,
  kAction,
  kNextState,
  kReward,
  kTerminal,
  kTruncated,
  kBehaviour,
  kTarget,
  kLogRatio,
  kXi,
  kX,
  kXNext
};

struct Slot {
  Role role = Role::kIgnore;
  int index = 0;  ///< the entry within a multi-column field (state, action, ...)
};

struct Span {
  const char* p;
  std::size_t n;
};

std::string shown(Span s) {
  std::string v(s.p, s.n);
  if (v.size() > 40) v = v.substr(0, 37) + "...";
  return "'" + v + "'";
}

Span trim(Span s) {
  while (s.n > 0 && (s.p[0] == ' ' || s.p[0] == '\t')) ++s.p, --s.n;
  while (s.n > 0 && (s.p[s.n - 1] == ' ' || s.p[s.n - 1] == '\t')) --s.n;
  if (s.n >= 2 && s.p[0] == '"' && s.p[s.n - 1] == '"') ++s.p, s.n -= 2;
  return s;
}

/// Splits a line at commas outside double quotes (a quoted field may hold commas and "" for ").
void split(const char* p, std::size_t n, std::vector<Span>& out) {
  out.clear();
  if (std::memchr(p, '"', n) == nullptr) {  // the common case: no quotes at all
    const char* end = p + n;
    while (true) {
      const char* c = static_cast<const char*>(std::memchr(p, ',', static_cast<std::size_t>(end - p)));
      if (c == nullptr) {
        out.push_back({p, static_cast<std::size_t>(end - p)});
        return;
      }
      out.push_back({p, static_cast<std::size_t>(c - p)});
      p = c + 1;
    }
  }
  bool quoted = false;
  const char* start = p;
  for (std::size_t i = 0; i < n; ++i) {
    if (p[i] == '"') quoted = !quoted;
    if (p[i] == ',' && !quoted) {
      out.push_back({start, static_cast<std::size_t>(p + i - start)});
      start = p + i + 1;
    }
  }
  out.push_back({start, static_cast<std::size_t>(p + n - start)});
}

bool parse_double(Span s, double& v) {
  s = trim(s);
  if (s.n > 0 && s.p[0] == '+') {
    ++s.p, --s.n;
    if (s.n > 0 && s.p[0] == '-') return false;  // "+-1" is not a number
  }
  if (s.n == 0) return false;
  const auto r = std::from_chars(s.p, s.p + s.n, v);
  if (r.ptr != s.p + s.n) return false;
  if (r.ec == std::errc::result_out_of_range) {
    // from_chars leaves v unchanged here; the value is an overflow (or an underflow to 0).
    v = std::strtod(std::string(s.p, s.n).c_str(), nullptr);
    return true;
  }
  return r.ec == std::errc();
}

bool parse_flag(Span s, std::uint8_t& f) {
  s = trim(s);
  std::string v(s.p, s.n);
  for (char& c : v) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  if (v == "0" || v == "false" || v == "0.0") {
    f = 0;
    return true;
  }
  if (v == "1" || v == "true" || v == "1.0") {
    f = 1;
    return true;
  }
  return false;
}

bool parse_agent(Span s, long long& id) {
  double d = 0.0;
  s = trim(s);
  const auto r = std::from_chars(s.p, s.p + s.n, id);
  if (r.ptr == s.p + s.n && r.ec == std::errc() && s.n > 0) return true;
  if (!parse_double(s, d) || !(d == std::floor(d)) || !(std::fabs(d) < 9.0e15)) return false;
  id = static_cast<long long>(d);
  return true;
}

}  // namespace

struct CsvLogParser::Impl {
  CsvLayout layout;
  std::string file;
  std::string carry;           ///< a line split across two feed() calls
  std::uint64_t line = 0;      ///< lines seen so far
  bool have_header = false;
  std::vector<Slot> slots;     ///< per header column
  std::vector<std::string> header;
  int agent_col = -1;
  std::vector<Span> fields;
  AgentLog log;
  std::size_t other_agents = 0;  ///< fleet: rows of other agents skipped
  std::size_t expected_bytes = 0;  ///< the file's size, when known: the columns are reserved from it

  /// Room for the rows a file of expected_bytes holds, judged by the first row's length (at most
  /// one row per two bytes a field: a reservation only takes address space until it is written,
  /// so a short first row costs no resident memory).
  void reserve(std::size_t row_bytes) {
    if (expected_bytes == 0 || row_bytes == 0 || layout.fleet) return;
    const std::size_t rows = std::min(expected_bytes / row_bytes + 16, expected_bytes / (2 * std::max<std::size_t>(1, slots.size())) + 16);
    core::LoggedData& d = log.data;
    const std::size_t sd = static_cast<std::size_t>(d.state_dim), ad = static_cast<std::size_t>(d.action_dim),
                      m = static_cast<std::size_t>(d.columns);
    d.rewards.reserve(rows);
    d.states.reserve(rows * sd);
    d.next_states.reserve(rows * sd);
    d.actions.reserve(rows * ad);
    d.x.reserve(rows * m);
    d.x_next.reserve(rows * m);
    for (auto* v : {&d.behaviour_prob, &d.target_prob, &d.log_ratio, &d.xi}) v->reserve(rows);
    d.terminal.reserve(rows);
    d.truncated.reserve(rows);
    log.origin.lines.reserve(rows);
  }

  [[noreturn]] void fail(const std::string& msg) const {
    throw DatasetError(file + ":" + std::to_string(line) + ": " + msg);
  }
  std::string column_name(std::size_t f) const { return f < header.size() ? header[f] : "#" + std::to_string(f + 1); }

  void on_header(const char* p, std::size_t n) {
    split(p, n, fields);
    std::map<std::string, int> at;
    for (std::size_t i = 0; i < fields.size(); ++i) {
      const Span s = trim(fields[i]);
      std::string name(s.p, s.n);
      if (at.count(name) != 0 && !name.empty())
        fail("the header names column '" + name + "' twice (columns " + std::to_string(at[name] + 1) + " and " +
             std::to_string(i + 1) + ")");
      at.emplace(name, static_cast<int>(i));
      header.push_back(std::move(name));
    }
    slots.assign(header.size(), Slot{});
    auto list_of = [&]() {
      std::string s;
      for (std::size_t i = 0; i < header.size() && i < 24; ++i) s += (i ? ", " : "") + header[i];
      if (header.size() > 24) s += ", ...";
      return s;
    };
    auto bind = [&](const std::string& name, Role role, int index, const char* key) {
      const auto it = at.find(name);
      if (it == at.end())
        fail("no column '" + name + "' (scenario.dataset." + key + "); the header has: " + list_of());
      Slot& s = slots[static_cast<std::size_t>(it->second)];
      if (s.role != Role::kIgnore)
        fail("column '" + name + "' is named twice in scenario.dataset (as " + key + " and as another field)");
      s = Slot{role, index};
      return it->second;
    };
    auto bind_all = [&](const std::vector<std::string>& cols, Role role, const char* key) {
      for (std::size_t i = 0; i < cols.size(); ++i) bind(cols[i], role, static_cast<int>(i), key);
    };
    const CsvLayout& L = layout;
    if (!L.agent_column.empty()) {
      const auto it = at.find(L.agent_column);
      if (it == at.end()) {
        if (L.fleet) fail("no column '" + L.agent_column + "' (scenario.dataset.agent_column); the header has: " + list_of());
      } else {
        agent_col = bind(L.agent_column, Role::kAgent, 0, "agent_column");
      }
    }
    bind_all(L.state, Role::kState, "state");
    bind_all(L.action, Role::kAction, "action");
    bind_all(L.next_state, Role::kNextState, "next_state");
    bind_all(L.x, Role::kX, "x");
    bind_all(L.x_next, Role::kXNext, "x_next");
    bind(L.reward, Role::kReward, 0, "reward");
    if (!L.terminal.empty()) bind(L.terminal, Role::kTerminal, 0, "terminal");
    if (!L.truncated.empty()) bind(L.truncated, Role::kTruncated, 0, "truncated");
    if (!L.behaviour_prob.empty()) bind(L.behaviour_prob, Role::kBehaviour, 0, "behaviour_prob");
    if (!L.target_prob.empty()) bind(L.target_prob, Role::kTarget, 0, "target_prob");
    if (!L.log_ratio.empty()) bind(L.log_ratio, Role::kLogRatio, 0, "log_ratio");
    if (!L.xi.empty()) bind(L.xi, Role::kXi, 0, "xi");
    core::LoggedData& d = log.data;
    d.agent = L.agent;
    d.state_dim = static_cast<int>(!L.state.empty() ? L.state.size() : 0);
    d.action_dim = static_cast<int>(L.action.size());
    d.columns = static_cast<int>(L.x.size());
    have_header = true;
  }

  void on_row(const char* p, std::size_t n) {
    split(p, n, fields);
    if (fields.size() != slots.size())
      fail("has " + std::to_string(fields.size()) + " fields, the header " + std::to_string(slots.size()) + " (a ragged row)");
    if (agent_col >= 0) {
      long long id = 0;
      const Span s = fields[static_cast<std::size_t>(agent_col)];
      if (!parse_agent(s, id)) fail("column " + header[static_cast<std::size_t>(agent_col)] + ": is not an agent id (got " + shown(trim(s)) + ")");
      if (id != layout.agent) {
        if (layout.fleet) {
          ++other_agents;
          return;
        }
        fail("column " + header[static_cast<std::size_t>(agent_col)] + ": names agent " + std::to_string(id) +
             ", but this is agent " + std::to_string(layout.agent) + "'s file");
      }
    }
    core::LoggedData& d = log.data;
    const std::size_t sd = static_cast<std::size_t>(d.state_dim), ad = static_cast<std::size_t>(d.action_dim),
                      m = static_cast<std::size_t>(d.columns);
    // Grow every column read by one row (the slots then write their entries in place).
    const std::size_t row = d.rewards.size();
    if (row == 0) reserve(n + 1);
    d.rewards.push_back(0.0);
    if (sd) d.states.resize((row + 1) * sd), d.next_states.resize((row + 1) * sd);
    if (ad) d.actions.resize((row + 1) * ad);
    if (m) d.x.resize((row + 1) * m), d.x_next.resize((row + 1) * m);
    if (!layout.terminal.empty()) d.terminal.push_back(0);
    if (!layout.truncated.empty()) d.truncated.push_back(0);
    if (!layout.behaviour_prob.empty()) d.behaviour_prob.push_back(0.0);
    if (!layout.target_prob.empty()) d.target_prob.push_back(0.0);
    if (!layout.log_ratio.empty()) d.log_ratio.push_back(0.0);
    if (!layout.xi.empty()) d.xi.push_back(0.0);
    for (std::size_t f = 0; f < slots.size(); ++f) {
      const Slot s = slots[f];
      if (s.role == Role::kIgnore || s.role == Role::kAgent) continue;
      if (s.role == Role::kTerminal || s.role == Role::kTruncated) {
        std::uint8_t flag = 0;
        if (!parse_flag(fields[f], flag))
          fail("column " + column_name(f) + ": is not a flag (0/1 or true/false; got " + shown(trim(fields[f])) + ")");
        (s.role == Role::kTerminal ? d.terminal : d.truncated)[row] = flag;
        continue;
      }
      double v = 0.0;
      if (!parse_double(fields[f], v))
        fail("column " + column_name(f) + ": is not a number (got " + shown(trim(fields[f])) + ")");
      const auto i = static_cast<std::size_t>(s.index);
      switch (s.role) {
        case Role::kState: d.states[row * sd + i] = v; break;
        case Role::kAction: d.actions[row * ad + i] = v; break;
        case Role::kNextState: d.next_states[row * sd + i] = v; break;
        case Role::kReward: d.rewards[row] = v; break;
        case Role::kBehaviour: d.behaviour_prob[row] = v; break;
        case Role::kTarget: d.target_prob[row] = v; break;
        case Role::kLogRatio: d.log_ratio[row] = v; break;
        case Role::kXi: d.xi[row] = v; break;
        case Role::kX: d.x[row * m + i] = v; break;
        case Role::kXNext: d.x_next[row * m + i] = v; break;
        default: break;
      }
    }
    log.origin.lines.push_back(line);
  }

  void on_line(const char* p, std::size_t n) {
    ++line;
    if (n > 0 && p[n - 1] == '\r') --n;
    bool blank = true;
    for (std::size_t i = 0; i < n && blank; ++i) blank = p[i] == ' ' || p[i] == '\t';
    if (blank) return;
    if (!have_header)
      on_header(p, n);
    else
      on_row(p, n);
  }
};

CsvLogParser::CsvLogParser(CsvLayout layout, std::string file) : impl_(std::make_unique<Impl>()) {
  impl_->layout = std::move(layout);
  impl_->file = std::move(file);
  impl_->log.origin.file = impl_->file;
}

CsvLogParser::~CsvLogParser() = default;

void CsvLogParser::expect_bytes(std::size_t n) { impl_->expected_bytes = n; }

void CsvLogParser::feed(const char* data, std::size_t n) {
  Impl& s = *impl_;
  const char* end = data + n;
  if (!s.carry.empty()) {
    const char* nl = static_cast<const char*>(std::memchr(data, '\n', n));
    if (nl == nullptr) {
      s.carry.append(data, n);
      return;
    }
    s.carry.append(data, static_cast<std::size_t>(nl - data));
    s.on_line(s.carry.data(), s.carry.size());
    s.carry.clear();
    data = nl + 1;
  }
  while (data < end) {
    const char* nl = static_cast<const char*>(std::memchr(data, '\n', static_cast<std::size_t>(end - data)));
    if (nl == nullptr) {
      s.carry.assign(data, static_cast<std::size_t>(end - data));
      return;
    }
    s.on_line(data, static_cast<std::size_t>(nl - data));
    data = nl + 1;
  }
}

AgentLog CsvLogParser::finish() {
  Impl& s = *impl_;
  if (!s.carry.empty()) {
    std::string last;
    last.swap(s.carry);
    s.on_line(last.data(), last.size());
  }
  if (!s.have_header) throw DatasetError(s.file + ": is empty (no header line, no rows)");
  if (s.log.data.rewards.empty()) {
    if (s.layout.fleet && s.agent_col >= 0)
      throw DatasetError(s.file + ": has no rows of agent " + std::to_string(s.layout.agent) + " (column " +
                         s.layout.agent_column + "; " + std::to_string(s.other_agents) + " rows of other agents)");
    throw DatasetError(s.file + ": has a header but no rows");
  }
  return std::move(s.log);
}

CsvColumns read_csv_columns(const std::string& path, const std::vector<std::string>& names) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DatasetError(path + ": cannot read (" + std::strerror(errno) + ")");
  CsvColumns out;
  std::string line;
  std::uint64_t no = 0;
  std::vector<Span> fields;
  std::vector<int> at;  // header index of names[i]
  std::size_t width = 0;
  while (std::getline(in, line)) {
    ++no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.find_first_not_of(" \t") == std::string::npos) continue;
    split(line.data(), line.size(), fields);
    if (at.empty()) {
      std::vector<std::string> header;
      for (const Span& f : fields) {
        const Span s = trim(f);
        header.emplace_back(s.p, s.n);
      }
      for (const auto& n : names) {
        const auto it = std::find(header.begin(), header.end(), n);
        if (it == header.end()) {
          std::string have;
          for (const auto& h : header) have += (have.empty() ? "" : ", ") + h;
          throw DatasetError(path + ":" + std::to_string(no) + ": no column '" + n + "'; the header has: " + have);
        }
        at.push_back(static_cast<int>(it - header.begin()));
      }
      width = header.size();
      continue;
    }
    if (fields.size() != width)
      throw DatasetError(path + ":" + std::to_string(no) + ": has " + std::to_string(fields.size()) + " fields, the header " +
                         std::to_string(width) + " (a ragged row)");
    for (std::size_t i = 0; i < at.size(); ++i) {
      double v = 0.0;
      const Span s = fields[static_cast<std::size_t>(at[i])];
      if (!parse_double(s, v) || !std::isfinite(v))
        throw DatasetError(path + ":" + std::to_string(no) + ": column " + names[i] + ": is not a finite number (got " +
                           shown(trim(s)) + ")");
      out.values.push_back(v);
    }
    out.lines.push_back(no);
  }
  if (at.empty() && !names.empty()) throw DatasetError(path + ": is empty (no header line, no rows)");
  return out;
}

}  // namespace fdpe::problem
