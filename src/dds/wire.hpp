#pragma once
// Internal to fdpe_dds, never included outside src/dds (and the DDS tests and tests/fuzz): the
// receiving side of every wire type. A DataReader hands over a generated IDL struct, deserialized
// from whatever bytes arrived; these functions turn it into FDPE's own types, and they are the
// only code that reads a received IDL struct. The sending side (to_wire) stays with each writer.
//
// A received struct is untrusted: a hostile or newer peer can send any enumerator value and any
// sequence length (the generated code does not enforce the IDL bounds when it deserializes).
// These functions only convert; the checks that follow are the callers' (PeerProtocol's for
// combine messages, RawDataset::validate for trajectories, run_id filters for all).
//
// Two defects of the generated code (fastddsgen for Fast DDS 2.9) are guarded here; fuzz_wire
// found both (docs/fuzzing.md, "Findings"):
// - its deserialize catches only Fast-CDR's NotEnoughMemoryException, so any other Fast-CDR
//   exception (a payload whose encapsulation header is not CDR) escapes into the DataReader and
//   terminates the process (eProsima/Fast-DDS#3422, Fast-DDS-Gen#168): fdpe_dds registers
//   GuardedPubSubType instead;
// - it stores whatever 32-bit value arrived in an enum member, and reading an unscoped enum that
//   holds a value outside its enumerators is undefined behaviour: from_wire reads the member's
//   bytes as an integer instead.
//
// Thread safety: none needed (pure functions on the caller's objects).
#include <fastcdr/exceptions/Exception.h>
#include <fastdds/rtps/common/SerializedPayload.h>

#include "fdpe.h"
#include "fdpe/core/problem.hpp"
#include "fdpe/dds/reference.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/net/protocol.hpp"

namespace fdpe::dds::detail {

/// The type support fdpe_dds registers for a wire type: the generated <Type>PubSubType, whose
/// deserialize returns false (the DataReader then drops the sample) for every payload Fast-CDR
/// refuses, instead of throwing out of the DataReader. Type name and encoding are the generated
/// type's, so peers built without the guard interoperate.
template <class Generated>
class GuardedPubSubType final : public Generated {
 public:
  bool deserialize(eprosima::fastrtps::rtps::SerializedPayload_t* payload, void* data) override {
    try {
      return Generated::deserialize(payload, data);
    } catch (const eprosima::fastcdr::exception::Exception&) {
      return false;
    }
  }
};

/// The message a CombineMessage carries, into `out` (every field; `out.heard` is replaced, with
/// the entries of an unknown phase left out). Returns false, `out` then unspecified, when its kind
/// or phase is an enumerator this build does not know: the caller rejects the sample. Moves phi
/// out of `w`.
bool from_wire(wire::CombineMessage& w, net::PeerMessage& out);

/// The raw dataset a Trajectory carries, its sequences moved out of `w`. Not validated: the
/// caller runs RawDataset::validate() before using it.
core::RawDataset from_wire(wire::Trajectory& w);

/// The status an AgentStatus carries, its theta moved out of `w`.
AgentStatus from_wire(wire::AgentStatus& w);

/// The references a Reference carries, its sequences moved out of `w`.
Reference from_wire(wire::Reference& w);

}  // namespace fdpe::dds::detail
