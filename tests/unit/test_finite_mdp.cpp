// The finite-MDP scenario of fdpe_core (core/finite_mdp.hpp): the closed forms, the data, the
// importance weights, and the conditioning of a lone agent's problem. Tests that need the whole
// network (simulator runs) are in test_sim.cpp.
#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "fdpe/core/errors.hpp"
#include "fdpe/core/finite_mdp.hpp"
#include "fdpe/core/problem.hpp"

using namespace fdpe::core;

namespace {

constexpr std::uint64_t kSeed = 7;

FiniteMdpParams small_params() {
  FiniteMdpParams p;
  p.states = 24;
  p.features = 6;
  p.regions = 4;
  p.episode_length = 4;
  p.samples = 400;
  return p;
}

}  // namespace

TEST(FiniteMdp, TheTrueValueSatisfiesTheBellmanEquation) {
  for (MdpFeatures f : {MdpFeatures::kTiles, MdpFeatures::kRandom}) {
    FiniteMdpParams p = small_params();
    p.feature_kind = f;
    const FiniteMdp mdp = make_finite_mdp(p, kSeed);
    const MdpSolution s = solve_finite_mdp(mdp, kSeed, {1.0, 1.0, 1.0, 1.0}, 1e-4, Regulariser::kIdentity,
                                           Eigen::VectorXd::Zero(p.features));
    // Checked here again, independently of the residual solve_finite_mdp reports.
    const Eigen::MatrixXd P = mdp.chain(mdp.target_right);
    const Eigen::VectorXd r = mdp.expected_reward(mdp.target_right);
    EXPECT_LT((r + p.gamma * P * s.v_pi - s.v_pi).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT(s.bellman_residual, 1e-12);
    // Each row of P is a distribution over the two neighbours.
    for (int st = 0; st < p.states; ++st) EXPECT_NEAR(P.row(st).sum(), 1.0, 1e-15);
    EXPECT_NEAR(s.d_network.sum(), 4.0, 1e-12);  // sum_k tau_k, each d_k a distribution
  }
}

TEST(FiniteMdp, TheDataIsConfinedNearTheAgentsRegionAndFollowsTheRing) {
  const FiniteMdp mdp = make_finite_mdp(small_params(), kSeed);
  for (int k = 0; k < 4; ++k) {
    const RawDataset d = generate_finite_mdp_dataset(mdp, kSeed, k);
    ASSERT_EQ(d.size(), 400);
    const auto [first, last] = mdp.region(k);
    std::set<int> seen;
    for (int n = 0; n < d.size(); ++n) {
      const int s = static_cast<int>(d.states[n]), next = static_cast<int>(d.next_states[n]);
      const int a = static_cast<int>(d.actions[n]);
      EXPECT_TRUE(next == mdp.step(s, a, false) || next == mdp.step(s, a, true)) << n;
      EXPECT_EQ(d.rewards[n], mdp.reward(next));
      if (n % 4 == 0) {
        EXPECT_TRUE(s >= first && s < last) << "episode start " << s << " outside region " << k;
      } else {
        EXPECT_EQ(s, static_cast<int>(d.next_states[n - 1])) << "episodes are trajectories";
      }
      seen.insert(s);
    }
    // Episodes of 4 steps reach at most 3 states beyond a region of 6: 12 of the 24 states.
    EXPECT_LE(static_cast<int>(seen.size()), 12);
    EXPECT_GT(static_cast<int>(seen.size()), 6);
  }
  // The same bits from the same seed, other bits from another agent's stream.
  EXPECT_EQ(generate_finite_mdp_dataset(mdp, kSeed, 1).states, generate_finite_mdp_dataset(mdp, kSeed, 1).states);
  EXPECT_NE(generate_finite_mdp_dataset(mdp, kSeed, 1).actions, generate_finite_mdp_dataset(mdp, kSeed, 5).actions);
}

TEST(FiniteMdp, ImportanceWeightsArePiOverPhiAndOneOnPolicy) {
  const FiniteMdp mdp = make_finite_mdp(small_params(), kSeed);
  RawDataset d = generate_finite_mdp_dataset(mdp, kSeed, 2);
  const LocalDataset x = finite_mdp_features(mdp, d);
  for (int n = 0; n < d.size(); ++n) {
    const int s = static_cast<int>(d.states[n]);
    const bool right = d.actions[n] == 1.0;
    const double pi = right ? mdp.target_right(s) : 1.0 - mdp.target_right(s);
    const double phi = right ? d.behaviour[s] : 1.0 - d.behaviour[s];
    EXPECT_NEAR(x.xi[n], pi / phi, 1e-14 * (pi / phi)) << n;
    EXPECT_GT(x.xi[n], 0.0);
  }
  // pi = phi_k: the behaviour is the target policy, every weight is 1.
  for (int s = 0; s < mdp.S(); ++s) d.behaviour[s] = mdp.target_right(s);
  const LocalDataset on = finite_mdp_features(mdp, d);
  for (double xi : on.xi) EXPECT_NEAR(xi, 1.0, 1e-15);
}

TEST(FiniteMdp, TheEmpiricalSaddlePointZeroesTheEmpiricalGradient) {
  const FiniteMdpParams p = small_params();
  const FiniteMdp mdp = make_finite_mdp(p, kSeed);
  std::vector<LocalDataset> ds;
  for (int k = 0; k < 4; ++k) ds.push_back(finite_mdp_features(mdp, generate_finite_mdp_dataset(mdp, kSeed, k)));
  const std::vector<double> tau(4, 0.25);
  const Estimates net = network_estimates(ds, tau, Regulariser::kIdentity);
  ProblemSpec spec;
  spec.theta_prior = Eigen::VectorXd::Zero(p.features);
  const SaddlePoint sp = solve_saddle_point(net, spec.eta, spec.theta_prior);
  Eigen::VectorXd psi(2 * p.features);
  psi << sp.theta, sp.omega;
  Eigen::VectorXd g = Eigen::VectorXd::Zero(2 * p.features);
  for (int k = 0; k < 4; ++k) g += tau[static_cast<std::size_t>(k)] * full_gradient(ds[static_cast<std::size_t>(k)], spec, psi);
  EXPECT_LT(g.cwiseAbs().maxCoeff(), 1e-12 * (1.0 + psi.cwiseAbs().maxCoeff()));
}

TEST(FiniteMdp, TheNetworksEstimatesApproachTheExpectedOnesUnderItsVisitationDistribution) {
  // A, b, C are expectations under D^M (eq. 12-14 with d_k the visitation distribution): with
  // many samples the data's estimates come close to them. Unequal tau_k: D^M leans on region 0,
  // which a uniform or stationary D would not.
  FiniteMdpParams p = small_params();
  p.samples = 40000;
  const FiniteMdp mdp = make_finite_mdp(p, kSeed);
  std::vector<LocalDataset> ds;
  for (int k = 0; k < 4; ++k) ds.push_back(finite_mdp_features(mdp, generate_finite_mdp_dataset(mdp, kSeed, k)));
  const std::vector<double> tau = {0.7, 0.1, 0.1, 0.1};
  const Estimates est = network_estimates(ds, tau, Regulariser::kIdentity);
  const MdpSolution s = solve_finite_mdp(mdp, kSeed, tau, 1e-4, Regulariser::kIdentity, Eigen::VectorXd::Zero(p.features));
  EXPECT_LT((est.C - s.expected.C).cwiseAbs().maxCoeff(), 0.01);
  EXPECT_LT((est.A - s.expected.A).cwiseAbs().maxCoeff(), 0.02);
  EXPECT_LT((est.b - s.expected.b).cwiseAbs().maxCoeff(), 0.02);
  const SaddlePoint emp = solve_saddle_point(est, 1e-4, Eigen::VectorXd::Zero(p.features));
  EXPECT_LT((emp.theta - s.theta_o).squaredNorm(), 0.01 * s.theta_o.squaredNorm());
}

TEST(FiniteMdp, ALoneAgentsProblemIsSingularWithTiles) {
  const FiniteMdp mdp = make_finite_mdp(small_params(), kSeed);
  const LocalDataset d = finite_mdp_features(mdp, generate_finite_mdp_dataset(mdp, kSeed, 0));
  const Conditioning c = conditioning(local_estimates(d, Regulariser::kIdentity));
  EXPECT_FALSE(c.well_posed());
  EXPECT_LT(c.rank_C, mdp.M());
  EXPECT_GT(c.rank_C, 0);
  // Its own regularised problem still has a solution (pseudo-inverse): the one its iterations reach.
  const SaddlePoint own = solve_saddle_point_pinv(local_estimates(d, Regulariser::kIdentity), 1e-4,
                                                  Eigen::VectorXd::Zero(mdp.M()));
  EXPECT_TRUE(own.theta.allFinite());
}

TEST(FiniteMdp, ThePseudoInverseSolutionEqualsTheInverseOneForAnInvertibleC) {
  const FiniteMdp mdp = make_finite_mdp(small_params(), kSeed);
  std::vector<LocalDataset> ds;
  for (int k = 0; k < 4; ++k) ds.push_back(finite_mdp_features(mdp, generate_finite_mdp_dataset(mdp, kSeed, k)));
  const Estimates net = network_estimates(ds, std::vector<double>(4, 1.0), Regulariser::kIdentity);
  const SaddlePoint a = solve_saddle_point(net, 1e-4, Eigen::VectorXd::Zero(mdp.M()));
  const SaddlePoint b = solve_saddle_point_pinv(net, 1e-4, Eigen::VectorXd::Zero(mdp.M()));
  EXPECT_LT((a.theta - b.theta).cwiseAbs().maxCoeff(), 1e-10 * (1.0 + a.theta.cwiseAbs().maxCoeff()));
}

TEST(FiniteMdp, MalformedDataAndParametersAreRefusedWithTheirName) {
  const FiniteMdp mdp = make_finite_mdp(small_params(), kSeed);
  RawDataset d = generate_finite_mdp_dataset(mdp, kSeed, 0);
  RawDataset jump = d;
  jump.next_states[3] = std::fmod(jump.states[3] + 5, mdp.S());
  EXPECT_THROW(finite_mdp_features(mdp, jump), InvalidArgument);
  RawDataset zero = d;
  zero.behaviour[0] = 0.0;  // phi_k must cover every action pi takes
  EXPECT_THROW(finite_mdp_features(mdp, zero), InvalidArgument);
  RawDataset out = d;
  out.states[0] = mdp.S();
  EXPECT_THROW(finite_mdp_features(mdp, out), InvalidArgument);
  FiniteMdpParams p = small_params();
  p.features = 5;  // does not divide 24 states into tiles
  try {
    make_finite_mdp(p, kSeed);
    FAIL();
  } catch (const InvalidArgument& e) {
    EXPECT_EQ(std::string(e.what()),
              "scenario.mdp.features must divide scenario.mdp.states for tiles (got features 5, states 24)");
  }
}
