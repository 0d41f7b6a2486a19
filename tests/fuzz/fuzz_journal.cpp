// Fuzzes the results journal reader (docs/fuzzing.md). An input is what a restarting agent holds:
//   u8 runs, u64 count, u64 chain (little-endian), then the bytes of results.journal
// i.e. the number of configured runs and the journal position its checkpoint names (records and
// hash chain), and the file. The file is written to a scratch folder (ResultsJournal reads a
// file) and replayed; after a successful replay the agent appends again, and so does the fuzzer.
// StateError is replay's answer to a journal that does not match (journal.hpp); anything else
// escaping, a crash or a sanitizer report is a finding. The seeds hold real journals with their
// checkpoints' counts and chains, and journals appended out of order (intact chains, wrong
// order), so that mutations reach the checks behind the hash chain.
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <vector>

#include "fdpe/agent/journal.hpp"
#include "fdpe/core/errors.hpp"
#include "fuzz_support.hpp"

namespace {

using namespace fdpe;

/// u8 runs + u64 count + u64 chain.
constexpr std::size_t kPrefix = 1 + 8 + 8;

std::uint64_t get_u64(const std::uint8_t* p) {
  std::uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= static_cast<std::uint64_t>(p[i]) << (8 * i);
  return v;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < kPrefix) return 0;
  static const std::filesystem::path file = fuzz::scratch_dir("fuzz-journal") / "results.journal";
  {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data + kPrefix), static_cast<std::streamsize>(size - kPrefix));
  }
  std::vector<report::AgentRunResult> runs(data[0]);
  const std::uint64_t count = get_u64(data + 1);
  const std::uint64_t chain = get_u64(data + 9);
  agent::ResultsJournal journal(file);
  try {
    journal.replay(count, chain, runs);
  } catch (const core::StateError&) {
    return 0;
  }
  const std::uint32_t last = runs.empty() ? 0 : static_cast<std::uint32_t>(runs.size() - 1);
  const std::uint32_t next = runs.empty() ? 0 : static_cast<std::uint32_t>(runs.back().theta_per_epoch.size());
  journal.append(last, next, std::vector<double>(fuzz::kFeatures, 1.0));
  return 0;
}
