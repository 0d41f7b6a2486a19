#include "fdpe/core/finite_mdp.hpp"

#include <Eigen/Sparse>
#include <algorithm>
#include <cmath>

#include "fdpe/core/errors.hpp"
#include "fdpe/core/rng.hpp"

namespace fdpe::core {

namespace {

[[noreturn]] void bad(const std::string& field, const std::string& problem) {
  throw InvalidArgument("scenario.mdp." + field + " " + problem);
}

std::string num(double v) {
  std::string s = std::to_string(v);
  s.erase(s.find_last_not_of('0') + 1);
  if (!s.empty() && s.back() == '.') s.pop_back();
  return s;
}

void open_unit(const std::string& field, double v) {
  if (!(v > 0.0 && v < 1.0)) bad(field, "must be in (0, 1) (got " + num(v) + ")");
}

/// P(s -> s+1) under a policy that goes clockwise in s with probability right(s); the chain moves
/// to s-1 otherwise (S >= 3: the two neighbours differ). The ring's chains are applied through
/// this, in O(S), never as S x S matrices (S goes up to kMaxMdpStates).
Eigen::VectorXd clockwise(const FiniteMdp& m, const Eigen::VectorXd& right) {
  const double slip = m.params.slip;
  return (right.array() * (1.0 - slip) + (1.0 - right.array()) * slip).matrix();
}

/// Row vector times the chain: out(s') = sum_s mu(s) P(s, s').
Eigen::RowVectorXd after_step(const Eigen::RowVectorXd& mu, const Eigen::VectorXd& up) {
  const int S = static_cast<int>(mu.size());
  Eigen::RowVectorXd out = Eigen::RowVectorXd::Zero(S);
  for (int s = 0; s < S; ++s) {
    out((s + 1) % S) += mu(s) * up(s);
    out((s + S - 1) % S) += mu(s) * (1.0 - up(s));
  }
  return out;
}

/// The chain times a matrix: (P Y)(s, :) = up(s) Y(s+1, :) + (1 - up(s)) Y(s-1, :).
Eigen::MatrixXd chain_times(const Eigen::VectorXd& up, const Eigen::MatrixXd& Y) {
  const int S = static_cast<int>(Y.rows());
  Eigen::MatrixXd out(S, Y.cols());
  for (int s = 0; s < S; ++s) out.row(s) = up(s) * Y.row((s + 1) % S) + (1.0 - up(s)) * Y.row((s + S - 1) % S);
  return out;
}

}  // namespace

MdpFeatures parse_mdp_features(const std::string& s) {
  if (s == "tiles") return MdpFeatures::kTiles;
  if (s == "random") return MdpFeatures::kRandom;
  throw InvalidArgument("unknown MDP feature kind '" + s + "' (expected tiles or random)");
}

std::string to_string(MdpFeatures f) { return f == MdpFeatures::kTiles ? "tiles" : "random"; }

void validate(const FiniteMdpParams& p) {
  if (p.states < 3 || p.states > kMaxMdpStates)
    bad("states", "must be in 3.." + std::to_string(kMaxMdpStates) + " (got " + std::to_string(p.states) + ")");
  if (p.features < 1 || p.features > std::min(p.states, kMaxMdpFeatures))
    bad("features", "must be in 1..min(states, " + std::to_string(kMaxMdpFeatures) + ") (states " +
                        std::to_string(p.states) + ") (got " + std::to_string(p.features) + ")");
  if (p.feature_kind == MdpFeatures::kTiles && p.states % p.features != 0)
    bad("features", "must divide scenario.mdp.states for tiles (got features " + std::to_string(p.features) +
                        ", states " + std::to_string(p.states) + ")");
  if (!(p.slip >= 0.0 && p.slip < 0.5)) bad("slip", "must be in [0, 0.5) (got " + num(p.slip) + ")");
  open_unit("gamma", p.gamma);
  if (p.regions < 1 || p.regions > p.states)
    bad("regions", "must be in 1..states (" + std::to_string(p.states) + ") (got " + std::to_string(p.regions) + ")");
  if (p.episode_length < 1) bad("episode_length", "must be >= 1 (got " + std::to_string(p.episode_length) + ")");
  open_unit("target_min", p.target_min);
  open_unit("target_max", p.target_max);
  if (p.target_min > p.target_max)
    bad("target_min", "must be <= scenario.mdp.target_max (got " + num(p.target_min) + " > " + num(p.target_max) + ")");
  open_unit("behaviour_min", p.behaviour_min);
  open_unit("behaviour_max", p.behaviour_max);
  if (p.behaviour_min > p.behaviour_max)
    bad("behaviour_min",
        "must be <= scenario.mdp.behaviour_max (got " + num(p.behaviour_min) + " > " + num(p.behaviour_max) + ")");
  if (!(p.reward_scale > 0.0 && std::isfinite(p.reward_scale)))
    bad("reward_scale", "must be a finite number > 0 (got " + num(p.reward_scale) + ")");
  if (p.samples < 1 || p.samples % p.episode_length != 0)
    throw InvalidArgument("scenario.samples must be a positive multiple of scenario.mdp.episode_length (got samples " +
                          std::to_string(p.samples) + ", episode_length " + std::to_string(p.episode_length) + ")");
}

int FiniteMdp::step(int s, int a, bool slipped) const {
  const int dir = (a == 1) != slipped ? 1 : -1;
  return (s + dir + S()) % S();
}

Eigen::MatrixXd FiniteMdp::transition(int a) const {
  Eigen::MatrixXd P = Eigen::MatrixXd::Zero(S(), S());
  for (int s = 0; s < S(); ++s) {
    P(s, step(s, a, false)) += 1.0 - params.slip;
    P(s, step(s, a, true)) += params.slip;
  }
  return P;
}

Eigen::MatrixXd FiniteMdp::chain(const Eigen::VectorXd& right) const {
  const Eigen::MatrixXd P0 = transition(0), P1 = transition(1);
  Eigen::MatrixXd P(S(), S());
  for (int s = 0; s < S(); ++s) P.row(s) = (1.0 - right(s)) * P0.row(s) + right(s) * P1.row(s);
  return P;
}

Eigen::VectorXd FiniteMdp::expected_reward(const Eigen::VectorXd& right) const { return chain(right) * reward; }

std::pair<int, int> FiniteMdp::region(int r) const {
  const long long S_ = S(), R = params.regions;
  return {static_cast<int>(r * S_ / R), static_cast<int>((r + 1) * S_ / R)};
}

FiniteMdp make_finite_mdp(const FiniteMdpParams& p, std::uint64_t seed) {
  validate(p);
  FiniteMdp m;
  m.params = p;
  Rng rng = Rng::stream(seed, -1, StreamPurpose::kModel);
  m.reward.resize(p.states);
  for (int s = 0; s < p.states; ++s) m.reward(s) = rng.uniform(-p.reward_scale, p.reward_scale);
  m.target_right.resize(p.states);
  for (int s = 0; s < p.states; ++s) m.target_right(s) = rng.uniform(p.target_min, p.target_max);
  m.X = Eigen::MatrixXd::Zero(p.states, p.features);
  if (p.feature_kind == MdpFeatures::kTiles) {
    const int width = p.states / p.features;
    for (int s = 0; s < p.states; ++s) m.X(s, s / width) = 1.0;
  } else {
    const double scale = 1.0 / std::sqrt(static_cast<double>(p.features));
    for (int s = 0; s < p.states; ++s)
      for (int i = 0; i < p.features; ++i) m.X(s, i) = scale * rng.normal();
  }
  return m;
}

Eigen::VectorXd finite_mdp_behaviour(const FiniteMdp& mdp, std::uint64_t seed, int agent) {
  Rng rng = Rng::stream(seed, agent, StreamPurpose::kData);
  Eigen::VectorXd q(mdp.S());
  for (int s = 0; s < mdp.S(); ++s) q(s) = rng.uniform(mdp.params.behaviour_min, mdp.params.behaviour_max);
  return q;
}

RawDataset generate_finite_mdp_dataset(const FiniteMdp& mdp, std::uint64_t seed, int agent) {
  const FiniteMdpParams& p = mdp.params;
  Rng rng = Rng::stream(seed, agent, StreamPurpose::kData);
  RawDataset ds;
  ds.agent = agent;
  ds.state_dim = 1;
  ds.action_dim = 1;
  ds.behaviour.resize(static_cast<std::size_t>(p.states));
  for (int s = 0; s < p.states; ++s) ds.behaviour[static_cast<std::size_t>(s)] = rng.uniform(p.behaviour_min, p.behaviour_max);
  const auto [first, last] = mdp.region(agent % p.regions);
  const std::size_t N = static_cast<std::size_t>(p.samples);
  ds.states.reserve(N);
  ds.actions.reserve(N);
  ds.rewards.reserve(N);
  ds.next_states.reserve(N);
  for (int e = 0; e < p.samples / p.episode_length; ++e) {
    int s = first + static_cast<int>(rng.below(static_cast<std::uint64_t>(last - first)));
    for (int t = 0; t < p.episode_length; ++t) {
      const int a = rng.uniform01() < ds.behaviour[static_cast<std::size_t>(s)] ? 1 : 0;
      const int next = mdp.step(s, a, rng.uniform01() < p.slip);
      ds.states.push_back(s);
      ds.actions.push_back(a);
      ds.rewards.push_back(mdp.reward(next));
      ds.next_states.push_back(next);
      s = next;
    }
  }
  return ds;
}

LocalDataset finite_mdp_features(const FiniteMdp& mdp, const RawDataset& raw) {
  raw.validate();
  const int S = mdp.S(), M = mdp.M();
  const std::string who = "agent " + std::to_string(raw.agent) + "'s finite-MDP data: ";
  if (raw.state_dim != 1 || raw.action_dim != 1)
    throw InvalidArgument(who + "state_dim and action_dim must be 1 (got " + std::to_string(raw.state_dim) + ", " +
                          std::to_string(raw.action_dim) + ")");
  if (raw.behaviour.size() != static_cast<std::size_t>(S))
    throw InvalidArgument(who + "the behaviour policy must have one probability per state (" + std::to_string(S) +
                          ") (got " + std::to_string(raw.behaviour.size()) + ")");
  for (std::size_t s = 0; s < raw.behaviour.size(); ++s)
    if (!(raw.behaviour[s] > 0.0 && raw.behaviour[s] < 1.0))
      throw InvalidArgument(who + "behaviour probability of state " + std::to_string(s) + " must be in (0, 1)");
  const auto index = [&](double v, int n, const char* what, int i) {
    if (!(v >= 0.0 && v < n && v == std::floor(v)))
      throw InvalidArgument(who + what + " of transition " + std::to_string(i) + " is not an index in 0.." +
                            std::to_string(n - 1));
    return static_cast<int>(v);
  };
  LocalDataset d;
  d.agent = raw.agent;
  d.M = M;
  d.gamma = mdp.params.gamma;
  const int N = raw.size();
  d.x.resize(static_cast<std::size_t>(N) * M);
  d.x_next.resize(static_cast<std::size_t>(N) * M);
  d.r = raw.rewards;
  d.xi.resize(static_cast<std::size_t>(N));
  for (int n = 0; n < N; ++n) {
    const std::size_t u = static_cast<std::size_t>(n);
    const int s = index(raw.states[u], S, "the state", n);
    const int a = index(raw.actions[u], 2, "the action", n);
    const int next = index(raw.next_states[u], S, "the next state", n);
    if (next != mdp.step(s, a, false) && next != mdp.step(s, a, true))
      throw InvalidArgument(who + "transition " + std::to_string(n) + " goes from state " + std::to_string(s) +
                            " to " + std::to_string(next) + ", which the ring cannot reach in one step");
    const double pi = a == 1 ? mdp.target_right(s) : 1.0 - mdp.target_right(s);
    const double phi = a == 1 ? raw.behaviour[static_cast<std::size_t>(s)] : 1.0 - raw.behaviour[static_cast<std::size_t>(s)];
    d.xi[u] = std::exp(std::log(pi) - std::log(phi));
    for (int i = 0; i < M; ++i) {
      d.x[u * M + static_cast<std::size_t>(i)] = mdp.X(s, i);
      d.x_next[u * M + static_cast<std::size_t>(i)] = mdp.X(next, i);
    }
  }
  d.finalize();
  return d;
}

Eigen::VectorXd finite_mdp_visitation(const FiniteMdp& mdp, const Eigen::VectorXd& behaviour, int agent) {
  const auto [first, last] = mdp.region(agent % mdp.params.regions);
  Eigen::RowVectorXd mu = Eigen::RowVectorXd::Zero(mdp.S());
  for (int s = first; s < last; ++s) mu(s) = 1.0 / (last - first);
  const Eigen::VectorXd up = clockwise(mdp, behaviour);
  Eigen::RowVectorXd d = Eigen::RowVectorXd::Zero(mdp.S());
  for (int t = 0; t < mdp.params.episode_length; ++t) {
    d += mu;
    mu = after_step(mu, up);
  }
  return (d / mdp.params.episode_length).transpose();
}

MdpSolution solve_finite_mdp(const FiniteMdp& mdp, std::uint64_t seed, const std::vector<double>& tau, double eta,
                             Regulariser U, const Eigen::VectorXd& theta_prior) {
  const int S = mdp.S();
  const double g = mdp.params.gamma;
  MdpSolution out;
  const Eigen::VectorXd up = clockwise(mdp, mdp.target_right);
  const Eigen::VectorXd r = chain_times(up, mdp.reward);
  // (I - gamma P_pi) v = r_pi: three entries per row, a sparse direct solve.
  std::vector<Eigen::Triplet<double>> t;
  t.reserve(static_cast<std::size_t>(3 * S));
  for (int s = 0; s < S; ++s) {
    t.emplace_back(s, s, 1.0);
    t.emplace_back(s, (s + 1) % S, -g * up(s));
    t.emplace_back(s, (s + S - 1) % S, -g * (1.0 - up(s)));
  }
  Eigen::SparseMatrix<double> IgP(S, S);
  IgP.setFromTriplets(t.begin(), t.end());
  Eigen::SparseLU<Eigen::SparseMatrix<double>> lu;
  lu.compute(IgP);
  ensure(lu.info() == Eigen::Success, "finite MDP: I - gamma P_pi is singular");
  out.v_pi = lu.solve(r);
  out.bellman_residual = (r + g * chain_times(up, out.v_pi) - out.v_pi).cwiseAbs().maxCoeff();
  out.d_network = Eigen::VectorXd::Zero(S);
  double weight = 0.0;
  for (std::size_t k = 0; k < tau.size(); ++k) {
    out.d_network += tau[k] * finite_mdp_visitation(mdp, finite_mdp_behaviour(mdp, seed, static_cast<int>(k)),
                                                    static_cast<int>(k));
    weight += tau[k];
  }
  const Eigen::MatrixXd& X = mdp.X;
  const Eigen::MatrixXd XtD = X.transpose() * out.d_network.asDiagonal();
  out.expected.A = XtD * (X - g * chain_times(up, X));
  out.expected.b = XtD * r;
  out.expected.C = XtD * X;
  out.expected.U = U == Regulariser::kIdentity ? Eigen::MatrixXd(weight * Eigen::MatrixXd::Identity(mdp.M(), mdp.M()))
                                               : out.expected.C;
  out.expected.weight = weight;
  out.theta_o = solve_saddle_point(out.expected, eta, theta_prior).theta;
  out.theta_fit = Eigen::FullPivLU<Eigen::MatrixXd>(out.expected.C).solve(XtD * out.v_pi);
  return out;
}

Conditioning conditioning(const Estimates& e) {
  Conditioning c;
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(0.5 * (e.C + e.C.transpose()));
  const Eigen::VectorXd ev = eig.eigenvalues();
  c.max_eig_C = ev.maxCoeff();
  c.min_eig_C = ev.minCoeff();
  for (int i = 0; i < ev.size(); ++i) c.rank_C += ev(i) > 1e-12 * c.max_eig_C ? 1 : 0;
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(e.A);
  c.max_sv_A = svd.singularValues().maxCoeff();
  c.min_sv_A = svd.singularValues().minCoeff();
  return c;
}

}  // namespace fdpe::core
