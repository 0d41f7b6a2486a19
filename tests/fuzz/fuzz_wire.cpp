// Fuzzes the decoding of every wire type from arbitrary bytes, as a DataReader sees them
// (docs/fuzzing.md). Each input is taken as the serialized payload of a sample of each of the
// four topics in turn and goes where Fast DDS and fdpe_dds take a received sample:
//   1. the generated <Type>PubSubType::deserialize (fastddsgen's code over Fast-CDR) behind
//      fdpe_dds's guard (src/dds/wire.hpp), as the DataReader calls it on take();
//   2. on success, detail::from_wire (src/dds/wire.hpp), the conversion fdpe_dds runs on it;
//   3. then what the receiver checks it with: a CombineMessage goes to a PeerProtocol (agent 0
//      of the default configuration, before and after its start barrier), a Trajectory to
//      RawDataset::validate; status and reference samples have no further check.
// Bad samples must be refused (deserialize false, from_wire false, a protocol counter, an
// InvalidArgument from validate); anything else escaping, a crash or a sanitizer report is a
// finding.
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "fdpe/core/errors.hpp"
#include "fdpePubSubTypes.h"
#include "fuzz_support.hpp"
#include "wire.hpp"

namespace {

using namespace fdpe;

/// bytes -> sample, as the DataReader's type support does it: fdpe_dds registers the generated
/// type behind detail::GuardedPubSubType. False when deserialize refuses.
template <class Generated, class Sample>
bool deserialize(const std::uint8_t* data, std::size_t size, Sample& out) {
  eprosima::fastrtps::rtps::SerializedPayload_t payload(static_cast<std::uint32_t>(size));
  if (size > 0) std::memcpy(payload.data, data, size);
  payload.length = static_cast<std::uint32_t>(size);
  dds::detail::GuardedPubSubType<Generated> type;
  return type.deserialize(&payload, &out);
}

void combine(const std::uint8_t* data, std::size_t size) {
  wire::CombineMessage w;
  if (!deserialize<wire::CombineMessagePubSubType>(data, size, w)) return;
  net::PeerMessage m;
  if (!dds::detail::from_wire(w, m)) return;
  const fuzz::Identity& id = fuzz::identity();
  fuzz::NullTransport transport;
  net::PeerProtocol protocol(id.self, fuzz::neighbours(), 2 * fuzz::kFeatures, id.schedule, net::ProtocolOptions{},
                             transport);
  const auto t0 = net::Clock::now();
  protocol.on_message(m, t0);  // in the start barrier
  (void)protocol.start(0, t0);
  const auto t1 = t0 + std::chrono::seconds(1);
  protocol.on_message(m, t1);  // the same sample again, once running (a duplicate or a replay)
  const std::vector<const double*>* got = nullptr;
  (void)protocol.collect(0, t1, got);
}

void trajectory(const std::uint8_t* data, std::size_t size) {
  wire::Trajectory w;
  if (!deserialize<wire::TrajectoryPubSubType>(data, size, w)) return;
  const core::RawDataset d = dds::detail::from_wire(w);
  try {
    d.validate();
  } catch (const core::InvalidArgument&) {
  }
}

void status(const std::uint8_t* data, std::size_t size) {
  wire::AgentStatus w;
  if (deserialize<wire::AgentStatusPubSubType>(data, size, w)) (void)dds::detail::from_wire(w);
}

void reference(const std::uint8_t* data, std::size_t size) {
  wire::Reference w;
  if (deserialize<wire::ReferencePubSubType>(data, size, w)) (void)dds::detail::from_wire(w);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  fuzz::quiet_logging();
  combine(data, size);
  trajectory(data, size);
  status(data, size);
  reference(data, size);
  return 0;
}
