#include "fdpe/report/agent_results.hpp"

#include <cmath>
#include <fstream>
#include <stdexcept>

#include "fdpe/report/report.hpp"
#include "fdpe/runtime/durable_file.hpp"

namespace fdpe::report {

namespace {
nlohmann::json hexes(const std::vector<double>& v) {
  nlohmann::json a = nlohmann::json::array();
  for (double d : v) a.push_back(double_hex(d));
  return a;
}
std::vector<double> from_hexes(const nlohmann::json& a) {
  std::vector<double> v;
  for (const auto& h : a) v.push_back(double_from_hex(h.get<std::string>()));
  return v;
}
}  // namespace

void to_json(nlohmann::json& j, const AgentRunResult& r) {
  j = nlohmann::json::object();
  j["name"] = r.name;
  j["algorithm"] = core::to_string(r.kind);
  j["epochs_completed"] = r.epochs_completed();
  j["diverged"] = r.diverged;
  j["error"] = r.error;
  j["seconds"] = r.seconds;
  j["iterations"] = r.iterations;
  j["iterations_per_s"] = r.iterations_per_s();
  j["stopped_epoch"] = r.stopped_epoch >= 0 ? nlohmann::json(r.stopped_epoch) : nlohmann::json(nullptr);
  j["last_change"] = std::isfinite(r.last_change) ? nlohmann::json(r.last_change) : nlohmann::json(nullptr);
  j["last_disagreement"] = std::isfinite(r.last_agree) ? nlohmann::json(r.last_agree) : nlohmann::json(nullptr);
  if (!r.theta_per_epoch.empty()) {
    j["final_theta"] = r.theta_per_epoch.back();
    j["final_theta_hex"] = hexes(r.theta_per_epoch.back());
  }
  nlohmann::json per = nlohmann::json::array();
  for (const auto& th : r.theta_per_epoch) per.push_back(hexes(th));
  j["theta_hex_per_epoch"] = std::move(per);
}

void from_json(const nlohmann::json& j, AgentRunResult& r) {
  r.name = j.at("name").get<std::string>();
  r.kind = core::parse_algorithm_kind(j.at("algorithm").get<std::string>());
  r.diverged = j.at("diverged").get<bool>();
  r.error = j.at("error").get<std::string>();
  r.seconds = j.at("seconds").get<double>();
  r.iterations = j.at("iterations").get<std::int64_t>();
  const auto opt = [&](const char* key, auto fallback) {
    const auto it = j.find(key);
    return it == j.end() || it->is_null() ? fallback : it->get<decltype(fallback)>();
  };
  r.stopped_epoch = opt("stopped_epoch", std::int64_t{-1});
  r.last_change = opt("last_change", std::numeric_limits<double>::quiet_NaN());
  r.last_agree = opt("last_disagreement", std::numeric_limits<double>::quiet_NaN());
  r.theta_per_epoch.clear();
  for (const auto& th : j.at("theta_hex_per_epoch")) r.theta_per_epoch.push_back(from_hexes(th));
}

void to_json(nlohmann::json& j, const AgentResults& r) {
  j = nlohmann::json::object();
  j["agent"] = r.agent;
  j["run_id"] = r.run_id;
  j["degree"] = r.degree;
  j["writer_matched"] = r.writer_matched;
  j["reader_matched"] = r.reader_matched;
  j["writer_matched_at_end"] = r.writer_matched_at_end;
  j["reader_matched_at_end"] = r.reader_matched_at_end;
  j["starts"] = r.starts;
  j["exit_code"] = r.exit_code;
  j["version"] = r.version;
  j["commit"] = r.commit;
  j["counters"] = r.counters;
  j["runs"] = r.runs;
}

void from_json(const nlohmann::json& j, AgentResults& r) {
  r.agent = j.at("agent").get<int>();
  r.run_id = j.at("run_id").get<std::string>();
  r.degree = j.at("degree").get<int>();
  r.writer_matched = j.at("writer_matched").get<int>();
  r.reader_matched = j.at("reader_matched").get<int>();
  r.writer_matched_at_end = j.at("writer_matched_at_end").get<int>();
  r.reader_matched_at_end = j.at("reader_matched_at_end").get<int>();
  r.starts = j.at("starts").get<std::uint32_t>();
  r.exit_code = j.at("exit_code").get<int>();
  r.version = j.value("version", std::string("unknown"));
  r.commit = j.value("commit", std::string("unknown"));
  r.counters = j.at("counters");
  r.runs = j.at("runs").get<std::vector<AgentRunResult>>();
}

void write_agent_results(const std::filesystem::path& path, const AgentResults& r) {
  std::error_code ec;
  std::filesystem::create_directories(path.parent_path(), ec);
  if (ec) throw std::runtime_error("cannot create directory " + path.parent_path().string() + ": " + ec.message());
  runtime::write_file_durably(path, nlohmann::json(r).dump() + "\n");
}

AgentResults read_agent_results(const std::filesystem::path& path) {
  std::ifstream f(path);
  if (!f) throw std::runtime_error(path.string() + ": missing (the agent did not finish)");
  try {
    return nlohmann::json::parse(f).get<AgentResults>();
  } catch (const std::exception& e) {
    throw std::runtime_error(path.string() + ": not an agent results file (" + e.what() + ")");
  }
}

}  // namespace fdpe::report
