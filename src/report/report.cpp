#include "fdpe/version.hpp"
#include "fdpe/report/report.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>
#include <stdexcept>

#include "io.hpp"

namespace fdpe::report {

namespace {

using nlohmann::json;




// A number, or null when non-finite (JSON has no NaN or infinity).
json number_or_null(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

std::string regulariser_name(core::Regulariser u) { return u == core::Regulariser::kIdentity ? "identity" : "C"; }

std::string importance_name(core::ImportanceMode m) { return m == core::ImportanceMode::kExact ? "exact" : "on_policy"; }

const config::RunConfig* find_run(const config::Config& cfg, const std::string& name) {
  for (const auto& r : cfg.algorithm.runs)
    if (r.name == name) return &r;
  return nullptr;
}

/// finite_mdp: the closed forms and each agent's own problem (docs/outputs.md).
json finite_mdp_json(const problem::Scenario& sc) {
  const core::MdpSolution& m = *sc.mdp;
  json lone = json::array();
  for (const auto& a : sc.lone) {
    const auto& c = a.conditioning;
    lone.push_back({{"agent", a.agent},
                    {"states_seen", a.states_seen},
                    {"features_seen", a.features_seen},
                    {"rank_C", c.rank_C},
                    {"min_eig_C", c.min_eig_C},
                    {"max_eig_C", c.max_eig_C},
                    {"min_sv_A", c.min_sv_A},
                    {"max_sv_A", c.max_sv_A},
                    {"well_posed", c.well_posed()}});
  }
  return {{"states", sc.model.mdp->S()},
          {"features", sc.model.mdp->M()},
          {"v_pi", detail::json_numbers(m.v_pi)},
          {"bellman_residual", m.bellman_residual},
          {"d_network", detail::json_numbers(m.d_network)},
          {"theta_fit", detail::json_numbers(m.theta_fit)},
          {"lone_agents", std::move(lone)}};
}

json finite_or_null(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

/// The network problem's conditioning: what limits how exactly theta_emp (and the iterations'
/// limit) can be known in double precision.
json conditioning_json(const problem::NetworkConditioning& c) {
  const auto& e = c.estimates;
  return {{"condition_number", finite_or_null(c.condition_number())},
          {"min_eig_H", c.min_eig_H},
          {"max_eig_H", c.max_eig_H},
          {"rank_C", e.rank_C},
          {"cond_C", finite_or_null(e.min_eig_C > 0 ? e.max_eig_C / e.min_eig_C : INFINITY)},
          {"cond_A", finite_or_null(e.min_sv_A > 0 ? e.max_sv_A / e.min_sv_A : INFINITY)}};
}

/// scenario.kind dataset: each agent's file, as read.
json dataset_json(const config::Config& cfg, const problem::Scenario& sc) {
  const auto& d = cfg.scenario.dataset;
  json files = json::array();
  for (std::size_t k = 0; k < sc.logs.size(); ++k) {
    const auto& l = sc.logs[k];
    files.push_back({{"agent", k},
                     {"file", l.file},
                     {"digest", l.digest},
                     {"transitions", l.summary.transitions},
                     {"terminal", l.summary.terminal},
                     {"truncated", l.summary.truncated},
                     {"zero_weight", l.summary.zero_weight},
                     {"episodes", l.episodes}});
  }
  return {{"format", d.format == config::DatasetConfig::Format::kCsv ? "csv" : "hdf5"},
          {"features", core::to_string(d.features.kind)},
          {"M", cfg.scenario.features()},
          {"weights", core::to_string(d.weights)},
          {"target_policy", core::to_string(d.target_policy.kind)},
          {"files", std::move(files)}};
}

json lqr_json(const core::LqrSolution& l) {
  json j;
  j["p_star"] = l.p;
  j["d_star"] = l.d;
  j["closed_loop_eigenvalue"] = {{"re", l.closed_loop_eigenvalue.real()},
                                 {"im", l.closed_loop_eigenvalue.imag()},
                                 {"abs", std::abs(l.closed_loop_eigenvalue)}};
  j["dare_residual"] = l.dare_residual;
  j["lyapunov_residual"] = l.lyapunov_residual;
  j["P"] = detail::json_matrix(l.P);
  j["W"] = detail::json_matrix(l.W);
  j["theta_o"] = detail::json_numbers(l.theta_o);
  return j;
}

/// `sizes`: each agent's N where the agents' N differ (logged data), else empty (all N).
json importance_json(const config::Config& cfg, const std::vector<core::ImportanceDiagnostics>& diags,
                     const std::vector<std::size_t>& sizes) {
  json j;
  const bool logged = cfg.scenario.kind == config::ScenarioKind::kDataset;
  j["mode"] = logged                                                ? core::to_string(cfg.scenario.dataset.weights)
              : cfg.scenario.kind == config::ScenarioKind::kFiniteMdp ? std::string("exact")
                                                                      : importance_name(cfg.scenario.importance);
  j["ess_warn_fraction"] = cfg.scenario.ess_warn_fraction;
  j["agents"] = diags.size();
  if (diags.empty()) return j;
  double min_log = std::numeric_limits<double>::infinity(), max_log = -min_log;
  double ess_min = std::numeric_limits<double>::infinity(), ess_max = -ess_min, ess_sum = 0.0;
  double fraction_min = std::numeric_limits<double>::infinity();  // min_k ESS_k / N_k
  json collapsed = json::array();
  for (std::size_t k = 0; k < diags.size(); ++k) {
    const auto& d = diags[k];
    min_log = std::min(min_log, d.min_log_xi);
    max_log = std::max(max_log, d.max_log_xi);
    ess_min = std::min(ess_min, d.effective_sample_size);
    ess_max = std::max(ess_max, d.effective_sample_size);
    ess_sum += d.effective_sample_size;
    const double n = k < sizes.size() ? static_cast<double>(sizes[k]) : static_cast<double>(cfg.scenario.samples());
    if (n > 0) fraction_min = std::min(fraction_min, d.effective_sample_size / n);
    if (d.collapsed) collapsed.push_back(k);
  }
  j["min_log_xi"] = number_or_null(min_log);
  j["max_log_xi"] = number_or_null(max_log);
  j["ess"] = {{"min", number_or_null(ess_min)},
              {"mean", number_or_null(ess_sum / static_cast<double>(diags.size()))},
              {"max", number_or_null(ess_max)}};
  j["ess_min_fraction"] = number_or_null(fraction_min);
  j["collapsed_agents"] = std::move(collapsed);
  return j;
}

json topology_json(const config::Config& cfg, const std::optional<core::Graph>& g) {
  json j;
  j["kind"] = cfg.topology.kind;
  j["rule"] = cfg.topology.weights.empty() ? core::to_string(cfg.topology.rule) : std::string("explicit_weights");
  if (cfg.topology.kind == "random_geometric") {
    j["radius"] = cfg.topology.radius;
    j["seed"] = cfg.topology.seed.value_or(cfg.swarm.seed);  // the graph's seed (topology.seed or swarm.seed)
  }
  if (g) {
    const auto edges = g->edges();
    j["edges"] = edges.size();
    int dmin = g->num_agents > 0 ? std::numeric_limits<int>::max() : 0, dmax = 0;
    for (int k = 0; k < g->num_agents; ++k) {
      dmin = std::min(dmin, g->degree(k));
      dmax = std::max(dmax, g->degree(k));
    }
    j["degree_min"] = dmin;
    j["degree_max"] = dmax;
    j["connected"] = g->connected();
  }
  return j;
}

json run_json(const config::Config& cfg, const problem::RunResult& r) {
  json j;
  j["name"] = r.name;
  j["kind"] = core::to_string(r.kind);
  // The steps the run used (auto resolved); else its config entry's.
  const config::RunConfig* rc = r.steps.mu_theta > 0.0 ? nullptr : find_run(cfg, r.name);
  if (r.steps.mu_theta > 0.0 || rc != nullptr) {
    const core::StepSchedule& st = rc != nullptr ? rc->steps : r.steps;
    j["steps"] = {{"mu_theta", st.mu_theta}, {"mu_omega", st.mu_omega}, {"decay", st.decay}};
    if (rc != nullptr ? rc->auto_steps : r.auto_steps) j["steps"]["auto"] = true;
  }
  j["epochs_completed"] = r.curve.empty() ? 0 : r.curve.back().epoch;
  if (r.curve.empty()) {
    j["final"] = nullptr;
  } else {
    const auto& m = r.curve.back();
    j["final"] = {{"epoch", m.epoch},
                  {"sq_error", number_or_null(m.sq_error)},
                  {"sq_emp_error", number_or_null(m.sq_emp_error)},
                  {"disagreement", number_or_null(m.disagreement)}};
  }
  if (cfg.algorithm.tolerance > 0) {
    // The stopping rule: where the run stopped, and what the agents could measure at the last vote.
    j["stopping"] = {{"tolerance", cfg.algorithm.tolerance},
                     {"stopped", r.stopped_epoch >= 0},
                     {"stopped_epoch", r.stopped_epoch >= 0 ? json(r.stopped_epoch) : json(nullptr)},
                     {"last_change", r.votes_decided ? number_or_null(r.last_change) : json(nullptr)},
                     {"last_disagreement", r.votes_decided ? number_or_null(r.last_agree) : json(nullptr)}};
  }
  j["diverged"] = r.diverged;
  j["diverged_epoch"] = r.diverged ? json(r.diverged_epoch) : json(nullptr);
  j["error"] = r.error.empty() ? json(nullptr) : json(r.error);
  j["seconds"] = r.seconds;
  j["agents"] = r.final_theta.size();
  if (!r.final_theta.empty()) {
    Eigen::VectorXd mean = Eigen::VectorXd::Zero(r.final_theta.front().size());
    bool same = true;
    for (const auto& t : r.final_theta) {
      if (t.size() != mean.size()) {
        same = false;
        break;
      }
      mean += t;
    }
    if (same) {
      mean /= static_cast<double>(r.final_theta.size());
      json a = json::array();
      for (Eigen::Index i = 0; i < mean.size(); ++i) a.push_back(number_or_null(mean(i)));
      j["final_theta_mean"] = std::move(a);
    }
  }
  return j;
}

// RFC 4180 quoting, only when needed (run names normally need none).
std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) {
    if (c == '"') q += '"';
    q += c;
  }
  return q + '"';
}

std::string sanitise(const std::string& name) {
  std::string s = name.empty() ? std::string("run") : name;
  for (char& c : s) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' ||
                    c == '_' || c == '-';
    if (!ok) c = '_';
  }
  if (s == "." || s == "..") s = "run";
  return s;
}

}  // namespace

