#include "agent_app.hpp"

#include <sys/resource.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <optional>

#include "fdpe/core/errors.hpp"
#include "fdpe/dds/exchange.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/dds/reference.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/dds/trajectory.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/sim/scenario.hpp"

namespace fdpe::services {

namespace {

using Clock = std::chrono::steady_clock;
namespace fs = std::filesystem;

std::vector<double> to_vec(const Eigen::Ref<const Eigen::VectorXd>& v) { return {v.data(), v.data() + v.size()}; }

std::vector<std::string> to_hex(const std::vector<double>& v) {
  std::vector<std::string> h;
  for (double d : v) h.push_back(report::double_hex(d));
  return h;
}

double sq_dist(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size() || a.empty()) return std::nan("");
  double s = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) s += (a[i] - b[i]) * (a[i] - b[i]);
  return s;
}

/// What one algorithm run of this agent produced; written to the results file.
struct RunRecord {
  std::string name;
  core::AlgorithmKind kind{};
  std::vector<std::vector<double>> theta_per_epoch;  ///< epoch 0 (initial) .. last completed
  bool diverged = false;
  std::string error;
  double seconds = 0.0;
  std::int64_t iterations = 0;
};

/// Matched counts at the start barrier: by the end, neighbours that finished first have left.
struct Matched {
  int writer = -1, reader = -1;
};

void write_results_file(const fs::path& path, const config::Config& cfg, int id, int degree,
                        const std::vector<RunRecord>& runs, const dds::DdsNeighbourExchange& ex,
                        const Matched& at_start) {
  nlohmann::json j;
  j["agent"] = id;
  j["run_id"] = cfg.swarm.run_id;
  j["degree"] = degree;
  j["writer_matched"] = at_start.writer;  // at the start barrier
  j["reader_matched"] = at_start.reader;
  j["writer_matched_at_end"] = ex.writer_matched();
  j["reader_matched_at_end"] = ex.reader_matched();
  const auto c = ex.counters();
  j["counters"] = {{"published", c.published},
                   {"accepted", c.accepted},
                   {"stale", c.stale},
                   {"duplicates", c.duplicates},
                   {"rejected", c.rejected}};
  j["runs"] = nlohmann::json::array();
  for (const auto& r : runs) {
    nlohmann::json jr;
    jr["name"] = r.name;
    jr["algorithm"] = core::to_string(r.kind);
    jr["epochs_completed"] = r.theta_per_epoch.empty() ? 0 : static_cast<std::int64_t>(r.theta_per_epoch.size()) - 1;
    jr["diverged"] = r.diverged;
    jr["error"] = r.error;
    jr["seconds"] = r.seconds;
    jr["iterations"] = r.iterations;
    jr["iterations_per_s"] = r.seconds > 0 ? static_cast<double>(r.iterations) / r.seconds : 0.0;
    if (!r.theta_per_epoch.empty()) {
      jr["final_theta"] = r.theta_per_epoch.back();
      jr["final_theta_hex"] = to_hex(r.theta_per_epoch.back());
    }
    nlohmann::json per = nlohmann::json::array();
    for (const auto& th : r.theta_per_epoch) per.push_back(to_hex(th));
    jr["theta_hex_per_epoch"] = std::move(per);
    j["runs"].push_back(std::move(jr));
  }
  fs::create_directories(path.parent_path());
  const fs::path tmp = path.string() + ".tmp";
  {
    std::ofstream f(tmp);
    if (!f) throw std::runtime_error(tmp.string() + ": cannot write agent results");
    f << j.dump() << "\n";
    if (!f) throw std::runtime_error(tmp.string() + ": cannot write agent results");
  }
  fs::rename(tmp, path);  // readers never see a half-written file
}

}  // namespace

AgentApp::AgentApp(config::Config cfg, AgentOptions opts) : cfg_(std::move(cfg)), opts_(std::move(opts)) {
  if (opts_.id < 0 || opts_.id >= cfg_.swarm.agents)
    throw config::ConfigError(cfg_.source + ": --id " + std::to_string(opts_.id) + " is not an agent of this swarm (0.." +
                              std::to_string(cfg_.swarm.agents - 1) + " for swarm.agents " +
                              std::to_string(cfg_.swarm.agents) + ")");
  if (!opts_.results_dir.empty()) cfg_.output.dir = opts_.results_dir;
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
}

void AgentApp::stop() {
  stop_.store(true);
  std::lock_guard<std::mutex> lk(exchange_mu_);  // run() cannot destroy the exchange meanwhile
  if (auto* ex = static_cast<dds::DdsNeighbourExchange*>(exchange_)) ex->stop();
}

