#include "agent_app.hpp"

#include <algorithm>
#include <chrono>
#include <optional>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>

#include "fdpe/agent/observers.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/core/runner.hpp"
#include "fdpe/dds/exchange.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/dds/reference.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/dds/trajectory.hpp"
#include "fdpe/report/agent_results.hpp"
#include "fdpe/report/value_file.hpp"
#include "fdpe/runtime/allocator.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/runtime/notify.hpp"
#include "fdpe/runtime/teardown.hpp"
#include "fdpe/security/security.hpp"
#include "fdpe/problem/dataset.hpp"
#include "fdpe/problem/scenario.hpp"

namespace fdpe::services {

namespace {

// Deleting the DDS entities takes well under a second; beyond this Fast DDS is stuck (runtime/teardown.hpp).
constexpr double kTeardownS = 20.0;

namespace fs = std::filesystem;

nlohmann::json tag_json(const core::IterationTag& t) {
  return {{"run", t.run}, {"epoch", t.epoch}, {"iteration", t.iteration}};
}

nlohmann::json counters_json(const net::ProtocolCounters& c, std::uint64_t transport_rejected) {
  return {{"published", c.published},
          {"accepted", c.accepted},
          {"duplicates", c.duplicates},
          {"stale", c.stale},
          {"outside_window", c.outside_window},
          {"rejected", c.rejected + transport_rejected},
          {"replay_mismatches", c.replay_mismatches},
          {"resend_requests", c.resend_requests},
          {"replayed", c.replayed},
          {"hellos", c.hellos},
          {"rejoins", c.rejoins},
          {"retransmitted", c.retransmitted},
          {"retransmit_timeouts", c.retransmit_timeouts},
          {"unrepaired_timeouts", c.unrepaired_timeouts}};
}

int exit_code_of(core::RunnerOutcome o, net::PeerProtocol::Failure f) {
  switch (o) {
    case core::RunnerOutcome::kCompleted: return runtime::kExitOk;
    case core::RunnerOutcome::kDiverged: return runtime::kExitDiverged;
    case core::RunnerOutcome::kStopped: return runtime::kExitStopped;
    case core::RunnerOutcome::kTimeout:
    case core::RunnerOutcome::kPeerLost: return runtime::kExitTimeout;
    case core::RunnerOutcome::kFailed:
      return f == net::PeerProtocol::Failure::kReplayMismatch ? runtime::kExitIntegrity : runtime::kExitBadConfig;
    case core::RunnerOutcome::kRunning: break;
  }
  return runtime::kExitError;
}

/// The DDS matched counts when the start barrier passes (the results file records them).
class MatchedAtStart final : public core::RunnerObserver {
 public:
  explicit MatchedAtStart(const dds::DdsNeighbourExchange& ex) : ex_(ex) {}
  void on_start(const core::AgentRunner&) override {
    writer = ex_.writer_matched();
    reader = ex_.reader_matched();
  }
  int writer = -1, reader = -1;

 private:
  const dds::DdsNeighbourExchange& ex_;
};

/// READY=1 for the service manager once the start barrier has passed: the agent has its data and
/// every neighbour is matched and has answered.
class ReadyNotifier final : public core::RunnerObserver {
 public:
  explicit ReadyNotifier(const std::vector<config::RunConfig>& runs) : runs_(runs) {}
  void on_start(const core::AgentRunner& r) override {
    const auto run = r.tag().run;
    runtime::notify::ready(run < runs_.size() ? "running: every neighbour matched; from run " + runs_[run].name + " (" +
                                                    std::to_string(run + 1) + "/" + std::to_string(runs_.size()) +
                                                    "), epoch " + std::to_string(r.tag().epoch)
                                              : std::string("finishing: every neighbour matched"));
  }

