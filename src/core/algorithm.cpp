#include "fdpe/core/algorithm.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <type_traits>
#include <utility>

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

namespace {

/// M fixed at compile time for the hot path (the AUV's features); any other M runs the FM = 0
/// instantiation of the same code.
constexpr int kFixedM = 3;
template <int FM>
using Dim = std::integral_constant<int, FM>;
template <Regulariser U>
using Reg = std::integral_constant<Regulariser, U>;

// The error paths stay out of line so that the checks in the hot path are a compare and a
// not-taken branch.
[[noreturn, gnu::cold, gnu::noinline]] void throw_call_order(int agent, const char* what) {
  throw InvalidArgument("agent " + std::to_string(agent) + ": " + what);
}
[[noreturn, gnu::cold, gnu::noinline]] void throw_neighbour_count(int agent, std::size_t got, std::size_t want) {
  throw InvalidArgument("agent " + std::to_string(agent) + ": combine got " + std::to_string(got) +
                        " vectors for " + std::to_string(want) + " neighbours");
}

using detail::f64x2;
using detail::for_each_index;
using detail::load_pair;
using detail::splat;
using detail::store_pair;

/// Heap scratch (FM = 0) seen as pairs; operator new aligns it for them.
f64x2* as_pairs(std::vector<double>& v) { return reinterpret_cast<f64x2*>(v.data()); }

/// to = from - steps .* grad, the gradient step of every algorithm, on M pairs of entries.
template <int FM>
inline void gradient_step(int M, const double* steps, const double* from, const f64x2* grad, double* to) {
  for_each_index<FM>(M, [&](int p) {
    store_pair(to + 2 * p, load_pair(from + 2 * p) - load_pair(steps + 2 * p) * grad[p]);
  });
}

}  // namespace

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
  // The messages are built only on failure: the simulator constructs K agents per run.
  auto require = [agent](bool cond, auto message) {
    if (!cond) throw InvalidArgument("agent " + std::to_string(agent) + ": " + message());
  };
  require(data_ != nullptr && M_ > 0 && N_ > 0, [] { return std::string("empty dataset"); });
  const auto stride = static_cast<std::size_t>(data_->stride()), N = static_cast<std::size_t>(N_);
  require(data_->packed.size() == N * stride && data_->paired.size() == 2 * N * stride,
          [] { return std::string("dataset not finalized"); });
  if (params_.iterations > 0) {
    require(params_.iterations <= N_, [&] {
      return "has N=" + std::to_string(N_) + " samples, fewer than the " + std::to_string(params_.iterations) +
             " minibatches of an epoch (algorithm.iterations): every minibatch needs a sample";
    });
  } else {
    require(B_ > 0 && N_ % B_ == 0, [&] {
      return "minibatch size B=" + std::to_string(B_) + " does not divide N=" + std::to_string(N_);
    });
  }
  require(spec_.theta_prior.size() == M_, [&] {
    return "theta_prior has " + std::to_string(spec_.theta_prior.size()) + " entries, expected " +
           std::to_string(M_);
  });
  require(params_.q > 0.0 && std::isfinite(params_.q), [] { return std::string("q must be > 0"); });
  require(weights_.self == agent && weights_.ids.size() == weights_.weights.size() &&
              std::is_sorted(weights_.ids.begin(), weights_.ids.end()) &&
              std::count(weights_.ids.begin(), weights_.ids.end(), agent) == 1,
          [] { return std::string("combine weights must list ascending ids including the agent itself once"); });
  const Minibatches mb(N_, params_.iterations > 0 ? params_.iterations : N_ / B_);
  J_ = mb.J;
  B_ = mb.base;
  extra_ = mb.extra;
  inv_B_ = 1.0 / mb.mean_size();  // 1 / B exactly when J divides N
  inv_N_ = 1.0 / N_;
  neighbours_ = weights_.neighbours();
  self_pos_ = static_cast<std::size_t>(std::find(weights_.ids.begin(), weights_.ids.end(), agent) - weights_.ids.begin());
  const std::size_t n2 = static_cast<std::size_t>(2 * M_);
  psi_.assign(n2, 0.0);
  out_.assign(n2, 0.0);
  if (M_ != kFixedM) {  // scratch of the run-time-M path; the fixed one keeps it on the stack
    tmp_.assign(n2, 0.0);
    work_.assign(5 * n2, 0.0);  // 5M pairs, see detail::minibatch_sums
  }
  steps_.assign(n2, 0.0);
  if (params_.init == InitialPoint::kRandom) {
    Rng init = Rng::stream(seed, agent, StreamPurpose::kInitialPoint);
    for (double& p : psi_) p = init.normal(0.0, params_.init_scale);
  }
}