int AgentApp::run() {
  const int id = opts_.id;
  const auto& dcfg = cfg_.dds;
  // Everything but the data is derived from the config, exactly as the simulator does.
  const sim::Network net = sim::build_network(cfg_);
  const core::LqrSolution lqr = core::solve_auv_lqr(cfg_.scenario.auv);
  const std::vector<int>& neighbours = net.graph.neighbours[static_cast<std::size_t>(id)];
  const int degree = static_cast<int>(neighbours.size());
  runtime::log_info("agent_start", {{"config", cfg_.source},
                                    {"run_id", cfg_.swarm.run_id},
                                    {"agents", cfg_.swarm.agents},
                                    {"neighbours", neighbours},
                                    {"domain", dcfg.domain},
                                    {"runs", cfg_.algorithm.runs.size()}});

  dds::Participant participant(dcfg, "fdpe-agent-" + std::to_string(id), opts_.participant_id);
  dds::StatusPublisher status(participant, dcfg);
  dds::TrajectorySubscriber trajectories(participant, dcfg, cfg_.swarm.run_id, id);
  dds::ReferenceSubscriber references(participant, dcfg, cfg_.swarm.run_id);
  dds::DdsNeighbourExchange exchange(participant, dcfg, cfg_.swarm.run_id, id, neighbours, 6);
  {
    std::lock_guard<std::mutex> lk(exchange_mu_);
    exchange_ = &exchange;
  }
  struct Detach {  // stop() must never touch the exchange after it is gone
    std::mutex& mu;
    void*& p;
    ~Detach() {
      std::lock_guard<std::mutex> lk(mu);
      p = nullptr;
    }
  } detach{exchange_mu_, exchange_};
  if (stop_.load()) exchange.stop();

  dds::AgentStatus st;
  st.agent = id;
  st.run_id = cfg_.swarm.run_id;
  st.sq_error = st.sq_emp_error = std::nan("");
  auto say = [&](const std::string& state) {
    st.state = state;
    st.timestamp_ns = 0;
    status.publish(st);
  };
  say("waiting_data");

  // ---- start barrier: own data, then every neighbour matched --------------------------------
  const auto raw = trajectories.wait_for(id, dcfg.start_timeout_s, &stop_);
  if (!raw) {
    if (stop_.load()) return runtime::kExitStopped;
    runtime::log_error("timeout", {{"for", "trajectory"},
                                   {"waited_s", dcfg.start_timeout_s},
                                   {"hint", "is fdpe-datagen running on DDS domain " + std::to_string(dcfg.domain) +
                                                " with run_id " + cfg_.swarm.run_id + "?"}});
    say("no_data");
    return runtime::kExitTimeout;
  }
  const sim::AgentData data = sim::build_agent_data(cfg_, lqr, *raw);
  if (data.importance.collapsed)
    runtime::log_warn("importance_collapse", {{"effective_sample_size", data.importance.effective_sample_size},
                                              {"samples", data.data->size()}});
  say("data_received");
  runtime::log_info("data_received", {{"samples", data.data->size()}, {"behaviour", raw->behaviour}});
  if (!exchange.wait_matched(dcfg.start_timeout_s)) {
    if (stop_.load()) return runtime::kExitStopped;
    runtime::log_error("timeout", {{"for", "neighbour_matching"},
                                   {"writer_matched", exchange.writer_matched()},
                                   {"reader_matched", exchange.reader_matched()},
                                   {"degree", degree},
                                   {"waited_s", dcfg.start_timeout_s}});
    say("failed");
    return runtime::kExitTimeout;
  }
  const Matched matched{exchange.writer_matched(), exchange.reader_matched()};
  runtime::log_info("matched", {{"writer_matched", matched.writer},
                                {"reader_matched", matched.reader},
                                {"degree", degree}});

  // ---- the runs ------------------------------------------------------------------------------
  const core::ProblemSpec spec = sim::problem_spec(cfg_, data.data->M);
  std::optional<dds::Reference> ref;
  std::vector<RunRecord> records;
  const fs::path results_path = fs::path(cfg_.output.dir) / "agents" / ("agent-" + std::to_string(id) + ".json");
  int exit_code = runtime::kExitOk;
  std::vector<const double*> nbr;

  for (std::size_t r = 0; r < cfg_.algorithm.runs.size() && exit_code == runtime::kExitOk; ++r) {
    const auto& run = cfg_.algorithm.runs[r];
    auto alg = core::make_agent_algorithm(id, data.data, spec, sim::algorithm_params(cfg_, run), net.graph, net.L,
                                          cfg_.swarm.seed);
    RunRecord rec;
    rec.name = run.name;
    rec.kind = run.kind;
    rec.theta_per_epoch.push_back(to_vec(alg->theta()));
    st.run = static_cast<std::uint32_t>(r);
    st.epoch = 0;
    st.iteration = 0;
    st.theta = rec.theta_per_epoch.back();
    say("running");
    runtime::log_info("run_start", {{"run", run.name}, {"algorithm", core::to_string(run.kind)},
                                    {"epochs", cfg_.algorithm.epochs}});
    const auto t0 = Clock::now();
    auto last_epoch_t = t0;
    try {
      for (std::int64_t e = 0; e < cfg_.algorithm.epochs && exit_code == runtime::kExitOk; ++e) {
        for (int i = 0; i < alg->iterations_per_epoch(); ++i) {
          const core::IterationTag tag{static_cast<std::uint32_t>(r), e, i};
          const std::vector<double>& phi = alg->local_step();
          // A non-finite vector cannot go on the wire (the exchange refuses it). The simulator
          // carries it to the epoch end and reports the divergence there; report it now, for
          // the same epoch, with the same exit code.
          for (double v : phi)
            if (!std::isfinite(v)) throw core::DivergenceError(id, e, INFINITY, core::to_string(run.kind));
          exchange.publish(tag, phi);
          const core::ExchangeStatus s = exchange.collect(tag, nbr);
          if (s != core::ExchangeStatus::kOk) {
            exit_code = s == core::ExchangeStatus::kStopped ? runtime::kExitStopped : runtime::kExitTimeout;
            runtime::log_error(s == core::ExchangeStatus::kStopped ? "stopped" : "exchange_failed",
                               {{"run", run.name},
                                {"tag", tag.str()},
                                {"status", s == core::ExchangeStatus::kPeerLost  ? "peer_lost"
                                           : s == core::ExchangeStatus::kTimeout ? "timeout"
                                                                                 : "stopped"}});
            break;
          }
          alg->combine(nbr);
          ++rec.iterations;
        }
        if (exit_code != runtime::kExitOk) break;
        // Epoch boundary: record, report, log.
        rec.theta_per_epoch.push_back(to_vec(alg->theta()));
        if (!ref) ref = references.latest();
        const auto now = Clock::now();
        const double dt = std::chrono::duration<double>(now - last_epoch_t).count();
        last_epoch_t = now;
        st.epoch = e + 1;
        st.theta = rec.theta_per_epoch.back();
        nlohmann::json line = {{"run", run.name},
                               {"epoch", e + 1},
                               {"theta", st.theta},
                               {"iterations_per_s", dt > 0 ? alg->iterations_per_epoch() / dt : 0.0}};
        if (ref) {
          st.sq_error = sq_dist(st.theta, ref->theta_o);
          st.sq_emp_error = sq_dist(st.theta, ref->theta_emp);
          line["sq_error"] = st.sq_error;
          line["sq_emp_error"] = st.sq_emp_error;
        }
        runtime::log_info("epoch", line);
        say("running");
      }
    } catch (const core::DivergenceError& d) {
      rec.diverged = true;
      rec.error = d.what();
      rec.theta_per_epoch.push_back(to_vec(alg->theta()));
      runtime::log_error("diverged", {{"run", run.name}, {"epoch", d.epoch()}, {"error", d.what()}});
      exit_code = runtime::kExitDiverged;
    }
    rec.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    runtime::log_info("run_end", {{"run", run.name},
                                  {"epochs", static_cast<std::int64_t>(rec.theta_per_epoch.size()) - 1},
                                  {"seconds", rec.seconds},
                                  {"iterations_per_s", rec.seconds > 0 ? rec.iterations / rec.seconds : 0.0},
                                  {"final_theta", rec.theta_per_epoch.back()},
                                  {"final_theta_hex", to_hex(rec.theta_per_epoch.back())}});
    records.push_back(std::move(rec));
  }

  // ---- end barrier: neighbours hold our last vector before we leave ------------------------------
  if (exit_code == runtime::kExitOk && !exchange.wait_acknowledged(dcfg.end_timeout_s)) {
    if (stop_.load()) {
      exit_code = runtime::kExitStopped;
    } else {
      runtime::log_error("timeout", {{"for", "acknowledgments"}, {"waited_s", dcfg.end_timeout_s}});
      exit_code = runtime::kExitTimeout;
    }
  }
  write_results_file(results_path, cfg_, id, degree, records, exchange, matched);
  const auto c = exchange.counters();
  say(exit_code == runtime::kExitOk ? "done" : exit_code == runtime::kExitStopped ? "stopped" : "failed");
  status.wait_acknowledged(2.0, nullptr);  // best effort: let monitors see the final state
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  runtime::log_info("agent_end", {{"exit_code", exit_code},
                                  {"max_rss_kb", ru.ru_maxrss},
                                  {"results", results_path.string()},
                                  {"published", c.published},
                                  {"stale", c.stale},
                                  {"duplicates", c.duplicates},
                                  {"rejected", c.rejected}});
  return exit_code;
}

}  // namespace fdpe::services
