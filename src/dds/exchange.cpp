#include "fdpe/dds/exchange.hpp"

#include <algorithm>
#include <map>
#include <stdexcept>
#include <thread>

#include "detail.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpe/version.hpp"
#include "fdpePubSubTypes.h"
#include "wire.hpp"

namespace fdpe::dds {

namespace fdds = eprosima::fastdds::dds;
using detail::Clock;
using detail::Endpoint;
using Wire = fdpe::wire::CombineMessage;

namespace {

std::string partition_of(int agent) { return detail::agent_partition(agent); }
using detail::agent_of_partition;

wire::MessageKind to_wire(net::MessageKind k) {
  switch (k) {
    case net::MessageKind::kVector: return wire::VECTOR;
    case net::MessageKind::kHello: return wire::HELLO;
    case net::MessageKind::kResend: return wire::RESEND;
  }
  return wire::VECTOR;
}

wire::PeerPhase to_wire(net::PeerPhase p) {
  switch (p) {
    case net::PeerPhase::kStarting: return wire::STARTING;
    case net::PeerPhase::kRunning: return wire::RUNNING;
    case net::PeerPhase::kFinished: return wire::FINISHED;
    case net::PeerPhase::kFailed: return wire::FAILED;
  }
  return wire::STARTING;
}

}  // namespace

net::ProtocolOptions protocol_options(const config::DdsConfig& cfg, std::int64_t retention) {
  net::ProtocolOptions o;
  o.start_timeout_s = cfg.start_timeout_s;
  o.silence_timeout_s = cfg.iteration_timeout_s;
  o.rejoin_timeout_s = cfg.rejoin_timeout_s;
  o.end_timeout_s = cfg.end_timeout_s;
  o.log_interval_s = cfg.log_interval_s;
  o.hello_interval_s = cfg.hello_interval_s;
  o.resend_after_s = cfg.resend_after_s;
  o.retention = retention;
  o.lockstep = cfg.combine_protocol == config::DdsConfig::CombineProtocol::kLockstep;
  o.retransmit_max_s = cfg.resend_after_s;
  return o;
}

struct DdsNeighbourExchange::Impl final : net::PeerTransport {
  Participant::Impl& p;
  config::DdsConfig cfg;
  ExchangeSession session;

  // Shared with the listeners (Fast DDS threads); declared before the entities that use them.
  detail::Mailbox<Wire> box;
  detail::WriterListener writer_listener{box};
  detail::ReaderListener<Wire> reader_listener{box};
  detail::WriterListener vectors_writer_listener{box, &detail::Signals::vectors_writer_matched};
  static constexpr int kVectorsChannel = 1;  ///< the samples and events of vectors_reader
  detail::ReaderListener<Wire> vectors_reader_listener{box, &detail::Signals::vectors_reader_matched, kVectorsChannel};

  fdds::Publisher* publisher = nullptr;
  fdds::DataWriter* writer = nullptr;  ///< fdpe_combine: everything, or (lockstep) all but vectors
  fdds::Subscriber* subscriber = nullptr;
  fdds::DataReader* reader = nullptr;
  // dds.combine_protocol: lockstep: the vectors' own BEST_EFFORT pair on fdpe_vectors.
  bool lockstep = false;
  fdds::DataWriter* vectors_writer = nullptr;
  fdds::DataReader* vectors_reader = nullptr;

  // Agent-thread state.
  net::PeerProtocol protocol;
  struct Remote {
    int agent = -1;                 ///< from the writer's partition (discovery), else its first sample
    std::uint64_t incarnation = 0;  ///< from its first sample
    bool matched = true;
    bool alive = true;
    /// A lockstep vectors writer: BEST_EFFORT, no liveliness of its own (AUTOMATIC, infinite),
    /// so only its match counts for presence; the process's fdpe_combine writer says if it lives.
    bool vectors = false;
  };
  std::map<fdds::InstanceHandle_t, Remote> remotes;
  /// Per neighbour agent: the incarnation of its latest accepted sample, and whether that
  /// incarnation delivered one on the vectors topic (agent thread only, like remotes).
  std::map<int, std::pair<std::uint64_t, bool>> vectors_proof;
  /// What the protocol was last told about each (agent, incarnation): all of its writers together.
  struct Presence {
    bool alive = true;
    bool left = false;
  };
  std::map<std::pair<int, std::uint64_t>, Presence> presence;
  std::uint64_t transport_rejected = 0;
  Wire out;        // reused by send()
  net::PeerMessage in;  // reused by drain()

