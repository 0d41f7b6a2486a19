// Property tests of fdpe_core: RNG, LQR closed forms, the saddle point, gradients, topology,
// the per-agent algorithms and their serialisation.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>

#include "fdpe/core/algorithm.hpp"
#include "fdpe/core/auv_lqr.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/core/problem.hpp"
#include "fdpe/core/rng.hpp"
#include "fdpe/core/topology.hpp"
#include "test_support.hpp"

using namespace fdpe;
using core::AlgorithmKind;

// ---- RNG ----------------------------------------------------------------------------------

TEST(Rng, Xoshiro256StarStarReferenceOutputs) {
  // Outputs of the reference xoshiro256** for the state {1, 2, 3, 4}.
  core::Rng r;
  r.set_state({1, 2, 3, 4});
  EXPECT_EQ(r.next_u64(), 11520ULL);
  EXPECT_EQ(r.next_u64(), 0ULL);
  EXPECT_EQ(r.next_u64(), 1509978240ULL);
  EXPECT_EQ(r.next_u64(), 1215971899390074240ULL);
}

TEST(Rng, StreamsAreDeterministicAndDistinct) {
  auto a = core::Rng::stream(42, 3, core::StreamPurpose::kData);
  auto b = core::Rng::stream(42, 3, core::StreamPurpose::kData);
  auto c = core::Rng::stream(42, 4, core::StreamPurpose::kData);
  auto d = core::Rng::stream(42, 3, core::StreamPurpose::kPermutation);
  auto e = core::Rng::stream(43, 3, core::StreamPurpose::kData);
  std::set<std::uint64_t> firsts;
  for (int i = 0; i < 100; ++i) EXPECT_EQ(a.next_u64(), b.next_u64());
  firsts.insert(c.next_u64());
  firsts.insert(d.next_u64());
  firsts.insert(e.next_u64());
  firsts.insert(core::Rng::stream(42, 3, core::StreamPurpose::kData).next_u64());
  EXPECT_EQ(firsts.size(), 4u);
}

TEST(Rng, NormalHasUnitMomentsAndUniformIsInRange) {
  core::Rng r(9);
  const int n = 200000;
  double s = 0, s2 = 0, s3 = 0;
  for (int i = 0; i < n; ++i) {
    const double x = r.normal();
    s += x;
    s2 += x * x;
    s3 += x * x * x;
  }
  EXPECT_NEAR(s / n, 0.0, 0.01);
  EXPECT_NEAR(s2 / n, 1.0, 0.01);
  EXPECT_NEAR(s3 / n, 0.0, 0.03);
  for (int i = 0; i < 10000; ++i) {
    const double u = r.uniform(-180.0, 180.0);
    ASSERT_GE(u, -180.0);
    ASSERT_LT(u, 180.0);
  }
}

TEST(Rng, PermutationIsAPermutationAndUnbiasedInFirstPlace) {
  core::Rng r(5);
  std::vector<std::uint32_t> p;
  std::vector<int> first(6, 0);
  for (int t = 0; t < 60000; ++t) {
    r.permutation(6, p);
    std::set<std::uint32_t> s(p.begin(), p.end());
    ASSERT_EQ(s.size(), 6u);
    ASSERT_EQ(*s.rbegin(), 5u);
    ++first[p[0]];
  }
  for (int c : first) EXPECT_NEAR(c, 10000, 500);
}

// ---- LQR ----------------------------------------------------------------------------------

