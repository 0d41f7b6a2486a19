// The auto-step rule (core/step_rule.hpp): the minibatch curvatures against dense algebra, the
// edge of stability against closed forms, and the steps derived from the edges.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <array>
#include <cmath>
#include <limits>

#include "fdpe/core/errors.hpp"
#include "fdpe/core/rng.hpp"
#include "fdpe/core/step_rule.hpp"

using namespace fdpe::core;

namespace {

LocalDataset random_dataset(int N, int M, std::uint64_t seed, double xi_spread) {
  Rng rng(seed);
  LocalDataset d;
  d.M = M;
  d.gamma = 0.9;
  for (int n = 0; n < N; ++n) {
    for (int i = 0; i < M; ++i) d.x.push_back(rng.normal());
    for (int i = 0; i < M; ++i) d.x_next.push_back(rng.normal());
    d.r.push_back(rng.normal());
    d.xi.push_back(std::exp(xi_spread * rng.normal()));
  }
  d.finalize();
  return d;
}

/// N copies of one transition (x, x', r), xi = 1, gamma 0.5, M = 2.
LocalDataset identical_samples(int N, std::array<double, 2> x, std::array<double, 2> x_next, double r) {
  LocalDataset d;
  d.M = 2;
  d.gamma = 0.5;
  for (int n = 0; n < N; ++n) {
    d.x.insert(d.x.end(), x.begin(), x.end());
    d.x_next.insert(d.x_next.end(), x_next.begin(), x_next.end());
    d.r.push_back(r);
    d.xi.push_back(1.0);
  }
  d.finalize();
  return d;
}

Eigen::MatrixXd rows(const std::vector<double>& v, int first, int count, int M) {
  Eigen::MatrixXd X(count, M);
  for (int l = 0; l < count; ++l)
    for (int i = 0; i < M; ++i) X(l, i) = v[static_cast<std::size_t>((first + l) * M + i)];
  return X;
}

}  // namespace

TEST(StepRule, CurvatureIsTheLargestMinibatchEigenvalueOfCAndOfTheSchurComplement) {
  // N = 12 in J = 12, 6, 4 minibatches (B = 1, 2, 3), and N = 13 in J = 4 (ragged: 4, 3, 3, 3
  // samples, each weighing J / N).
  for (const auto& [N, J] : std::vector<std::pair<int, int>>{{12, 12}, {12, 6}, {12, 4}, {13, 4}}) {
    for (Regulariser U : {Regulariser::kIdentity, Regulariser::kC}) {
      const int M = 4;
      const LocalDataset d = random_dataset(N, M, 7 + static_cast<std::uint64_t>(N / J), 0.5);
      ProblemSpec spec;
      spec.eta = 0.3;
      spec.U = U;
      const Minibatches mb(N, J);
      const double w = static_cast<double>(J) / N;
      double want_c = 0.0, want_t = 0.0;
      for (int j = 0; j < J; ++j) {
        // Dense M x M sample-weighted means of minibatch j.
        const int first = mb.first(j), B = mb.size(j);
        const Eigen::MatrixXd X = rows(d.x, first, B, M), D = rows(d.d, first, B, M);
        Eigen::MatrixXd A = Eigen::MatrixXd::Zero(M, M), C = Eigen::MatrixXd::Zero(M, M);
        for (int l = 0; l < B; ++l) {
          const double xi = d.xi[static_cast<std::size_t>(first + l)];
          A += w * xi * X.row(l).transpose() * D.row(l);
          C += w * X.row(l).transpose() * X.row(l);
        }
        const Eigen::MatrixXd Cp = C.completeOrthogonalDecomposition().pseudoInverse();
        const Eigen::MatrixXd Uj = U == Regulariser::kIdentity ? Eigen::MatrixXd::Identity(M, M) : C;
        const Eigen::MatrixXd S = A.transpose() * Cp * A;
        const double c = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(C).eigenvalues().maxCoeff();
        const double s = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>((S + S.transpose()) / 2).eigenvalues().maxCoeff();
        const double u = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(Uj).eigenvalues().maxCoeff();
        want_c = std::max(want_c, c);
        want_t = std::max(want_t, s + spec.eta * u);
      }
      const Curvature got = local_curvature(d, spec, J);
      EXPECT_NEAR(got.omega, want_c, 1e-10 * want_c) << "N=" << N << " J=" << J;
      EXPECT_NEAR(got.theta, want_t, 1e-9 * want_t) << "N=" << N << " J=" << J;
    }
  }
}

