#include "fdpe/sim/simulator.hpp"

#include <algorithm>
#include <chrono>
#include <iomanip>
#include <sstream>

#include "fdpe/core/errors.hpp"

namespace fdpe::sim {


LockstepNetwork::LockstepNetwork(const problem::Network& net) {
  const auto K = static_cast<std::size_t>(net.graph.num_agents);
  neighbours_ = net.graph.neighbours;
  slots_.assign(K, nullptr);
  lists_.resize(K);
  readers_.resize(K);
  for (std::size_t k = 0; k < K; ++k) {
    const auto& nbrs = net.graph.neighbours[k];
    lists_[k].assign(nbrs.size(), nullptr);
    for (std::size_t i = 0; i < nbrs.size(); ++i) readers_[static_cast<std::size_t>(nbrs[i])].emplace_back(k, i);
  }
  endpoints_.reserve(K);
  for (std::size_t k = 0; k < K; ++k) endpoints_.emplace_back(*this, static_cast<int>(k));
}

void LockstepNetwork::repoint(std::size_t k, const double* phi) {
  slots_[k] = phi;
  for (const auto& [reader, index] : readers_[k]) lists_[reader][index] = phi;
}



problem::RunResult run_alone(const problem::Scenario& sc, const config::Config& cfg, const config::RunConfig& run, int agent,
                    const core::StopToken& stop, double* step_scale) {
  core::ensure(agent >= 0 && agent < sc.K(), "run_alone: no agent " + std::to_string(agent));
  const auto k = static_cast<std::size_t>(agent);
  problem::Scenario one;
  one.net.graph = core::graph_from_edges(1, {});
  one.net.L = Eigen::MatrixXd::Identity(1, 1);
  one.model = sc.model;
  if (k < sc.raw.size()) one.raw = {sc.raw[k]};  // logged data (kind dataset) has no raw trajectories
  one.agents = {sc.agents[k]};
  one.tau = {sc.tau[k]};
  one.problem = sc.problem;
  one.estimates = sc.estimates;
  one.empirical = sc.empirical;
  one.theta_o = sc.theta_o;
  one.iterations = sc.iterations;
  config::Config c = cfg;
  c.swarm.agents = 1;
  c.algorithm.q = cfg.q();  // the network's step scaling, not auto = 1/1
  // Auto steps: the agent's own edges decide them, as for any network of one; else the
  // network's steps scaled to the agent's own curvature.
  double f = run.auto_steps ? 1.0 : problem::alone_step_scale(sc, agent, cfg.algorithm.U);
  if (run.auto_steps) {
    one.agent_step_edges = {core::local_step_edges(*sc.agents[k].data, sc.problem, sc.J())};
    one.step_edges = one.agent_step_edges.front();
  }
  problem::RunResult r;
  for (int attempt = 0;; ++attempt) {
    // An auto run's steps are resolved here, from the agent's own edges, so that the halving
    // applies to them; run_simulation then sees numeric steps.
    config::RunConfig scaled = run.auto_steps ? problem::resolve_steps(run, *one.step_edges, c.q()) : run;
    scaled.auto_steps = false;
    scaled.steps.mu_theta *= f;
    scaled.steps.mu_omega *= f;
    r = run_simulation(one, c, scaled, 0, nullptr, stop);
    if (!r.diverged || stop.stop_requested() || attempt == kAloneHalvings) break;
    f *= 0.5;
  }
  r.auto_steps = run.auto_steps;
  if (step_scale != nullptr) *step_scale = f;
  r.name = run.name + " (agent " + std::to_string(agent) + " alone)";
  return r;
}


problem::RunResult run_simulation(const problem::Scenario& sc, const config::Config& cfg, const config::RunConfig& run_in,
                         std::uint32_t /*run_index*/, Observer* observer, const core::StopToken& stop) {
  const auto t0 = std::chrono::steady_clock::now();
  const int K = sc.K();
  // Auto steps: the agents first agree on the network's edges, in as many rounds as the graph's
  // diameter, exactly as the DDS agents do (AgentRunner::Options::agreement).
  core::RoundSchedule schedule{1, cfg.algorithm.epochs, sc.J()};
  if (run_in.auto_steps) {
    core::ensure(sc.agent_step_edges.size() == static_cast<std::size_t>(K),
                 "run " + run_in.name + ": auto steps without the agents' edges (problem::build_scenario computes them)");
    schedule.agreement = sc.net.graph.diameter();
  }
  LockstepNetwork network(sc.net);
  // One contiguous array: each round walks the runners in order twice, and the hardware prefetches
  // an array where it could not follow a hundred separate allocations.
  std::vector<core::AgentRunner> runners;
  runners.reserve(static_cast<std::size_t>(K));
  // The stopping rule (algorithm.tolerance): votes over as many rounds as the graph's diameter,
  // in extra entries of every vector, exactly as the DDS agents vote.
  const bool voting = cfg.algorithm.tolerance > 0;
  for (int k = 0; k < K; ++k) {
    core::AgentRunner::Options o;
    if (run_in.auto_steps) {
      o.agreement = problem::agreement_of(sc.agent_step_edges[static_cast<std::size_t>(k)]);
      o.agreement_dim = 2 * sc.agents[static_cast<std::size_t>(k)].data->M + (voting ? core::kVoteEntries : 0);
    }
    o.tolerance = cfg.algorithm.tolerance;
    o.vote_rounds = voting ? sc.net.graph.diameter() : 0;
    runners.emplace_back(k, schedule,
                         problem::algorithm_factory(cfg, {run_in}, k, sc.agents[static_cast<std::size_t>(k)].data, sc.problem, sc.net),
                         network.endpoint(k), o);
  }
  for (auto& r : runners) r.step();  // the start barrier: immediate on a perfect network
  while (!runners.empty() && runners.front().phase() == core::RunnerPhase::kAgreeSend) {
    for (auto& r : runners) r.step();  // every agent publishes its running minimum,
    for (auto& r : runners) r.step();  // then takes its neighbours'
  }
  config::RunConfig run = run_in;
  if (run_in.auto_steps) {
    for (const auto& r : runners)
      core::ensure(r.agreed() == runners.front().agreed(), "auto steps: the agents did not agree on the edges");
    run = problem::resolve_steps(run_in, problem::edges_of(runners.front().agreed()), cfg.q());
  }

  problem::RunResult res;
  res.name = run.name;
  res.steps = run.steps;
  res.auto_steps = run.auto_steps;
  res.kind = run.kind;
  std::vector<Eigen::VectorXd> thetas(static_cast<std::size_t>(K));
  auto record = [&](std::int64_t epoch) {
    for (int k = 0; k < K; ++k) thetas[static_cast<std::size_t>(k)] = runners[static_cast<std::size_t>(k)].algorithm()->theta();
    res.curve.push_back(problem::epoch_metrics(epoch, thetas, sc.theta_o, sc.empirical.theta));
    if (observer) observer->on_epoch(run, res.curve.back());
  };
  if (observer) observer->on_run_start(run, cfg.algorithm.epochs);
  record(0);
  // One epoch of rounds, every agent in lockstep: all sends, then all receives, per round.
  // Like an exception in the round, a divergence stops at the first agent in id order: the
  // later agents keep their pre-combine state in final_theta. With votes, round by round (the
  // batched epoch has no vote entries); the run ends when a vote stops it.
  auto vote_epoch = [&]() -> std::size_t {
    do {
      for (auto& r : runners) r.send();
      for (std::size_t k = 0; k < runners.size(); ++k)
        if (runners[k].receive() == core::RunnerOutcome::kDiverged) return k;
    } while (runners.front().phase() == core::RunnerPhase::kSend && runners.front().tag().iteration != 0);
    return runners.size();
  };
  for (std::int64_t e = 0; e < cfg.algorithm.epochs && !res.diverged; ++e) {
    if (stop.stop_requested()) break;
    if (runners.front().phase() != core::RunnerPhase::kSend) break;  // a vote ended the run
    const std::size_t d = voting ? vote_epoch() : core::AgentRunner::lockstep_epoch(runners.data(), runners.size());
    if (d < runners.size()) {
      const core::AgentRunner& r = runners[d];
      res.diverged = true;
      res.diverged_epoch = r.divergence()->epoch();
      res.error = r.divergence()->what();
    }
    if (!res.diverged) record(e + 1);
  }
  if (!res.diverged && !stop.stop_requested())
    for (auto& r : runners) r.step();  // the end barrier: immediate too
  for (const auto& r : runners) res.final_theta.emplace_back(r.algorithm()->theta());
  if (voting) {
    const core::AgentRunner& r0 = runners.front();
    res.votes_decided = r0.last_vote().epoch > 0;
    res.last_change = r0.last_vote().change;
    res.last_agree = r0.last_vote().agree;
    if (r0.last_vote().stop && !res.diverged) res.stopped_epoch = r0.last_vote().stop_epochs;
  }
  problem::detect_error_growth(res, cfg.algorithm.divergence_growth);
  res.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (observer) observer->on_run_end(res);
  return res;
}

}  // namespace fdpe::sim