TEST(AuvLqr, GainsValueAndResidualsMatchTheNotes) {
  const core::AuvParams prm;
  const auto s = core::solve_auv_lqr(prm);
  EXPECT_NEAR(s.p, 8.30393, 5e-5);
  EXPECT_NEAR(s.d, -5.84946, 5e-5);
  EXPECT_NEAR(s.closed_loop_eigenvalue.real(), 0.8457, 5e-5);
  EXPECT_NEAR(s.closed_loop_eigenvalue.imag(), 0.1354, 5e-5);
  EXPECT_NEAR(s.W(0, 0), -7.09530, 5e-5);
  EXPECT_NEAR(s.W(0, 1), -2.22631, 5e-5);
  EXPECT_NEAR(s.W(1, 1), -1.36152, 5e-5);
  EXPECT_NEAR(s.theta_o(0), -7.09530, 5e-5);
  EXPECT_NEAR(s.theta_o(1), -1.36152, 5e-5);
  EXPECT_NEAR(s.theta_o(2), -4.45261, 5e-5);
  EXPECT_LT(s.dare_residual, 1e-10);
  EXPECT_LT(s.lyapunov_residual, 1e-10);
  // eq. 43 at the optimal gains gives -P_DARE.
  EXPECT_LT((s.W + s.P).cwiseAbs().maxCoeff(), 1e-9);
  // The DARE residual detects a perturbed solution.
  Eigen::Matrix2d P = s.P;
  P(0, 0) += 1e-3;
  EXPECT_GT(core::auv_dare_residual(prm, s, P), 1e-5);
}

TEST(AuvLqr, DatasetIsDeterministicPerAgentAndFollowsTheDynamics) {
  const core::AuvParams prm;
  const auto lqr = core::solve_auv_lqr(prm);
  const auto a = core::generate_auv_dataset(prm, lqr, 11, 4);
  const auto b = core::generate_auv_dataset(prm, lqr, 11, 4);
  const auto c = core::generate_auv_dataset(prm, lqr, 11, 5);
  EXPECT_EQ(test::hex(a.states), test::hex(b.states));
  EXPECT_NE(test::hex(a.states), test::hex(c.states));
  ASSERT_EQ(a.size(), 60);
  EXPECT_EQ(a.states[1], 0.0);  // z_0 = 0
  EXPECT_LE(std::abs(a.states[0]), 180.0);
  for (int t = 0; t + 1 < a.size(); ++t) {
    EXPECT_EQ(a.next_states[static_cast<std::size_t>(2 * t)], a.states[static_cast<std::size_t>(2 * t + 2)]);
    const double y = a.states[static_cast<std::size_t>(2 * t)], act = a.actions[static_cast<std::size_t>(t)];
    EXPECT_DOUBLE_EQ(a.rewards[static_cast<std::size_t>(t)], -(y * y) - 0.01 * act * act);
  }
}

TEST(AuvLqr, ExactImportanceWeightsAreComputedInLogSpaceAndCollapseIsFlagged) {
  core::AuvParams prm;
  const auto lqr = core::solve_auv_lqr(prm);
  const auto raw = core::generate_auv_dataset(prm, lqr, 2019, 0);
  core::ImportanceDiagnostics on, ex;
  const auto d_on = core::auv_features(prm, lqr, raw, core::ImportanceMode::kOnPolicy, &on);
  const auto d_ex = core::auv_features(prm, lqr, raw, core::ImportanceMode::kExact, &ex);
  for (double xi : d_on.xi) EXPECT_EQ(xi, 1.0);
  EXPECT_DOUBLE_EQ(on.effective_sample_size, 60.0);
  EXPECT_LT(ex.min_log_xi, -100.0);  // the degenerate ratio the notes describe
  EXPECT_TRUE(std::isfinite(ex.effective_sample_size));
  EXPECT_GT(ex.effective_sample_size, 0.0);
  // Behaviour equal to the target policy gives xi = 1 exactly in exact mode too.
  auto same = raw;
  same.behaviour = {lqr.p, lqr.d};
  core::ImportanceDiagnostics sd;
  const auto d_same = core::auv_features(prm, lqr, same, core::ImportanceMode::kExact, &sd);
  for (double xi : d_same.xi) EXPECT_DOUBLE_EQ(xi, 1.0);
  EXPECT_FALSE(sd.collapsed);
  // A dataset with a strongly shifted behaviour collapses.
  auto far = raw;
  far.behaviour = {lqr.p + 0.05, lqr.d - 0.05};
  core::ImportanceDiagnostics fd;
  (void)core::auv_features(prm, lqr, far, core::ImportanceMode::kExact, &fd);
  EXPECT_TRUE(fd.collapsed) << fd.effective_sample_size;
  // A ratio that overflows a double is refused with a message, not turned into inf.
  auto absurd = raw;
  absurd.behaviour = {lqr.p + 3.0, lqr.d};
  try {
    (void)core::auv_features(prm, lqr, absurd, core::ImportanceMode::kExact);
    FAIL() << "an overflowing importance weight was accepted";
  } catch (const core::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("on_policy"), std::string::npos) << e.what();
  }
}

