#include "fdpe/agent/state.hpp"

#include <fstream>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/durable_file.hpp"

namespace fdpe::agent {

namespace fs = std::filesystem;

namespace {
fs::path make_dir(const fs::path& d) {
  std::error_code ec;
  fs::create_directories(d, ec);
  if (ec) throw std::runtime_error("cannot create state directory " + d.string() + ": " + ec.message());
  return d;
}
}  // namespace

AgentState::AgentState(fs::path dir) : dir_(std::move(dir)), lock_(dir_) {
  checkpoints_ = std::make_unique<runtime::CheckpointStore>(make_dir(dir_ / "checkpoints"), 2);
  data_ = std::make_unique<runtime::CheckpointStore>(make_dir(dir_ / "data"), 1);
  journal_ = std::make_unique<ResultsJournal>(dir_ / "results.journal");
}

std::uint32_t AgentState::count_start() {
  const fs::path p = dir_ / "starts";
  std::uint32_t before = 0;
  std::error_code ec;
  if (fs::exists(p, ec)) {
    std::ifstream f(p);
    long long v = -1;
    if (!(f >> v) || v < 0 || v > 0xFFFFFFFFLL)
      throw std::runtime_error(p.string() + ": not a start count (expected one non-negative integer)");
    before = static_cast<std::uint32_t>(v);
  }
  runtime::write_file_durably(p, std::to_string(before + 1) + "\n");
  return before;
}

AgentState::Loaded AgentState::load_checkpoint() {
  Loaded out;
  // A file can be intact (checksum) and still not decode (a payload schema this build does not
  // read): fall back past it too, one generation at a time.
  for (;;) {
    runtime::LoadResult r = checkpoints_->load_latest();
    for (const auto& rej : r.rejected) out.rejected.push_back({rej.path, runtime::to_string(rej.reason), rej.detail});
    if (!r.checkpoint) return out;
    try {
      out.checkpoint = decode_checkpoint(r.checkpoint->payload);
      out.generation = r.checkpoint->generation;
      return out;
    } catch (const core::StateError& e) {
      out.rejected.push_back({r.checkpoint->path, "undecodable", e.what()});
      // Set it aside so that load_latest() looks further back, and keep it for inspection.
      std::error_code ec;
      fs::rename(r.checkpoint->path, r.checkpoint->path.string() + ".undecodable", ec);
      if (ec) return out;
    }
  }
}

std::uint64_t AgentState::save_checkpoint(const AgentCheckpoint& c) {
  // The journal records the checkpoint names are durable before the checkpoint is.
  journal_->sync();
  return checkpoints_->save(encode(c));
}

std::optional<DataCopy> AgentState::load_data(std::string* problem) {
  runtime::LoadResult r = data_->load_latest();
  if (!r.rejected.empty() && problem != nullptr)
    *problem = r.rejected.front().path.string() + ": " + runtime::to_string(r.rejected.front().reason) + " (" +
               r.rejected.front().detail + ")";
  if (!r.checkpoint) return std::nullopt;
  try {
    return decode_data_copy(r.checkpoint->payload);
  } catch (const core::StateError& e) {
    if (problem != nullptr) *problem = r.checkpoint->path.string() + ": " + e.what();
    return std::nullopt;
  }
}

void AgentState::save_data(const DataCopy& d) { data_->save(encode(d)); }

std::optional<References> AgentState::load_references(std::uint64_t fingerprint, const std::string& run_id) {
  std::error_code ec;
  if (!fs::exists(dir_ / "references.json", ec)) return std::nullopt;
  try {
    const auto bytes = runtime::read_file(dir_ / "references.json");
    const auto j = nlohmann::json::parse(bytes.begin(), bytes.end());
    if (j.at("fingerprint").get<std::uint64_t>() != fingerprint || j.at("run_id").get<std::string>() != run_id)
      return std::nullopt;
    return References{j.at("theta_o").get<std::vector<double>>(), j.at("theta_emp").get<std::vector<double>>()};
  } catch (const std::exception&) {
    return std::nullopt;  // a damaged copy: the data generator's is the reference
  }
}

void AgentState::save_references(std::uint64_t fingerprint, const std::string& run_id, const References& r) {
  // JSON numbers round-trip doubles exactly (shortest representation, parsed back to the same bits).
  const nlohmann::json j = {
      {"fingerprint", fingerprint}, {"run_id", run_id}, {"theta_o", r.theta_o}, {"theta_emp", r.theta_emp}};
  runtime::write_file_durably(dir_ / "references.json", j.dump());
}

void AgentState::discard() {
  checkpoints_->discard_all();
  data_->discard_all();
  std::error_code gone;
  fs::remove(dir_ / "references.json", gone);
  journal_->reset();
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir_ / "checkpoints", ec))
    if (e.path().extension() == ".undecodable") fs::remove(e.path(), ec);
}

}  // namespace fdpe::agent