  // Liveliness keeper (MANUAL_BY_TOPIC writers only, see create_entities()).
  std::thread keeper;
  std::mutex keeper_mu;
  std::condition_variable keeper_cv;
  bool keeper_stop = false;

  core::StopToken stop_token;
  std::unique_ptr<core::StopCallback> on_stop;

  Impl(Participant::Impl& pi, const config::DdsConfig& c, ExchangeSession s)
      : p(pi),
        cfg(c),
        session(std::move(s)),
        lockstep(c.combine_protocol == config::DdsConfig::CombineProtocol::kLockstep),
        protocol(net::PeerIdentity{session.agent, session.run_id, session.incarnation, session.fingerprint,
                                   session.protocol, fdpe::version_line("fdpe")},
                 session.neighbours, session.dim, session.schedule, protocol_options(c, session.retention), *this) {}

  void send(const net::PeerMessage& m) override;
  void create_entities();
  void start_keeper(double period_s);
  void stop_keeper();
  /// Announces the combine writer and reader again (a QoS update with a new user_data: fresh
  /// DATA(w)/DATA(r) through endpoint discovery). See start().
  /// Under DDS-Security, creates the readers anew instead (see the definition).
  void reannounce(int count, const char* waiting_for);
  /// The combine reader and (lockstep) the vectors reader, in `subscriber`.
  void create_readers();
  void delete_readers();
  void destroy_entities();
  void drain();
  void on_event(const detail::ReaderEvent& ev);
  /// Tells the protocol when every writer of (agent, incarnation) has lost liveliness or gone.
  void update_presence(int agent, std::uint64_t incarnation);
  void on_sample(detail::Received<Wire>& r);
  int partition_agent(const fdds::InstanceHandle_t& h);
  /// Runs `poll(now)` until it is not kPending, waiting between calls.
  template <typename Poll>
  core::ExchangeStatus wait(Poll poll);
  /// wait(poll); while it is pending, reannounce() after 5 s and then at a period that doubles
  /// up to max_period_s (5: every 5 s), each time `needed()` holds when the time comes.
  template <typename Poll, typename Needed>
  core::ExchangeStatus wait_reannouncing(Poll poll, Needed needed, double max_period_s, const char* waiting_for);
  /// Lockstep: some neighbour's latest incarnation has not yet delivered an accepted sample on the
  /// BEST_EFFORT vectors topic, so its vectors writer may never have learned of our reader.
  bool vectors_unproven() const;
  std::int64_t index(const core::IterationTag& t) const {
    return t.run >= session.schedule.runs ? session.schedule.rounds() : session.schedule.index(t);
  }
};

void DdsNeighbourExchange::Impl::create_entities() {
  auto* participant = p.participant;
  const int agent = session.agent;
  fdds::PublisherQos pq = fdds::PUBLISHER_QOS_DEFAULT;
  pq.partition().push_back(partition_of(agent).c_str());
  publisher = detail::ensure_created(participant->create_publisher(pq),
                                     "cannot create DDS publisher for partition " + partition_of(agent));
  fdds::Topic* topic = p.topic(Endpoint::kCombine);
  writer = publisher->create_datawriter(topic, p.writer_qos(publisher, Endpoint::kCombine), &writer_listener,
                                        fdds::StatusMask::publication_matched());
  detail::ensure_created(writer, std::string("cannot create DataWriter on ") + detail::topic_name(Endpoint::kCombine) +
                                     " (profile " + detail::writer_profile(Endpoint::kCombine) +
                                     "): " + detail::refusal_reason(p) + " (e.g. history depth > resource limits)");
  // Fast DDS 2.9 asserts AUTOMATIC liveliness per kind rather than per participant (fixed
  // upstream in 2.10+, eProsima/Fast-DDS#4373): one live neighbour keeps a dead one "alive" until
  // the participant lease ends. MANUAL_BY_TOPIC liveliness is tracked per writer, so the
  // built-in QoS use it and this thread asserts it, which makes it automatic in effect.
  const auto& lv = writer->get_qos().liveliness();
  if (lv.kind == fdds::MANUAL_BY_TOPIC_LIVELINESS_QOS && lv.lease_duration != eprosima::fastrtps::c_TimeInfinite) {
    double period = detail::to_seconds(lv.announcement_period);
    const double lease = detail::to_seconds(lv.lease_duration);
    if (!(period > 0 && period < lease)) period = lease / 3;
    start_keeper(period);
  }
  if (lockstep) {
    fdds::Topic* vt = p.topic(Endpoint::kVectors);
    vectors_writer = publisher->create_datawriter(vt, p.writer_qos(publisher, Endpoint::kVectors),
                                                  &vectors_writer_listener, fdds::StatusMask::publication_matched());
    detail::ensure_created(vectors_writer, std::string("cannot create DataWriter on ") +
                                               detail::topic_name(Endpoint::kVectors) + " (profile " +
                                               detail::writer_profile(Endpoint::kVectors) + "): " +
                                               detail::refusal_reason(p));
  }
  if (session.neighbours.empty()) return;

  fdds::SubscriberQos sq = fdds::SUBSCRIBER_QOS_DEFAULT;
  for (int n : session.neighbours) sq.partition().push_back(partition_of(n).c_str());
  subscriber = detail::ensure_created(participant->create_subscriber(sq), "cannot create DDS subscriber");
  create_readers();
}

void DdsNeighbourExchange::Impl::create_readers() {
  // A reader's history is one instance shared by all neighbours (the topics have no key): make
  // room for a replay batch of every neighbour at once (a restarted agent catching up) even if
  // the listener lags.
  const int want = static_cast<int>(session.neighbours.size()) * (16 + 4);
  auto widened = [want](fdds::DataReaderQos q) {
    if (q.history().kind == fdds::KEEP_LAST_HISTORY_QOS && q.history().depth < want) {
      q.history().depth = want;
      auto& rl = q.resource_limits();
      if (rl.max_samples_per_instance > 0 && rl.max_samples_per_instance < want) rl.max_samples_per_instance = want;
      if (rl.max_samples > 0 && rl.max_samples < want * std::max(1, rl.max_instances))
        rl.max_samples = want * std::max(1, rl.max_instances);
    }
    return q;
  };
  fdds::Topic* topic = p.topic(Endpoint::kCombine);
  const fdds::DataReaderQos rq = widened(p.reader_qos(subscriber, Endpoint::kCombine));
  fdds::StatusMask mask = fdds::StatusMask::data_available();
  mask << fdds::StatusMask::subscription_matched() << fdds::StatusMask::liveliness_changed();
  reader = subscriber->create_datareader(topic, rq, &reader_listener, mask);
  detail::ensure_created(reader, std::string("cannot create DataReader on ") + detail::topic_name(Endpoint::kCombine) +
                                     " (profile " + detail::reader_profile(Endpoint::kCombine) +
                                     "): " + detail::refusal_reason(p) + " (e.g. history depth > resource limits)");
  if (!lockstep) return;
  const fdds::DataReaderQos vq = widened(p.reader_qos(subscriber, Endpoint::kVectors));
  vectors_reader = subscriber->create_datareader(p.topic(Endpoint::kVectors), vq, &vectors_reader_listener, mask);
  detail::ensure_created(vectors_reader, std::string("cannot create DataReader on ") +
                                             detail::topic_name(Endpoint::kVectors) + " (profile " +
                                             detail::reader_profile(Endpoint::kVectors) + "): " +
                                             detail::refusal_reason(p));
}

void DdsNeighbourExchange::Impl::delete_readers() {
  for (fdds::DataReader** r : {&vectors_reader, &reader}) {
    if (*r == nullptr) continue;
    (*r)->set_listener(nullptr);
    subscriber->delete_datareader(*r);
    *r = nullptr;
  }
}

void DdsNeighbourExchange::Impl::start_keeper(double period_s) {
  const auto period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(period_s));
  keeper = std::thread([this, period] {
    std::unique_lock<std::mutex> lk(keeper_mu);
    while (!keeper_cv.wait_for(lk, period, [&] { return keeper_stop; })) writer->assert_liveliness();
  });
}