TEST(AuvLqr, MalformedRawDataIsRejected) {
  const core::AuvParams prm;
  const auto lqr = core::solve_auv_lqr(prm);
  auto raw = core::generate_auv_dataset(prm, lqr, 1, 0);
  auto shortened = raw;
  shortened.states.pop_back();
  EXPECT_THROW(core::auv_features(prm, lqr, shortened, core::ImportanceMode::kOnPolicy), core::InvalidArgument);
  auto nan = raw;
  nan.rewards[3] = std::nan("");
  try {
    core::auv_features(prm, lqr, nan, core::ImportanceMode::kOnPolicy);
    FAIL() << "NaN accepted";
  } catch (const core::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("non-finite"), std::string::npos);
  }
}

// ---- problem, closed forms, gradients --------------------------------------------------------

namespace {
core::SaddlePoint network_saddle(const test::TinyNetwork& t, double q, int B, core::Estimates* est_out = nullptr) {
  std::vector<core::LocalDataset> ds;
  for (const auto& d : t.data) ds.push_back(*d);
  const int J = ds.front().size() / B;
  const std::vector<double> tau(ds.size(), q * J);
  const auto est = core::network_estimates(ds, tau, t.spec.U);
  if (est_out) *est_out = est;
  return core::solve_saddle_point(est, t.spec.eta, t.spec.theta_prior);
}
}  // namespace

TEST(Problem, GradientVanishesAtTheEmpiricalSaddlePoint) {
  for (auto U : {core::Regulariser::kIdentity, core::Regulariser::kC}) {
    auto t = test::tiny_network(6, 20);
    t.spec.U = U;
    t.spec.theta_prior = Eigen::Vector3d(0.5, -1.0, 2.0);
    const double q = 1.0 / 6;
    const auto sp = network_saddle(t, q, 2);
    Eigen::VectorXd psi(6);
    psi << sp.theta, sp.omega;
    Eigen::VectorXd g = Eigen::VectorXd::Zero(6), scale = Eigen::VectorXd::Zero(6);
    for (const auto& d : t.data) {
      g += q * core::full_gradient(*d, t.spec, psi);
      // Scale: the same sum with absolute values of each sample's gradient at a nearby point.
      scale += q * core::full_gradient(*d, t.spec, psi + Eigen::VectorXd::Constant(6, 1.0)).cwiseAbs();
    }
    EXPECT_LT(g.cwiseAbs().maxCoeff(), 1e-9 * scale.maxCoeff()) << "U=" << static_cast<int>(U);
    // And not at a perturbed point.
    psi(0) += 1e-3;
    Eigen::VectorXd g2 = Eigen::VectorXd::Zero(6);
    for (const auto& d : t.data) g2 += q * core::full_gradient(*d, t.spec, psi);
    EXPECT_GT(g2.cwiseAbs().maxCoeff(), 1e3 * g.cwiseAbs().maxCoeff());
  }
}

