#include "fdpe/agent/checkpoint.hpp"

#include <openssl/evp.h>

#include <cmath>
#include <cstring>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "fdpe/core/errors.hpp"

namespace fdpe::agent {

namespace {

using json = nlohmann::json;
constexpr int kCheckpointSchema = 2;  // 2: thetas in the results journal
constexpr int kDataSchema = 1;

// Doubles travel as their bytes (little-endian IEEE-754), never through text or a float32
// shortcut: what is restored is exactly what was saved.
json pack(const std::vector<double>& v) {
  std::vector<std::uint8_t> b(v.size() * sizeof(double));
  if (!v.empty()) std::memcpy(b.data(), v.data(), b.size());
  return json::binary(std::move(b));
}

std::vector<double> unpack(const json& j, const char* what) {
  if (!j.is_binary()) throw core::StateError(std::string("checkpoint field ") + what + " is not a byte string");
  const auto& b = j.get_binary();
  if (b.size() % sizeof(double) != 0)
    throw core::StateError(std::string("checkpoint field ") + what + " has a length that is not a multiple of 8");
  std::vector<double> v(b.size() / sizeof(double));
  if (!v.empty()) std::memcpy(v.data(), b.data(), b.size());
  return v;
}

// A list of vectors as two byte strings: their lengths (u32 each) and their doubles, one after
// the other. One allocation and two memcpy per list, however long it is (the theta history of a
// long run holds thousands of vectors, and a checkpoint is written at every epoch).
json pack_all(const std::vector<std::vector<double>>& vs) {
  std::vector<std::uint8_t> lengths(vs.size() * sizeof(std::uint32_t));
  std::size_t total = 0;
  for (std::size_t i = 0; i < vs.size(); ++i) {
    const auto n = static_cast<std::uint32_t>(vs[i].size());
    std::memcpy(lengths.data() + i * sizeof n, &n, sizeof n);
    total += vs[i].size();
  }
  std::vector<std::uint8_t> values(total * sizeof(double));
  std::size_t at = 0;
  for (const auto& v : vs) {
    if (!v.empty()) std::memcpy(values.data() + at, v.data(), v.size() * sizeof(double));
    at += v.size() * sizeof(double);
  }
  return {{"lengths", json::binary(std::move(lengths))}, {"values", json::binary(std::move(values))}};
}

std::vector<std::vector<double>> unpack_all(const json& j, const char* what) {
  if (!j.is_object() || !j.at("lengths").is_binary() || !j.at("values").is_binary())
    throw core::StateError(std::string("checkpoint field ") + what + " is not a packed vector list");
  const auto& lengths = j.at("lengths").get_binary();
  const auto& values = j.at("values").get_binary();
  if (lengths.size() % sizeof(std::uint32_t) != 0 || values.size() % sizeof(double) != 0)
    throw core::StateError(std::string("checkpoint field ") + what + " has a malformed packing");
  std::vector<std::vector<double>> out(lengths.size() / sizeof(std::uint32_t));
  std::size_t at = 0;
  for (std::size_t i = 0; i < out.size(); ++i) {
    std::uint32_t n = 0;
    std::memcpy(&n, lengths.data() + i * sizeof n, sizeof n);
    if ((values.size() - at) / sizeof(double) < n)
      throw core::StateError(std::string("checkpoint field ") + what + " is shorter than its lengths say");
    out[i].resize(n);
    if (n != 0) std::memcpy(out[i].data(), values.data() + at, n * sizeof(double));
    at += n * sizeof(double);
  }
  if (at != values.size())
    throw core::StateError(std::string("checkpoint field ") + what + " is longer than its lengths say");
  return out;
}

template <typename F>
auto guarded(const char* what, F f) {
  try {
    return f();
  } catch (const core::StateError&) {
    throw;
  } catch (const std::exception& e) {
    throw core::StateError(std::string(what) + " cannot be decoded: " + e.what());
  }
}

}  // namespace

std::vector<std::uint8_t> encode(const AgentCheckpoint& c) {
  json j;
  j["schema"] = kCheckpointSchema;
  j["fingerprint"] = c.fingerprint;
  j["run_id"] = c.run_id;
  if (!c.data_digest.empty()) j["data_digest"] = c.data_digest;
  j["agent"] = c.agent;
  j["complete"] = c.complete;
  j["position"] = {{"run", c.position.run}, {"algorithm", json::binary(c.position.algorithm)}};
  if (!c.position.agreed.empty()) j["position"]["agreed"] = c.position.agreed;  // CBOR doubles: exact
  // The stopping rule: the runs' epochs decided so far and the vote in flight (only when used,
  // so that a checkpoint without them is what it was before they existed).
  if (!c.position.run_epochs.empty()) j["position"]["run_epochs"] = c.position.run_epochs;
  if (!c.position.vote.prev_theta.empty()) {
    const core::VoteState& v = c.position.vote;
    j["position"]["vote"] = {{"in_flight", v.in_flight}, {"first_round", v.first_round}, {"change", v.change},
                             {"agree", v.agree}, {"prev_theta", pack(v.prev_theta)}};
  }
  // The retained vectors are most of a checkpoint (3 x checkpoint interval rounds per lane): each
  // packed byte string is moved into the tree, never copied (a braced initialiser list copies).
  std::size_t doubles = 0, vectors = c.exchange.sent.size();
  for (const auto& v : c.exchange.sent) doubles += v.size();
  json lanes = json::array();
  for (const auto& l : c.exchange.received) {
    json lane = json::object();
    lane["agent"] = l.agent;
    lane["first"] = l.first;
    lane["rounds"] = pack_all(l.rounds);
    lanes.push_back(std::move(lane));
    for (const auto& v : l.rounds) doubles += v.size();
    vectors += l.rounds.size();
  }
  json exchange = json::object();
  exchange["sent_first"] = c.exchange.sent_first;
  exchange["sent"] = pack_all(c.exchange.sent);
  exchange["received"] = std::move(lanes);
  j["exchange"] = std::move(exchange);
  if (c.recorded.size() != c.runs.size())
    throw std::logic_error("agent checkpoint: " + std::to_string(c.runs.size()) + " runs but " +
                           std::to_string(c.recorded.size()) + " record counts");
  json runs = json::array();
  for (std::size_t i = 0; i < c.runs.size(); ++i) {
    const auto& r = c.runs[i];
    runs.push_back({{"name", r.name},
                    {"algorithm", core::to_string(r.kind)},
                    {"recorded", c.recorded[i]},
                    {"diverged", r.diverged},
                    {"error", r.error},
                    {"seconds", r.seconds},
                    {"iterations", r.iterations},
                    {"stopped_epoch", r.stopped_epoch},
                    {"last_change", r.last_change},     // CBOR doubles: exact, NaN included
                    {"last_agree", r.last_agree}});
  }
  j["runs"] = runs;
  j["journal"] = {{"records", c.journal_records}, {"chain", c.journal_chain}};
  // Reserved once (the doubles, their lengths and room for the rest), so that the output does
  // not (usually) double its capacity while the tree is alive.
  std::vector<std::uint8_t> out;
  out.reserve(doubles * sizeof(double) + vectors * sizeof(std::uint32_t) + c.position.algorithm.size() + 4096);
  json::to_cbor(j, out);
  return out;
}

AgentCheckpoint decode_checkpoint(const std::vector<std::uint8_t>& bytes) {
  return guarded("agent checkpoint", [&] {
    const json j = json::from_cbor(bytes);
    const int schema = j.at("schema").get<int>();
    if (schema != kCheckpointSchema)
      throw core::StateError("agent checkpoint schema " + std::to_string(schema) + " is not supported (this build reads " +
                             std::to_string(kCheckpointSchema) + ")");
    AgentCheckpoint c;
    c.fingerprint = j.at("fingerprint").get<std::uint64_t>();
    c.run_id = j.at("run_id").get<std::string>();
    if (j.contains("data_digest")) c.data_digest = j.at("data_digest").get<std::string>();
    c.agent = j.at("agent").get<int>();
    c.complete = j.at("complete").get<bool>();
    c.position.run = j.at("position").at("run").get<std::uint32_t>();
    c.position.algorithm = j.at("position").at("algorithm").get_binary();
    if (j.at("position").contains("agreed")) {
      c.position.agreed = j.at("position").at("agreed").get<std::vector<double>>();
      for (double v : c.position.agreed)
        if (!std::isfinite(v)) throw core::StateError("agent checkpoint: position.agreed holds a non-finite value");
    }
    if (j.at("position").contains("run_epochs"))
      c.position.run_epochs = j.at("position").at("run_epochs").get<std::vector<std::int64_t>>();
    if (j.at("position").contains("vote")) {
      const auto& v = j.at("position").at("vote");
      core::VoteState& s = c.position.vote;
      s.in_flight = v.at("in_flight").get<bool>();
      s.first_round = v.at("first_round").get<std::int64_t>();
      s.change = v.at("change").get<double>();
      s.agree = v.at("agree").get<double>();
      s.prev_theta = unpack(v.at("prev_theta"), "position.vote.prev_theta");
      if (!std::isfinite(s.change) || !std::isfinite(s.agree) || s.first_round < 0)
        throw core::StateError("agent checkpoint: position.vote holds a non-finite value or a negative round");
    }
    const auto& ex = j.at("exchange");
    c.exchange.sent_first = ex.at("sent_first").get<std::int64_t>();
    c.exchange.sent = unpack_all(ex.at("sent"), "exchange.sent");
    for (const auto& l : ex.at("received")) {
      net::PeerProtocol::State::Lane lane;
      lane.agent = l.at("agent").get<int>();
      lane.first = l.at("first").get<std::int64_t>();
      lane.rounds = unpack_all(l.at("rounds"), "exchange.received");
      c.exchange.received.push_back(std::move(lane));
    }
    for (const auto& r : j.at("runs")) {
      report::AgentRunResult rr;
      rr.name = r.at("name").get<std::string>();
      rr.kind = core::parse_algorithm_kind(r.at("algorithm").get<std::string>());
      c.recorded.push_back(r.at("recorded").get<std::uint64_t>());
      rr.diverged = r.at("diverged").get<bool>();
      rr.error = r.at("error").get<std::string>();
      rr.seconds = r.at("seconds").get<double>();
      rr.iterations = r.at("iterations").get<std::int64_t>();
      if (r.contains("stopped_epoch")) rr.stopped_epoch = r.at("stopped_epoch").get<std::int64_t>();
      if (r.contains("last_change") && r.at("last_change").is_number()) rr.last_change = r.at("last_change").get<double>();
      if (r.contains("last_agree") && r.at("last_agree").is_number()) rr.last_agree = r.at("last_agree").get<double>();
      c.runs.push_back(std::move(rr));
    }
    c.journal_records = j.at("journal").at("records").get<std::uint64_t>();
    c.journal_chain = j.at("journal").at("chain").get<std::uint64_t>();
    std::uint64_t sum = 0;
    for (auto n : c.recorded) sum += n;
    if (sum != c.journal_records)
      throw core::StateError("agent checkpoint: its runs record " + std::to_string(sum) + " thetas, its journal count is " +
                             std::to_string(c.journal_records));
    return c;
  });
}

std::vector<std::uint8_t> encode(const DataCopy& d) {
  json j;
  j["schema"] = kDataSchema;
  j["fingerprint"] = d.fingerprint;
  j["run_id"] = d.run_id;
  j["agent"] = d.data.agent;
  j["state_dim"] = d.data.state_dim;
  j["action_dim"] = d.data.action_dim;
  j["behaviour"] = pack(d.data.behaviour);
  j["states"] = pack(d.data.states);
  j["actions"] = pack(d.data.actions);
  j["rewards"] = pack(d.data.rewards);
  j["next_states"] = pack(d.data.next_states);
  return json::to_cbor(j);
}

DataCopy decode_data_copy(const std::vector<std::uint8_t>& bytes) {
  return guarded("dataset copy", [&] {
    const json j = json::from_cbor(bytes);
    const int schema = j.at("schema").get<int>();
    if (schema != kDataSchema) throw core::StateError("dataset copy schema " + std::to_string(schema) + " is not supported");
    DataCopy d;
    d.fingerprint = j.at("fingerprint").get<std::uint64_t>();
    d.run_id = j.at("run_id").get<std::string>();
    d.data.agent = j.at("agent").get<int>();
    d.data.state_dim = j.at("state_dim").get<int>();
    d.data.action_dim = j.at("action_dim").get<int>();
    d.data.behaviour = unpack(j.at("behaviour"), "behaviour");
    d.data.states = unpack(j.at("states"), "states");
    d.data.actions = unpack(j.at("actions"), "actions");
    d.data.rewards = unpack(j.at("rewards"), "rewards");
    d.data.next_states = unpack(j.at("next_states"), "next_states");
    d.data.validate();
    return d;
  });
}


}  // namespace fdpe::agent