void DdsNeighbourExchange::Impl::stop_keeper() {
  {
    std::lock_guard<std::mutex> lk(keeper_mu);
    keeper_stop = true;
  }
  keeper_cv.notify_all();
  if (keeper.joinable()) keeper.join();
}

void DdsNeighbourExchange::Impl::destroy_entities() {
  on_stop.reset();
  stop_keeper();
  if (subscriber != nullptr) delete_readers();
  if (subscriber != nullptr) {
    p.participant->delete_subscriber(subscriber);
    subscriber = nullptr;
  }
  if (vectors_writer != nullptr) {
    vectors_writer->set_listener(nullptr);
    publisher->delete_datawriter(vectors_writer);
    vectors_writer = nullptr;
  }
  if (writer != nullptr) {
    writer->set_listener(nullptr);
    publisher->delete_datawriter(writer);
    writer = nullptr;
  }
  if (publisher != nullptr) {
    p.participant->delete_publisher(publisher);
    publisher = nullptr;
  }
}

void DdsNeighbourExchange::Impl::send(const net::PeerMessage& m) {
  out.agent(m.agent);
  out.run_id(m.run_id);
  out.round(m.round);
  out.run(m.tag.run);
  out.epoch(m.tag.epoch);
  out.iteration(m.tag.iteration);
  out.phi(m.phi);
  out.kind(to_wire(m.kind));
  out.incarnation(m.incarnation);
  out.fingerprint(m.fingerprint);
  out.protocol(m.protocol);
  out.software(m.software);
  out.phase(to_wire(m.phase));
  out.target(m.target);
  out.cause(m.cause);
  out.lockstep(m.lockstep);
  out.repeat(m.repeat);
  auto& heard = out.heard();
  heard.resize(m.heard.size());
  for (std::size_t i = 0; i < m.heard.size(); ++i) {
    heard[i].agent(m.heard[i].agent);
    heard[i].incarnation(m.heard[i].incarnation);
    heard[i].phase(to_wire(m.heard[i].phase));
  }
  // Lockstep: vectors best-effort on their own writer; hellos and re-requests stay reliable.
  fdds::DataWriter* w = lockstep && m.kind == net::MessageKind::kVector ? vectors_writer : writer;
  if (!w->write(&out))
    throw std::runtime_error(std::string("DDS write of a ") + net::to_string(m.kind) + " message failed at " +
                             m.tag.str());
}