TEST(Problem, BetaMatchesFiniteDifferenceOfTheSaddleFunction) {
  for (auto U : {core::Regulariser::kIdentity, core::Regulariser::kC}) {
    auto t = test::tiny_network(2, 10);
    t.spec.U = U;
    t.spec.eta = 0.3;
    t.spec.theta_prior = Eigen::Vector3d(0.1, 0.2, -0.3);
    const auto& d = *t.data[0];
    for (int n : {0, 4, 9}) {
      Eigen::VectorXd th(3), om(3);
      th << -7.0, -1.3, -4.4;
      om << 1e-3, -2e-3, 5e-4;
      Eigen::VectorXd psi(6);
      psi << th, om;
      Eigen::VectorXd beta = Eigen::VectorXd::Zero(6);
      core::kernels::add_beta(d, n, t.spec, psi.data(), beta.data());
      // Central differences; F is quadratic so they are exact up to rounding.
      for (int i = 0; i < 3; ++i) {
        const double h = 1e-3;
        Eigen::VectorXd e = Eigen::VectorXd::Zero(3);
        e(i) = h;
        const double dth = (core::saddle_function(d, n, t.spec, th + e, om) -
                            core::saddle_function(d, n, t.spec, th - e, om)) / (2 * h);
        const double dom = (core::saddle_function(d, n, t.spec, th, om + e) -
                            core::saddle_function(d, n, t.spec, th, om - e)) / (2 * h);
        EXPECT_NEAR(beta(i), dth, 1e-6 * (1 + std::abs(dth))) << "theta " << i << " n " << n;
        EXPECT_NEAR(beta(3 + i), -dom, 1e-6 * (1 + std::abs(dom))) << "omega " << i << " n " << n;
      }
      // The linear part is beta(psi) - beta(psi').
      Eigen::VectorXd psi2 = psi + Eigen::VectorXd::LinSpaced(6, 0.1, 0.6), delta = psi - psi2;
      Eigen::VectorXd b2 = Eigen::VectorXd::Zero(6), lin = Eigen::VectorXd::Zero(6);
      core::kernels::add_beta(d, n, t.spec, psi2.data(), b2.data());
      core::kernels::add_beta_linear(d, n, t.spec, delta.data(), lin.data());
      EXPECT_LT((beta - b2 - lin).cwiseAbs().maxCoeff(), 1e-9 * (1 + lin.cwiseAbs().maxCoeff()));
    }
  }
}

TEST(Problem, SaddlePointMatchesADenseSolveOfTheStationarityConditions) {
  const auto t = test::tiny_network(4, 20);
  core::Estimates est;
  const auto sp = network_saddle(t, 0.25, 2, &est);
  // [eta U, -A^T; A, C] [theta; omega] = [eta U theta_prior; b]
  Eigen::MatrixXd G(6, 6);
  G << t.spec.eta * est.U, -est.A.transpose(), est.A, est.C;
  Eigen::VectorXd rhs(6);
  rhs << t.spec.eta * est.U * t.spec.theta_prior, est.b;
  const Eigen::VectorXd x = G.fullPivLu().solve(rhs);
  EXPECT_LT((x.head(3) - sp.theta).norm(), 1e-6 * sp.theta.norm());
  // U = identity accumulates sum_k tau_k * I.
  EXPECT_NEAR(est.U(0, 0), 4 * 0.25 * 10, 1e-12);
}

// ---- topology -----------------------------------------------------------------------------

TEST(Topology, MetropolisAndFriendsAreSymmetricDoublyStochasticAndValid) {
  const auto g = core::random_geometric_graph(40, 0.3, 3, 1000);
  ASSERT_TRUE(g.connected());
  for (auto rule : {core::CombinationRule::kMetropolis, core::CombinationRule::kLaplacian,
                    core::CombinationRule::kMaximumDegree}) {
    const auto L = core::combination_matrix(g, rule);
    EXPECT_LT((L - L.transpose()).cwiseAbs().maxCoeff(), 1e-15);
    EXPECT_LT((L.rowwise().sum().array() - 1.0).abs().maxCoeff(), 1e-12);
    EXPECT_LT((L.colwise().sum().array() - 1.0).abs().maxCoeff(), 1e-12);
    const auto v = core::validate_combination_matrix(g, L, true);
    EXPECT_TRUE(v.ok()) << core::to_string(rule) << ": " << v.error;
  }
  const auto Lm = core::combination_matrix(g, core::CombinationRule::kMetropolis);
  const auto e = g.edges().front();
  EXPECT_DOUBLE_EQ(Lm(e.first, e.second), 1.0 / (1.0 + std::max(g.degree(e.first), g.degree(e.second))));
}

