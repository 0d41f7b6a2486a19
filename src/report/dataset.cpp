#include <stdexcept>
#include <string>

#include "fdpe/report/report.hpp"
#include "io.hpp"

namespace fdpe::report {

namespace {

using nlohmann::json;


json texts(const Eigen::VectorXd& v) {
  json a = json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(format_double(v(i)));
  return a;
}



// A reference vector as numbers (shortest round-trip form), %.17g text and IEEE-754 hex.
void put_vector(json& j, const std::string& key, const Eigen::VectorXd& v) {
  j[key] = detail::json_numbers(v);
  j[key + "_text"] = texts(v);
  j[key + "_hex"] = detail::json_hexes(v);
}

void append_row(std::string& out, const double* v, int n) {
  for (int i = 0; i < n; ++i) {
    out += ',';
    detail::append_double(out, v[i]);
  }
}

std::string transitions_csv(const std::vector<core::RawDataset>& raw) {
  const int sd = raw.empty() ? 0 : raw.front().state_dim;
  const int ad = raw.empty() ? 0 : raw.front().action_dim;
  const bool auv = sd == 2 && ad == 1;
  std::string out = "agent,n";
  if (auv) {
    out += ",y,z,a,r,y_next,z_next\n";
  } else {
    for (int i = 0; i < sd; ++i) out += ",s_" + std::to_string(i);
    for (int i = 0; i < ad; ++i) out += ",a_" + std::to_string(i);
    out += ",r";
    for (int i = 0; i < sd; ++i) out += ",s_next_" + std::to_string(i);
    out += '\n';
  }
  for (const auto& d : raw) {
    if (d.state_dim != sd || d.action_dim != ad)
      throw std::invalid_argument("export_dataset: agent " + std::to_string(d.agent) +
                                  " has other state/action dimensions than agent 0");
    for (int n = 0; n < d.size(); ++n) {
      const std::size_t s = static_cast<std::size_t>(n) * static_cast<std::size_t>(sd);
      const std::size_t a = static_cast<std::size_t>(n) * static_cast<std::size_t>(ad);
      out += std::to_string(d.agent) + ',' + std::to_string(n);
      append_row(out, d.states.data() + s, sd);
      append_row(out, d.actions.data() + a, ad);
      append_row(out, d.rewards.data() + n, 1);
      append_row(out, d.next_states.data() + s, sd);
      out += '\n';
    }
  }
  return out;
}

std::string features_csv(const std::vector<problem::AgentData>& agents, int M) {
  std::string out = "agent,n";
  for (int i = 0; i < M; ++i) out += ",x_" + std::to_string(i);
  for (int i = 0; i < M; ++i) out += ",x_next_" + std::to_string(i);
  out += ",r,xi\n";
  for (const auto& a : agents) {
    const core::LocalDataset& d = *a.data;
    if (d.M != M)
      throw std::invalid_argument("export_dataset: agent " + std::to_string(d.agent) + " has M = " +
                                  std::to_string(d.M) + ", agent 0 has " + std::to_string(M));
    for (int n = 0; n < d.size(); ++n) {
      const std::size_t o = static_cast<std::size_t>(n) * static_cast<std::size_t>(M);
      out += std::to_string(d.agent) + ',' + std::to_string(n);
      append_row(out, d.x.data() + o, M);
      append_row(out, d.x_next.data() + o, M);
      append_row(out, d.r.data() + n, 1);
      append_row(out, d.xi.data() + n, 1);
      out += '\n';
    }
  }
  return out;
}

std::string behaviour_csv(const std::vector<core::RawDataset>& raw) {
  const std::size_t nb = raw.empty() ? 0 : raw.front().behaviour.size();
  std::string out = "agent";
  if (nb == 2) {
    out += ",p_k,d_k";
  } else {
    for (std::size_t i = 0; i < nb; ++i) out += ",behaviour_" + std::to_string(i);
  }
  out += '\n';
  for (const auto& d : raw) {
    if (d.behaviour.size() != nb)
      throw std::invalid_argument("export_dataset: agent " + std::to_string(d.agent) +
                                  " has another number of behaviour parameters than agent 0");
    out += std::to_string(d.agent);
    append_row(out, d.behaviour.data(), static_cast<int>(nb));
    out += '\n';
  }
  return out;
}

std::string topology_csv(const core::Graph& g) {
  std::string out = "a,b\n";
  for (const auto& [a, b] : g.edges()) out += std::to_string(a) + ',' + std::to_string(b) + '\n';
  return out;
}

std::string positions_csv(const core::Graph& g) {
  std::string out = "agent,x,y\n";
  for (std::size_t k = 0; k < g.positions.size(); ++k) {
    out += std::to_string(k);
    append_row(out, &g.positions[k].first, 1);
    append_row(out, &g.positions[k].second, 1);
    out += '\n';
  }
  return out;
}

std::string matrix_csv(const Eigen::MatrixXd& L) {
  std::string out;
  for (Eigen::Index i = 0; i < L.rows(); ++i) {
    for (Eigen::Index j = 0; j < L.cols(); ++j) {
      if (j > 0) out += ',';
      detail::append_double(out, L(i, j));
    }
    out += '\n';
  }
  return out;
}

}  // namespace

std::vector<std::filesystem::path> export_dataset(const std::filesystem::path& dir, const config::Config& cfg,
                                                  const problem::Scenario& sc) {
  if (sc.agents.empty() || !sc.agents.front().data)
    throw std::invalid_argument("export_dataset: the scenario has no agent data");
  const std::filesystem::path ds = dir / "dataset";
  detail::ensure_directory(ds);
  const int K = sc.K();
  const core::LocalDataset& d0 = *sc.agents.front().data;
  const int M = d0.M;
  std::vector<std::filesystem::path> written;
  auto put = [&](const std::string& name, const std::string& content) {
    detail::write_file(ds / name, content);
    written.push_back(ds / name);
  };

  // Logged data (scenario.kind dataset) has no generated trajectories: its transitions are the
  // agents' own files; the features and weights computed from them are exported.
  const bool generated = !sc.raw.empty();
  if (generated) put("transitions.csv", transitions_csv(sc.raw));
  put("features.csv", features_csv(sc.agents, M));
  if (generated) put("behaviour.csv", behaviour_csv(sc.raw));
  put("topology.csv", topology_csv(sc.net.graph));
  const bool has_positions = !sc.net.graph.positions.empty();
  if (has_positions) put("positions.csv", positions_csv(sc.net.graph));
  put("combination_matrix.csv", matrix_csv(sc.net.L));

  json meta;
  meta["format"] = "fdpe-dataset/1";
  meta["run_id"] = cfg.swarm.run_id;
  meta["seed"] = cfg.swarm.seed;
  if (cfg.topology.kind == "random_geometric") meta["topology_seed"] = cfg.topology.seed.value_or(cfg.swarm.seed);
  meta["scenario"] = config::to_string(cfg.scenario.kind);
  meta["K"] = K;
  const bool logged = cfg.scenario.kind == config::ScenarioKind::kDataset;
  if (logged) {
    // Each agent's N is its log's; the minibatch size varies with it (J is the common count).
    meta["N"] = nullptr;
    json n = json::array();
    for (const auto& a : sc.agents) n.push_back(a.data->size());
    meta["N_per_agent"] = std::move(n);
  } else {
    meta["N"] = d0.size();
  }
  meta["M"] = M;
  meta["B"] = logged ? json(nullptr) : json(cfg.algorithm.minibatch);
  meta["J"] = sc.J();
  meta["state_dim"] = sc.raw.empty() ? 0 : sc.raw.front().state_dim;
  meta["action_dim"] = sc.raw.empty() ? 0 : sc.raw.front().action_dim;
  meta["gamma"] = d0.gamma;
  meta["gamma_text"] = format_double(d0.gamma);
  meta["eta"] = sc.problem.eta;
  meta["eta_text"] = format_double(sc.problem.eta);
  meta["U"] = sc.problem.U == core::Regulariser::kIdentity ? "identity" : "C";
  meta["importance"] = cfg.scenario.kind == config::ScenarioKind::kDataset ? core::to_string(cfg.scenario.dataset.weights)
                       : cfg.scenario.kind == config::ScenarioKind::kFiniteMdp || cfg.scenario.importance == core::ImportanceMode::kExact
                           ? "exact"
                           : "on_policy";
  meta["q"] = cfg.q();
  meta["q_text"] = format_double(cfg.q());
  json tau = json::array(), tau_text = json::array();
  for (double t : sc.tau) {
    tau.push_back(t);
    tau_text.push_back(format_double(t));
  }
  meta["tau"] = std::move(tau);
  meta["tau_text"] = std::move(tau_text);
  put_vector(meta, "theta_prior", sc.problem.theta_prior);
  put_vector(meta, "theta_emp", sc.empirical.theta);
  put_vector(meta, "omega_emp", sc.empirical.omega);
  put_vector(meta, "theta_o", sc.theta_o);
  meta["estimates"] = {{"A", detail::json_matrix(sc.estimates.A)},
                       {"b", detail::json_numbers(sc.estimates.b)},
                       {"C", detail::json_matrix(sc.estimates.C)},
                       {"U", detail::json_matrix(sc.estimates.U)},
                       {"weight", sc.estimates.weight}};
  if (sc.model.mdp) {
    const core::FiniteMdp& m = *sc.model.mdp;
    // The model itself, so that an outside tool can rebuild P_pi, v_pi and the features.
    meta["finite_mdp"] = {{"states", m.S()},
                          {"features", m.M()},
                          {"slip", m.params.slip},
                          {"gamma", m.params.gamma},
                          {"regions", m.params.regions},
                          {"episode_length", m.params.episode_length},
                          {"reward", detail::json_numbers(m.reward)},
                          {"target_right", detail::json_numbers(m.target_right)},
                          {"X", detail::json_matrix(m.X)}};
  } else if (sc.model.kind == config::ScenarioKind::kAuvLqr) {
    meta["lqr"] = {{"p_star", sc.model.lqr.p}, {"d_star", sc.model.lqr.d}};
  }
  meta["topology"] = {{"kind", cfg.topology.kind},
                      {"rule", cfg.topology.weights.empty() ? core::to_string(cfg.topology.rule)
                                                            : std::string("explicit_weights")},
                      {"edges", sc.net.graph.edges().size()}};
  json files = generated ? json::array({"transitions.csv", "features.csv", "behaviour.csv", "topology.csv"})
                         : json::array({"features.csv", "topology.csv"});
  if (has_positions) files.push_back("positions.csv");
  files.push_back("combination_matrix.csv");
  meta["files"] = std::move(files);
  put("meta.json", meta.dump(2) + "\n");
  return written;
}

}  // namespace fdpe::report