int DdsNeighbourExchange::Impl::partition_agent(const fdds::InstanceHandle_t& h) {
  auto w = p.discovery.find(h);
  if (!w || w->moved) return -1;
  for (const auto& part : w->partitions) {
    const int n = agent_of_partition(part);
    if (n >= 0 && std::binary_search(session.neighbours.begin(), session.neighbours.end(), n)) return n;
  }
  return -1;
}

void DdsNeighbourExchange::Impl::on_event(const detail::ReaderEvent& ev) {
  const auto it = remotes.find(ev.writer);
  if (it == remotes.end() || it->second.incarnation == 0) return;  // a writer we never heard from
  Remote& r = it->second;
  switch (ev.kind) {
    case detail::ReaderEvent::kMatched: r.matched = true; r.alive = true; break;
    case detail::ReaderEvent::kUnmatched: r.matched = false; break;
    case detail::ReaderEvent::kAlive: r.alive = true; break;
    case detail::ReaderEvent::kNotAlive: r.alive = false; break;
  }
  update_presence(r.agent, r.incarnation);
}

void DdsNeighbourExchange::Impl::update_presence(int agent, std::uint64_t incarnation) {
  // A real agent has one writer per incarnation; another writer in its partition with its
  // incarnation (an impostor, or a tool) must not make it look gone when that writer goes.
  bool any_matched = false, any_alive = false;
  for (const auto& [h, r] : remotes) {
    if (r.agent != agent || r.incarnation != incarnation || !r.matched) continue;
    any_matched = true;
    any_alive = any_alive || (r.alive && !r.vectors);
  }
  Presence& pr = presence[{agent, incarnation}];
  const auto now = Clock::now();
  if (!any_matched && !pr.left) {
    pr.left = true;
    protocol.on_left(agent, incarnation, now);
    return;
  }
  if (any_matched && any_alive != pr.alive) {
    pr.alive = any_alive;
    protocol.on_liveliness(agent, incarnation, any_alive, now);
  }
}