TEST(Topology, RandomGeometricGraphIsDeterministicAndFailsClearly) {
  const auto a = core::random_geometric_graph(30, 0.3, 8, 1000);
  const auto b = core::random_geometric_graph(30, 0.3, 8, 1000);
  EXPECT_EQ(a.edges(), b.edges());
  try {
    core::random_geometric_graph(50, 0.01, 1, 5);
    FAIL() << "a disconnected draw was accepted";
  } catch (const core::TopologyError& e) {
    EXPECT_NE(std::string(e.what()).find("in 5 attempts"), std::string::npos) << e.what();
  }
}

TEST(Topology, ValidatorRejectsEachBadMatrixWithItsOwnMessage) {
  const auto g = core::graph_from_edges(3, {{0, 1}, {1, 2}});
  const Eigen::MatrixXd good = core::combination_matrix(g, core::CombinationRule::kMetropolis);
  ASSERT_TRUE(core::validate_combination_matrix(g, good, true).ok());
  auto expect = [&](const core::Graph& gr, const Eigen::MatrixXd& L, const std::string& needle, bool exact = true) {
    const auto v = core::validate_combination_matrix(gr, L, exact);
    EXPECT_FALSE(v.ok()) << needle;
    EXPECT_NE(v.error.find(needle), std::string::npos) << "got: " << v.error;
  };
  expect(g, Eigen::MatrixXd::Identity(2, 2), "is 2x2 but the graph has 3 agents");
  Eigen::MatrixXd neg = good;
  neg(0, 0) = -0.1;
  neg(0, 1) = 1.1;
  neg(1, 0) = 1.1;
  expect(g, neg, "is negative");
  Eigen::MatrixXd off = good;
  off(0, 2) = off(2, 0) = 0.1;
  expect(g, off, "not neighbours");
  Eigen::MatrixXd zero_edge = good;
  zero_edge(0, 1) = zero_edge(1, 0) = 0.0;
  expect(g, zero_edge, "is 0 on an edge");
  Eigen::MatrixXd asym = good;
  asym(0, 1) += 0.1;
  expect(g, asym, "not symmetric");
  Eigen::MatrixXd sub = good * 0.9;
  expect(g, sub, "not doubly stochastic");
  const auto disc = core::graph_from_edges(4, {{0, 1}, {2, 3}});
  expect(disc, core::combination_matrix(disc, core::CombinationRule::kMetropolis), "not connected");
  const auto tri = core::graph_from_edges(3, {{0, 1}, {1, 2}, {0, 2}});
  Eigen::MatrixXd noself = Eigen::MatrixXd::Constant(3, 3, 0.5);
  noself.diagonal().setZero();
  expect(tri, noself, "self weight");
  const auto pair = core::graph_from_edges(2, {{0, 1}});
  Eigen::MatrixXd flip(2, 2);
  flip << 0, 1, 1, 0;
  expect(pair, flip, "(I+L)/2 is not positive definite");
  const auto avg = core::combination_matrix(g, core::CombinationRule::kAveraging);
  expect(g, avg, "not symmetric", false);
  EXPECT_THROW(core::graph_from_edges(3, {{0, 0}}), core::TopologyError);
  EXPECT_THROW(core::graph_from_edges(3, {{0, 1}, {1, 0}}), core::TopologyError);
  EXPECT_THROW(core::graph_from_edges(3, {{0, 3}}), core::TopologyError);
}

