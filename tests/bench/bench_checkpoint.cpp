// What a checkpoint costs the agent (issue 11): building the AgentCheckpoint from the exchange's
// retention window, encoding it, and writing it durably (runtime::CheckpointStore: SHA-256,
// write, fsync, rename). The retention window is 3C + 2 rounds of (1 + degree) vectors, C the
// rounds between checkpoints (checkpoint_every_epochs x J, at most agent.checkpoint_max_rounds),
// so a checkpoint every 100 epochs at J = 30 with the cap lifted carries 9002 rounds.
//
//   build/tests/bench/bench_checkpoint [--keep-freed-memory] --benchmark_repetitions=3
//
// --keep-freed-memory sets the allocator thresholds the services run with (runtime/allocator.hpp);
// without it, glibc's defaults.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "fdpe/agent/checkpoint.hpp"
#include "fdpe/runtime/allocator.hpp"
#include "fdpe/runtime/checkpoint_store.hpp"

namespace {

using fdpe::agent::AgentCheckpoint;

/// A checkpoint of `rounds` retained rounds, `lanes` neighbours, vectors of `dim` doubles.
AgentCheckpoint make(std::int64_t rounds, int lanes, int dim) {
  AgentCheckpoint c;
  c.fingerprint = 42;
  c.run_id = "bench";
  c.agent = 0;
  c.position.run = 0;
  c.position.algorithm.assign(2048, 7);
  std::vector<double> v(static_cast<std::size_t>(dim));
  for (int i = 0; i < dim; ++i) v[static_cast<std::size_t>(i)] = 0.1 * i;
  c.exchange.sent_first = 0;
  c.exchange.sent.assign(static_cast<std::size_t>(rounds), v);
  for (int l = 0; l < lanes; ++l) {
    fdpe::net::PeerProtocol::State::Lane lane;
    lane.agent = l + 1;
    lane.first = 0;
    lane.rounds.assign(static_cast<std::size_t>(rounds), v);
    c.exchange.received.push_back(std::move(lane));
  }
  fdpe::report::AgentRunResult r;
  r.name = "fast_diffusion";
  c.runs.push_back(r);
  c.recorded.push_back(0);
  return c;
}

void Encode(benchmark::State& st) {
  const AgentCheckpoint c = make(st.range(0), static_cast<int>(st.range(1)), 6);
  std::size_t bytes = 0;
  for (auto _ : st) {
    auto b = fdpe::agent::encode(c);
    bytes = b.size();
    benchmark::DoNotOptimize(b.data());
  }
  st.counters["bytes"] = static_cast<double>(bytes);
  st.SetBytesProcessed(static_cast<std::int64_t>(st.iterations() * bytes));
}

void Copy(benchmark::State& st) {  // what the agent thread does: copy the window out of the exchange
  const AgentCheckpoint c = make(st.range(0), static_cast<int>(st.range(1)), 6);
  for (auto _ : st) {
    AgentCheckpoint d = c;
    benchmark::DoNotOptimize(d.exchange.sent.data());
  }
}

// The same copy into vectors that already have their storage, as PeerProtocol::save(State&)
// copies into the last written checkpoint's state (save also walks its own deque and the round
// buffer's lookups, which this leaves out, in both).
void CopyIntoReused(benchmark::State& st) {
  const AgentCheckpoint c = make(st.range(0), static_cast<int>(st.range(1)), 6);
  AgentCheckpoint d = c;
  for (auto _ : st) {
    d = c;
    benchmark::DoNotOptimize(d.exchange.sent.data());
  }
}

void EncodeAndSave(benchmark::State& st) {
  const AgentCheckpoint c = make(st.range(0), static_cast<int>(st.range(1)), 6);
  char tmpl[] = "/tmp/fdpe-bench-checkpoint-XXXXXX";
  const std::filesystem::path dir = ::mkdtemp(tmpl);
  {
    fdpe::runtime::CheckpointStore store(dir);
    for (auto _ : st) benchmark::DoNotOptimize(store.save(fdpe::agent::encode(c)));
  }
  std::filesystem::remove_all(dir);
}

// K=2 (one lane) and a degree-10 agent; checkpoint every epoch (92 rounds) and every 100 (9002).
void Args(benchmark::internal::Benchmark* b) {
  for (int lanes : {1, 10})
    for (int rounds : {92, 9002}) b->Args({rounds, lanes});
  b->ArgNames({"rounds", "lanes"})->Unit(benchmark::kMillisecond);
}

BENCHMARK(Encode)->Apply(Args);
BENCHMARK(Copy)->Apply(Args);
BENCHMARK(CopyIntoReused)->Apply(Args);
BENCHMARK(EncodeAndSave)->Apply(Args)->UseRealTime();

}  // namespace

int main(int argc, char** argv) {
  int kept = 1;
  for (int i = 1; i < argc; ++i) {
    if (std::string(argv[i]) == "--keep-freed-memory") {
      if (!fdpe::runtime::keep_freed_memory()) return 1;
    } else {
      argv[kept++] = argv[i];
    }
  }
  argc = kept;
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
