// fuzz_seed_gen: writes the seed corpora of the fuzzers (docs/fuzzing.md) from a real session,
// so that the seeds are what the readers see in production:
//   wire/             serialized samples of every topic, as a DataWriter sends them
//   checkpoint/       agent checkpoint and dataset copy payloads (CBOR)
//   checkpoint_file/  the same as the files CheckpointStore writes
//   journal/          results journals with the count and chain their checkpoint names
//   csv_log/          CSV logs for fuzz_csv_log's two layouts (fuzz_support.hpp): hand-written
//                     ones with every form the reader takes (quotes, CRLF, blank lines, flags,
//                     NaN and infinities) or refuses, and the session's own transitions and
//                     features as %.17g text; each is checked to be taken or refused as it says
// The session is the built-in default configuration shortened to kEpochs epochs, run in process
// over net::MemoryNetwork (the agents' real PeerProtocol, in memory); agent 0 records its results
// and is checkpointed as fdpe-agent does it.
// Usage: fuzz_seed_gen <corpus folder> (tests/fuzz/make_corpus.sh runs it; the config corpus is
// the repository's YAML files, which the script copies). Deterministic: the same build writes
// the same bytes. Exit 0, or 1 with a message.
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "fdpe/agent/checkpoint.hpp"
#include "fdpe/agent/journal.hpp"
#include "fdpe/agent/observers.hpp"
#include "fdpe/core/logged.hpp"
#include "fdpe/core/runner.hpp"
#include "fdpe/net/memory_network.hpp"
#include "fdpe/runtime/checkpoint_store.hpp"
#include "fdpe/runtime/durable_file.hpp"
#include "fdpe/problem/dataset.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/sim/simulator.hpp"
#include "fdpePubSubTypes.h"
#include "fuzz_support.hpp"
#include "wire.hpp"

