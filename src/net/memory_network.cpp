#include "fdpe/net/memory_network.hpp"

#include <algorithm>
#include <cstring>

#include "fdpe/core/errors.hpp"

namespace fdpe::net {

class MemoryNetwork::Endpoint final : public core::NeighbourExchange, public PeerTransport {
 public:
  Endpoint(MemoryNetwork& net, int k, std::uint64_t incarnation, const PeerProtocol::State* restored)
      : net_(net),
        k_(k),
        schedule_(net.schedule_),
        protocol_(PeerIdentity{k, net.options_.run_id, incarnation, net.options_.fingerprint},
                  net.graph_.neighbours[static_cast<std::size_t>(k)], net.dim_, net.schedule_, net.options_.protocol,
                  *this) {
    if (restored != nullptr) protocol_.restore(*restored);
  }

  // PeerTransport
  void send(const PeerMessage& m) override { net_.route(k_, m); }

  // core::NeighbourExchange
  const std::vector<int>& neighbours() const override { return protocol_.neighbours(); }
  core::ExchangeStatus start(const core::IterationTag& resume) override {
    net_.deliver(k_);
    return protocol_.start(index(resume), net_.clock_.now());
  }
  void publish(const core::IterationTag& tag, const std::vector<double>& phi) override {
    protocol_.publish(schedule_.index(tag), phi, net_.clock_.now());
  }
  core::ExchangeStatus collect(const core::IterationTag& tag, const std::vector<const double*>*& out) override {
    net_.deliver(k_);
    floor_ = schedule_.index(tag);
    return protocol_.collect(floor_, net_.clock_.now(), out);
  }
  core::ExchangeStatus finish() override {
    net_.deliver(k_);
    floor_ = schedule_.rounds();
    return protocol_.finish(net_.clock_.now());
  }
  void abandon() override { protocol_.abandon(-1, net_.clock_.now()); }
  void end_run_at(std::uint32_t run, std::int64_t epochs) override {
    schedule_.end_run_at(run, epochs);
    protocol_.end_run_at(run, epochs);
  }

  PeerProtocol& protocol() { return protocol_; }
  std::int64_t floor() const { return floor_; }