template <typename Pick>
void AgentAlgorithm::select_parts(Pick pick) {
  auto set = [this](auto parts) {
    local_part_ = static_cast<LocalPart>(parts.first);
    combine_part_ = static_cast<CombinePart>(parts.second);
  };
  const bool identity = spec_.U == Regulariser::kIdentity;
  if (M_ == kFixedM) {
    if (identity)
      set(pick(Dim<kFixedM>{}, Reg<Regulariser::kIdentity>{}));
    else
      set(pick(Dim<kFixedM>{}, Reg<Regulariser::kC>{}));
  } else {
    if (identity)
      set(pick(Dim<0>{}, Reg<Regulariser::kIdentity>{}));
    else
      set(pick(Dim<0>{}, Reg<Regulariser::kC>{}));
  }
}

inline void AgentAlgorithm::begin_local() {
  if (mid_) throw_call_order(agent_, "local_step called twice without combine");
  mid_ = true;
  if (iteration_ == 0) {
    perm_rng_.permutation(static_cast<std::size_t>(J_), perm_);
    refresh_steps();
  }
}

inline void AgentAlgorithm::begin_combine(const std::vector<const double*>& nbr) const {
  if (!mid_) throw_call_order(agent_, "combine called before local_step");
  if (nbr.size() != neighbours_.size()) throw_neighbour_count(agent_, nbr.size(), neighbours_.size());
}

template <int FM>
inline void AgentAlgorithm::weighted_sum(const double* own, const std::vector<const double*>& nbr, double* out) {
  // Ascending agent id, the agent's own vector at its place: the order is part of the contract
  // (simulator and DDS swarm agree bit for bit because they both sum exactly like this). Term i
  // is ids[i]'s vector: nbr[i] before the agent's own place, own at it, nbr[i - 1] after it;
  // the loops below walk those three ranges without a per-term branch. Each lane of a pair
  // does the scalar acc[m] += w_i * vec_i[m].
  const std::size_t count = weights_.ids.size(), self = self_pos_;
  const double* w = weights_.weights.data();
  const double* const* nb = nbr.data();
  f64x2 acc_local[FM > 0 ? FM : 1];
  f64x2* acc = FM > 0 ? acc_local : as_pairs(work_);
  auto add = [&](double wi, const double* v) {
    const f64x2 wp = splat(wi);
    for_each_index<FM>(M_, [&](int p) { acc[p] += wp * load_pair(v + 2 * p); });
  };
  const double* v0 = self == 0 ? own : nb[0];
  for_each_index<FM>(M_, [&](int p) { acc[p] = splat(w[0]) * load_pair(v0 + 2 * p); });
  for (std::size_t i = 1; i < self; ++i) add(w[i], nb[i]);
  if (self > 0) add(w[self], own);
  for (std::size_t i = self + 1; i < count; ++i) add(w[i], nb[i - 1]);
  for_each_index<FM>(M_, [&](int p) { store_pair(out + 2 * p, acc[p]); });
}

void AgentAlgorithm::refresh_steps() {
  const double st = params_.q * params_.steps.theta_at(epoch_);
  const double so = params_.q * params_.steps.omega_at(epoch_);
  for (int m = 0; m < 2 * M_; ++m) steps_[static_cast<std::size_t>(m)] = m < M_ ? st : so;
}

inline void AgentAlgorithm::advance() {
  mid_ = false;
  if (++iteration_ < J_) return;
  iteration_ = 0;
  ++epoch_;
  check_divergence();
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
  if (M_ != kFixedM) {
    v_.assign(n2, 0.0);
    delta_.assign(n2, 0.0);
  }
  select_parts([](auto fm, auto u) {
    constexpr int FM = decltype(fm)::value;
    constexpr Regulariser U = decltype(u)::value;
    return std::make_pair(&FastDiffusion::local_t<FM, U>, &FastDiffusion::combine_t<FM, U>);
  });
}

