// Fuzzes the agent's checkpoint payload decoders (docs/fuzzing.md): every input is taken as the
// payload of a checkpoint file (agent::decode_checkpoint) and as that of a dataset copy
// (agent::decode_data_copy, which validates the dataset). A checkpoint that decodes then goes
// where fdpe-agent takes it on a restart: its exchange state is restored into the agent's
// PeerProtocol, whose start barrier resumes from it. StateError is the decoders' one answer to
// bad bytes (checkpoint.hpp); an InvalidArgument from the protocol refusing a state is an answer
// too (the agent exits naming it). Anything else escaping, a crash or a sanitizer report is a
// finding.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "fdpe/agent/checkpoint.hpp"
#include "fdpe/core/errors.hpp"
#include "fuzz_support.hpp"

namespace {

using namespace fdpe;

void resume_exchange(const agent::AgentCheckpoint& c) {
  const fuzz::Identity& id = fuzz::identity();
  fuzz::NullTransport transport;
  net::PeerProtocol protocol(id.self, fuzz::neighbours(), 2 * fuzz::kFeatures, id.schedule, net::ProtocolOptions{},
                             transport);
  try {
    protocol.restore(c.exchange);
    // The agent resumes at its runner's round; the saved own vectors end there.
    const std::int64_t resume = std::clamp<std::int64_t>(c.exchange.sent_first, 0, id.schedule.rounds());
    (void)protocol.start(resume, net::Clock::now());
  } catch (const core::InvalidArgument&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fuzz::quiet_logging();
  const std::vector<std::uint8_t> bytes(data, data + size);
  try {
    resume_exchange(agent::decode_checkpoint(bytes));
  } catch (const core::StateError&) {
  }
  try {
    (void)agent::decode_data_copy(bytes);
  } catch (const core::StateError&) {
  }
  return 0;
}
