#include "fdpe/core/algorithm.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "fdpe/core/errors.hpp"
#include "kernels.hpp"

namespace fdpe::core {

DivergenceError::DivergenceError(int agent, std::int64_t epoch, double norm, const std::string& algorithm)
    : Error(algorithm + " diverged at agent " + std::to_string(agent) + ", epoch " + std::to_string(epoch) +
            " (|psi|_inf = " + std::to_string(norm) +
            "): reduce the step sizes (mu_theta, mu_omega) or algorithm.q"),
      agent_(agent),
      epoch_(epoch),
      norm_(norm) {}

AlgorithmKind parse_algorithm_kind(const std::string& s) {
  if (s == "fast_diffusion") return AlgorithmKind::kFastDiffusion;
  if (s == "gtd2") return AlgorithmKind::kGtd2;
  if (s == "alg2") return AlgorithmKind::kAlg2;
  throw InvalidArgument("unknown algorithm '" + s + "' (expected fast_diffusion, gtd2 or alg2)");
}

std::string to_string(AlgorithmKind k) {
  switch (k) {
    case AlgorithmKind::kFastDiffusion: return "fast_diffusion";
    case AlgorithmKind::kGtd2: return "gtd2";
    case AlgorithmKind::kAlg2: return "alg2";
  }
  return "?";
}

bool uses_exact_diffusion(AlgorithmKind k) { return k == AlgorithmKind::kFastDiffusion; }

AgentAlgorithm::AgentAlgorithm(int agent, std::shared_ptr<const LocalDataset> data, ProblemSpec spec,
                               AlgorithmParams params, CombineWeights weights, std::uint64_t seed)
    : agent_(agent),
      M_(data ? data->M : 0),
      N_(data ? data->size() : 0),
      J_(0),
      B_(params.minibatch),
      data_(std::move(data)),
      spec_(std::move(spec)),
      params_(params),
      weights_(std::move(weights)),
      perm_rng_(Rng::stream(seed, agent, StreamPurpose::kPermutation)) {
  const std::string who = "agent " + std::to_string(agent) + ": ";
  ensure(data_ != nullptr && M_ > 0 && N_ > 0, who + "empty dataset");
  ensure(data_->packed.size() == static_cast<std::size_t>(N_) * static_cast<std::size_t>(data_->stride()), who + "dataset not finalized");
  ensure(B_ > 0 && N_ % B_ == 0, who + "minibatch size B=" + std::to_string(B_) + " does not divide N=" +
                                     std::to_string(N_));
  ensure(spec_.theta_prior.size() == M_, who + "theta_prior has " + std::to_string(spec_.theta_prior.size()) +
                                             " entries, expected " + std::to_string(M_));
  ensure(params_.q > 0.0 && std::isfinite(params_.q), who + "q must be > 0");
  ensure(weights_.self == agent && weights_.ids.size() == weights_.weights.size() &&
             std::is_sorted(weights_.ids.begin(), weights_.ids.end()) &&
             std::count(weights_.ids.begin(), weights_.ids.end(), agent) == 1,
         who + "combine weights must list ascending ids including the agent itself once");
  J_ = N_ / B_;
  inv_B_ = 1.0 / B_;
  inv_N_ = 1.0 / N_;
  neighbours_ = weights_.neighbours();
  self_pos_ = static_cast<std::size_t>(std::find(weights_.ids.begin(), weights_.ids.end(), agent) - weights_.ids.begin());
  const std::size_t n2 = static_cast<std::size_t>(2 * M_);
  psi_.assign(n2, 0.0);
  out_.assign(n2, 0.0);
  tmp_.assign(n2, 0.0);
  if (params_.init == InitialPoint::kRandom) {
    Rng init = Rng::stream(seed, agent, StreamPurpose::kInitialPoint);
    for (double& p : psi_) p = init.normal(0.0, params_.init_scale);
  }
}

template <int FM>
void AgentAlgorithm::minibatch_gradient_t(int j, const double* at, double* out) const {
  const int n2 = 2 * (FM > 0 ? FM : M_);
  for (int i = 0; i < n2; ++i) out[i] = 0.0;
  for (int l = j * B_; l < (j + 1) * B_; ++l) detail::add_beta<FM>(*data_, l, spec_, at, out);
  const double invB = inv_B_;
  for (int i = 0; i < n2; ++i) out[i] *= invB;
}

void AgentAlgorithm::minibatch_gradient(int j, const double* at, double* out) const {
  if (M_ == 3)
    minibatch_gradient_t<3>(j, at, out);
  else
    minibatch_gradient_t<0>(j, at, out);
}

template <int FM>
void AgentAlgorithm::weighted_sum_t(const double* own, const std::vector<const double*>& nbr, double* out) const {
  // Ascending agent id, the agent's own vector at its place: the order is part of the contract
  // (simulator and DDS swarm agree bit for bit because they both sum exactly like this).
  const int n2 = 2 * (FM > 0 ? FM : M_);
  const std::size_t count = weights_.ids.size();
  const double* w = weights_.weights.data();
  auto vec = [&](std::size_t i) { return i < self_pos_ ? nbr[i] : (i == self_pos_ ? own : nbr[i - 1]); };
  // Accumulate in a local array so that the fixed-size case stays in registers.
  constexpr int kLocal = FM > 0 ? 2 * FM : 1;
  double local[kLocal];
  double* acc = FM > 0 ? local : out;
  const double* v0 = vec(0);
  for (int m = 0; m < n2; ++m) acc[m] = w[0] * v0[m];
  for (std::size_t i = 1; i < count; ++i) {
    const double* v = vec(i);
    const double wi = w[i];
    for (int m = 0; m < n2; ++m) acc[m] += wi * v[m];
  }
  if (FM > 0)
    for (int m = 0; m < n2; ++m) out[m] = acc[m];
}

void AgentAlgorithm::weighted_sum(const double* own, const std::vector<const double*>& nbr, double* out) const {
  if (M_ == 3)
    weighted_sum_t<3>(own, nbr, out);
  else
    weighted_sum_t<0>(own, nbr, out);
}

void AgentAlgorithm::refresh_steps() {
  step_epoch_ = epoch_;
  step_theta_ = params_.q * params_.steps.theta_at(epoch_);
  step_omega_ = params_.q * params_.steps.omega_at(epoch_);
}

void AgentAlgorithm::enter_local() {
  if (mid_)
    throw InvalidArgument("agent " + std::to_string(agent_) + ": local_step called twice without combine");
  mid_ = true;
  if (iteration_ == 0) perm_rng_.permutation(static_cast<std::size_t>(J_), perm_);
}

void AgentAlgorithm::enter_combine(const std::vector<const double*>& nbr) {
  if (!mid_) throw InvalidArgument("agent " + std::to_string(agent_) + ": combine called before local_step");
  if (nbr.size() != neighbours_.size())
    throw InvalidArgument("agent " + std::to_string(agent_) + ": combine got " + std::to_string(nbr.size()) +
                          " vectors for " + std::to_string(neighbours_.size()) + " neighbours");
}

bool AgentAlgorithm::advance() {
  mid_ = false;
  if (++iteration_ < J_) return false;
  iteration_ = 0;
  ++epoch_;
  check_divergence();
  return true;
}

void AgentAlgorithm::check_divergence() const {
  double norm = 0.0;
  bool finite = true;
  for (double p : psi_) {
    finite = finite && std::isfinite(p);
    norm = std::max(norm, std::abs(p));
  }
  if (!finite || norm > params_.divergence_norm)
    throw DivergenceError(agent_, epoch_ - 1, finite ? norm : INFINITY, to_string(params_.kind));
}

// ---- Fast Diffusion -------------------------------------------------------------------------

FastDiffusion::FastDiffusion(int agent, std::shared_ptr<const LocalDataset> data, ProblemSpec spec,
                             AlgorithmParams params, CombineWeights weights, std::uint64_t seed)
    : AgentAlgorithm(agent, std::move(data), std::move(spec), params, std::move(weights), seed) {
  const std::size_t n2 = static_cast<std::size_t>(2 * M_);
  psi_adapt_prev_ = psi_;  // psi^adapt_{-1} = psi_0: the first correction is then zero
  snapshot_.assign(n2, 0.0);
  g_.assign(n2, 0.0);
  g_next_.assign(n2, 0.0);
  v_.assign(n2, 0.0);
  delta_.assign(n2, 0.0);
}

std::vector<std::vector<double>*> FastDiffusion::extra_state() {
  return {&psi_adapt_prev_, &snapshot_, &g_, &g_next_};
}

const std::vector<double>& FastDiffusion::local_step() {
  enter_local();
  if (M_ == 3)
    local_step_t<3>();
  else
    local_step_t<0>();
  return out_;
}

template <int FM>
void FastDiffusion::local_step_t() {
  const int M = FM > 0 ? FM : M_, n2 = 2 * M;
  double* psi = psi_.data();
  double* prev = psi_adapt_prev_.data();
  double* snap = snapshot_.data();
  double* g = g_.data();
  double* gn = g_next_.data();
  // Scratch lives on the stack when M is fixed, so the compiler can keep it in registers.
  constexpr int kLocal = FM > 0 ? 2 * FM : 1;
  double v_local[kLocal], full_local[kLocal], dl_local[kLocal];
  double* v = FM > 0 ? v_local : v_.data();
  double* full = FM > 0 ? full_local : tmp_.data();
  double* dl = FM > 0 ? dl_local : delta_.data();
  double* out = out_.data();
  if (iteration_ == 0) {
    for (int m = 0; m < n2; ++m) {
      snap[m] = psi[m];
      gn[m] = 0.0;
    }
  }
  const int j = static_cast<int>(perm_[static_cast<std::size_t>(iteration_)]);
  // full = sum_l beta_l(psi_i); v = sum_l G_l (psi_i - psi_0^e) (= beta_l(psi_i) - beta_l(psi_0^e)).
  for (int m = 0; m < n2; ++m) {
    full[m] = 0.0;
    v[m] = 0.0;
    dl[m] = psi[m] - snap[m];
  }
  if (epoch_ > 0) {
    for (int l = j * B_; l < (j + 1) * B_; ++l) detail::add_beta_and_linear<FM>(*data_, l, spec_, psi, dl, full, v);
  } else {
    for (int l = j * B_; l < (j + 1) * B_; ++l) detail::add_beta<FM>(*data_, l, spec_, psi, full);
  }
  const double invB = inv_B_, invN = inv_N_;
  if (epoch_ == 0) {
    for (int m = 0; m < n2; ++m) v[m] = full[m] * invB;
  } else {
    for (int m = 0; m < n2; ++m) v[m] = g[m] + v[m] * invB;
  }
  for (int m = 0; m < n2; ++m) gn[m] += full[m] * invN;
  const double st = step_theta(), so = step_omega();
  for (int m = 0; m < n2; ++m) {
    const double adapt = psi[m] - (m < M ? st : so) * v[m];
    out[m] = adapt + (psi[m] - prev[m]);  // correct: phi = adapt + (psi - adapt_prev)
    prev[m] = adapt;
  }
}

void FastDiffusion::combine(const std::vector<const double*>& nbr) {
  enter_combine(nbr);
  weighted_sum(out_.data(), nbr, psi_.data());
  if (iteration_ + 1 == J_) g_.swap(g_next_);  // the epoch's amortized gradient becomes g^{e+1}
  advance();
}

// ---- Diffusion GTD2 -------------------------------------------------------------------------

DiffusionGtd2::DiffusionGtd2(int agent, std::shared_ptr<const LocalDataset> data, ProblemSpec spec,
                             AlgorithmParams params, CombineWeights weights, std::uint64_t seed)
    : AgentAlgorithm(agent, std::move(data), std::move(spec), params, std::move(weights), seed) {}

const std::vector<double>& DiffusionGtd2::local_step() {
  enter_local();
  const int j = static_cast<int>(perm_[static_cast<std::size_t>(iteration_)]);
  minibatch_gradient(j, psi_.data(), tmp_.data());
  const double st = step_theta(), so = step_omega();
  const std::size_t M = static_cast<std::size_t>(M_), n2 = 2 * M;
  for (std::size_t m = 0; m < n2; ++m) out_[m] = psi_[m] - (m < M ? st : so) * tmp_[m];
  return out_;
}

void DiffusionGtd2::combine(const std::vector<const double*>& nbr) {
  enter_combine(nbr);
  weighted_sum(out_.data(), nbr, psi_.data());
  advance();
}

// ---- ALG2 -----------------------------------------------------------------------------------

Alg2::Alg2(int agent, std::shared_ptr<const LocalDataset> data, ProblemSpec spec, AlgorithmParams params,
           CombineWeights weights, std::uint64_t seed)
    : AgentAlgorithm(agent, std::move(data), std::move(spec), params, std::move(weights), seed) {}

const std::vector<double>& Alg2::local_step() {
  enter_local();
  out_ = psi_;
  return out_;
}

void Alg2::combine(const std::vector<const double*>& nbr) {
  enter_combine(nbr);
  weighted_sum(out_.data(), nbr, psi_.data());
  const int j = static_cast<int>(perm_[static_cast<std::size_t>(iteration_)]);
  minibatch_gradient(j, psi_.data(), tmp_.data());
  const double st = step_theta(), so = step_omega();
  const std::size_t M = static_cast<std::size_t>(M_), n2 = 2 * M;
  for (std::size_t m = 0; m < n2; ++m) psi_[m] -= (m < M ? st : so) * tmp_[m];
  advance();
}

// ---- factory and state ----------------------------------------------------------------------

std::unique_ptr<AgentAlgorithm> make_agent_algorithm(int agent, std::shared_ptr<const LocalDataset> data,
                                                     const ProblemSpec& spec, const AlgorithmParams& params,
                                                     const Graph& graph, const Eigen::MatrixXd& L,
                                                     std::uint64_t seed) {
  CombineWeights w = combine_weights(graph, L, agent, uses_exact_diffusion(params.kind));
  switch (params.kind) {
    case AlgorithmKind::kFastDiffusion:
      return std::make_unique<FastDiffusion>(agent, std::move(data), spec, params, std::move(w), seed);
    case AlgorithmKind::kGtd2:
      return std::make_unique<DiffusionGtd2>(agent, std::move(data), spec, params, std::move(w), seed);
    case AlgorithmKind::kAlg2:
      return std::make_unique<Alg2>(agent, std::move(data), spec, params, std::move(w), seed);
  }
  throw InvalidArgument("unknown algorithm kind");
}

namespace {
constexpr std::uint32_t kStateMagic = 0x45504446;  // "FDPE" little-endian
constexpr std::uint32_t kStateVersion = 1;

template <typename T>
void put(std::vector<std::uint8_t>& b, const T& v) {
  const auto* p = reinterpret_cast<const std::uint8_t*>(&v);
  b.insert(b.end(), p, p + sizeof(T));
}
struct Reader {
  const std::vector<std::uint8_t>& b;
  std::size_t pos = 0;
  template <typename T>
  T get() {
    if (pos + sizeof(T) > b.size()) throw StateError("agent state is truncated at byte " + std::to_string(pos));
    T v;
    std::memcpy(&v, b.data() + pos, sizeof(T));
    pos += sizeof(T);
    return v;
  }
};
}  // namespace

std::vector<std::uint8_t> AgentAlgorithm::save_state() const {
  if (mid_) throw StateError("agent " + std::to_string(agent_) + ": cannot save state between local_step and combine");
  std::vector<std::uint8_t> b;
  put(b, kStateMagic);
  put(b, kStateVersion);
  put(b, static_cast<std::uint8_t>(params_.kind));
  put(b, static_cast<std::int32_t>(agent_));
  put(b, static_cast<std::int32_t>(M_));
  put(b, static_cast<std::int32_t>(J_));
  put(b, epoch_);
  put(b, static_cast<std::int32_t>(iteration_));
  for (std::uint64_t w : perm_rng_.state()) put(b, w);
  put(b, static_cast<std::uint32_t>(perm_.size()));
  for (std::uint32_t p : perm_) put(b, p);
  auto vecs = const_cast<AgentAlgorithm*>(this)->extra_state();
  vecs.insert(vecs.begin(), const_cast<std::vector<double>*>(&psi_));
  put(b, static_cast<std::uint32_t>(vecs.size()));
  for (const auto* v : vecs)
    for (double x : *v) put(b, x);
  return b;
}

void AgentAlgorithm::restore_state(const std::vector<std::uint8_t>& bytes) {
  Reader r{bytes};
  const std::string who = "agent " + std::to_string(agent_) + " state: ";
  if (r.get<std::uint32_t>() != kStateMagic) throw StateError(who + "not an FDPE agent state (bad magic)");
  const auto version = r.get<std::uint32_t>();
  if (version != kStateVersion) throw StateError(who + "unsupported version " + std::to_string(version));
  const auto kind = r.get<std::uint8_t>();
  if (kind != static_cast<std::uint8_t>(params_.kind))
    throw StateError(who + "saved by algorithm " + to_string(static_cast<AlgorithmKind>(kind)) + ", not " +
                     to_string(params_.kind));
  if (r.get<std::int32_t>() != agent_) throw StateError(who + "saved by another agent");
  if (r.get<std::int32_t>() != M_ || r.get<std::int32_t>() != J_)
    throw StateError(who + "feature dimension or minibatch count differs from this configuration");
  const auto epoch = r.get<std::int64_t>();
  const auto iteration = r.get<std::int32_t>();
  if (epoch < 0 || iteration < 0 || iteration >= J_) throw StateError(who + "epoch/iteration out of range");
  Rng::State s;
  for (auto& w : s) w = r.get<std::uint64_t>();
  const auto np = r.get<std::uint32_t>();
  if (np != 0 && np != static_cast<std::uint32_t>(J_)) throw StateError(who + "permutation has the wrong length");
  std::vector<std::uint32_t> perm(np);
  for (auto& p : perm) {
    p = r.get<std::uint32_t>();
    if (p >= static_cast<std::uint32_t>(J_)) throw StateError(who + "permutation entry out of range");
  }
  auto vecs = extra_state();
  vecs.insert(vecs.begin(), &psi_);
  if (r.get<std::uint32_t>() != vecs.size()) throw StateError(who + "wrong number of state vectors");
  std::vector<std::vector<double>> vals(vecs.size(), std::vector<double>(static_cast<std::size_t>(2 * M_)));
  for (auto& v : vals)
    for (double& x : v) x = r.get<double>();
  if (r.pos != bytes.size()) throw StateError(who + "trailing bytes after the state");
  epoch_ = epoch;
  iteration_ = iteration;
  perm_rng_.set_state(s);
  perm_ = std::move(perm);
  for (std::size_t i = 0; i < vecs.size(); ++i) *vecs[i] = std::move(vals[i]);
  mid_ = false;
}

}  // namespace fdpe::core