ReportContext make_report_context(const config::Config& cfg, const problem::Scenario& sc) {
  ReportContext ctx;
  ctx.cfg = &cfg;
  ctx.scenario = &sc;
  ctx.theta_o = sc.theta_o;
  ctx.theta_emp = sc.empirical.theta;
  ctx.omega_emp = sc.empirical.omega;
  if (sc.model.kind == config::ScenarioKind::kAuvLqr) ctx.lqr = sc.model.lqr;
  ctx.graph = sc.net.graph;
  ctx.importance.reserve(sc.agents.size());
  for (const auto& a : sc.agents) ctx.importance.push_back(a.importance);
  ctx.J = sc.J();
  return ctx;
}

void write_curve_csv(const std::filesystem::path& path, const problem::RunResult& r) {
  std::string out = "epoch,sq_error,sq_emp_error,disagreement\n";
  out.reserve(out.size() + r.curve.size() * 80);
  for (const auto& m : r.curve) {
    out += std::to_string(m.epoch);
    out += ',';
    detail::append_double(out, m.sq_error);
    out += ',';
    detail::append_double(out, m.sq_emp_error);
    out += ',';
    detail::append_double(out, m.disagreement);
    out += '\n';
  }
  detail::write_file(path, out);
}

void write_final_thetas_csv(const std::filesystem::path& path, const std::vector<problem::RunResult>& runs) {
  Eigen::Index M = -1;
  for (const auto& r : runs)
    for (const auto& t : r.final_theta)
      if (M < 0) M = t.size();
  if (M < 0) M = 0;
  std::string out = "algorithm,agent";
  for (Eigen::Index i = 0; i < M; ++i) out += ",theta_" + std::to_string(i);
  for (Eigen::Index i = 0; i < M; ++i) out += ",hex_" + std::to_string(i);
  out += '\n';
  for (const auto& r : runs) {
    for (std::size_t k = 0; k < r.final_theta.size(); ++k) {
      const Eigen::VectorXd& t = r.final_theta[k];
      if (t.size() != M)
        throw std::invalid_argument("write_final_thetas_csv: run '" + r.name + "' agent " + std::to_string(k) +
                                    " has " + std::to_string(t.size()) + " parameters, expected " +
                                    std::to_string(M));
      out += csv_field(r.name);
      out += ',';
      out += std::to_string(k);
      for (Eigen::Index i = 0; i < M; ++i) {
        out += ',';
        detail::append_double(out, t(i));
      }
      for (Eigen::Index i = 0; i < M; ++i) {
        out += ',';
        out += double_hex(t(i));
      }
      out += '\n';
    }
  }
  detail::write_file(path, out);
}