 private:
  const std::vector<config::RunConfig>& runs_;
};

/// The STATUS= line `systemctl status` shows: state, run, epoch, error.
std::string status_line(const dds::AgentStatus& st, const std::vector<config::RunConfig>& runs, bool in_session) {
  std::string s = st.state;
  if (in_session && st.run < runs.size())
    s += ": run " + runs[static_cast<std::size_t>(st.run)].name + " (" + std::to_string(st.run + 1) + "/" +
         std::to_string(runs.size()) + "), epoch " + std::to_string(st.epoch);
  if (std::isfinite(st.sq_emp_error)) {
    char buf[64];
    std::snprintf(buf, sizeof buf, ", sq_emp_error %.3e", st.sq_emp_error);
    s += buf;
  }
  return s;
}

/// The rounds a neighbour keeps for a restart. A restart replays from its newest durable checkpoint:
/// at most two intervals old (one being written in the background, one before it), one more if the
/// newest is damaged. Neighbours keep that many rounds, plus the rounds in flight. The first
/// checkpoint comes after the agreement rounds (a restart before it starts them again), so they
/// count too. The interval is at most checkpoint_max_rounds, so none of this grows with N.
std::int64_t retention_rounds(const config::Config& cfg, int J, const core::RoundSchedule& schedule) {
  const std::int64_t checkpoint_interval =
      core::checkpoint_interval_rounds(cfg.agent.checkpoint_every_epochs, J, cfg.agent.checkpoint_max_rounds);
  // (Saturated: more rounds than the session has are never asked for.)
  return std::min<std::int64_t>(checkpoint_interval, schedule.rounds()) * 3 + 2 + schedule.agreement;
}

/// The STATUS= line while the start barrier waits.
void notify_start_barrier(const std::vector<int>& neighbours, int domain) {
  std::string waiting_for;
  for (int n : neighbours) waiting_for += (waiting_for.empty() ? "" : ",") + std::to_string(n);
  runtime::notify::status("start barrier: waiting for neighbours " + (waiting_for.empty() ? "(none)" : waiting_for) +
                          " on DDS domain " + std::to_string(domain));
}

}  // namespace

AgentApp::AgentApp(config::Config cfg, AgentOptions opts) : cfg_(std::move(cfg)), opts_(std::move(opts)) {
  if (opts_.id < 0 || opts_.id >= cfg_.swarm.agents)
    throw config::ConfigError(cfg_.source + ": --id " + std::to_string(opts_.id) + " is not an agent of this swarm (0.." +
                              std::to_string(cfg_.swarm.agents - 1) + " for swarm.agents " +
                              std::to_string(cfg_.swarm.agents) + ")");
  if (!opts_.results_dir.empty()) cfg_.output.dir = opts_.results_dir;
  if (!opts_.state_dir.empty()) cfg_.agent.state_dir = opts_.state_dir;
  config::check_dds_files(cfg_);
  if (!opts_.only.empty()) {
    // Config order, each run once: the runs' numbers in DDS messages must agree between agents.
    for (const auto& name : opts_.only) {
      bool known = false;
      for (const auto& r : cfg_.algorithm.runs) known = known || r.name == name;
      if (!known) throw config::ConfigError(cfg_.source + ": --only " + name + " is not a run of algorithm.runs");
    }
    std::vector<config::RunConfig> kept;
    for (const auto& r : cfg_.algorithm.runs)
      if (std::find(opts_.only.begin(), opts_.only.end(), r.name) != opts_.only.end()) kept.push_back(r);
    cfg_.algorithm.runs = kept;
  }
  fingerprint_ = config::fingerprint_of(config::canonical_text(cfg_));

  // ---- the state directory: lock, count this start, load the newest usable checkpoint ----------
  const fs::path dir = config::state_dir_of(cfg_, opts_.id);
  state_ = std::make_unique<agent::AgentState>(dir);
  starts_before_ = state_->count_start();
  if (opts_.fresh) {
    state_->discard();
    runtime::log_info("state_discarded", {{"state_dir", dir.string()}, {"reason", "--fresh"}});
  }
  auto loaded = state_->load_checkpoint();
  for (const auto& r : loaded.rejected)
    runtime::log_error("checkpoint_corrupt", {{"file", r.path.string()}, {"reason", r.reason}, {"detail", r.detail},
                                              {"action", loaded.checkpoint ? "falling back to an older checkpoint"
                                                                           : "no older checkpoint"}});
  if (!loaded.checkpoint && !loaded.rejected.empty())
    throw std::runtime_error("no usable checkpoint in " + (dir / "checkpoints").string() + " (newest: " +
                             loaded.rejected.front().reason + ", " + loaded.rejected.front().detail +
                             "); --fresh discards them and starts over");
  if (loaded.checkpoint) {
    const auto& c = *loaded.checkpoint;
    if (c.agent != opts_.id || c.run_id != cfg_.swarm.run_id || c.fingerprint != fingerprint_)
      throw config::ConfigError(
          dir.string() + " holds a checkpoint of another run (agent " + std::to_string(c.agent) + ", run_id " + c.run_id +
          ", config fingerprint " + std::to_string(c.fingerprint) + "; this is agent " + std::to_string(opts_.id) +
          ", run_id " + cfg_.swarm.run_id + ", fingerprint " + std::to_string(fingerprint_) +
          "): refusing to resume; --fresh discards it");
    checkpoint_ = std::move(loaded.checkpoint);
    checkpoint_generation_ = loaded.generation;
    // The thetas the checkpoint names come back from the results journal; the records after
    // them are cut, to be recomputed.
    try {
      state_->journal().replay(checkpoint_->journal_records, checkpoint_->journal_chain, checkpoint_->runs);
    } catch (const core::StateError& e) {
      throw core::StateError(std::string(e.what()) + "; --fresh discards the state and starts over");
    }
    // Runs the saved position has not started have no records (a run start appends its first).
    const auto& pos = checkpoint_->position;
    for (std::size_t i = 0; i < checkpoint_->recorded.size(); ++i)
      if (checkpoint_->recorded[i] != 0 && (i > pos.run || (i == pos.run && pos.algorithm.empty())))
        throw core::StateError(dir.string() + " holds a checkpoint whose run " + std::to_string(i) +
                               " has records but was not started; --fresh discards the state and starts over");
    for (std::size_t i = 0; i < checkpoint_->runs.size(); ++i)
      if (checkpoint_->runs[i].theta_per_epoch.size() != checkpoint_->recorded.at(i))
        throw core::StateError(state_->journal().path().string() + " holds " +
                               std::to_string(checkpoint_->runs[i].theta_per_epoch.size()) + " thetas of run " +
                               checkpoint_->runs[i].name + ", its checkpoint " + std::to_string(checkpoint_->recorded[i]) +
                               "; --fresh discards the state and starts over");
  } else {
    state_->journal().reset();  // no checkpoint: the session starts from its beginning
  }
}

AgentApp::~AgentApp() = default;

void AgentApp::write_value(const std::vector<report::AgentRunResult>& runs) const {
  report::ValueFunction v = report::value_function(cfg_, fingerprint_, opts_.id);
  for (const auto& r : runs) {
    if (r.theta_per_epoch.empty()) continue;
    report::ValueRun vr;
    vr.name = r.name;
    vr.kind = r.kind;
    vr.epochs = r.epochs_completed();
    vr.stopped_epoch = r.stopped_epoch;
    vr.diverged = r.diverged;
    vr.theta = r.theta_per_epoch.back();
    v.runs.push_back(std::move(vr));
  }
  const fs::path path = fs::path(cfg_.output.dir) / "agents" / ("agent-" + std::to_string(opts_.id) + ".value.json");
  report::write_value_file(path, v);
  runtime::log_info("value_written", {{"file", path.string()}, {"runs", v.runs.size()}});
}

/// The agent_start line: who, where, and the checkpoint it resumes from.
void AgentApp::log_start(const std::vector<int>& neighbours, std::uint64_t incarnation) const {
  nlohmann::json start = {{"config", cfg_.source},
                          {"run_id", cfg_.swarm.run_id},
                          {"agents", cfg_.swarm.agents},
                          {"neighbours", neighbours},
                          {"domain", cfg_.dds.domain},
                          {"runs", cfg_.algorithm.runs.size()},
                          {"incarnation", incarnation},
                          {"start", starts_before_ + 1},
                          {"state_dir", state_->dir().string()}};
  if (checkpoint_) {
    const core::RunnerPosition& p = checkpoint_->position;
    nlohmann::json at = tag_json(core::IterationTag{p.run, 0, 0});  // a run not started (or every run done)
    if (!p.algorithm.empty()) {
      try {
        const auto [epoch, iteration] = core::AgentAlgorithm::saved_round(p.algorithm);
        at = tag_json(core::IterationTag{p.run, epoch, iteration});
      } catch (const core::StateError&) {
        at = nullptr;  // resume() below refuses it, saying why
      }
    }
    start["resumed_from"] = {{"checkpoint", checkpoint_generation_}, {"complete", checkpoint_->complete}, {"at", at}};
    if (cfg_.algorithm.tolerance > 0) start["resumed_from"]["vote_in_flight"] = p.vote.in_flight;
  }
  runtime::log_info("agent_start", start);
}

/// scenario.kind dataset: the agent's own log, loaded and converted (nullopt for the generated
/// kinds). Throws DatasetError for a bad file, too few transitions for an epoch, or a checkpoint
/// of other data.
std::optional<problem::AgentData> AgentApp::load_log(int J, std::string* digest) const {
  if (cfg_.scenario.kind != config::ScenarioKind::kDataset) return std::nullopt;
  const auto t0 = std::chrono::steady_clock::now();
  problem::LogInfo info;
  std::optional<problem::AgentData> logged = problem::load_agent_data(cfg_, opts_.id, &info);
  *digest = info.digest;
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  runtime::log_info("data_loaded", {{"source", "file"},
                                    {"file", info.file},
                                    {"samples", logged->data->size()},
                                    {"episodes", info.episodes},
                                    {"terminal", info.summary.terminal},
                                    {"truncated", info.summary.truncated},
                                    {"zero_weight", info.summary.zero_weight},
                                    {"effective_sample_size", logged->importance.effective_sample_size},
                                    {"digest", info.digest},
                                    {"seconds", secs}});
  if (logged->data->size() < J)
    throw problem::DatasetError(info.file + ": has " + std::to_string(logged->data->size()) +
                                " transitions, fewer than the " + std::to_string(J) +
                                " minibatches of an epoch (algorithm.iterations): every minibatch needs one");
  // The checkpoint's data must be this file's: an edited log does not resume the old session.
  if (checkpoint_ && checkpoint_->data_digest != info.digest)
    throw problem::DatasetError(state_->dir().string() + " holds a checkpoint of other data: " + info.file +
                                " now digests to " + info.digest.substr(0, 16) + "..., the checkpoint's data to " +
                                (checkpoint_->data_digest.empty() ? std::string("(none)") : checkpoint_->data_digest.substr(0, 16) + "...") +
                                " (the file changed): refusing to resume; --fresh discards the checkpoint and starts over");
  return logged;
}

/// What run() derives from the config before it starts: everything but the data, exactly as the
/// simulator does.
struct AgentApp::Plan {
  explicit Plan(const AgentApp& app);
  Plan(const Plan&) = delete;  // neighbours refers into net
  Plan& operator=(const Plan&) = delete;

