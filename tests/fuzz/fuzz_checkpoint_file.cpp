// Fuzzes the checkpoint file reader (docs/fuzzing.md): every input is the content of the newest
// checkpoint file of an agent's state folder, checked by runtime::verify_checkpoint_bytes exactly
// as CheckpointStore::load_latest() checks each file (header, version, flags, length, SHA-256,
// generation); a file that passes is decoded as AgentState does, as an agent checkpoint
// (checkpoints/) and as a dataset copy (data/). A rejection or a StateError is the answer to bad
// bytes; anything else escaping, a crash or a sanitizer report is a finding. The seeds are real
// files, so that mutations of their header reach every check after the magic.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "fdpe/agent/checkpoint.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/checkpoint_store.hpp"

namespace {
/// The generation of the seed files (fuzz_seed_gen writes generation 1, the first save).
constexpr std::uint64_t kGeneration = 1;
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace fdpe;
  const std::vector<std::uint8_t> bytes(data, data + size);
  runtime::Checkpoint c;
  if (runtime::verify_checkpoint_bytes(runtime::checkpoint_file_name(kGeneration), bytes, kGeneration, &c)) return 0;
  try {
    (void)agent::decode_checkpoint(c.payload);
  } catch (const core::StateError&) {
  }
  try {
    (void)agent::decode_data_copy(c.payload);
  } catch (const core::StateError&) {
  }
  return 0;
}