void DdsNeighbourExchange::Impl::on_sample(detail::Received<Wire>& r) {
  Wire& s = r.data;
  Remote& remote = remotes[r.writer];
  if (r.channel == kVectorsChannel) remote.vectors = true;  // its presence is its match (Remote)
  if (remote.agent < 0) remote.agent = partition_agent(r.writer);
  // The writer's partition names the agent that may write there: a sample claiming another agent
  // is refused before the protocol sees it.
  // Under DDS-Security a writer must be bound to an agent's partition (a writer that moved
  // partitions after discovery is bound to none).
  if ((remote.agent >= 0 && remote.agent != s.agent()) || (remote.agent < 0 && !p.identity.empty())) {
    if (++transport_rejected <= 20 || transport_rejected % 1000 == 0)
      runtime::log_warn("sample_rejected", {{"reason", "sender_mismatch"},
                                            {"sender", s.agent()},
                                            {"writer_partition_agent", remote.agent},
                                            {"rejected_total", transport_rejected}});
    return;
  }
  if (!detail::from_wire(s, in)) {
    if (++transport_rejected <= 20 || transport_rejected % 1000 == 0)
      runtime::log_warn("sample_rejected", {{"reason", "unknown_enum"}, {"sender", s.agent()}});
    return;
  }
  // One writer belongs to one process: remember its incarnation, so that its liveliness events
  // can be told apart from those of a ghost (the endpoints of a killed incarnation).
  if (remote.agent < 0 && std::binary_search(session.neighbours.begin(), session.neighbours.end(), in.agent))
    remote.agent = in.agent;
  if (remote.agent == in.agent && remote.incarnation == 0) remote.incarnation = in.incarnation;
  // What vectors_unproven() reads: per neighbour, its latest incarnation and whether that one has
  // delivered an accepted sample on the vectors topic (a restarted neighbour starts unproven).
  if (remote.agent == in.agent) {
    auto& proof = vectors_proof[in.agent];
    if (proof.first != in.incarnation) proof = {in.incarnation, false};
    proof.second = proof.second || r.channel == kVectorsChannel;
  }
  protocol.on_message(in, Clock::now());
}

void DdsNeighbourExchange::Impl::drain() {
  std::deque<detail::Received<Wire>> samples;
  std::deque<detail::ReaderEvent> events;
  {
    std::lock_guard<std::mutex> lk(box.mu);
    samples.swap(box.samples);
    events.swap(box.events);
  }
  // Samples first: a writer's first sample tells whose it is, which its events need.
  for (auto& r : samples) on_sample(r);
  for (const auto& ev : events) on_event(ev);
}

template <typename Poll>
core::ExchangeStatus DdsNeighbourExchange::Impl::wait(Poll poll) {
  for (;;) {
    drain();
    if (stop_token.stop_requested()) return core::ExchangeStatus::kStopped;
    const auto now = Clock::now();
    const auto ka = p.keepalive.tick(now);  // every round too: a computing agent is alive
    const core::ExchangeStatus s = poll(now);
    if (s != core::ExchangeStatus::kPending) return s;
    // Every sample, event and stop rings after it is queued: one queued since drain() above
    // makes this return at once.
    box.bell.wait_until(std::min(protocol.next_deadline(), ka));
  }
}

template <typename Poll, typename Needed>
core::ExchangeStatus DdsNeighbourExchange::Impl::wait_reannouncing(Poll poll, Needed needed, double max_period_s,
                                                                   const char* waiting_for) {
  double period_s = 5.0;
  const auto after = [&](net::TimePoint t) {
    return t + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(period_s));
  };
  auto next = after(Clock::now());
  int count = 0;
  return wait([&](net::TimePoint now) {
    const core::ExchangeStatus s = poll(now);
    if (s == core::ExchangeStatus::kPending && now >= next) {
      if (needed()) reannounce(++count, waiting_for);
      period_s = std::min(2 * period_s, max_period_s);
      next = after(now);
    }
    return s;
  });
}

bool DdsNeighbourExchange::Impl::vectors_unproven() const {
  for (int n : session.neighbours) {
    const auto it = vectors_proof.find(n);
    if (it == vectors_proof.end() || !it->second.second) return true;
  }
  return false;
}