  problem::Network net;
  problem::Model model;
  const std::vector<int>& neighbours;
  int degree;
  int J;
  // Under the stopping rule every vector carries the vote's entries after its 2M.
  bool voting;
  core::RoundSchedule schedule;
  std::int64_t retention;
  std::uint64_t incarnation;
  fs::path results_path;
  dds::ExchangeSession session;
};

AgentApp::Plan::Plan(const AgentApp& app)
    : net(problem::build_network(app.cfg_)),
      model(problem::build_model(app.cfg_)),
      neighbours(net.graph.neighbours[static_cast<std::size_t>(app.opts_.id)]),
      degree(static_cast<int>(neighbours.size())),
      J(app.cfg_.iterations_per_epoch()),
      voting(app.cfg_.algorithm.tolerance > 0),
      // Auto steps: the agents agree on the network's edges first, in as many rounds as the graph's
      // diameter (every agent knows the graph from the config).
      schedule{static_cast<std::uint32_t>(app.cfg_.algorithm.runs.size()), app.cfg_.algorithm.epochs, J,
               problem::agreement_rounds(app.cfg_, net)},
      retention(retention_rounds(app.cfg_, J, schedule)),
      incarnation(net::make_incarnation(app.starts_before_, static_cast<std::uint32_t>(std::random_device{}()))),
      results_path(fs::path(app.cfg_.output.dir) / "agents" / ("agent-" + std::to_string(app.opts_.id) + ".json")) {
  session.agent = app.opts_.id;
  session.neighbours = neighbours;
  session.dim = 2 * model.features() + (voting ? core::kVoteEntries : 0);
  session.run_id = app.cfg_.swarm.run_id;
  session.incarnation = incarnation;
  session.fingerprint = app.fingerprint_;
  session.schedule = schedule;
  session.retention = retention;
}

/// What the agent says of itself: its fdpe_status sample, and the service manager's STATUS= line.
class AgentApp::StatusBoard {
 public:
  StatusBoard(dds::StatusPublisher& status, const AgentApp& app, std::uint64_t incarnation)
      : status_(status), runs_(app.cfg_.algorithm.runs) {
    st.agent = app.opts_.id;
    st.run_id = app.cfg_.swarm.run_id;
    st.incarnation = incarnation;
    st.sq_error = st.sq_emp_error = std::nan("");
  }