TEST(Topology, CombineWeightsUseHalfIPlusLForExactDiffusion) {
  const auto g = core::graph_from_edges(3, {{0, 1}, {1, 2}});
  const auto L = core::combination_matrix(g, core::CombinationRule::kMetropolis);
  const auto w = core::combine_weights(g, L, 1, true);
  ASSERT_EQ(w.ids, (std::vector<int>{0, 1, 2}));
  EXPECT_DOUBLE_EQ(w.weights[0], 0.5 * L(0, 1));
  EXPECT_DOUBLE_EQ(w.weights[1], 0.5 * (1 + L(1, 1)));
  const auto wl = core::combine_weights(g, L, 1, false);
  EXPECT_DOUBLE_EQ(wl.weights[1], L(1, 1));
  EXPECT_EQ(w.neighbours(), (std::vector<int>{0, 2}));
}

// ---- algorithms ---------------------------------------------------------------------------

namespace {
core::AlgorithmParams fd_params(double q) {
  core::AlgorithmParams p;
  p.kind = AlgorithmKind::kFastDiffusion;
  p.steps = {1.5e-7, 2e-7, 0.0};
  p.minibatch = 2;
  p.q = q;
  return p;
}
}  // namespace

TEST(FastDiffusion, SingleAgentReducesExactlyToAvrg) {
  const auto t = test::tiny_network(1, 20);
  const auto p = fd_params(0.02);
  auto agents = test::make_agents(t, p);
  // Reference single-agent AVRG on the saddle-point problem, written out independently of the
  // exact-diffusion machinery (same per-sample gradient and permutation stream).
  const auto& d = *t.data[0];
  const int N = d.size(), B = 2, J = N / B;
  core::Rng rng = core::Rng::stream(7, 0, core::StreamPurpose::kPermutation);
  std::vector<std::uint32_t> perm;
  std::vector<double> psi(6, 0.0), snap(6), g(6, 0.0), gn(6);
  for (int e = 0; e < 30; ++e) {
    rng.permutation(static_cast<std::size_t>(J), perm);
    snap = psi;
    std::fill(gn.begin(), gn.end(), 0.0);
    for (int i = 0; i < J; ++i) {
      const int j = static_cast<int>(perm[static_cast<std::size_t>(i)]);
      std::vector<double> full(6, 0.0), lin(6, 0.0), delta(6), v(6);
      for (int m = 0; m < 6; ++m) delta[static_cast<std::size_t>(m)] = psi[static_cast<std::size_t>(m)] - snap[static_cast<std::size_t>(m)];
      for (int l = j * B; l < (j + 1) * B; ++l) {
        core::kernels::add_beta(d, l, t.spec, psi.data(), full.data());
        if (e > 0) core::kernels::add_beta_linear(d, l, t.spec, delta.data(), lin.data());
      }
      for (std::size_t m = 0; m < 6; ++m) {
        v[m] = e == 0 ? full[m] * (1.0 / B) : g[m] + lin[m] * (1.0 / B);
        gn[m] += full[m] * (1.0 / N);
        psi[m] = psi[m] - (m < 3 ? p.q * p.steps.mu_theta : p.q * p.steps.mu_omega) * v[m];
      }
      test::lockstep_iteration(agents);
      ASSERT_EQ(test::hex(agents[0]->psi()), test::hex(psi)) << "epoch " << e << " iteration " << i;
    }
    g = gn;
  }
}

