#include "fdpe/problem/dataset.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <openssl/evp.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <memory>

#include "hdf5_log.hpp"

namespace fdpe::problem {

std::string LogOrigin::where(std::size_t n) const {
  if (n < lines.size()) return file + ":" + std::to_string(lines[n]);
  if (!episodes.empty()) {
    auto it = std::upper_bound(episodes.begin(), episodes.end(), n,
                               [](std::size_t v, const Episode& e) { return v < e.first; });
    if (it != episodes.begin()) {
      --it;
      return file + ": " + it->name + " step " + std::to_string(n - it->first);
    }
  }
  return file + ": sample " + std::to_string(n);
}

namespace {

bool uses_target_policy(const config::DatasetConfig& d) {
  return d.weights == core::WeightSource::kProbabilities && d.target_policy.kind != core::TargetPolicy::Kind::kNone;
}

/// The file's name for a field of a SampleError.
std::string column_of(const config::DatasetConfig& d, const std::string& field) {
  const bool csv = d.format == config::DatasetConfig::Format::kCsv;
  auto join = [](const std::vector<std::string>& v) {
    std::string s;
    for (const auto& c : v) s += (s.empty() ? "" : ",") + c;
    return s;
  };
  if (field == "state") return csv ? join(d.state) : "observations";
  if (field == "next_state") return csv ? join(d.next_state) : "observations (the next row)";
  if (field == "action") return csv ? join(d.action) : "actions";
  if (field == "reward") return csv ? d.reward : "rewards";
  if (field == "terminal") return csv ? d.terminal : "terminations";
  if (field == "truncated") return csv ? d.truncated : "truncations";
  if (field == "x") return join(d.x);
  if (field == "x_next") return join(d.x_next);
  const std::string name = field == "behaviour_prob" ? d.behaviour_prob
                           : field == "target_prob"  ? d.target_prob
                           : field == "log_ratio"    ? d.log_ratio
                                                     : d.xi;
  return csv ? name : "infos/" + name;
}

/// The weights' columns that scenario.dataset reads, as (LoggedData field, configured name).
std::vector<std::pair<std::string, std::string>> weight_columns(const config::DatasetConfig& d) {
  switch (d.weights) {
    case core::WeightSource::kProbabilities:
      if (uses_target_policy(d)) return {{"behaviour_prob", d.behaviour_prob}};
      return {{"behaviour_prob", d.behaviour_prob}, {"target_prob", d.target_prob}};
    case core::WeightSource::kLogRatio: return {{"log_ratio", d.log_ratio}};
    case core::WeightSource::kXi: return {{"xi", d.xi}};
    case core::WeightSource::kOnPolicy: break;
  }
  return {};
}

AgentLog read_csv_file(const std::string& path, CsvLayout layout) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw DatasetError(path + ": cannot read the dataset file (" + std::strerror(errno) + ")");
  struct Close {
    int fd;
    ~Close() { ::close(fd); }
  } closer{fd};
  ::posix_fadvise(fd, 0, 0, POSIX_FADV_SEQUENTIAL);
  CsvLogParser parser(std::move(layout), path);
  struct stat st {};
  if (::fstat(fd, &st) == 0 && st.st_size > 0) parser.expect_bytes(static_cast<std::size_t>(st.st_size));
  constexpr std::size_t kChunk = 1 << 20;
  std::unique_ptr<char[]> buf(new char[kChunk]);
  while (true) {
    const ssize_t n = ::read(fd, buf.get(), kChunk);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw DatasetError(path + ": cannot read the dataset file (" + std::strerror(errno) + ")");
    if (n == 0) break;
    parser.feed(buf.get(), static_cast<std::size_t>(n));
  }
  return parser.finish();
}

}  // namespace