  void say(const std::string& state, const core::AgentRunner* r) {
    st.state = state;
    if (r != nullptr) {
      st.run = r->tag().run;
      st.epoch = r->tag().epoch;
      st.iteration = r->tag().iteration;
      if (r->algorithm() != nullptr) {
        const auto t = r->algorithm()->theta();
        st.theta.assign(t.data(), t.data() + t.size());
      }
    }
    st.timestamp_ns = 0;
    status_.publish(st);
    runtime::notify::status(status_line(st, runs_, r != nullptr));
  }

  dds::AgentStatus st;

 private:
  dds::StatusPublisher& status_;
  const std::vector<config::RunConfig>& runs_;
};

/// The runner's observers, declared in the order they are added (and destroyed in reverse), and
/// the checkpoints they write.
class AgentApp::Observers {
 public:
  Observers(AgentApp& app, const std::string& data_digest, dds::ReferenceSubscriber& references,
            dds::DdsNeighbourExchange& exchange, StatusBoard& board);
  Observers(const Observers&) = delete;
  Observers& operator=(const Observers&) = delete;

  /// Adds them to the runner, in this order.
  void attach(core::AgentRunner& runner);
  /// Continues from the checkpoint: the recorded runs, the exchange's state, the runner's position.
  void resume(core::AgentRunner& runner);
  agent::AgentCheckpoint checkpoint_of(const core::AgentRunner& r, bool complete);

