#pragma once
// A finite MDP where the agents' data is off-policy for real and no agent sees the whole state
// space (issue 12; paper sections II-III, "the agents can divide the entire state space in
// sections"). docs/algorithm.md, "The finite-MDP scenario", gives the reasoning.
//
// The ring world: S states 0..S-1 on a ring, two actions (0 = one step counter-clockwise,
// 1 = one step clockwise). An action moves the intended way with probability 1 - slip and the
// other way with probability slip. The reward of a transition is R(s'), the reward of the state
// it reaches. The target policy is pi(1|s) = p_s; agent k's behaviour policy is
// phi_k(1|s) = q_{k,s}. Features are coarse tiles (x_s = e_{floor(s M / S)}) or seeded random
// features. Everything is drawn from the seed: R, p and random features from the global
// (seed, -1, kModel) stream, agent k's q_{k,.} and its episodes from (seed, k, kData).
//
// Agent k's data: `episodes` episodes of `episode_length` steps each, every one starting at a
// state drawn uniformly from the agent's region (region k mod regions, an arc of about S/regions
// states), acting with phi_k. Short episodes confine an agent near its region, while phi_k gives
// both actions a positive probability everywhere, so importance sampling stays valid:
// xi = pi(a|s) / phi_k(a|s), computed in log space.
//
// The distribution agent k's samples are drawn from is its visitation distribution
// d_k = (1/L) sum_{t<L} mu_k P_phi_k^t (mu_k uniform on its region, L the episode length); it plays
// the role of the paper's D^phi_k, and the network's D^M = sum_k tau_k diag(d_k) (eq. 19).
#include <Eigen/Dense>
#include <cstdint>
#include <string>
#include <vector>

#include "fdpe/core/problem.hpp"

namespace fdpe::core {

/// The most states and features validate() admits: the DDS trajectory carries one behaviour value
/// per state, and a combine vector 2M <= 1024 values.
inline constexpr int kMaxMdpStates = 4096;
inline constexpr int kMaxMdpFeatures = 512;

enum class MdpFeatures { kTiles, kRandom };
MdpFeatures parse_mdp_features(const std::string& s);  ///< "tiles" | "random"
std::string to_string(MdpFeatures f);

/// The ring world's constants (config scenario.mdp, docs/config.md).
struct FiniteMdpParams {
  int states = 60;             ///< S in 3..kMaxMdpStates
  int features = 12;           ///< M, 1 <= M <= S; tiles need S divisible by M
  MdpFeatures feature_kind = MdpFeatures::kTiles;
  double slip = 0.1;           ///< in [0, 0.5)
  double gamma = 0.9;          ///< in (0, 1)
  int regions = 6;             ///< arcs the ring is divided into, 1 <= regions <= S
  int episode_length = 5;      ///< steps per episode, >= 1
  double target_min = 0.25, target_max = 0.75;      ///< p_s ~ U(target_min, target_max), in (0, 1)
  double behaviour_min = 0.1, behaviour_max = 0.9;  ///< q_{k,s} ~ U(...), in (0, 1)
  double reward_scale = 1.0;   ///< R(s) ~ U(-scale, scale), > 0
  int samples = 60;            ///< N per agent, a multiple of episode_length
};

/// Throws InvalidArgument naming the first field out of range (as `scenario.mdp.<field>`).
void validate(const FiniteMdpParams& p);

/// The model: everything an agent or the data generator needs, regenerated from the seed.
struct FiniteMdp {
  FiniteMdpParams params;
  Eigen::VectorXd reward;        ///< R(s), size S
  Eigen::VectorXd target_right;  ///< pi(1|s) = p_s, size S
  Eigen::MatrixXd X;             ///< S x M features
  int S() const { return params.states; }
  int M() const { return params.features; }
  /// The state action a leads to from s, intended or slipped.
  int step(int s, int a, bool slipped) const;
  /// P(s'|s, a) as a dense S x S matrix for action a.
  Eigen::MatrixXd transition(int a) const;
  /// The S x S chain of a policy that takes action 1 in s with probability right(s).
  Eigen::MatrixXd chain(const Eigen::VectorXd& right) const;
  /// The expected reward of each state under a policy (sum_a pi(a|s) sum_s' P(s'|s,a) R(s')).
  Eigen::VectorXd expected_reward(const Eigen::VectorXd& right) const;
  /// The first and one-past-last state of region r (the ring cut into `regions` arcs).
  std::pair<int, int> region(int r) const;
};

/// The global part, from the (seed, -1, kModel) stream. Validates the parameters.
FiniteMdp make_finite_mdp(const FiniteMdpParams& p, std::uint64_t seed);

/// Agent k's behaviour policy q_{k,s} = phi_k(1|s), size S: the first S draws of (seed, k, kData).
Eigen::VectorXd finite_mdp_behaviour(const FiniteMdp& mdp, std::uint64_t seed, int agent);

/// Agent k's raw data, state_dim = action_dim = 1 (indices as doubles), behaviour = q_{k,.}.
/// Draws, from (seed, k, kData) after the S behaviour draws: per episode the start state, then per
/// step one uniform for the action and one for the slip.
RawDataset generate_finite_mdp_dataset(const FiniteMdp& mdp, std::uint64_t seed, int agent);

/// Features and exact importance weights xi = exp(log pi(a|s) - log phi_k(a|s)) of a raw
/// dataset (phi_k from raw.behaviour). Throws InvalidArgument on a malformed dataset: sizes, a
/// state or action index out of range, a transition the ring cannot make, a behaviour
/// probability outside (0, 1).
LocalDataset finite_mdp_features(const FiniteMdp& mdp, const RawDataset& raw);

/// Closed forms of the model (paper eqs. 7-11, 19).
struct MdpSolution {
  Eigen::VectorXd v_pi;          ///< the true value (I - gamma P_pi)^-1 r_pi, size S
  double bellman_residual = 0.0; ///< max |r_pi + gamma P_pi v_pi - v_pi|
  Eigen::VectorXd d_network;     ///< D^M's diagonal, sum_k tau_k d_k, size S
  Estimates expected;            ///< A, b, C, U of eq. 10 under D^M (what the data estimates)
  Eigen::VectorXd theta_o;       ///< eq. 11 with those: the projection of v_pi the network targets
  Eigen::VectorXd theta_fit;     ///< eq. 7: argmin ||X theta - v_pi||_{D^M}
};
/// tau.size() is the number of agents; agent k's behaviour from finite_mdp_behaviour.
MdpSolution solve_finite_mdp(const FiniteMdp& mdp, std::uint64_t seed, const std::vector<double>& tau, double eta,
                             Regulariser U, const Eigen::VectorXd& theta_prior);

/// Agent k's visitation distribution d_k (see the top of this file), size S.
Eigen::VectorXd finite_mdp_visitation(const FiniteMdp& mdp, const Eigen::VectorXd& behaviour, int agent);

/// How well posed one agent's own empirical problem is: the eigenvalues of its C_k, and the
/// smallest singular value of its A_k, relative to their largest.
struct Conditioning {
  int rank_C = 0;                ///< eigenvalues of C above 1e-12 x the largest
  double min_eig_C = 0.0, max_eig_C = 0.0;
  double min_sv_A = 0.0, max_sv_A = 0.0;
  /// C_k invertible and A_k nonsingular, each to 1e-12 of its scale.
  bool well_posed() const { return max_eig_C > 0 && min_eig_C > 1e-12 * max_eig_C && min_sv_A > 1e-12 * max_sv_A; }
};
Conditioning conditioning(const Estimates& e);

}  // namespace fdpe::core
