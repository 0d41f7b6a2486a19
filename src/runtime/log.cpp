#include "fdpe/runtime/log.hpp"

#include "fdpe/version.hpp"

#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>

#include <unistd.h>

#include <cctype>
#include <chrono>
#include <ctime>
#include <mutex>

namespace fdpe::runtime {

namespace {
struct LogState {
  std::mutex mu;
  std::string service = "fdpe";
  int agent = -1;
  bool text = false;    // readable lines instead of JSON
  bool colour = false;  // ANSI colour for the level (a terminal)
  std::shared_ptr<spdlog::logger> logger;
  std::shared_ptr<spdlog::logger> file;  // add_log_file(): a JSON copy of every line
  // The first line a service writes to each sink carries its version and commit.
  bool versioned = false, file_versioned = false;
};
LogState& state() {
  static LogState s;
  return s;
}
std::string now_iso() {
  const auto now = std::chrono::system_clock::now();
  const auto us = std::chrono::duration_cast<std::chrono::microseconds>(now.time_since_epoch()).count() % 1000000;
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%06ldZ", tm.tm_year + 1900, tm.tm_mon + 1,
                tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<long>(us));
  return buf;
}
spdlog::level::level_enum to_spd(Level l) {
  switch (l) {
    case Level::kDebug: return spdlog::level::debug;
    case Level::kInfo: return spdlog::level::info;
    case Level::kWarn: return spdlog::level::warn;
    case Level::kError: return spdlog::level::err;
  }
  return spdlog::level::info;
}
const char* name(Level l) {
  switch (l) {
    case Level::kDebug: return "debug";
    case Level::kInfo: return "info";
    case Level::kWarn: return "warn";
    case Level::kError: return "error";
  }
  return "info";
}
std::shared_ptr<spdlog::logger> make_logger() {
  auto sink = std::make_shared<spdlog::sinks::stderr_sink_mt>();
  auto lg = std::make_shared<spdlog::logger>("fdpe", sink);
  lg->set_pattern("%v");
  lg->flush_on(spdlog::level::debug);
  return lg;
}
}  // namespace

std::string text_line(const nlohmann::json& line, bool colour) {
  auto str = [&](const char* key) {
    const auto it = line.find(key);
    return it != line.end() && it->is_string() ? it->get<std::string>() : std::string();
  };
  // "2026-12-15T04:56:56.440344Z" -> "04:56:56.440" (UTC, as in the JSON)
  const std::string ts = str("ts");
  std::string out = ts.size() >= 23 ? ts.substr(11, 12) : ts;
  std::string level = str("level");
  for (auto& c : level) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  level.resize(5, ' ');
  const char* on = !colour ? "" : level[0] == 'E' ? "\033[31m" : level[0] == 'W' ? "\033[33m" : level[0] == 'D' ? "\033[2m" : "";
  out += std::string(" ") + on + level + (colour && *on ? "\033[0m" : "") + " " + str("service");
  const auto agent = line.find("agent");
  if (agent != line.end() && agent->is_number_integer()) out += "[" + std::to_string(agent->get<int>()) + "]";
  out += " " + str("event");
  for (auto it = line.begin(); it != line.end(); ++it) {
    const std::string& k = it.key();
    if (k == "ts" || k == "level" || k == "service" || k == "agent" || k == "event") continue;
    // Quoted (JSON-escaped, so one line whatever the value holds) unless plain; invalid UTF-8
    // is replaced as in the JSON lines.
    const std::string dumped = it->dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
    std::string v = dumped;
    if (it->is_string()) {
      const std::string raw = it->get<std::string>();
      const bool plain = !raw.empty() && dumped == "\"" + raw + "\"" && raw.find_first_of(" \"=") == std::string::npos;
      if (plain) v = raw;
    }
    out += " " + k + "=" + v;
  }
  return out;
}

void init_logging(const std::string& service, int agent, const std::string& level, const std::string& format) {
  auto& s = state();
  std::lock_guard<std::mutex> lk(s.mu);
  s.service = service;
  s.agent = agent;
  s.versioned = false;
  const bool tty = isatty(STDERR_FILENO) == 1;
  s.text = format == "text" || (format == "auto" && tty);
  s.colour = s.text && tty;
  if (!s.logger) s.logger = make_logger();
  s.logger->set_level(spdlog::level::from_str(level == "warn" ? "warning" : level));
}

void add_log_file(const std::string& path, bool append) {
  auto& s = state();
  auto sink = std::make_shared<spdlog::sinks::basic_file_sink_mt>(path, !append);  // throws spdlog_ex
  auto lg = std::make_shared<spdlog::logger>("fdpe-file", sink);
  lg->set_pattern("%v");
  lg->set_level(spdlog::level::trace);  // the level check is the stderr logger's
  lg->flush_on(spdlog::level::debug);
  std::lock_guard<std::mutex> lk(s.mu);
  s.file = lg;
  s.file_versioned = false;
}

void log(Level level, const std::string& event, const nlohmann::json& fields) {
  auto& s = state();
  std::shared_ptr<spdlog::logger> lg, file;
  nlohmann::json line;
  bool text = false, colour = false, versioned = true;
  {
    std::lock_guard<std::mutex> lk(s.mu);
    if (!s.logger) s.logger = make_logger();
    lg = s.logger;
    file = s.file;
    if (!lg->should_log(to_spd(level))) return;
    line["ts"] = now_iso();
    line["level"] = name(level);
    line["service"] = s.service;
    line["agent"] = s.agent >= 0 ? nlohmann::json(s.agent) : nlohmann::json(nullptr);
    text = s.text;
    colour = s.colour;
    versioned = s.versioned && (!file || s.file_versioned);
    s.versioned = true;
    if (file) s.file_versioned = true;
  }
  line["event"] = event;
  if (fields.is_object())
    for (auto it = fields.begin(); it != fields.end(); ++it) line[it.key()] = it.value();
  if (!versioned) {
    line["version"] = fdpe::version();
    line["commit"] = fdpe::commit();
  }
  // On a terminal a line starts by clearing the current one: a progress line that another
  // stream keeps redrawing there (fdpe-swarm up) is replaced, not cut in two.
  const std::string json = line.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  lg->log(to_spd(level), text ? (colour ? "\r\033[K" : "") + text_line(line, colour) : json);
  if (file) file->log(to_spd(level), json);
}

}  // namespace fdpe::runtime
