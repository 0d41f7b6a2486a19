#pragma once
// `mu_theta: auto` / `mu_omega: auto` for Fast Diffusion (docs/algorithm.md, "Step sizes that
// need no tuning"). Each agent finds, on its own data, the largest steps at which its own
// incremental epoch map is still stable (local: no communication); the network takes the
// smallest of them (a min-consensus, exact, so every agent and the simulator hold the same
// bits); the steps are a fixed fraction of that edge. Pure computation: no I/O here.
#include <limits>

#include "fdpe/core/problem.hpp"

namespace fdpe::core {

/// The largest curvature of one agent's minibatches, per block of psi = [theta; omega]. With
/// minibatch j's sample-weighted means A_j, C_j, U_j (the J fixed minibatches of
/// core::Minibatches, each sample weighing J / N as in the algorithms):
///   omega = max_j lambda_max(C_j)                        the omega block's own curvature
///   theta = max_j lambda_max(A_j^T C_j^+ A_j) + eta lambda_max(U_j)  theta's, once omega has followed
/// omega's exactly and theta's Schur part exactly, in the minibatch's B x B sample space; with
/// U = C the sum is an upper bound of lambda_max(A_j^T C_j^+ A_j + eta U_j) (equal for U = I).
/// They bracket the edge search, and 1 / theta bounds theta's edge from below.
struct Curvature {
  double theta = 0.0;
  double omega = 0.0;
};
Curvature local_curvature(const LocalDataset& data, const ProblemSpec& spec, int iterations);

/// Effective per-iteration steps s = q * mu, per block.
struct BlockSteps {
  double theta = 0.0;
  double omega = 0.0;
};

/// The edge of stability of one agent's own incremental epoch map
///     e <- (I - S G_j) e  for the minibatches j = 0 .. J-1 in order,  S = diag(s_theta I, s_omega I),
/// (the error dynamics of one epoch of local steps, without the network and without the
/// variance-reduction terms). omega: the largest s_omega (theta frozen) whose map has spectral
/// radius <= 1; theta: the larger of 1 / Curvature::theta and the largest s_theta whose map,
/// with s_omega = kOmegaFraction * omega's edge, has radius <= 1 (docs/algorithm.md says why). Each is
/// found by bisection in log scale (kEdgeBisections halvings of [2^-10, 2^10] / curvature), the
/// radius by kEdgePowerIterations power iterations from a fixed start, with only +, *, / and
/// sqrt (correctly rounded in IEEE arithmetic, no libm transcendental); the bracket comes from
/// Eigen's symmetric eigensolver on B x B matrices. Deterministic. `iterations` is J, the
/// minibatches per epoch; throws InvalidArgument unless 1 <= J <= data.size().
/// A block with zero curvature (no data moves it) has the edge kNoEdge.
inline constexpr double kNoEdge = std::numeric_limits<double>::max();
BlockSteps local_step_edges(const LocalDataset& data, const ProblemSpec& spec, int iterations);

/// Entry-wise minimum: what the network agrees on.
BlockSteps min(const BlockSteps& a, const BlockSteps& b);

/// The fractions of the network's edges that `auto` uses (docs/algorithm.md says why).
inline constexpr double kOmegaFraction = 0.5;
inline constexpr double kThetaFraction = 0.25;
inline constexpr int kEdgeBisections = 12;
inline constexpr int kEdgePowerIterations = 24;

/// mu_theta, mu_omega for the network's edges (min over agents) and the agents' common q:
/// mu = fraction * edge / q. Throws InvalidArgument when an edge is kNoEdge, not finite or not
/// positive (no agent's data has curvature in that block).
BlockSteps auto_steps(const BlockSteps& network_edges, double q);

}  // namespace fdpe::core