nlohmann::json summary_json(const ReportContext& ctx, const std::vector<problem::RunResult>& runs,
                            const std::vector<std::string>& curve_files) {
  if (ctx.cfg == nullptr) throw std::invalid_argument("summary_json: ReportContext::cfg is required");
  const config::Config& cfg = *ctx.cfg;
  const int N = cfg.scenario.samples();
  const int B = cfg.algorithm.minibatch;
  json j;
  j["format"] = "fdpe-summary/1";
  j["version"] = fdpe::version();  // the build that wrote this summary
  j["commit"] = fdpe::commit();
  j["run_id"] = cfg.swarm.run_id;
  j["config_source"] = cfg.source;
  j["scenario"] = config::to_string(cfg.scenario.kind);
  j["K"] = cfg.swarm.agents;
  const bool logged = cfg.scenario.kind == config::ScenarioKind::kDataset;
  j["N"] = logged ? json(nullptr) : json(N);  // dataset: each agent's N is its log's (dataset.files)
  j["B"] = logged ? json(nullptr) : json(B);
  j["J"] = ctx.J > 0 ? ctx.J : cfg.iterations_per_epoch();
  j["M"] = ctx.theta_o.size() > 0 ? ctx.theta_o.size() : ctx.theta_emp.size() > 0 ? ctx.theta_emp.size()
                                                                                 : static_cast<Eigen::Index>(cfg.scenario.features());
  j["epochs"] = cfg.algorithm.epochs;
  j["seed"] = cfg.swarm.seed;
  j["gamma"] = cfg.scenario.gamma();
  j["eta"] = cfg.algorithm.eta;
  j["U"] = regulariser_name(cfg.algorithm.U);
  j["q"] = cfg.q();
  j["topology"] = topology_json(cfg, ctx.graph);
  // A reference the data does not give is null, never a made-up vector: logged data has no
  // theta_o, and theta_emp only where one process could read every agent's file.
  auto vec_or_null = [](const Eigen::VectorXd& v) { return v.size() > 0 ? detail::json_numbers(v) : json(nullptr); };
  auto hex_or_null = [](const Eigen::VectorXd& v) { return v.size() > 0 ? detail::json_hexes(v) : json(nullptr); };
  j["theta_o"] = vec_or_null(ctx.theta_o);
  j["theta_emp"] = vec_or_null(ctx.theta_emp);
  j["omega_emp"] = vec_or_null(ctx.omega_emp);
  j["theta_o_hex"] = hex_or_null(ctx.theta_o);
  j["theta_emp_hex"] = hex_or_null(ctx.theta_emp);
  j["references"] = ctx.theta_emp.size() == 0 ? "none: no process read every agent's data"
                    : ctx.theta_o.size() == 0 ? "theta_emp only: logged data has no true theta_o"
                                              : "theta_o and theta_emp";
  if (ctx.theta_o.size() > 0 && ctx.theta_o.size() == ctx.theta_emp.size())
    j["emp_gap_sq"] = number_or_null((ctx.theta_emp - ctx.theta_o).squaredNorm());
  else
    j["emp_gap_sq"] = nullptr;
  json rs = json::array();
  for (std::size_t i = 0; i < runs.size(); ++i) {
    json r = run_json(cfg, runs[i]);
    if (i < curve_files.size()) r["curve_file"] = curve_files[i];
    rs.push_back(std::move(r));
  }
  j["runs"] = std::move(rs);
  j["lqr"] = ctx.lqr ? lqr_json(*ctx.lqr) : json(nullptr);
  if (ctx.scenario != nullptr && ctx.scenario->mdp) j["finite_mdp"] = finite_mdp_json(*ctx.scenario);
  if (ctx.scenario != nullptr && !ctx.scenario->agents.empty()) j["problem"] = conditioning_json(ctx.scenario->conditioning);
  if (ctx.scenario != nullptr && logged) j["dataset"] = dataset_json(cfg, *ctx.scenario);
  std::vector<std::size_t> sizes;
  if (ctx.scenario != nullptr && logged)
    for (const auto& a : ctx.scenario->agents) sizes.push_back(static_cast<std::size_t>(a.data->size()));
  j["importance"] = importance_json(cfg, ctx.importance, sizes);
  if (!ctx.extra.is_null()) j["extra"] = ctx.extra;
  return j;
}