namespace {

using namespace fdpe;
namespace fs = std::filesystem;

constexpr std::int64_t kEpochs = 3;          ///< of the seed session: small files, every run started
constexpr std::uint32_t kCheckpointRun = 1;  ///< the session is checkpointed in run 1 ...
constexpr std::int64_t kCheckpointEpoch = 1; ///< ... at the start of its epoch 1
constexpr int kTrajectorySeedTransitions = 8;  ///< keeps the trajectory seed small
/// Rounds of vectors the exchange keeps (agents keep 3 x checkpoint interval + 2 = 92): keeps the
/// checkpoint seed a few KiB (libFuzzer's input size limit is the largest seed's size).
constexpr std::int64_t kSeedRetention = 4;
constexpr double kSeedRunSeconds = 0.25;     ///< each run's recorded wall time in the checkpoint seed

void write(const fs::path& file, const std::vector<std::uint8_t>& bytes) {
  fs::create_directories(file.parent_path());
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error("cannot write " + file.string());
}

template <class PubSubType, class Sample>
std::vector<std::uint8_t> serialize(Sample& s) {
  PubSubType type;
  eprosima::fastrtps::rtps::SerializedPayload_t payload(type.getSerializedSizeProvider(&s)());
  if (!type.serialize(&s, &payload)) throw std::runtime_error("serialize failed");
  return {payload.data, payload.data + payload.length};
}

/// A journal seed: u8 runs, u64 count, u64 chain, then the file (fuzz_journal.cpp).
std::vector<std::uint8_t> journal_seed(std::size_t runs, std::uint64_t count, std::uint64_t chain,
                                       const fs::path& file) {
  std::vector<std::uint8_t> b{static_cast<std::uint8_t>(runs)};
  for (std::uint64_t v : {count, chain})
    for (int i = 0; i < 8; ++i) b.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
  const auto content = runtime::read_file(file);
  b.insert(b.end(), content.begin(), content.end());
  return b;
}

/// The checkpoint file a CheckpointStore writes for `payload` (generation 1, the first save).
std::vector<std::uint8_t> checkpoint_file(const fs::path& scratch, const std::vector<std::uint8_t>& payload) {
  fs::remove_all(scratch);
  fs::create_directories(scratch);
  runtime::CheckpointStore store(scratch, 1);
  const std::uint64_t g = store.save(payload);
  return runtime::read_file(scratch / runtime::checkpoint_file_name(g));
}

// ---- csv_log/ ----------------------------------------------------------------------------------

/// What a CSV seed is meant to reach with one of fuzz_csv_log's layouts.
enum class CsvExpect { kConverts, kConversionRefuses, kParserRefuses };

const char* to_string(CsvExpect e) {
  return e == CsvExpect::kConverts ? "converts" : e == CsvExpect::kConversionRefuses ? "is refused by the conversion"
                                                                                        : "is refused by the parser";
}

CsvExpect csv_outcome(const problem::CsvLayout& layout, const core::LogConversion& conv, const std::string& text) {
  problem::AgentLog log;
  try {
    problem::CsvLogParser p(layout, "seed.csv");
    p.feed(text.data(), text.size());
    log = p.finish();
  } catch (const problem::DatasetError&) {
    return CsvExpect::kParserRefuses;
  }
  try {
    (void)core::to_local_dataset(std::move(log.data), conv);
  } catch (const core::InvalidArgument&) {
    return CsvExpect::kConversionRefuses;
  }
  return CsvExpect::kConverts;
}

/// A fuzz_csv_log input: the split byte (fuzz_csv_log.cpp), then the file. Throws when the file
/// does not reach what `fleet` and `columns` say with the fuzzer's two layouts.
void write_csv_seed(const fs::path& file, std::uint8_t split, const std::string& text, CsvExpect fleet,
                    CsvExpect columns) {
  const CsvExpect got_fleet = csv_outcome(fuzz::csv_fleet_layout(), fuzz::csv_fleet_conversion(), text);
  const CsvExpect got_columns = csv_outcome(fuzz::csv_columns_layout(), fuzz::csv_columns_conversion(), text);
  if (got_fleet != fleet || got_columns != columns)
    throw std::runtime_error(file.filename().string() + ": with the fleet layout it " + to_string(got_fleet) +
                             " (meant: " + to_string(fleet) + "), with the columns layout it " + to_string(got_columns) +
                             " (meant: " + to_string(columns) + ")");
  std::vector<std::uint8_t> b{split};
  b.insert(b.end(), text.begin(), text.end());
  write(file, b);
}

std::string g17(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

void write_csv_seeds(const fs::path& dir, const std::vector<core::RawDataset>& raw, const core::LocalDataset& features) {
  using E = CsvExpect;
  // A fleet file: agents 0 to 2 interleaved, quoted names and fields, an ignored column with a
  // quoted comma and "", flags in every accepted form.
  write_csv_seed(dir / "fleet-quoted.csv", 0x00,
                 "\"agent\",\"y\",\"z\",\"a\",\"y2\",\"z2\",\"r\",\"done\",\"cut\",\"mu\",\"pi\",note\n"
                 "0,0.5,-0.25,1,0.5,-0.2,1.0,0,0,0.5,0.5,\"a, b\"\n"
                 "1,\"0.125\",-1.5e-3,0,0.1,0.2,-2,false,true,0.25,1,\"say \"\"hi\"\"\"\n"
                 "2,1,2,1,3,4,5,TRUE,False,1,0,\n"
                 "1,+3.5,\"-0\",1,2.5,-0.5,0.75,1,0,0.75,0.5,x\n"
                 "1.0,-0.5,0.25,0,-0.4,0.3,0.0,0.0,1.0,1,0,\"\"\n",
                 E::kConverts, E::kParserRefuses);
  // CRLF line ends, blank and whitespace-only lines, padded fields, no newline at the end; fed
  // in pieces of 6 bytes, so that \r and \n fall into different pieces.
  write_csv_seed(dir / "crlf-blank-lines.csv", 0x85,
                 "agent,y,z,a,y2,z2,r,done,cut,mu,pi\r\n"
                 "\r\n"
                 "1, 0.1 ,\t0.2,1,0.3,0.4,1e-3,0,0,0.5,0.5\r\n"
                 "   \t\r\n"
                 "\n"
                 "1,-1E2,2.5e+1,0,1,2,3,1,0,0.125,1\r\n"
                 "1,0,0,1,0,0,0,0,1,1,0.25",
                 E::kConverts, E::kParserRefuses);
  // Parsed as numbers, refused by the conversion: NaN, infinities, an overflow (1e999), with
  // extremes that are valid (1e308, the smallest subnormal).
  write_csv_seed(dir / "nan-inf.csv", 0x40,
                 "agent,y,z,a,y2,z2,r,done,cut,mu,pi\n"
                 "1,1e308,4.9406564584124654e-324,1,-0,0,1,0,0,1,1\n"
                 "1,nan,0,1,0,0,1,0,0,0.5,0.5\n"
                 "1,0,inf,1,0,-infinity,NaN,0,0,0.5,0.5\n"
                 "1,0,0,1,0,0,1e999,0,0,0.5,-INF\n",
                 E::kConversionRefuses, E::kParserRefuses);
  // Weights whose log is 700 or more: mu the smallest subnormal under pi = 1 (log xi = 744), and
  // a xi column of 1e308 (709); both refused by the conversion.
  write_csv_seed(dir / "weights-overflow.csv", 0x83,
                 "agent,y,z,a,y2,z2,r,done,cut,mu,pi\n"
                 "1,0,0,1,0,0,1,0,0,0.5,0.5\n"
                 "1,0,0,1,0,0,1,0,0,4.9406564584124654e-324,1\n",
                 E::kConversionRefuses, E::kParserRefuses);
  write_csv_seed(dir / "columns-xi-overflow.csv", 0x30,
                 "x_0,x_1,x_2,x_next_0,x_next_1,x_next_2,r,xi\n"
                 "1,0,0,0,0,0,1,1\n"
                 "1,0,0,0,0,0,1,1e308\n",
                 E::kParserRefuses, E::kConversionRefuses);
  // A ragged row (one field short) after a good one.
  write_csv_seed(dir / "ragged-row.csv", 0x20,
                 "agent,y,z,a,y2,z2,r,done,cut,mu,pi\n"
                 "1,0,0,1,0,0,1,0,0,0.5,0.5\n"
                 "1,0,0,1,0,0,1,0,0,0.5\n",
                 E::kParserRefuses, E::kParserRefuses);
  // A header and no rows; and a fleet file without rows of agent 1.
  write_csv_seed(dir / "header-only.csv", 0x7f, "agent,y,z,a,y2,z2,r,done,cut,mu,pi\r\n\r\n", E::kParserRefuses,
                 E::kParserRefuses);
  write_csv_seed(dir / "fleet-other-agents.csv", 0x81,
                 "agent,y,z,a,y2,z2,r,done,cut,mu,pi\n"
                 "0,0,0,1,0,0,1,0,0,0.5,0.5\n"
                 "2,0,0,1,0,0,1,0,0,0.5,0.5\n",
                 E::kParserRefuses, E::kParserRefuses);
  // Precomputed features, agent 0's own file (features.csv's columns), with a zero weight.
  write_csv_seed(dir / "columns.csv", 0x10,
                 "agent,n,x_0,x_1,x_2,x_next_0,x_next_1,x_next_2,r,xi\n"
                 "0,0,1,0.25,-0.5,0.9,0.2,-0.4,1,1\n"
                 "0,1,\"0.5\",0,0,0,0,0,-1,0\n"
                 "0,2,2,4,8,1.5,3,6,0.5,2.5\r\n",
                 E::kParserRefuses, E::kConverts);

  // The session's own data: agents 0 to 2's first transitions in a fleet file (continuous
  // actions; mu and pi are made up), and agent 0's features as the export writes features.csv.
  std::string fleet = "agent,n,y,z,a,r,y2,z2,done,cut,mu,pi\n";
  for (std::size_t k = 0; k < 3 && k < raw.size(); ++k) {
    const core::RawDataset& d = raw[k];
    for (int n = 0; n < 3 && n < d.size(); ++n) {
      const auto i = static_cast<std::size_t>(n);
      fleet += std::to_string(d.agent) + "," + std::to_string(n) + "," + g17(d.states[2 * i]) + "," +
               g17(d.states[2 * i + 1]) + "," + g17(d.actions[i]) + "," + g17(d.rewards[i]) + "," +
               g17(d.next_states[2 * i]) + "," + g17(d.next_states[2 * i + 1]) + ",0," + (n == 2 ? "1" : "0") +
               ",0.5,0.25\n";
    }
  }
  write_csv_seed(dir / "session-fleet.csv", 0x8f, fleet, E::kConverts, E::kParserRefuses);
  std::string cols = "agent,n,x_0,x_1,x_2,x_next_0,x_next_1,x_next_2,r,xi\n";
  const auto M = static_cast<std::size_t>(features.M);
  for (std::size_t n = 0; n < 4 && n < static_cast<std::size_t>(features.size()); ++n) {
    cols += std::to_string(features.agent) + "," + std::to_string(n);
    for (std::size_t i = 0; i < M; ++i) cols += "," + g17(features.x[n * M + i]);
    for (std::size_t i = 0; i < M; ++i) cols += "," + g17(features.x_next[n * M + i]);
    cols += "," + g17(features.r[n]) + "," + g17(features.xi[n]) + "\n";
  }
  write_csv_seed(dir / "session-features.csv", 0x00, cols, E::kParserRefuses, E::kConverts);
}

struct Session {
  config::Config cfg;
  problem::Scenario sc;
  core::RoundSchedule schedule;
};

int run(const fs::path& out) {
  const fs::path scratch = fuzz::scratch_dir("seed-gen");
  fuzz::quiet_logging();

  // ---- a real session: agent 0 records, the session stops mid-run ---------------------------
  Session s;
  s.cfg = config::default_config();
  s.cfg.algorithm.epochs = kEpochs;
  s.sc = problem::build_scenario(s.cfg);
  s.schedule = core::RoundSchedule{static_cast<std::uint32_t>(s.cfg.algorithm.runs.size()), kEpochs, s.sc.J()};
  const std::uint64_t fingerprint = config::fingerprint_of(config::canonical_text(s.cfg));
  net::MemoryNetwork::Options options;
  options.run_id = s.cfg.swarm.run_id;
  options.fingerprint = fingerprint;
  options.protocol.retention = kSeedRetention;
  net::MemoryNetwork net(s.sc.net.graph, 2 * fuzz::kFeatures, s.schedule, options);
  std::vector<std::unique_ptr<core::AgentRunner>> runners;
  for (int k = 0; k < s.sc.K(); ++k)
    runners.push_back(std::make_unique<core::AgentRunner>(
        k, s.schedule,
        problem::algorithm_factory(s.cfg, s.cfg.algorithm.runs, k, s.sc.agents[static_cast<std::size_t>(k)].data,
                               s.sc.problem, s.sc.net),
        net.connect(k)));
  const fs::path journal_file = scratch / "results.journal";
  fs::remove(journal_file);
  agent::ResultsJournal journal(journal_file);
  journal.reset();
  agent::ResultsRecorder recorder(s.cfg.algorithm.runs);
  recorder.set_journal(&journal);
  runners[0]->add_observer(recorder);
  // Every runner one step at a time; when none could move, the clock jumps to the next deadline.
  const core::IterationTag stop_at{kCheckpointRun, kCheckpointEpoch, 0};
  for (;;) {
    auto& r0 = *runners[0];
    if (r0.phase() == core::RunnerPhase::kSend && r0.tag() == stop_at) break;
    if (r0.phase() == core::RunnerPhase::kDone) throw std::runtime_error("the seed session ended early");
    bool moved = false;
    for (auto& r : runners) {
      if (r->phase() == core::RunnerPhase::kDone) continue;
      r->step();
      moved = moved || !r->pending();
    }
    if (!moved) {
      const net::TimePoint next = net.next_event();
      if (next == net::TimePoint::max()) throw std::runtime_error("the seed session is stuck");
      net.clock().advance_to(next);
    }
  }

  // ---- checkpoint/ and checkpoint_file/ -----------------------------------------------------
  agent::AgentCheckpoint c;
  c.fingerprint = fingerprint;
  c.run_id = s.cfg.swarm.run_id;
  c.agent = 0;
  c.position = runners[0]->position();
  c.exchange = net.protocol(0).save();
  c.runs = recorder.summary(&c.recorded);
  for (auto& r : c.runs) r.seconds = kSeedRunSeconds;  // wall time: fixed, so that the seeds are reproducible
  c.journal_records = journal.records();
  c.journal_chain = journal.chain();
  journal.sync();
  const auto checkpoint = agent::encode(c);
  agent::AgentCheckpoint fresh;  // what a first checkpoint before any run holds
  fresh.fingerprint = c.fingerprint;
  fresh.run_id = c.run_id;
  fresh.agent = 0;
  agent::DataCopy copy;
  copy.fingerprint = c.fingerprint;
  copy.run_id = c.run_id;
  copy.data = s.sc.raw[0];
  const auto data_copy = agent::encode(copy);
  write(out / "checkpoint" / "agent-checkpoint.cbor", checkpoint);
  write(out / "checkpoint" / "agent-checkpoint-fresh.cbor", agent::encode(fresh));
  write(out / "checkpoint" / "data-copy.cbor", data_copy);
  write(out / "checkpoint_file" / "agent-checkpoint.bin", checkpoint_file(scratch / "store", checkpoint));
  write(out / "checkpoint_file" / "data-copy.bin", checkpoint_file(scratch / "store", data_copy));

  // ---- journal/ -------------------------------------------------------------------------------
  const std::size_t runs = s.cfg.algorithm.runs.size();
  write(out / "journal" / "checkpointed.bin", journal_seed(runs, c.journal_records, c.journal_chain, journal_file));
  {  // the same journal named by an older checkpoint: run 0's records only
    fs::path older = scratch / "older.journal";
    fs::remove(older);
    agent::ResultsJournal j(older);
    j.reset();
    const auto full = recorder.snapshot();
    for (std::size_t e = 0; e < full[0].theta_per_epoch.size(); ++e)
      j.append(0, static_cast<std::uint32_t>(e), full[0].theta_per_epoch[e]);
    j.sync();
    write(out / "journal" / "older.bin", journal_seed(runs, j.records(), j.chain(), older));
    // Intact chain, wrong order: run 1 before run 0, and an index that skips.
    fs::path disordered = scratch / "disordered.journal";
    fs::remove(disordered);
    agent::ResultsJournal d(disordered);
    d.reset();
    d.append(1, 0, full[0].theta_per_epoch[0]);
    d.append(0, 0, full[0].theta_per_epoch[0]);
    d.append(0, 2, full[0].theta_per_epoch[0]);
    d.sync();
    write(out / "journal" / "disordered.bin", journal_seed(runs, d.records(), d.chain(), disordered));
  }

  // ---- wire/: samples as agent 1, the data generator and the monitor's peers send them -------
  const fuzz::Identity& id = fuzz::identity();  // the receiving agent the wire fuzzer runs
  auto combine = [&](wire::MessageKind kind) {
    wire::CombineMessage m;
    m.agent(fuzz::kSender);
    m.run_id() = id.self.run_id;
    m.run(0);
    m.epoch(0);
    m.iteration(0);
    m.kind(kind);
    m.incarnation(net::make_incarnation(0, 7));
    m.fingerprint(id.self.fingerprint);
    m.phase(wire::STARTING);
    m.target(-1);
    m.cause(-1);
    return m;
  };
  wire::CombineMessage vector = combine(wire::VECTOR);
  vector.phi(runners[fuzz::kSender]->algorithm()->psi());
  write(out / "wire" / "combine-vector.cdr", serialize<wire::CombineMessagePubSubType>(vector));
  wire::CombineMessage hello = combine(wire::HELLO);
  wire::PeerRef heard;
  heard.agent(fuzz::kAgent);
  heard.incarnation(id.self.incarnation);
  heard.phase(wire::STARTING);
  hello.heard({heard});
  write(out / "wire" / "combine-hello.cdr", serialize<wire::CombineMessagePubSubType>(hello));
  wire::CombineMessage failed = combine(wire::HELLO);
  failed.phase(wire::FAILED);
  failed.cause(2);
  write(out / "wire" / "combine-hello-failed.cdr", serialize<wire::CombineMessagePubSubType>(failed));
  wire::CombineMessage resend = combine(wire::RESEND);
  resend.target(fuzz::kAgent);
  write(out / "wire" / "combine-resend.cdr", serialize<wire::CombineMessagePubSubType>(resend));
  // dds.combine_protocol: lockstep: a hello that says so, and a re-sent vector.
  wire::CombineMessage lockstep_hello = hello;
  lockstep_hello.lockstep(true);
  write(out / "wire" / "combine-hello-lockstep.cdr", serialize<wire::CombineMessagePubSubType>(lockstep_hello));
  wire::CombineMessage repeat = vector;
  repeat.repeat(true);
  write(out / "wire" / "combine-vector-repeat.cdr", serialize<wire::CombineMessagePubSubType>(repeat));

  const core::RawDataset& raw = s.sc.raw[0];
  const auto n = static_cast<std::size_t>(kTrajectorySeedTransitions);
  wire::Trajectory t;
  t.agent(raw.agent);
  t.run_id() = s.cfg.swarm.run_id;
  t.state_dim(raw.state_dim);
  t.action_dim(raw.action_dim);
  t.behaviour(raw.behaviour);
  const auto sd = static_cast<std::size_t>(raw.state_dim), ad = static_cast<std::size_t>(raw.action_dim);
  t.states({raw.states.begin(), raw.states.begin() + static_cast<std::ptrdiff_t>(n * sd)});
  t.actions({raw.actions.begin(), raw.actions.begin() + static_cast<std::ptrdiff_t>(n * ad)});
  t.rewards({raw.rewards.begin(), raw.rewards.begin() + static_cast<std::ptrdiff_t>(n)});
  t.next_states({raw.next_states.begin(), raw.next_states.begin() + static_cast<std::ptrdiff_t>(n * sd)});
  write(out / "wire" / "trajectory.cdr", serialize<wire::TrajectoryPubSubType>(t));

  wire::AgentStatus st;
  st.agent(0);
  st.run_id() = s.cfg.swarm.run_id;
  st.incarnation(net::make_incarnation(0, 7));
  st.run(kCheckpointRun);
  st.epoch(kCheckpointEpoch);
  st.iteration(0);
  st.state() = "running";
  const auto& psi = runners[0]->algorithm()->psi();
  st.theta({psi.begin(), psi.begin() + fuzz::kFeatures});
  st.sq_error(1.5e-3);
  st.sq_emp_error(2.5e-7);
  st.timestamp_ns(1700000000000000000LL);
  write(out / "wire" / "status.cdr", serialize<wire::AgentStatusPubSubType>(st));

  wire::Reference ref;
  ref.run_id() = s.cfg.swarm.run_id;
  const auto vec = [](const Eigen::VectorXd& v) { return std::vector<double>(v.data(), v.data() + v.size()); };
  ref.theta_o(vec(s.sc.theta_o));
  ref.theta_emp(vec(s.sc.empirical.theta));
  ref.omega_emp(vec(s.sc.empirical.omega));
  write(out / "wire" / "reference.cdr", serialize<wire::ReferencePubSubType>(ref));

  // ---- csv_log/ --------------------------------------------------------------------------------
  write_csv_seeds(out / "csv_log", s.sc.raw, *s.sc.agents[0].data);

  fs::remove_all(scratch);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: fuzz_seed_gen <corpus folder>\n");
    return 1;
  }
  try {
    return run(argv[1]);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz_seed_gen: %s\n", e.what());
    return 1;
  }
}