std::vector<std::vector<double>*> FastDiffusion::extra_state() {
  return {&psi_adapt_prev_, &snapshot_, &g_, &g_next_};
}


template <int FM, Regulariser U>
const std::vector<double>& FastDiffusion::local_t() {
  begin_local();
  const int M = FM > 0 ? FM : M_;
  const double* psi = psi_.data();
  double* snap = snapshot_.data();
  double* gn = g_next_.data();
  if (iteration_ == 0) {  // epoch start: psi_0^e = psi, g^{e+1} = 0
    for_each_index<FM>(M, [&](int p) {
      store_pair(snap + 2 * p, load_pair(psi + 2 * p));
      store_pair(gn + 2 * p, splat(0.0));
    });
  }
  // Everything runs on pairs of entries; with M fixed the scratch is local, i.e. registers.
  constexpr int kLocal = FM > 0 ? FM : 1;
  f64x2 full_local[kLocal], v_local[kLocal], dl_local[kLocal];
  f64x2* full = FM > 0 ? full_local : as_pairs(tmp_);
  f64x2* v = FM > 0 ? v_local : as_pairs(v_);
  f64x2* dl = FM > 0 ? dl_local : as_pairs(delta_);
  // full = sum_l beta_l(psi_i); from epoch 1 on also v = sum_l G_l (psi_i - psi_0^e), which is
  // sum_l [beta_l(psi_i) - beta_l(psi_0^e)]; then v = g^e + v / B (epoch 0: full / B).
  const f64x2 invB = splat(inv_B_), invN = splat(inv_N_);
  if (epoch_ > 0) {
    const double* g = g_.data();
    for_each_index<FM>(M, [&](int p) { dl[p] = load_pair(psi + 2 * p) - load_pair(snap + 2 * p); });
    detail::minibatch_sums<FM, U, true>(*data_, first_sample(), batch_size(), spec_, psi, dl, full, v, as_pairs(work_));
    for_each_index<FM>(M, [&](int p) { v[p] = load_pair(g + 2 * p) + v[p] * invB; });
  } else {
    detail::minibatch_sums<FM, U, false>(*data_, first_sample(), batch_size(), spec_, psi, nullptr, full, nullptr,
                                         as_pairs(work_));
    for_each_index<FM>(M, [&](int p) { v[p] = full[p] * invB; });
  }
  // g^{e+1} += full / N; adapt; correct.
  const double* steps = steps_.data();
  double* prev = psi_adapt_prev_.data();
  double* out = out_.data();
  for_each_index<FM>(M, [&](int p) {
    store_pair(gn + 2 * p, load_pair(gn + 2 * p) + full[p] * invN);
    const f64x2 x = load_pair(psi + 2 * p);
    const f64x2 adapt = x - load_pair(steps + 2 * p) * v[p];
    store_pair(out + 2 * p, adapt + (x - load_pair(prev + 2 * p)));  // phi = adapt + (psi - adapt_prev)
    store_pair(prev + 2 * p, adapt);
  });
  return out_;
}

template <int FM, Regulariser>
void FastDiffusion::combine_t(const std::vector<const double*>& nbr) {
  begin_combine(nbr);
  weighted_sum<FM>(out_.data(), nbr, psi_.data());
  if (iteration_ + 1 == J_) g_.swap(g_next_);  // the epoch's amortized gradient becomes g^{e+1}
  advance();
}

// ---- Diffusion GTD2 -------------------------------------------------------------------------

DiffusionGtd2::DiffusionGtd2(int agent, std::shared_ptr<const LocalDataset> data, ProblemSpec spec,
                             AlgorithmParams params, CombineWeights weights, std::uint64_t seed)
    : AgentAlgorithm(agent, std::move(data), std::move(spec), params, std::move(weights), seed) {
  select_parts([](auto fm, auto u) {
    constexpr int FM = decltype(fm)::value;
    constexpr Regulariser U = decltype(u)::value;
    return std::make_pair(&DiffusionGtd2::local_t<FM, U>, &DiffusionGtd2::combine_t<FM, U>);
  });
}