TEST(FastDiffusion, FullBatchIsExactDiffusionWithTheAmortizedGradient) {
  // B = N gives J = 1, so v = g^e + beta(psi_0^e) - beta(psi_0^e) = g^e: AVRG's amortized full
  // gradient, accumulated at the previous epoch's iterate (and the current one in epoch 0).
  // This is deterministic exact diffusion driven by a one-epoch-delayed full gradient.
  const auto t = test::tiny_network(4, 10);
  auto p = fd_params(0.002);
  p.minibatch = 10;
  auto agents = test::make_agents(t, p);
  const int K = 4;
  std::vector<Eigen::VectorXd> psi(K, Eigen::VectorXd::Zero(6)), adapt_prev = psi, prev_grad(K);
  Eigen::VectorXd mu(6);
  mu << Eigen::VectorXd::Constant(3, p.q * p.steps.mu_theta), Eigen::VectorXd::Constant(3, p.q * p.steps.mu_omega);
  const Eigen::MatrixXd Abar = 0.5 * (Eigen::MatrixXd::Identity(K, K) + t.L);
  for (int it = 0; it < 300; ++it) {
    std::vector<Eigen::VectorXd> phi(K);
    for (int k = 0; k < K; ++k) {
      const Eigen::VectorXd grad_now = core::full_gradient(*t.data[k], t.spec, psi[k]);
      const Eigen::VectorXd v = it == 0 ? grad_now : prev_grad[k];
      prev_grad[k] = grad_now;
      const Eigen::VectorXd adapt = psi[k] - mu.cwiseProduct(v);
      phi[k] = adapt + (psi[k] - adapt_prev[k]);
      adapt_prev[k] = adapt;
    }
    for (int k = 0; k < K; ++k) {
      psi[k].setZero();
      for (int n = 0; n < K; ++n) psi[k] += Abar(n, k) * phi[n];
    }
    test::lockstep_iteration(agents);
  }
  for (int k = 0; k < K; ++k) {
    const Eigen::Map<const Eigen::VectorXd> got(agents[k]->psi().data(), 6);
    EXPECT_LT((got - psi[k]).norm(), 1e-9 * (1 + psi[k].norm())) << "agent " << k;
  }
}

TEST(Algorithms, SameSeedSameBitsAndSaveRestoreContinuesBitIdentically) {
  const auto t = test::tiny_network(5, 20);
  for (auto kind : {AlgorithmKind::kFastDiffusion, AlgorithmKind::kGtd2, AlgorithmKind::kAlg2}) {
    auto p = fd_params(0.02);
    p.kind = kind;
    if (kind != AlgorithmKind::kFastDiffusion) p.steps.decay = 0.06;
    auto a = test::make_agents(t, p), b = test::make_agents(t, p);
    const int J = a[0]->iterations_per_epoch();
    // Stop mid-epoch: 3 epochs and 4 iterations.
    for (int i = 0; i < 3 * J + 4; ++i) {
      test::lockstep_iteration(a);
      test::lockstep_iteration(b);
    }
    std::vector<std::vector<std::uint8_t>> saved;
    for (auto& ag : b) saved.push_back(ag->save_state());
    auto c = test::make_agents(t, p);  // fresh objects, as after a restart
    for (std::size_t k = 0; k < c.size(); ++k) c[k]->restore_state(saved[k]);
    EXPECT_EQ(c[0]->epoch(), 3);
    EXPECT_EQ(c[0]->iteration(), 4);
    for (int i = 0; i < 5 * J + 3; ++i) {
      test::lockstep_iteration(a);
      test::lockstep_iteration(c);
    }
    for (std::size_t k = 0; k < a.size(); ++k)
      EXPECT_EQ(test::hex(a[k]->psi()), test::hex(c[k]->psi())) << core::to_string(kind) << " agent " << k;
  }
}

TEST(Algorithms, RestoreRejectsForeignOrCorruptState) {
  const auto t = test::tiny_network(3, 20);
  auto fd = test::make_agents(t, fd_params(0.02));
  auto p2 = fd_params(0.02);
  p2.kind = AlgorithmKind::kGtd2;
  auto gt = test::make_agents(t, p2);
  const auto s = fd[0]->save_state();
  EXPECT_THROW(gt[0]->restore_state(s), core::StateError);
  EXPECT_THROW(fd[1]->restore_state(s), core::StateError);
  auto truncated = s;
  truncated.resize(truncated.size() - 3);
  EXPECT_THROW(fd[0]->restore_state(truncated), core::StateError);
  auto bad = s;
  bad[0] ^= 0xff;
  EXPECT_THROW(fd[0]->restore_state(bad), core::StateError);
  fd[0]->local_step();
  EXPECT_THROW(fd[0]->save_state(), core::StateError);
}