DdsNeighbourExchange::DdsNeighbourExchange(Participant& participant, const config::DdsConfig& cfg,
                                           ExchangeSession session, core::StopToken stop) {
  core::ensure(session.agent >= 0, "agent id must be >= 0 (got " + std::to_string(session.agent) + ")");
  core::ensure(session.dim >= 1 && static_cast<std::size_t>(session.dim) <= detail::kMaxVector,
               "exchange dimension must be in 1.." + std::to_string(detail::kMaxVector) + " (got " +
                   std::to_string(session.dim) + ")");
  core::ensure(session.neighbours.size() <= detail::kMaxVector, "at most 1024 neighbours");
  detail::check_bounded("run_id", session.run_id, detail::kMaxRunId);
  detail::check_bounded("software", fdpe::version_line("fdpe"), 64);
  impl_ = std::make_unique<Impl>(participant.impl(), cfg, std::move(session));
  auto& m = *impl_;
  m.stop_token = stop;
  m.on_stop = std::make_unique<core::StopCallback>(stop, [&m] {
    {
      std::lock_guard<std::mutex> lk(m.box.mu);
      m.box.stopped = true;
    }
    m.box.notify();
  });
  try {
    m.create_entities();
  } catch (...) {
    m.destroy_entities();
    throw;
  }
  runtime::log_info("exchange_created", {{"agent", m.session.agent},
                                         {"partition", partition_of(m.session.agent)},
                                         {"neighbours", m.session.neighbours},
                                         {"dim", m.session.dim},
                                         {"run_id", m.session.run_id},
                                         {"incarnation", m.session.incarnation},
                                         {"retention_rounds", m.session.retention},
                                         {"combine_protocol", m.lockstep ? "lockstep" : "reliable"}});
}

DdsNeighbourExchange::~DdsNeighbourExchange() {
  if (impl_) impl_->destroy_entities();
}

const std::vector<int>& DdsNeighbourExchange::neighbours() const { return impl_->session.neighbours; }

void DdsNeighbourExchange::Impl::reannounce(int count, const char* waiting_for) {
  bool ok = true;
  const bool secure = !p.identity.empty();
  if (secure) {
    // Fast DDS 2.9.1 refuses a QoS update of a secure endpoint ("Received incompatible update
    // for WriterQos"), so the readers are created anew: a new reader is a new endpoint (GUID)
    // that every neighbour's writer discovers afresh, which repairs a writer that never learned
    // of the old one. TRANSIENT_LOCAL hands it each writer's last 8 samples again (the protocol
    // drops them as duplicates and re-requests anything older), and the lockstep protocol re-sends
    // lost vectors. The writers stay: a stall the other way leaves the neighbour's own wait
    // incomplete (it hears nothing from this agent), so the neighbour re-creates its readers.
    delete_readers();
    {
      std::lock_guard<std::mutex> lk(box.mu);
      box.reader_matched = 0;
      box.vectors_reader_matched = 0;
    }
    create_readers();
  } else {
    const std::string tag = "fdpe-reannounce-" + std::to_string(count);
    const std::vector<eprosima::fastrtps::rtps::octet> bytes(tag.begin(), tag.end());
    {
      // Not while the liveliness thread asserts on the same writer (it holds keeper_mu to do so).
      std::lock_guard<std::mutex> lk(keeper_mu);
      fdds::DataWriterQos wq = writer->get_qos();
      wq.user_data().data_vec(bytes);
      ok = writer->set_qos(wq) == ReturnCode_t::RETCODE_OK && ok;
    }
    for (fdds::DataReader* r : {reader, vectors_reader}) {
      if (r == nullptr) continue;
      fdds::DataReaderQos rq = r->get_qos();
      rq.user_data().data_vec(bytes);
      ok = r->set_qos(rq) == ReturnCode_t::RETCODE_OK && ok;
    }
    if (vectors_writer != nullptr) {
      fdds::DataWriterQos vq = vectors_writer->get_qos();
      vq.user_data().data_vec(bytes);
      ok = vectors_writer->set_qos(vq) == ReturnCode_t::RETCODE_OK && ok;
    }
  }
  int wm = 0, rm = 0;
  {
    std::lock_guard<std::mutex> lk(box.mu);
    wm = box.writer_matched;
    rm = box.reader_matched;
  }
  runtime::log_info("endpoints_reannounced", {{"for", waiting_for},
                                              {"count", count},
                                              {"how", secure ? "readers_recreated" : "qos_update"},
                                              {"writer_matched", wm},
                                              {"reader_matched", rm},
                                              {"degree", session.neighbours.size()},
                                              {"ok", ok}});
}