 private:
  // What the observers' callbacks and checkpoint_of() use.
  AgentApp& app_;
  const std::string& data_digest_;
  dds::ReferenceSubscriber& references_;
  dds::DdsNeighbourExchange& exchange_;
  StatusBoard& board_;

 public:
  agent::ResultsRecorder recorder;
  // The data generator's references, kept in the state directory on first receipt: an agent
  // restarted after the generator has left still logs (and reports) its errors.
  std::optional<agent::References> kept_refs;
  bool refs_saved;
  agent::EpochLogger logger;
  agent::StatusReporter reporter;
  agent::CheckpointWriter writer;
  agent::Checkpointer checkpointer;
  MatchedAtStart matched;
  ReadyNotifier ready;
};

AgentApp::Observers::Observers(AgentApp& app, const std::string& data_digest, dds::ReferenceSubscriber& references,
                               dds::DdsNeighbourExchange& exchange, StatusBoard& board)
    : app_(app),
      data_digest_(data_digest),
      references_(references),
      exchange_(exchange),
      board_(board),
      recorder(app.cfg_.algorithm.runs),
      kept_refs(app.state_->load_references(app.fingerprint_, app.cfg_.swarm.run_id)),
      refs_saved(kept_refs.has_value()),
      logger(app.cfg_.algorithm.runs,
             [this]() -> std::optional<agent::References> {
               if (auto r = references_.latest()) {
                 agent::References got{r->theta_o, r->theta_emp};
                 if (!refs_saved) {
                   app_.state_->save_references(app_.fingerprint_, app_.cfg_.swarm.run_id, got);
                   refs_saved = true;
                 }
                 return got;
               }
               return kept_refs;
             },
             std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                 std::chrono::duration<double>(app.cfg_.agent.epoch_log_interval_s))),
      reporter([this](const std::string& state, const core::AgentRunner* r) {
        board_.st.sq_error = logger.sq_error();
        board_.st.sq_emp_error = logger.sq_emp_error();
        board_.say(state, r);
      }),
      writer(*app.state_),
      checkpointer(writer, [this](const core::AgentRunner& r) { return checkpoint_of(r, false); }),
      matched(exchange),
      ready(app.cfg_.algorithm.runs) {}