template <int FM, Regulariser U>
const std::vector<double>& DiffusionGtd2::local_t() {
  begin_local();
  f64x2 grad_local[FM > 0 ? FM : 1];
  f64x2* grad = FM > 0 ? grad_local : as_pairs(tmp_);
  detail::minibatch_gradient<FM, U>(*data_, first_sample(), batch_size(), inv_B_, spec_, psi_.data(), grad, as_pairs(work_));
  gradient_step<FM>(M_, steps_.data(), psi_.data(), grad, out_.data());
  return out_;
}

template <int FM, Regulariser>
void DiffusionGtd2::combine_t(const std::vector<const double*>& nbr) {
  begin_combine(nbr);
  weighted_sum<FM>(out_.data(), nbr, psi_.data());
  advance();
}

// ---- ALG2 -----------------------------------------------------------------------------------

Alg2::Alg2(int agent, std::shared_ptr<const LocalDataset> data, ProblemSpec spec, AlgorithmParams params,
           CombineWeights weights, std::uint64_t seed)
    : AgentAlgorithm(agent, std::move(data), std::move(spec), params, std::move(weights), seed) {
  select_parts([](auto fm, auto u) {
    constexpr int FM = decltype(fm)::value;
    constexpr Regulariser U = decltype(u)::value;
    return std::make_pair(&Alg2::local_t<FM, U>, &Alg2::combine_t<FM, U>);
  });
}


template <int FM, Regulariser>
const std::vector<double>& Alg2::local_t() {
  begin_local();
  for_each_index<FM>(M_, [&](int p) { store_pair(out_.data() + 2 * p, load_pair(psi_.data() + 2 * p)); });
  return out_;
}

template <int FM, Regulariser U>
void Alg2::combine_t(const std::vector<const double*>& nbr) {
  begin_combine(nbr);
  // Consensus into psi, then the gradient step there in place. out_ stays untouched: neighbours
  // that combine after this agent still read it.
  f64x2 grad_local[FM > 0 ? FM : 1];
  f64x2* grad = FM > 0 ? grad_local : as_pairs(tmp_);
  double* psi = psi_.data();
  weighted_sum<FM>(out_.data(), nbr, psi);
  detail::minibatch_gradient<FM, U>(*data_, first_sample(), batch_size(), inv_B_, spec_, psi, grad, as_pairs(work_));
  gradient_step<FM>(M_, steps_.data(), psi, grad, psi);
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
/// The fields save_state() writes before the RNG state, in that order.
struct StateHeader {
  std::uint8_t kind = 0;
  std::int32_t agent = 0, M = 0, J = 0;
  std::int64_t epoch = 0;
  std::int32_t iteration = 0;
};
/// Reads them after checking the magic and the version; `who` prefixes the errors.
StateHeader read_header(Reader& r, const std::string& who) {
  if (r.get<std::uint32_t>() != kStateMagic) throw StateError(who + "not an FDPE agent state (bad magic)");
  const auto version = r.get<std::uint32_t>();
  if (version != kStateVersion) throw StateError(who + "unsupported version " + std::to_string(version));
  StateHeader h;
  h.kind = r.get<std::uint8_t>();
  h.agent = r.get<std::int32_t>();
  h.M = r.get<std::int32_t>();
  h.J = r.get<std::int32_t>();
  h.epoch = r.get<std::int64_t>();
  h.iteration = r.get<std::int32_t>();
  return h;
}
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

std::pair<std::int64_t, int> AgentAlgorithm::saved_round(const std::vector<std::uint8_t>& bytes) {
  Reader r{bytes};
  const StateHeader h = read_header(r, "agent state: ");
  return {h.epoch, h.iteration};
}

void AgentAlgorithm::restore_state(const std::vector<std::uint8_t>& bytes) {
  Reader r{bytes};
  const std::string who = "agent " + std::to_string(agent_) + " state: ";
  const StateHeader h = read_header(r, who);
  if (h.kind != static_cast<std::uint8_t>(params_.kind))
    throw StateError(who + "saved by algorithm " + to_string(static_cast<AlgorithmKind>(h.kind)) + ", not " +
                     to_string(params_.kind));
  if (h.agent != agent_) throw StateError(who + "saved by another agent");
  if (h.M != M_ || h.J != J_)
    throw StateError(who + "feature dimension or minibatch count differs from this configuration");
  const std::int64_t epoch = h.epoch;
  const std::int32_t iteration = h.iteration;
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
  refresh_steps();
}

}  // namespace fdpe::core