CsvLayout csv_layout(const config::Config& cfg, int id) {
  const auto& d = cfg.scenario.dataset;
  CsvLayout L;
  L.agent = id;
  L.agent_column = d.agent_column;
  L.fleet = config::dataset_is_fleet_file(cfg);
  L.state = d.state;
  L.action = d.action;
  L.next_state = d.next_state;
  L.x = d.x;
  L.x_next = d.x_next;
  L.reward = d.reward;
  L.terminal = d.terminal;
  L.truncated = d.truncated;
  for (const auto& [field, name] : weight_columns(d)) {
    if (field == "behaviour_prob") L.behaviour_prob = name;
    if (field == "target_prob") L.target_prob = name;
    if (field == "log_ratio") L.log_ratio = name;
    if (field == "xi") L.xi = name;
  }
  return L;
}

AgentLog read_agent_log(const config::Config& cfg, int id) {
  const auto& d = cfg.scenario.dataset;
  const std::string path = config::dataset_path_of(cfg, id);
  if (d.format == config::DatasetConfig::Format::kCsv) return read_csv_file(path, csv_layout(cfg, id));
  if (::access(path.c_str(), R_OK) != 0)
    throw DatasetError(path + ": cannot read the dataset file (" + std::strerror(errno) + ")");
  Hdf5Request rq;
  rq.path = path;
  rq.agent = id;
  rq.state_dim = d.state_dim;
  rq.action_dim = uses_target_policy(d) ? d.action_dim : 0;
  for (const auto& [field, name] : weight_columns(d)) {
    rq.infos.push_back(name);
    rq.info_keys.push_back(field);
  }
  return read_hdf5_log(rq);
}

std::string log_digest(const core::LoggedData& log) {
  std::unique_ptr<EVP_MD_CTX, void (*)(EVP_MD_CTX*)> ctx(EVP_MD_CTX_new(), EVP_MD_CTX_free);
  if (!ctx || EVP_DigestInit_ex(ctx.get(), EVP_sha256(), nullptr) != 1) throw DatasetError("cannot compute a SHA-256 digest");
  auto put = [&](const void* p, std::size_t n) { EVP_DigestUpdate(ctx.get(), p, n); };
  auto num = [&](std::uint64_t v) { put(&v, sizeof v); };
  put("fdpe-log-1", 10);
  num(log.size());
  num(static_cast<std::uint64_t>(log.state_dim));
  num(static_cast<std::uint64_t>(log.action_dim));
  num(static_cast<std::uint64_t>(log.columns));
  for (const auto* v : {&log.states, &log.actions, &log.rewards, &log.next_states, &log.behaviour_prob, &log.target_prob,
                        &log.log_ratio, &log.xi, &log.x, &log.x_next}) {
    num(v->size());
    put(v->data(), v->size() * sizeof(double));
  }
  for (const auto* v : {&log.terminal, &log.truncated}) {
    num(v->size());
    put(v->data(), v->size());
  }
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_DigestFinal_ex(ctx.get(), md, &len);
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < len; ++i) {
    out += hex[md[i] >> 4];
    out += hex[md[i] & 15];
  }
  return out;
}

core::LogConversion log_conversion(const config::Config& cfg) {
  const auto& d = cfg.scenario.dataset;
  core::LogConversion c;
  c.features = d.features;
  c.gamma = d.gamma;
  c.weights = d.weights;
  c.discrete_actions = d.discrete_actions;
  c.target = uses_target_policy(d) ? &d.target_policy : nullptr;
  c.ess_warn_fraction = cfg.scenario.ess_warn_fraction;
  return c;
}

LoadedLog load_agent_log(const config::Config& cfg, int id) {
  AgentLog log = read_agent_log(cfg, id);
  LoadedLog out;
  out.file = log.origin.file;
  out.episodes = log.episodes;
  out.digest = log_digest(log.data);
  try {
    out.data = core::to_local_dataset(std::move(log.data), log_conversion(cfg), &out.importance, &out.summary);
  } catch (const core::SampleError& e) {
    throw DatasetError(log.origin.where(e.sample()) + ": column " + column_of(cfg.scenario.dataset, e.field()) + ": " + e.what());
  } catch (const core::InvalidArgument& e) {
    throw DatasetError(out.file + ": " + e.what());
  }
  return out;
}

}  // namespace fdpe::problem