void AgentApp::Observers::attach(core::AgentRunner& runner) {
  for (core::RunnerObserver* o :
       std::initializer_list<core::RunnerObserver*>{&recorder, &logger, &reporter, &checkpointer, &matched, &ready})
    runner.add_observer(*o);
  recorder.set_journal(&app_.state_->journal());
}

void AgentApp::Observers::resume(core::AgentRunner& runner) {
  recorder.restore(app_.checkpoint_->runs);
  exchange_.restore(app_.checkpoint_->exchange);
  runner.resume(app_.checkpoint_->position);
}

agent::AgentCheckpoint AgentApp::Observers::checkpoint_of(const core::AgentRunner& r, bool complete) {
  agent::AgentCheckpoint c;
  c.fingerprint = app_.fingerprint_;
  c.run_id = app_.cfg_.swarm.run_id;
  c.agent = app_.opts_.id;
  c.data_digest = data_digest_;
  c.complete = complete;
  c.position = r.position();
  if (!complete) {
    // Into the storage of the last checkpoint written: at a checkpoint the agent's thread then
    // copies the retained rounds without allocating a vector for each.
    c.exchange = writer.take_spare();
    exchange_.save(c.exchange);
  }
  c.runs = recorder.summary(&c.recorded);
  app_.state_->journal().flush();  // the checkpoint names written records only
  c.journal_records = app_.state_->journal().records();
  c.journal_chain = app_.state_->journal().chain();
  return c;
}

int AgentApp::run() {
  const Plan plan(*this);
  log_start(plan.neighbours, plan.incarnation);

  // ---- logged data (scenario.kind dataset): the agent's own file, read before DDS starts -------
  // (an HDF5 file is read in a forked child, which is safest before Fast DDS's threads exist).
  std::string data_digest;
  std::optional<problem::AgentData> logged = load_log(plan.J, &data_digest);
  if (checkpoint_ && checkpoint_->complete) return report_already_complete(plan);

  // ---- DDS ------------------------------------------------------------------------------------
  // Bounds the teardown of everything below (declared first: destroyed last); armed on return.
  runtime::TeardownDeadline teardown;
  auto finish = [&teardown](int code) {
    teardown.arm(kTeardownS, code, "fdpe-agent: deleting its DDS entities");
    return code;
  };
  dds::Participant participant(cfg_.dds, "fdpe-agent-" + std::to_string(opts_.id), opts_.participant_id,
                               security::agent_identity(opts_.id));
  // WATCHDOG=1 from this thread: every DDS wait below wakes for it, and every round ticks it.
  participant.set_keepalive(runtime::notify::keepalive_interval_s(), runtime::notify::alive);
  dds::StatusPublisher status(participant, cfg_.dds, opts_.id);
  dds::ReferenceSubscriber references(participant, cfg_.dds, cfg_.swarm.run_id);
  dds::DdsNeighbourExchange exchange(participant, cfg_.dds, plan.session, stop_.token());
  StatusBoard board(status, *this, plan.incarnation);

  // ---- data: its log, or its own copy, else from the data generator (then kept) ------------------
  std::optional<core::RawDataset> raw = logged ? std::nullopt : load_data_copy();
  if (!raw && !logged) {
    const int code = receive_data(participant, board, &raw);
    if (code != runtime::kExitOk) return finish(code);
  }
  const problem::AgentData data = agent_data_of(plan.model, &logged, &raw);
  board.say("data_received", nullptr);

  // ---- the runner and its observers -----------------------------------------------------------
  const core::ProblemSpec spec = problem::problem_spec(cfg_, data.data->M);
  const core::AgentRunner::Options ro = runner_options(plan, data, spec);
  core::AgentRunner runner(opts_.id, plan.schedule,
                           problem::algorithm_factory(cfg_, cfg_.algorithm.runs, opts_.id, data.data, spec, plan.net),
                           exchange, ro);
  Observers observers(*this, data_digest, references, exchange, board);
  observers.attach(runner);
  if (checkpoint_) observers.resume(runner);
  notify_start_barrier(plan.neighbours, cfg_.dds.domain);
  const core::RunnerOutcome outcome = runner.run(stop_.token());

  // ---- the end ----------------------------------------------------------------------------------
  return finish(end_session(outcome, runner, exchange, observers, board, plan));
}

