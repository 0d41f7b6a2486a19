#include "fdpe/report/value_file.hpp"

#include <fstream>
#include <stdexcept>

#include "fdpe/core/errors.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/runtime/durable_file.hpp"

namespace fdpe::report {

namespace {

using nlohmann::json;
constexpr const char* kFormat = "fdpe-value/1";

/// The monomials of quadratic features: the squares, then the cross products (core/features.hpp).
std::vector<std::vector<int>> quadratic_monomials(int n) {
  std::vector<std::vector<int>> out;
  for (int i = 0; i < n; ++i) out.push_back({i, i});
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) out.push_back({i, j});
  return out;
}

json features_json(const core::FeatureSpec& f, const std::vector<std::string>& columns) {
  json j;
  j["kind"] = core::to_string(f.kind);
  j["state_dim"] = f.kind == core::FeatureKind::kColumns ? f.columns : f.state_dim;
  switch (f.kind) {
    case core::FeatureKind::kQuadratic:
      // x_m = prod over the listed state indices (a square lists its index twice)
      j["monomials"] = quadratic_monomials(f.state_dim);
      break;
    case core::FeatureKind::kPolynomial:
      j["degree"] = f.degree;
      j["bias"] = f.bias;  // a constant 1 first
      j["monomials"] = core::polynomial_monomials(f.state_dim, f.degree);
      break;
    case core::FeatureKind::kRbf: {
      // x_m = exp(-|s - c_m|^2 / (2 width^2)) over the centres in this order, then 1 if bias
      json centres = json::array();
      std::vector<int> cell(f.grid.size(), 0);
      while (true) {
        json c = json::array();
        for (std::size_t i = 0; i < f.grid.size(); ++i) {
          const auto& a = f.grid[i];
          c.push_back(a.count == 1 ? 0.5 * (a.low + a.high)
                                   : a.low + (a.high - a.low) * static_cast<double>(cell[i]) / (a.count - 1));
        }
        centres.push_back(std::move(c));
        int p = static_cast<int>(f.grid.size()) - 1;
        while (p >= 0 && ++cell[static_cast<std::size_t>(p)] == f.grid[static_cast<std::size_t>(p)].count) cell[static_cast<std::size_t>(p--)] = 0;
        if (p < 0) break;
      }
      j["centres"] = std::move(centres);
      j["width"] = f.width;
      j["bias"] = f.bias;
      json grid = json::array();  // what the centres were made from (fdpe-value reads it)
      for (const auto& a : f.grid) grid.push_back({{"low", a.low}, {"high", a.high}, {"count", a.count}});
      j["grid"] = std::move(grid);
      break;
    }
    case core::FeatureKind::kTiles: {
      // one-hot of the cell: per axis floor((s - low) / (high - low) * count) clamped to
      // 0..count-1, the cell index row-major (the last axis fastest)
      json grid = json::array();
      for (const auto& a : f.grid) grid.push_back({{"low", a.low}, {"high", a.high}, {"count", a.count}});
      j["grid"] = std::move(grid);
      break;
    }
    case core::FeatureKind::kOneHot: j["states"] = f.states; break;  // x = e_s, s an integer in 0..states-1
    case core::FeatureKind::kColumns: j["columns"] = columns; break;  // x itself, in these columns
  }
  return j;
}

core::FeatureSpec features_from_json(const json& j) {
  core::FeatureSpec f;
  f.kind = core::parse_feature_kind(j.at("kind").get<std::string>());
  const int n = j.at("state_dim").get<int>();
  f.state_dim = f.kind == core::FeatureKind::kColumns ? 0 : n;
  switch (f.kind) {
    case core::FeatureKind::kQuadratic: break;
    case core::FeatureKind::kPolynomial:
      f.degree = j.at("degree").get<int>();
      f.bias = j.at("bias").get<bool>();
      break;
    case core::FeatureKind::kRbf:
      f.width = j.at("width").get<double>();
      f.bias = j.at("bias").get<bool>();
      for (const auto& a : j.at("grid")) f.grid.push_back({a.at("low").get<double>(), a.at("high").get<double>(), a.at("count").get<int>()});
      break;
    case core::FeatureKind::kTiles:
      for (const auto& a : j.at("grid")) f.grid.push_back({a.at("low").get<double>(), a.at("high").get<double>(), a.at("count").get<int>()});
      break;
    case core::FeatureKind::kOneHot: f.states = j.at("states").get<int>(); break;
    case core::FeatureKind::kColumns: f.columns = n; break;
  }
  return f;
}

}  // namespace

int ValueFunction::M() const { return core::feature_dim(features, config::kMaxFeatures); }

std::size_t ValueFunction::run_index(const std::string& name) const {
  if (runs.empty()) throw core::InvalidArgument("the value file holds no run");
  if (name.empty()) return 0;
  std::string names;
  for (std::size_t i = 0; i < runs.size(); ++i) {
    if (runs[i].name == name) return i;
    names += (i ? ", " : "") + runs[i].name;
  }
  throw core::InvalidArgument("no run '" + name + "' in the value file (it holds " + names + ")");
}