void write_summary_json(const std::filesystem::path& path, const ReportContext& ctx,
                        const std::vector<problem::RunResult>& runs, const std::vector<std::string>& curve_files) {
  detail::write_file(path, summary_json(ctx, runs, curve_files).dump(2) + "\n");
}

std::vector<std::filesystem::path> write_results(const std::filesystem::path& dir, const ReportContext& ctx,
                                                 const std::vector<problem::RunResult>& runs, std::string* plot_error) {
  if (ctx.cfg == nullptr) throw std::invalid_argument("write_results: ReportContext::cfg is required");
  if (plot_error != nullptr) plot_error->clear();
  std::vector<std::filesystem::path> written;
  detail::ensure_directory(dir);
  detail::ensure_directory(dir / "curves");

  std::vector<std::string> curve_files;
  std::set<std::string> used;
  for (const auto& r : runs) {
    const std::string base = sanitise(r.name);
    std::string stem = base;
    for (int n = 2; !used.insert(stem).second; ++n) stem = base + "_" + std::to_string(n);
    const std::string rel = "curves/" + stem + ".csv";
    write_curve_csv(dir / rel, r);
    written.push_back(dir / rel);
    curve_files.push_back(rel);
  }

  write_final_thetas_csv(dir / "final_theta.csv", runs);
  written.push_back(dir / "final_theta.csv");
  write_summary_json(dir / "summary.json", ctx, runs, curve_files);
  written.push_back(dir / "summary.json");

  if (ctx.cfg->output.plot) {
    std::string msg;
    if (plot_figure1(dir, ctx, runs, &msg))
      written.push_back(dir / "figure1.png");
    else if (plot_error != nullptr)
      *plot_error = msg;
  }
  if (ctx.cfg->output.export_dataset && ctx.scenario != nullptr) {
    const auto files = export_dataset(dir, *ctx.cfg, *ctx.scenario);
    written.insert(written.end(), files.begin(), files.end());
  }
  return written;
}

}  // namespace fdpe::report