core::ExchangeStatus DdsNeighbourExchange::start(const core::IterationTag& resume) {
  auto& m = *impl_;
  const std::int64_t r = m.index(resume);
  // Endpoint discovery can stall for good under packet loss: with a Fast DDS 2.9 Discovery
  // Server at 20% loss, about one start in six left an agent whose reader two neighbours never
  // learned of (their writers matched 2 of 3 readers) until the start timeout. While the
  // handshake is incomplete, the endpoints are announced again after 5 s, 15 s, 35 s, ... (the
  // period doubles up to 60 s; wait_reannouncing): a new DATA(w)/DATA(r) that the server relays
  // (and simple discovery sends) afresh. Peers that know the endpoint just update its QoS, but
  // at K=100 on two cores a start of minutes re-announced every 5 s by every agent kept discovery
  // flooded (44 re-announcements per agent, no round after 4 minutes). Under DDS-Security the
  // readers are created anew instead (reannounce()).
  return m.wait_reannouncing([&](net::TimePoint now) { return m.protocol.start(r, now); }, [] { return true; }, 60.0,
                              "neighbour_handshake");
}

void DdsNeighbourExchange::end_run_at(std::uint32_t run, std::int64_t epochs) {
  auto& m = *impl_;
  m.session.schedule.end_run_at(run, epochs);
  m.protocol.end_run_at(run, epochs);
}

void DdsNeighbourExchange::publish(const core::IterationTag& tag, const std::vector<double>& phi) {
  auto& m = *impl_;
  m.protocol.publish(m.session.schedule.index(tag), phi, Clock::now());
}

core::ExchangeStatus DdsNeighbourExchange::collect(const core::IterationTag& tag, const std::vector<const double*>*& out) {
  auto& m = *impl_;
  const std::int64_t r = m.session.schedule.index(tag);
  // Lockstep: the handshake proves the reliable path only. If endpoint discovery of the
  // BEST_EFFORT vectors stalled (as start() guards against for the reliable pair), re-sends and
  // replays would vanish while keepalive hellos keep the silence timeout away: a long wait
  // announces the endpoints again, as start() does (under DDS-Security: creates the readers anew),
  // but only while some neighbour has never delivered a vector on that topic (one that has knows
  // our reader: a slow round on a loaded host is no discovery stall), and ever less often. At
  // K=100 on two cores, re-announcing every slow round's endpoints every 5 s flooded discovery
  // (104 re-announcements per agent in 20 epochs, load average 280, 2 iterations/s), which made
  // the rounds slower still.
  return m.wait_reannouncing([&](net::TimePoint now) { return m.protocol.collect(r, now, out); },
                              [&] { return m.lockstep && m.vectors_unproven(); }, 60.0, "neighbour_vectors");
}

core::ExchangeStatus DdsNeighbourExchange::finish() {
  auto& m = *impl_;
  return m.wait([&](net::TimePoint now) { return m.protocol.finish(now); });
}

void DdsNeighbourExchange::abandon() { impl_->protocol.abandon(-1, Clock::now()); }

net::PeerProtocol::State DdsNeighbourExchange::save() const { return impl_->protocol.save(); }
void DdsNeighbourExchange::save(net::PeerProtocol::State& into) const { impl_->protocol.save(into); }
void DdsNeighbourExchange::restore(net::PeerProtocol::State s) { impl_->protocol.restore(std::move(s)); }
const net::PeerProtocol& DdsNeighbourExchange::protocol() const { return impl_->protocol; }

int DdsNeighbourExchange::agent() const { return impl_->session.agent; }
int DdsNeighbourExchange::dim() const { return impl_->session.dim; }
int DdsNeighbourExchange::degree() const { return static_cast<int>(impl_->session.neighbours.size()); }

int DdsNeighbourExchange::writer_matched() const {
  std::lock_guard<std::mutex> lk(impl_->box.mu);
  return impl_->box.writer_matched;
}

int DdsNeighbourExchange::reader_matched() const {
  std::lock_guard<std::mutex> lk(impl_->box.mu);
  return impl_->box.reader_matched;
}

std::uint64_t DdsNeighbourExchange::transport_rejected() const { return impl_->transport_rejected; }

}  // namespace fdpe::dds