TEST(Algorithms, StateMachineRejectsOutOfOrderCalls) {
  const auto t = test::tiny_network(3, 20);
  auto a = test::make_agents(t, fd_params(0.02));
  std::vector<const double*> none;
  EXPECT_THROW(a[0]->combine(none), core::InvalidArgument);
  a[0]->local_step();
  EXPECT_THROW(a[0]->local_step(), core::InvalidArgument);
  EXPECT_THROW(a[0]->combine(none), core::InvalidArgument);  // wrong neighbour count
}

TEST(Algorithms, MinibatchMustDivideN) {
  const auto t = test::tiny_network(2, 20);
  auto p = fd_params(0.5);
  p.minibatch = 3;
  try {
    test::make_agents(t, p);
    FAIL();
  } catch (const core::InvalidArgument& e) {
    EXPECT_NE(std::string(e.what()).find("B=3 does not divide N=20"), std::string::npos) << e.what();
  }
}

TEST(Algorithms, DivergenceIsATypedErrorNamingTheEpoch) {
  const auto t = test::tiny_network(4, 20);
  auto p = fd_params(1.0);  // q = 1 with these steps is far beyond stability
  auto a = test::make_agents(t, p);
  try {
    for (int i = 0; i < 10000; ++i) test::lockstep_iteration(a);
    FAIL() << "no divergence detected";
  } catch (const core::DivergenceError& e) {
    EXPECT_GE(e.epoch(), 0);
    EXPECT_NE(std::string(e.what()).find("epoch " + std::to_string(e.epoch())), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("reduce"), std::string::npos);
  }
}

TEST(FastDiffusion, ConvergesLinearlyToTheEmpiricalSaddlePointWhileBaselinesLag) {
  const auto t = test::tiny_network(8, 20);
  const double q = 0.02;
  const auto sp = network_saddle(t, q, 2);
  std::map<AlgorithmKind, double> err;
  std::vector<double> fd_curve;
  for (auto kind : {AlgorithmKind::kFastDiffusion, AlgorithmKind::kGtd2, AlgorithmKind::kAlg2}) {
    auto p = fd_params(q);
    p.kind = kind;
    if (kind == AlgorithmKind::kGtd2) p.steps = {3.75e-7, 5e-7, 0.06};
    if (kind == AlgorithmKind::kAlg2) p.steps = {5e-7, 5e-7, 0.06};
    auto a = test::make_agents(t, p);
    for (int e = 0; e < 1500; ++e) {
      for (int i = 0; i < a[0]->iterations_per_epoch(); ++i) test::lockstep_iteration(a);
      if (kind == AlgorithmKind::kFastDiffusion && (e + 1) % 300 == 0) {
        double s = 0;
        for (auto& ag : a) s += (ag->theta() - sp.theta).squaredNorm();
        fd_curve.push_back(s / a.size());
      }
    }
    double s = 0;
    for (auto& ag : a) s += (ag->theta() - sp.theta).squaredNorm();
    err[kind] = s / a.size();
  }
  // Linear: every 300 epochs the error shrinks by at least a constant factor.
  for (std::size_t i = 1; i < fd_curve.size(); ++i) EXPECT_LT(fd_curve[i], 0.2 * fd_curve[i - 1]) << i;
  EXPECT_LT(err[AlgorithmKind::kFastDiffusion], 1e-7 * sp.theta.squaredNorm());
  EXPECT_GT(err[AlgorithmKind::kGtd2], 100 * err[AlgorithmKind::kFastDiffusion]);
  EXPECT_GT(err[AlgorithmKind::kAlg2], 100 * err[AlgorithmKind::kFastDiffusion]);
}
