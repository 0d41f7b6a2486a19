#pragma once
// Per-agent algorithms as pull-style state machines.
//
// One iteration of agent k is always:
//     const std::vector<double>& v = alg.local_step();   // the vector to send to neighbours
//     ... deliver v to every neighbour, receive theirs for the same (epoch, iteration) ...
//     alg.combine(neighbour_vectors);                   // ascending neighbour id
// The simulator and the DDS agent both drive exactly this object; only who delivers the
// vectors differs. Nothing here does I/O, logging or threading.
#include <Eigen/Dense>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "fdpe/core/problem.hpp"
#include "fdpe/core/rng.hpp"
#include "fdpe/core/topology.hpp"

namespace fdpe::core {

enum class AlgorithmKind : std::uint8_t { kFastDiffusion = 1, kGtd2 = 2, kAlg2 = 3 };
AlgorithmKind parse_algorithm_kind(const std::string& s);  ///< fast_diffusion | gtd2 | alg2
std::string to_string(AlgorithmKind k);

/// mu(e) = mu0 / (1 + decay * e) for each block.
struct StepSchedule {
  double mu_theta = 0.0;
  double mu_omega = 0.0;
  double decay = 0.0;
  double theta_at(std::int64_t epoch) const { return mu_theta / (1.0 + decay * static_cast<double>(epoch)); }
  double omega_at(std::int64_t epoch) const { return mu_omega / (1.0 + decay * static_cast<double>(epoch)); }
};

enum class InitialPoint { kZeros, kRandom };

struct AlgorithmParams {
  AlgorithmKind kind = AlgorithmKind::kFastDiffusion;
  StepSchedule steps;
  int minibatch = 2;          ///< B; must divide N (used when iterations is 0)
  /// J, the minibatches per epoch, the same for every agent; 0 = N / minibatch. With J given the
  /// agent's N samples split into J minibatches of floor(N/J) or floor(N/J) + 1 (core::Minibatches).
  int iterations = 0;
  double q = 0.0;             ///< q_k, the agent's step scaling (default 1/K, chosen by the caller)
  InitialPoint init = InitialPoint::kZeros;
  double init_scale = 1.0;    ///< std of the random initial point
  double divergence_norm = 1e8;  ///< ||psi||_inf above this at an epoch end is divergence
};

/// The weights an agent uses, already including the (I+L)/2 transform where the algorithm needs it.
/// Fast Diffusion requires symmetric L (see validate_combination_matrix); the caller checks.
class AgentAlgorithm {
 public:
  virtual ~AgentAlgorithm() = default;
  AgentAlgorithm(const AgentAlgorithm&) = delete;
  AgentAlgorithm& operator=(const AgentAlgorithm&) = delete;

  /// Local part of iteration (epoch(), iteration()). Returns the 2M vector to send; the reference
  /// stays valid until the next call of local_step. Throws InvalidArgument if called twice
  /// without combine in between.
  const std::vector<double>& local_step() { return (this->*local_part_)(); }

  /// Completes the iteration with the neighbours' vectors for the same (epoch, iteration):
  /// nbr[i] points to the 2M doubles of neighbours()[i]. The weighted sum runs in ascending
  /// agent id with the agent's own vector at its place. Advances iteration/epoch. Throws
  /// DivergenceError at an epoch end when psi is non-finite or above divergence_norm.
  void combine(const std::vector<const double*>& nbr) { (this->*combine_part_)(nbr); }

  int agent() const { return agent_; }
  AlgorithmKind kind() const { return params_.kind; }
  std::int64_t epoch() const { return epoch_; }
  int iteration() const { return iteration_; }
  int iterations_per_epoch() const { return J_; }
  int dim() const { return 2 * M_; }  ///< length of psi and of every message
  const std::vector<int>& neighbours() const { return neighbours_; }
  const CombineWeights& weights() const { return weights_; }
  const AlgorithmParams& params() const { return params_; }
  /// True between local_step and combine.
  bool mid_iteration() const { return mid_; }

  /// Current iterate psi = [theta; omega].
  const std::vector<double>& psi() const { return psi_; }
  Eigen::Map<const Eigen::VectorXd> theta() const { return {psi_.data(), M_}; }
  Eigen::Map<const Eigen::VectorXd> omega() const { return {psi_.data() + M_, M_}; }

  /// Full state, O(1) in N except the permutation (J entries). Only between iterations.
  std::vector<std::uint8_t> save_state() const;
  /// Restores a state saved by the same algorithm kind, agent and dimensions; throws StateError.
  void restore_state(const std::vector<std::uint8_t>& bytes);
  /// The (epoch, iteration) a save_state() holds, read from its header without restoring it
  /// (for logs: where a restart resumes). Throws StateError when the bytes are not a state.
  static std::pair<std::int64_t, int> saved_round(const std::vector<std::uint8_t>& bytes);

 protected:
  AgentAlgorithm(int agent, std::shared_ptr<const LocalDataset> data, ProblemSpec spec, AlgorithmParams params,
                 CombineWeights weights, std::uint64_t seed);

  /// Named state vectors beyond psi, for serialisation (each 2M doubles).
  virtual std::vector<std::vector<double>*> extra_state() = 0;