/// The results file's header: who, and which start of the agent this is.
report::AgentResults AgentApp::results_of_this_start(int degree) const {
  report::AgentResults results;
  results.agent = opts_.id;
  results.run_id = cfg_.swarm.run_id;
  results.degree = degree;
  results.starts = starts_before_ + 1;
  return results;
}

/// A complete checkpoint: nothing is left to do, the results are in the checkpoint.
int AgentApp::report_already_complete(const Plan& plan) const {
  report::AgentResults results = results_of_this_start(plan.degree);
  results.runs = checkpoint_->runs;
  results.exit_code = runtime::kExitOk;
  report::write_agent_results(plan.results_path, results);
  if (cfg_.scenario.kind == config::ScenarioKind::kDataset) write_value(results.runs);
  runtime::log_info("already_complete",
                    {{"checkpoint", checkpoint_generation_}, {"results", plan.results_path.string()}});
  runtime::notify::ready("complete (checkpoint " + std::to_string(checkpoint_generation_) + "); nothing to do");
  return runtime::kExitOk;
}

/// The agent's own dataset copy in its state directory, if it is one of this run and configuration
/// (else nullopt, and a warning when there was a copy it cannot use).
std::optional<core::RawDataset> AgentApp::load_data_copy() const {
  std::string copy_problem;
  std::optional<core::RawDataset> raw;
  if (auto copy = state_->load_data(&copy_problem)) {
    if (copy->fingerprint == fingerprint_ && copy->run_id == cfg_.swarm.run_id && copy->data.agent == opts_.id) {
      raw = std::move(copy->data);
      runtime::log_info("data_loaded", {{"source", "state_dir"}, {"samples", raw->size()}});
    } else {
      copy_problem = "the dataset copy belongs to another run or configuration";
    }
  }
  if (!copy_problem.empty())
    runtime::log_warn("data_copy_unusable", {{"detail", copy_problem}, {"action", "waiting for fdpe-datagen"}});
  return raw;
}

/// Waits for its trajectory from the data generator and keeps it in the state directory. Returns
/// kExitOk with *raw set, else the exit code to end with: stopped, or no data in time.
int AgentApp::receive_data(dds::Participant& participant, StatusBoard& board, std::optional<core::RawDataset>* raw) {
  const auto& dcfg = cfg_.dds;
  board.say("waiting_data", nullptr);
  {
    dds::TrajectorySubscriber trajectories(participant, dcfg, cfg_.swarm.run_id, opts_.id);
    *raw = trajectories.wait_for(opts_.id, dcfg.start_timeout_s, stop_.token());
  }  // the reader goes, and with it Fast DDS's copy of the sample, before the dataset is saved
  if (!*raw) {
    if (stop_.stop_requested()) return runtime::kExitStopped;
    runtime::log_error("timeout", {{"for", "trajectory"},
                                   {"waited_s", dcfg.start_timeout_s},
                                   {"hint", "is fdpe-datagen running on DDS domain " + std::to_string(dcfg.domain) +
                                                " with run_id " + cfg_.swarm.run_id + "?"}});
    board.say("no_data", nullptr);
    return runtime::kExitTimeout;
  }
  agent::DataCopy copy{fingerprint_, cfg_.swarm.run_id, std::move(**raw)};  // moved in and out: no copy
  state_->save_data(copy);  // before confirming
  *raw = std::move(copy.data);
  runtime::log_info("data_received",
                    {{"samples", (*raw)->size()}, {"behaviour", (*raw)->behaviour}, {"kept_in", state_->dir().string()}});
  return runtime::kExitOk;
}

/// The run's data, from the log or converted from the raw samples; both are released.
problem::AgentData AgentApp::agent_data_of(const problem::Model& model, std::optional<problem::AgentData>* logged,
                                           std::optional<core::RawDataset>* raw) const {
  problem::AgentData data = *logged ? std::move(**logged) : problem::build_agent_data(cfg_, model, **raw);
  logged->reset();
  raw->reset();  // converted (and kept on disk): the run needs only the features
  // The load's buffers (the DDS sample, its decoding, the copy's encoding) are free now; give
  // them back rather than keep them resident for the whole run (docs/benchmarks.md, "Memory").
  runtime::release_freed_memory();
  if (data.importance.collapsed)
    runtime::log_warn("importance_collapse", {{"effective_sample_size", data.importance.effective_sample_size},
                                              {"samples", data.data->size()}});
  return data;
}