 private:
  std::int64_t index(const core::IterationTag& t) const {
    return t.run >= schedule_.runs ? schedule_.rounds() : schedule_.index(t);
  }
  MemoryNetwork& net_;
  int k_;
  core::RoundSchedule schedule_;  ///< this agent's: the runs that stopped early, as it knows them
  PeerProtocol protocol_;
  std::int64_t floor_ = -1;
};

MemoryNetwork::MemoryNetwork(const core::Graph& graph, int dim, core::RoundSchedule schedule, Options options)
    : graph_(graph), dim_(dim), schedule_(schedule), options_(std::move(options)), rng_(options_.seed) {
  const auto K = static_cast<std::size_t>(graph_.num_agents);
  endpoints_.resize(K);
  latest_.assign(K, nullptr);
  restarts_.assign(K, 0);
  frozen_until_.assign(K, TimePoint::min());
  inbox_.resize(K);
}

MemoryNetwork::~MemoryNetwork() = default;

core::NeighbourExchange& MemoryNetwork::connect(int k, const PeerProtocol::State* restored) {
  core::ensure(k >= 0 && k < graph_.num_agents, "memory network: no agent " + std::to_string(k));
  const auto i = static_cast<std::size_t>(k);
  // Deterministic incarnations: the restart count above, the agent id below.
  const std::uint64_t incarnation = make_incarnation(restarts_[i]++, static_cast<std::uint32_t>(k + 1));
  inbox_[i].clear();
  endpoints_[i] = std::make_unique<Endpoint>(*this, k, incarnation, restored);
  latest_[i] = endpoints_[i].get();
  return *endpoints_[i];
}

void MemoryNetwork::kill(int k) {
  const auto i = static_cast<std::size_t>(k);
  core::ensure(endpoints_[i] != nullptr, "memory network: agent " + std::to_string(k) + " is not running");
  const std::uint64_t inc = endpoints_[i]->protocol().identity().incarnation;
  // The old endpoint object stays alive until the agent is connected again (its runner may still
  // hold a reference); it just receives and sends nothing more.
  graveyard_.push_back(std::move(endpoints_[i]));
  inbox_[i].clear();
  const TimePoint lapse = clock_.now() + std::chrono::duration_cast<Clock::duration>(
                                             std::chrono::duration<double>(options_.liveliness_lease_s));
  for (int n : graph_.neighbours[i]) events_.push_back(Event{lapse, n, k, inc, false});
}

void MemoryNetwork::freeze(int k, double seconds) {
  const auto i = static_cast<std::size_t>(k);
  core::ensure(endpoints_[i] != nullptr, "memory network: agent " + std::to_string(k) + " is not running");
  const auto now = clock_.now();
  const auto d = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
  frozen_until_[i] = now + d;
  if (seconds > options_.liveliness_lease_s) {
    const std::uint64_t inc = endpoints_[i]->protocol().identity().incarnation;
    const auto lapse = now + std::chrono::duration_cast<Clock::duration>(
                                 std::chrono::duration<double>(options_.liveliness_lease_s));
    for (int n : graph_.neighbours[i]) {
      events_.push_back(Event{lapse, n, k, inc, false});
      events_.push_back(Event{now + d, n, k, inc, true});
    }
  }
}

void MemoryNetwork::leave(int k) {
  const auto i = static_cast<std::size_t>(k);
  core::ensure(endpoints_[i] != nullptr, "memory network: agent " + std::to_string(k) + " is not running");
  const std::uint64_t inc = endpoints_[i]->protocol().identity().incarnation;
  graveyard_.push_back(std::move(endpoints_[i]));
  inbox_[i].clear();
  for (int n : graph_.neighbours[i]) {
    auto& ep = endpoints_[static_cast<std::size_t>(n)];
    if (ep) ep->protocol().on_left(k, inc, clock_.now());
  }
}

PeerProtocol& MemoryNetwork::protocol(int k) {
  Endpoint* ep = latest_.at(static_cast<std::size_t>(k));
  core::ensure(ep != nullptr, "memory network: agent " + std::to_string(k) + " never started");
  return ep->protocol();
}

void MemoryNetwork::lose_liveliness(int observer, int k) {
  core::ensure(connected(k), "memory network: agent " + std::to_string(k) + " is not running");
  events_.push_back(Event{clock_.now(), observer, k, endpoints_[static_cast<std::size_t>(k)]->protocol().identity().incarnation, false});
}

void MemoryNetwork::hang(int k) {
  core::ensure(connected(k), "memory network: agent " + std::to_string(k) + " is not running");
  frozen_until_[static_cast<std::size_t>(k)] = TimePoint::max();
}

bool MemoryNetwork::connected(int k) const { return endpoints_[static_cast<std::size_t>(k)] != nullptr; }

bool MemoryNetwork::frozen(int k) const { return clock_.now() < frozen_until_[static_cast<std::size_t>(k)]; }

void MemoryNetwork::route(int from, const PeerMessage& m) {
  if (endpoints_[static_cast<std::size_t>(from)] == nullptr) return;  // a dead process sends nothing
  for (int to : graph_.neighbours[static_cast<std::size_t>(from)]) {
    PeerMessage copy = m;
    int copies = 1;
    bool hold = false;
    Envelope env{to, {}, -1, TimePoint::max()};
    for (auto& f : faults_) {
      if (f.count <= 0 || f.kind != m.kind || (f.from >= 0 && f.from != from) || (f.to >= 0 && f.to != to)) continue;
      if (f.round >= 0 && (m.kind != MessageKind::kVector || m.round != f.round)) continue;
      if (f.probability < 1.0 && !(rng_.uniform01() < f.probability)) continue;
      --f.count;
      switch (f.action) {
        case Fault::Action::kDrop: copies = 0; ++stats_.dropped; break;
        case Fault::Action::kDuplicate: copies = 2; ++stats_.duplicated; break;
        case Fault::Action::kHold:
          hold = true;
          env.release_round = f.release_after_round;
          if (f.release_after_s >= 0)
            env.release_at = clock_.now() + std::chrono::duration_cast<Clock::duration>(
                                                std::chrono::duration<double>(f.release_after_s));
          ++stats_.held;
          break;
        case Fault::Action::kCorrupt:
          if (!copy.phi.empty()) {
            std::uint64_t bits;
            std::memcpy(&bits, &copy.phi[0], sizeof bits);
            bits ^= 1u;
            std::memcpy(&copy.phi[0], &bits, sizeof bits);
            ++stats_.corrupted;
          }
          break;
      }
      break;  // one rule per message
    }
    if (copies == 0) continue;
    if (hold) {
      env.m = std::move(copy);
      held_.push_back(std::move(env));
      continue;
    }
    auto& box = inbox_[static_cast<std::size_t>(to)];
    for (int c = 0; c < copies; ++c) box.push_back(copy);
  }
}

void MemoryNetwork::deliver(int k) {
  const auto i = static_cast<std::size_t>(k);
  Endpoint* ep = endpoints_[i].get();
  if (ep == nullptr) return;
  const TimePoint now = clock_.now();
  // Liveliness changes due now, in time order.
  std::stable_sort(events_.begin(), events_.end(), [](const Event& a, const Event& b) { return a.at < b.at; });
  for (auto it = events_.begin(); it != events_.end();) {
    if (it->observer == k && it->at <= now) {
      ep->protocol().on_liveliness(it->agent, it->incarnation, it->alive, now);
      it = events_.erase(it);
    } else {
      ++it;
    }
  }
  // Held messages whose release came.
  for (auto it = held_.begin(); it != held_.end();) {
    const bool due = it->to == k && ((it->release_round >= 0 && ep->floor() > it->release_round) || it->release_at <= now);
    if (due) {
      inbox_[i].push_back(std::move(it->m));
      it = held_.erase(it);
    } else {
      ++it;
    }
  }
  while (!inbox_[i].empty()) {
    PeerMessage m = std::move(inbox_[i].front());
    inbox_[i].pop_front();
    ++stats_.delivered;
    ep->protocol().on_message(m, now);
    if (endpoints_[i].get() != ep) return;  // (cannot happen: on_message does not reconnect)
  }
}

TimePoint MemoryNetwork::next_event() const {
  const TimePoint now = clock_.now();
  TimePoint t = TimePoint::max();
  auto consider = [&](TimePoint x) {
    if (x > now && x < t) t = x;
  };
  for (std::size_t k = 0; k < endpoints_.size(); ++k) {
    if (!endpoints_[k]) continue;
    if (now < frozen_until_[k]) {
      if (frozen_until_[k] != TimePoint::max()) consider(frozen_until_[k]);
    } else {
      consider(endpoints_[k]->protocol().next_deadline());
    }
  }
  for (const auto& e : events_) consider(e.at);
  for (const auto& h : held_) consider(h.release_at);
  return t;
}

}  // namespace fdpe::net