TEST(StepRule, TheOmegaEdgeOfIdenticalSamplesIsTwoOverTheirCurvature) {
  // Every sample the same x: each step multiplies omega's error along x by (1 - s |x|^2), so the
  // epoch map is stable up to s = 2 / |x|^2 exactly. The bisection returns a stable step just
  // below it (its resolution is 20 octaves / 2^12).
  const LocalDataset d = identical_samples(8, {3.0, 4.0}, {1.0, -1.0}, 1.0);
  const BlockSteps e = local_step_edges(d, ProblemSpec{}, 4);
  EXPECT_LE(e.omega * 25.0, 2.0);
  EXPECT_GT(e.omega * 25.0, 2.0 * std::pow(2.0, -20.0 / 4096.0) * 0.999);
  // theta's edge is at least 1 / its curvature (here |d|^2 = |x - 0.5 x'|^2 = 2.5^2 + 4.5^2,
  // plus eta): the rule's lower bound.
  const Curvature cv = local_curvature(d, ProblemSpec{}, 4);
  EXPECT_NEAR(cv.theta, 2.5 * 2.5 + 4.5 * 4.5 + ProblemSpec{}.eta, 1e-9);
  EXPECT_GE(e.theta, 1.0 / cv.theta);
  EXPECT_TRUE(std::isfinite(e.theta));
}

TEST(StepRule, EdgesAreStableStepsAndTwiceThemAreNot) {
  // The property the rule rests on, checked by running the map itself: at the edge the error of
  // the omega block stays bounded; at twice the edge it grows.
  const LocalDataset d = random_dataset(40, 3, 11, 0.3);
  ProblemSpec spec;
  const BlockSteps e = local_step_edges(d, spec, 20);
  auto run = [&](double so) {
    std::vector<double> err(6, 0.0), g(6);
    err[3] = err[4] = err[5] = 1.0;
    for (int epoch = 0; epoch < 200; ++epoch)
      for (int j = 0; j < 20; ++j) {
        std::fill(g.begin(), g.end(), 0.0);
        for (int l = 0; l < 2; ++l) kernels::add_beta_linear(d, 2 * j + l, spec, err.data(), g.data());
        for (int i = 3; i < 6; ++i) err[static_cast<std::size_t>(i)] -= so * g[static_cast<std::size_t>(i)] / 2;
      }
    return std::sqrt(err[3] * err[3] + err[4] * err[4] + err[5] * err[5]);
  };
  EXPECT_LT(run(e.omega), 10.0);
  const double twice = run(2.0 * e.omega);
  EXPECT_TRUE(!std::isfinite(twice) || twice > 1e3) << twice;  // it grew, possibly past the doubles
}

TEST(StepRule, AutoStepsAreFixedFractionsOfTheNetworksEdgesOverQ) {
  const BlockSteps edges{0.8, 0.2};
  const BlockSteps mu = auto_steps(edges, 0.1);
  EXPECT_DOUBLE_EQ(mu.theta, kThetaFraction * 0.8 / 0.1);
  EXPECT_DOUBLE_EQ(mu.omega, kOmegaFraction * 0.2 / 0.1);
  const BlockSteps m = min(BlockSteps{1.0, 0.1}, BlockSteps{0.5, 0.3});
  EXPECT_EQ(m.theta, 0.5);
  EXPECT_EQ(m.omega, 0.1);
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_THROW(auto_steps(BlockSteps{inf, 0.2}, 0.1), InvalidArgument);
  EXPECT_THROW(auto_steps(BlockSteps{0.8, 0.2}, 0.0), InvalidArgument);
  EXPECT_THROW(auto_steps(BlockSteps{-0.8, 0.2}, 0.1), InvalidArgument);
  EXPECT_THROW(auto_steps(BlockSteps{0.8, 0.0}, 0.1), InvalidArgument);
}

TEST(StepRule, AnAllZeroDatasetHasNoEdgeAndMoreMinibatchesThanSamplesAreRefused) {
  const LocalDataset d = identical_samples(4, {0.0, 0.0}, {0.0, 0.0}, 0.0);
  ProblemSpec spec;
  spec.U = Regulariser::kC;
  const BlockSteps e = local_step_edges(d, spec, 2);
  EXPECT_EQ(e.omega, kNoEdge);  // finite, so that it can travel in the agreement rounds
  EXPECT_EQ(e.theta, kNoEdge);
  EXPECT_THROW(auto_steps(e, 0.1), InvalidArgument);
  EXPECT_THROW(local_step_edges(d, spec, 5), InvalidArgument);
  EXPECT_THROW(local_step_edges(d, spec, 0), InvalidArgument);
}