  // The hot path is templated on the feature dimension FM (kernels.hpp: FM = 3 fixes M at
  // compile time, FM = 0 reads it at run time; same bits either way) and on U. Each algorithm
  // has a local part local_t<FM, U>() and a combine part combine_t<FM, U>(nbr), each a complete
  // local_step() / combine() for one (FM, U); its constructor selects the instantiation for this
  // agent's (M, U) once with select_parts, and local_step() and combine() just call it.
  using LocalPart = const std::vector<double>& (AgentAlgorithm::*)();
  using CombinePart = void (AgentAlgorithm::*)(const std::vector<const double*>&);
  /// pick(Dim<FM>, Reg<U>) returns the derived class's (local_t, combine_t) pair for (FM, U).
  template <typename Pick>
  void select_parts(Pick pick);
  /// The state machine around the parts: every local part starts with begin_local (call order;
  /// the epoch's permutation and steps at iteration 0), every combine part with begin_combine
  /// (call order, neighbour count) and ends with advance.
  void begin_local();
  void begin_combine(const std::vector<const double*>& nbr) const;
  /// The first sample and the size of this iteration's minibatch sigma(i) (core::Minibatches).
  int first_sample() const {
    const int j = static_cast<int>(perm_[static_cast<std::size_t>(iteration_)]);
    return j * B_ + (j < extra_ ? j : extra_);
  }
  int batch_size() const { return B_ + (static_cast<int>(perm_[static_cast<std::size_t>(iteration_)]) < extra_ ? 1 : 0); }
  /// out = sum_i w_i * vec_i over ids in ascending order; own vector is `own`.
  template <int FM>
  void weighted_sum(const double* own, const std::vector<const double*>& nbr, double* out);
  /// iteration += 1, epoch rolls over after J; runs the divergence check at the roll-over.
  void advance();
  void check_divergence() const;
  /// steps_ for the current epoch, once per epoch (the divisions are not free).
  void refresh_steps();

  int agent_;
  int M_;
  int N_;
  int J_;
  int B_;          ///< floor(N / J): every minibatch's size, or the smaller of the two
  int extra_ = 0;  ///< N mod J: the first extra_ minibatches hold B_ + 1 samples
  std::shared_ptr<const LocalDataset> data_;
  ProblemSpec spec_;
  AlgorithmParams params_;
  CombineWeights weights_;
  std::vector<int> neighbours_;
  std::size_t self_pos_ = 0;  ///< index of the agent itself in weights_.ids
  double inv_B_ = 0.0, inv_N_ = 0.0;  ///< 1 / (N / J) (the samples' weight in a minibatch) and 1 / N
  Rng perm_rng_;
  std::vector<std::uint32_t> perm_;
  std::int64_t epoch_ = 0;
  int iteration_ = 0;
  bool mid_ = false;
  std::vector<double> psi_;
  std::vector<double> out_;  ///< the vector returned by local_step
  std::vector<double> steps_;  ///< q_k mu(epoch) for each entry of psi, see refresh_steps
  std::vector<double> tmp_;    ///< scratch, 2M (FM = 0 only)
  std::vector<double> work_;   ///< kernel scratch, 10M (FM = 0 only)
  LocalPart local_part_ = nullptr;
  CombinePart combine_part_ = nullptr;
};

/// Fast Diffusion for Policy Evaluation (Algorithm 1): exact diffusion over (I+L)/2 with AVRG.
/// weights must come from combine_weights(..., exact_diffusion=true).
class FastDiffusion final : public AgentAlgorithm {
 public:
  FastDiffusion(int agent, std::shared_ptr<const LocalDataset> data, ProblemSpec spec, AlgorithmParams params,
                CombineWeights weights, std::uint64_t seed);

 private:
  std::vector<std::vector<double>*> extra_state() override;
  template <int FM, Regulariser U>
  const std::vector<double>& local_t();
  template <int FM, Regulariser U>
  void combine_t(const std::vector<const double*>& nbr);
  std::vector<double> psi_adapt_prev_, snapshot_, g_, g_next_;
  std::vector<double> v_, delta_;  ///< scratch, 2M each (FM = 0 only)
};

/// Diffusion GTD2 (Macua et al. 2015): adapt-then-combine on both theta and omega, with L.
class DiffusionGtd2 final : public AgentAlgorithm {
 public:
  DiffusionGtd2(int agent, std::shared_ptr<const LocalDataset> data, ProblemSpec spec, AlgorithmParams params,
                CombineWeights weights, std::uint64_t seed);

 private:
  std::vector<std::vector<double>*> extra_state() override { return {}; }
  template <int FM, Regulariser U>
  const std::vector<double>& local_t();
  template <int FM, Regulariser U>
  void combine_t(const std::vector<const double*>& nbr);
};

/// ALG2 (Stankovic & Stankovic 2016): consensus with L, then a local gradient step.
class Alg2 final : public AgentAlgorithm {
 public:
  Alg2(int agent, std::shared_ptr<const LocalDataset> data, ProblemSpec spec, AlgorithmParams params,
       CombineWeights weights, std::uint64_t seed);

 private:
  std::vector<std::vector<double>*> extra_state() override { return {}; }
  template <int FM, Regulariser U>
  const std::vector<double>& local_t();
  template <int FM, Regulariser U>
  void combine_t(const std::vector<const double*>& nbr);
};

/// True when the kind combines with (I+L)/2 (exact diffusion) rather than with L.
bool uses_exact_diffusion(AlgorithmKind k);

/// Builds agent k's algorithm for the network (graph, L): derives its CombineWeights with the
/// transform the kind needs. Throws InvalidArgument when params.iterations is 0 and B does not
/// divide N, or when N < params.iterations.
std::unique_ptr<AgentAlgorithm> make_agent_algorithm(int agent, std::shared_ptr<const LocalDataset> data,
                                                     const ProblemSpec& spec, const AlgorithmParams& params,
                                                     const Graph& graph, const Eigen::MatrixXd& L,
                                                     std::uint64_t seed);

}  // namespace fdpe::core
