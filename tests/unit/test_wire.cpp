// The receiving side of the wire types (src/dds/wire.hpp) on bytes in memory: what a DataReader
// of fdpe_dds does with a payload, without a participant. Regression tests of fuzz_wire's
// findings (docs/fuzzing.md): a payload whose encapsulation is not CDR is refused, not thrown out
// of the DataReader, and unknown enumerators are refused.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <vector>

#include "fdpePubSubTypes.h"
#include "wire.hpp"

namespace {

using namespace fdpe;
using eprosima::fastrtps::rtps::SerializedPayload_t;

template <class Generated, class Sample>
std::vector<std::uint8_t> serialize(Sample& s) {
  Generated type;
  SerializedPayload_t payload(type.getSerializedSizeProvider(&s)());
  EXPECT_TRUE(type.serialize(&s, &payload));
  return {payload.data, payload.data + payload.length};
}

/// What the DataReader's take() does with a payload: the registered (guarded) type support.
template <class Generated, class Sample>
bool deserialize(const std::vector<std::uint8_t>& bytes, Sample& out) {
  SerializedPayload_t payload(static_cast<std::uint32_t>(bytes.size()));
  if (!bytes.empty()) std::memcpy(payload.data, bytes.data(), bytes.size());
  payload.length = static_cast<std::uint32_t>(bytes.size());
  dds::detail::GuardedPubSubType<Generated> type;
  return type.deserialize(&payload, &out);
}

/// Stores a value in an enum member as the generated deserializer does (no enum conversion).
template <class Enum>
void store_raw(Enum& member, std::uint32_t v) {
  std::memcpy(&member, &v, sizeof v);
}

wire::CombineMessage hello() {
  wire::CombineMessage m;
  m.agent(3);
  m.run_id() = "run-a";
  m.run(1);
  m.epoch(2);
  m.iteration(4);
  m.kind(wire::HELLO);
  m.incarnation(77);
  m.fingerprint(0xABCDEF);
  m.phase(wire::RUNNING);
  m.target(-1);
  m.cause(5);
  wire::PeerRef a, b;
  a.agent(1);
  a.incarnation(10);
  a.phase(wire::FINISHED);
  b.agent(2);
  b.incarnation(20);
  b.phase(wire::STARTING);
  m.heard({a, b});
  m.lockstep(true);
  m.repeat(true);
  return m;
}

// The payload fuzz_wire found: its first encapsulation byte is not 0, on which Fast-CDR throws
// BadParamException; the generated deserialize lets it escape, which terminates the process.
const std::vector<std::uint8_t> kNotCdr = {
    0x01, 0x01, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x0c, 0x00, 0x00, 0x00, 0x61, 0x75, 0x76,
    0x2d, 0x64, 0x65, 0x66, 0x61, 0x75, 0xbc, 0x53, 0xce, 0x31, 0xa1, 0x27, 0x83, 0x03, 0x00,
    0x00, 0x00, 0xff, 0xef, 0xff, 0xff, 0x02, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00};

TEST(WireDecoding, APayloadThatIsNotCdrIsRefusedByEveryType) {
  wire::CombineMessage c;
  EXPECT_FALSE(deserialize<wire::CombineMessagePubSubType>(kNotCdr, c));
  wire::Trajectory t;
  EXPECT_FALSE(deserialize<wire::TrajectoryPubSubType>(kNotCdr, t));
  wire::AgentStatus s;
  EXPECT_FALSE(deserialize<wire::AgentStatusPubSubType>(kNotCdr, s));
  wire::Reference r;
  EXPECT_FALSE(deserialize<wire::ReferencePubSubType>(kNotCdr, r));
}

TEST(WireDecoding, TruncatedAndEmptyPayloadsAreRefused) {
  wire::CombineMessage m = hello();
  auto bytes = serialize<wire::CombineMessagePubSubType>(m);
  bytes.resize(bytes.size() / 2);
  wire::CombineMessage got;
  EXPECT_FALSE(deserialize<wire::CombineMessagePubSubType>(bytes, got));
  EXPECT_FALSE(deserialize<wire::CombineMessagePubSubType>({}, got));
}

TEST(WireDecoding, CombineMessageRoundTrip) {
  wire::CombineMessage m = hello();
  wire::CombineMessage w;
  ASSERT_TRUE(deserialize<wire::CombineMessagePubSubType>(serialize<wire::CombineMessagePubSubType>(m), w));
  net::PeerMessage p;
  ASSERT_TRUE(dds::detail::from_wire(w, p));
  EXPECT_EQ(p.kind, net::MessageKind::kHello);
  EXPECT_EQ(p.phase, net::PeerPhase::kRunning);
  EXPECT_EQ(p.agent, 3);
  EXPECT_EQ(p.run_id, "run-a");
  EXPECT_EQ(p.incarnation, 77u);
  EXPECT_EQ(p.tag, (core::IterationTag{1, 2, 4}));
  EXPECT_EQ(p.fingerprint, 0xABCDEFu);
  EXPECT_EQ(p.cause, 5);
  ASSERT_EQ(p.heard.size(), 2u);
  EXPECT_EQ(p.heard[0].agent, 1);
  EXPECT_EQ(p.heard[0].phase, net::PeerPhase::kFinished);
  EXPECT_EQ(p.heard[1].incarnation, 20u);
  EXPECT_TRUE(p.lockstep);
  EXPECT_TRUE(p.repeat);
}

TEST(WireDecoding, UnknownEnumeratorsAreRefused) {
  constexpr std::uint32_t kUnknown = 7;  // no MessageKind or PeerPhase has it
  wire::CombineMessage bad_kind = hello();
  store_raw(bad_kind.kind(), kUnknown);
  wire::CombineMessage w;
  ASSERT_TRUE(deserialize<wire::CombineMessagePubSubType>(serialize<wire::CombineMessagePubSubType>(bad_kind), w));
  net::PeerMessage p;
  EXPECT_FALSE(dds::detail::from_wire(w, p));

  wire::CombineMessage bad_phase = hello();
  store_raw(bad_phase.phase(), kUnknown);
  ASSERT_TRUE(deserialize<wire::CombineMessagePubSubType>(serialize<wire::CombineMessagePubSubType>(bad_phase), w));
  EXPECT_FALSE(dds::detail::from_wire(w, p));

  // An unknown phase in a heard entry drops that entry only.
  wire::CombineMessage bad_heard = hello();
  store_raw(bad_heard.heard()[0].phase(), kUnknown);
  ASSERT_TRUE(deserialize<wire::CombineMessagePubSubType>(serialize<wire::CombineMessagePubSubType>(bad_heard), w));
  ASSERT_TRUE(dds::detail::from_wire(w, p));
  ASSERT_EQ(p.heard.size(), 1u);
  EXPECT_EQ(p.heard[0].agent, 2);
}

TEST(WireDecoding, TrajectoryStatusAndReferenceRoundTrip) {
  wire::Trajectory t;
  t.agent(4);
  t.run_id() = "run-a";
  t.state_dim(2);
  t.action_dim(1);
  t.behaviour({0.5, 0.25});
  t.states({1, 2, 3, 4});
  t.actions({0.1, 0.2});
  t.rewards({-1, -2});
  t.next_states({5, 6, 7, 8});
  wire::Trajectory tw;
  ASSERT_TRUE(deserialize<wire::TrajectoryPubSubType>(serialize<wire::TrajectoryPubSubType>(t), tw));
  const core::RawDataset d = dds::detail::from_wire(tw);
  EXPECT_EQ(d.agent, 4);
  EXPECT_EQ(d.size(), 2);
  EXPECT_EQ(d.next_states, (std::vector<double>{5, 6, 7, 8}));
  EXPECT_NO_THROW(d.validate());

  wire::AgentStatus s;
  s.agent(2);
  s.run_id() = "run-a";
  s.state() = "running";
  s.theta({1.5, 2.5, 3.5});
  s.epoch(9);
  wire::AgentStatus sw;
  ASSERT_TRUE(deserialize<wire::AgentStatusPubSubType>(serialize<wire::AgentStatusPubSubType>(s), sw));
  const dds::AgentStatus st = dds::detail::from_wire(sw);
  EXPECT_EQ(st.agent, 2);
  EXPECT_EQ(st.state, "running");
  EXPECT_EQ(st.epoch, 9);
  EXPECT_EQ(st.theta, (std::vector<double>{1.5, 2.5, 3.5}));

  wire::Reference r;
  r.run_id() = "run-a";
  r.theta_o({1, 2, 3});
  r.theta_emp({4, 5, 6});
  r.omega_emp({7, 8, 9});
  wire::Reference rw;
  ASSERT_TRUE(deserialize<wire::ReferencePubSubType>(serialize<wire::ReferencePubSubType>(r), rw));
  const dds::Reference ref = dds::detail::from_wire(rw);
  EXPECT_EQ(ref.run_id, "run-a");
  EXPECT_EQ(ref.omega_emp, (std::vector<double>{7, 8, 9}));
}

}  // namespace