double ValueFunction::value(std::size_t run, const double* s) const {
  const std::vector<double>& th = runs.at(run).theta;
  const int M = static_cast<int>(th.size());
  std::vector<double> x(static_cast<std::size_t>(M));
  if (features.kind == core::FeatureKind::kColumns) {
    x.assign(s, s + M);
  } else if (!core::compute_features(features, s, x.data())) {
    throw core::InvalidArgument("state " + format_double(s[0]) + " is not a state of the " + core::to_string(features.kind) +
                                " features" +
                                (features.kind == core::FeatureKind::kOneHot
                                     ? " (an integer in 0.." + std::to_string(features.states - 1) + ")"
                                     : std::string()));
  }
  double v = 0.0;
  for (int m = 0; m < M; ++m) v += th[static_cast<std::size_t>(m)] * x[static_cast<std::size_t>(m)];
  return v;
}

ValueFunction value_function(const config::Config& cfg, std::uint64_t fingerprint, int agent) {
  core::ensure(cfg.scenario.kind == config::ScenarioKind::kDataset, "value_function: only for scenario.kind dataset");
  const auto& d = cfg.scenario.dataset;
  ValueFunction v;
  v.run_id = cfg.swarm.run_id;
  v.fingerprint = fingerprint;
  v.agent = agent;
  v.gamma = d.gamma;
  v.features = d.features;
  v.state_columns = d.features.kind == core::FeatureKind::kColumns ? d.x : d.state;
  if (v.state_columns.empty())  // HDF5: the observation's entries
    for (int i = 0; i < d.state_dim; ++i) v.state_columns.push_back("s_" + std::to_string(i));
  return v;
}

ValueFunction network_value_function(const config::Config& cfg, const std::vector<problem::RunResult>& runs) {
  ValueFunction v = value_function(cfg, config::fingerprint(cfg), -1);
  for (const auto& r : runs) {
    if (r.final_theta.empty()) continue;
    Eigen::VectorXd mean = Eigen::VectorXd::Zero(r.final_theta.front().size());
    for (const auto& t : r.final_theta) mean += t;
    mean /= static_cast<double>(r.final_theta.size());
    ValueRun vr;
    vr.name = r.name;
    vr.kind = r.kind;
    vr.epochs = r.curve.empty() ? 0 : r.curve.back().epoch;
    vr.stopped_epoch = r.stopped_epoch;
    vr.diverged = r.diverged;
    vr.theta.assign(mean.data(), mean.data() + mean.size());
    v.runs.push_back(std::move(vr));
  }
  return v;
}

void to_json(json& j, const ValueFunction& v) {
  j = json::object();
  j["format"] = kFormat;
  j["run_id"] = v.run_id;
  j["fingerprint"] = v.fingerprint;
  j["agent"] = v.agent >= 0 ? json(v.agent) : json("mean");
  j["gamma"] = v.gamma;
  j["features"] = features_json(v.features, v.state_columns);
  j["state_columns"] = v.state_columns;
  json runs = json::array();
  for (const auto& r : v.runs) {
    json hex = json::array();
    for (double t : r.theta) hex.push_back(double_hex(t));
    runs.push_back({{"name", r.name},
                    {"algorithm", core::to_string(r.kind)},
                    {"epochs", r.epochs},
                    {"stopped_epoch", r.stopped_epoch >= 0 ? json(r.stopped_epoch) : json(nullptr)},
                    {"diverged", r.diverged},
                    {"theta", r.theta},
                    {"theta_hex", std::move(hex)}});
  }
  j["runs"] = std::move(runs);
}

void from_json(const json& j, ValueFunction& v) {
  if (j.at("format").get<std::string>() != kFormat)
    throw core::InvalidArgument("format is " + j.at("format").dump() + ", not " + kFormat);
  v.run_id = j.at("run_id").get<std::string>();
  v.fingerprint = j.at("fingerprint").get<std::uint64_t>();
  v.agent = j.at("agent").is_number() ? j.at("agent").get<int>() : -1;
  v.gamma = j.at("gamma").get<double>();
  v.features = features_from_json(j.at("features"));
  v.state_columns = j.at("state_columns").get<std::vector<std::string>>();
  v.runs.clear();
  const int M = v.M();
  for (const auto& r : j.at("runs")) {
    ValueRun vr;
    vr.name = r.at("name").get<std::string>();
    vr.kind = core::parse_algorithm_kind(r.at("algorithm").get<std::string>());
    vr.epochs = r.at("epochs").get<std::int64_t>();
    vr.stopped_epoch = r.at("stopped_epoch").is_null() ? -1 : r.at("stopped_epoch").get<std::int64_t>();
    vr.diverged = r.at("diverged").get<bool>();
    for (const auto& h : r.at("theta_hex")) vr.theta.push_back(double_from_hex(h.get<std::string>()));  // the exact bits
    if (static_cast<int>(vr.theta.size()) != M)
      throw core::InvalidArgument("run " + vr.name + " has " + std::to_string(vr.theta.size()) + " thetas for " +
                                  std::to_string(M) + " features");
    v.runs.push_back(std::move(vr));
  }
}

void write_value_file(const std::filesystem::path& path, const ValueFunction& v) {
  std::error_code ec;
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path(), ec);
  if (ec) throw std::runtime_error("cannot create directory " + path.parent_path().string() + ": " + ec.message());
  runtime::write_file_durably(path, json(v).dump(2) + "\n");
}

ValueFunction read_value_file(const std::filesystem::path& path) {
  std::ifstream f(path);
  if (!f) throw core::InvalidArgument(path.string() + ": cannot read the value file");
  try {
    return json::parse(f).get<ValueFunction>();
  } catch (const std::exception& e) {
    throw core::InvalidArgument(path.string() + ": not an FDPE value file (" + e.what() + ")");
  }
}

}  // namespace fdpe::report