core::AgentRunner::Options AgentApp::runner_options(const Plan& plan, const problem::AgentData& data,
                                                    const core::ProblemSpec& spec) const {
  core::AgentRunner::Options ro;
  ro.checkpoint_every_epochs = cfg_.agent.checkpoint_every_epochs;
  ro.checkpoint_max_rounds = cfg_.agent.checkpoint_max_rounds;
  ro.refuse_non_finite = true;  // a non-finite vector cannot go on the wire: report the divergence now
  ro.tolerance = cfg_.algorithm.tolerance;
  ro.vote_rounds = plan.voting ? plan.net.graph.diameter() : 0;
  if (problem::needs_step_edges(cfg_)) {  // auto steps (a swarm of one agrees with itself in 0 rounds)
    const core::BlockSteps own = core::local_step_edges(*data.data, spec, cfg_.iterations_per_epoch());
    ro.agreement = problem::agreement_of(own);
    ro.agreement_dim = plan.session.dim;
    runtime::log_info("step_edges",
                      {{"theta", own.theta}, {"omega", own.omega}, {"agreement_rounds", plan.schedule.agreement}});
  }
  return ro;
}

/// The final checkpoint (or why the session failed), the results file, the last status and the
/// agent_end line. Returns the exit code.
int AgentApp::end_session(core::RunnerOutcome outcome, const core::AgentRunner& runner,
                          const dds::DdsNeighbourExchange& exchange, Observers& observers, StatusBoard& board,
                          const Plan& plan) {
  agent::CheckpointWriter& writer = observers.writer;
  const int exit_code = exit_code_of(outcome, exchange.protocol().failure());
  writer.flush();  // the checkpoints submitted so far are durable (or this throws)
  if (outcome == core::RunnerOutcome::kCompleted) {
    writer.submit(observers.checkpoint_of(runner, true));
    writer.flush();
  } else if (outcome != core::RunnerOutcome::kStopped && outcome != core::RunnerOutcome::kDiverged) {
    const int lost = exchange.protocol().lost_agent();
    runtime::log_error("session_failed", {{"outcome", core::to_string(outcome)},
                                          {"status", core::to_string(runner.exchange_status())},
                                          {"neighbour", lost},
                                          {"tag", tag_json(runner.tag())}});
  }
  report::AgentResults results = results_of_this_start(plan.degree);
  results.writer_matched = observers.matched.writer;
  results.reader_matched = observers.matched.reader;
  results.writer_matched_at_end = exchange.writer_matched();
  results.reader_matched_at_end = exchange.reader_matched();
  results.counters = counters_json(exchange.protocol().counters(), exchange.transport_rejected());
  results.counters["checkpoints"] = writer.written();
  results.counters["checkpoint_seconds"] = writer.seconds();
  results.counters["checkpoint_wait_seconds"] = writer.wait_seconds();
  results.runs = observers.recorder.snapshot();
  results.exit_code = exit_code;
  report::write_agent_results(plan.results_path, results);
  if (exit_code == runtime::kExitOk && cfg_.scenario.kind == config::ScenarioKind::kDataset)
    write_value(results.runs);
  board.say(exit_code == runtime::kExitOk ? "done" : exit_code == runtime::kExitStopped ? "stopped" : "failed",
            &runner);
  nlohmann::json end = counters_json(exchange.protocol().counters(), exchange.transport_rejected());
  end["exit_code"] = exit_code;
  end["outcome"] = core::to_string(outcome);
  end["max_rss_kb"] = runtime::peak_resident_kb();  // the peak: the dataset's load, usually
  end["rss_kb"] = runtime::resident_kb();            // at the end: what the run itself held
  end["results"] = plan.results_path.string();
  end["checkpoints"] = writer.written();
  end["checkpoint_wait_seconds"] = writer.wait_seconds();
  runtime::log_info("agent_end", end);
  return exit_code;
}

}  // namespace fdpe::services
