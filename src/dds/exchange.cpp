#include "fdpe/dds/exchange.hpp"

#include <algorithm>
#include <atomic>
#include <map>
#include <stdexcept>
#include <thread>

#include "detail.hpp"
#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/log.hpp"
#include "fdpePubSubTypes.h"

namespace fdpe::dds {

namespace fdds = eprosima::fastdds::dds;
using detail::Clock;
using detail::Endpoint;
using detail::ReturnCode_t;
using Wire = fdpe::wire::CombineVector;

namespace {

constexpr std::size_t kMaxBuffered = 1 << 16;  // early vectors kept before further ones are refused
constexpr std::uint64_t kRejectLogBurst = 20;  // log every rejection up to this many, then 1 in 1000

nlohmann::json tag_json(const core::IterationTag& t) {
  return {{"run", t.run}, {"epoch", t.epoch}, {"iteration", t.iteration}};
}

std::string partition_of(int agent) { return "agent." + std::to_string(agent); }

/// "agent.<n>" -> n, else -1.
int agent_of_partition(const std::string& p) {
  static const std::string prefix = "agent.";
  if (p.size() <= prefix.size() || p.compare(0, prefix.size(), prefix) != 0) return -1;
  int v = 0;
  for (std::size_t i = prefix.size(); i < p.size(); ++i) {
    if (p[i] < '0' || p[i] > '9' || v > 100000000) return -1;
    v = v * 10 + (p[i] - '0');
  }
  return v;
}

}  // namespace

struct DdsNeighbourExchange::Impl {
  Participant::Impl& p;
  config::DdsConfig cfg;
  std::string run_id;
  int agent;
  std::vector<int> neighbours;
  int dim;
  std::map<int, std::size_t> index;  // neighbour id -> position in `neighbours`

  // Shared with the listeners (Fast DDS threads); declared before the entities that use them.
  detail::Mailbox<Wire> box;
  detail::WriterListener writer_listener{box};
  detail::ReaderListener<Wire> reader_listener{box};

  fdds::Publisher* publisher = nullptr;
  fdds::DataWriter* writer = nullptr;
  fdds::Subscriber* subscriber = nullptr;
  fdds::DataReader* reader = nullptr;

  // Agent-thread state.
  struct Key {
    core::IterationTag tag;
    int sender;
    bool operator<(const Key& o) const {
      if (tag != o.tag) return tag < o.tag;
      return sender < o.sender;
    }
  };
  std::map<Key, std::vector<double>> buffer;
  std::vector<std::vector<double>> current;  // the vectors handed out by the last collect()
  bool have_floor = false;
  bool floor_done = false;
  core::IterationTag floor;  // the round being (or last) collected; older rounds are stale

  struct RemoteState {
    bool matched = false;
    bool alive = true;
    int agent = -1;  // -1 until resolved from discovery or from its first valid sample
  };
  std::map<fdds::InstanceHandle_t, RemoteState> remotes;
  std::vector<bool> ever_matched;  // per neighbour position
  std::vector<bool> lost_logged;   // per neighbour position
  Clock::time_point start_deadline;  // creation + start_timeout_s: the swarm may still be starting

  std::atomic<std::uint64_t> published{0}, accepted{0}, stale{0}, duplicates{0}, rejected{0};
  Wire out;  // reused by publish()

  // Liveliness keeper (MANUAL_BY_TOPIC writers only, see create_entities()).
  std::thread keeper;
  std::mutex keeper_mu;
  std::condition_variable keeper_cv;
  bool keeper_stop = false;

  Impl(Participant::Impl& pi, const config::DdsConfig& c, std::string rid, int a, std::vector<int> nb, int d)
      : p(pi), cfg(c), run_id(std::move(rid)), agent(a), neighbours(std::move(nb)), dim(d) {}

  int degree() const { return static_cast<int>(neighbours.size()); }

  void create_entities();
  void start_keeper(double period_s);
  void stop_keeper();
  void destroy_entities();
  void drain();
  void on_event(const detail::ReaderEvent& ev);
  void on_sample(detail::Received<Wire>& r);
  void reject(const char* reason, const Wire& s, nlohmann::json extra = nlohmann::json::object());
  void resolve(const fdds::InstanceHandle_t& h, RemoteState& st);
  void update_lost();
  /// "liveliness_lost", "unmatched", or "" when neighbour position i has a live writer (or never had one).
  std::string lost_reason(std::size_t i) const;
  std::vector<int> missing(const core::IterationTag& tag) const;
  bool is_stopped() {
    std::lock_guard<std::mutex> lk(box.mu);
    return box.stopped;
  }
};

void DdsNeighbourExchange::Impl::create_entities() {
  auto* participant = p.participant;
  fdds::PublisherQos pq = fdds::PUBLISHER_QOS_DEFAULT;
  pq.partition().push_back(partition_of(agent).c_str());
  publisher = detail::ensure_created(participant->create_publisher(pq),
                                     "cannot create DDS publisher for partition " + partition_of(agent));
  fdds::Topic* topic = p.topic(Endpoint::kCombine);
  writer = publisher->create_datawriter(topic, p.writer_qos(publisher, Endpoint::kCombine), &writer_listener,
                                        fdds::StatusMask::publication_matched());
  detail::ensure_created(writer, std::string("cannot create DataWriter on ") + detail::topic_name(Endpoint::kCombine) +
                                     " (profile " + detail::writer_profile(Endpoint::kCombine) +
                                     "): inconsistent QoS, e.g. history depth > resource limits");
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
  if (neighbours.empty()) return;

  fdds::SubscriberQos sq = fdds::SUBSCRIBER_QOS_DEFAULT;
  for (int n : neighbours) sq.partition().push_back(partition_of(n).c_str());
  subscriber = detail::ensure_created(participant->create_subscriber(sq), "cannot create DDS subscriber");
  fdds::DataReaderQos rq = p.reader_qos(subscriber, Endpoint::kCombine);
  // The reader's history is one instance shared by all neighbours (the topic has no key):
  // make room for several rounds of every neighbour even if the listener lags.
  const int want = 4 * degree();
  if (rq.history().kind == fdds::KEEP_LAST_HISTORY_QOS && rq.history().depth < want) {
    rq.history().depth = want;
    auto& rl = rq.resource_limits();
    if (rl.max_samples_per_instance > 0 && rl.max_samples_per_instance < want) rl.max_samples_per_instance = want;
    if (rl.max_samples > 0 && rl.max_samples < want * std::max(1, rl.max_instances)) rl.max_samples = want * std::max(1, rl.max_instances);
  }
  fdds::StatusMask mask = fdds::StatusMask::data_available();
  mask << fdds::StatusMask::subscription_matched() << fdds::StatusMask::liveliness_changed();
  reader = subscriber->create_datareader(topic, rq, &reader_listener, mask);
  detail::ensure_created(reader, std::string("cannot create DataReader on ") + detail::topic_name(Endpoint::kCombine) +
                                     " (profile " + detail::reader_profile(Endpoint::kCombine) +
                                     "): inconsistent QoS, e.g. history depth > resource limits");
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
  stop_keeper();
  if (reader != nullptr) {
    reader->set_listener(nullptr);
    subscriber->delete_datareader(reader);
    reader = nullptr;
  }
  if (subscriber != nullptr) {
    p.participant->delete_subscriber(subscriber);
    subscriber = nullptr;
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

void DdsNeighbourExchange::Impl::drain() {
  std::deque<detail::Received<Wire>> samples;
  std::deque<detail::ReaderEvent> events;
  {
    std::lock_guard<std::mutex> lk(box.mu);
    samples.swap(box.samples);
    events.swap(box.events);
  }
  for (const auto& ev : events) on_event(ev);
  for (auto& r : samples) on_sample(r);
  if (!events.empty()) update_lost();
}

void DdsNeighbourExchange::Impl::resolve(const fdds::InstanceHandle_t& h, RemoteState& st) {
  if (st.agent >= 0) return;
  auto w = p.discovery.find(h);
  if (!w) return;
  for (const auto& part : w->partitions) {
    const int n = agent_of_partition(part);
    if (n >= 0 && index.count(n)) {
      st.agent = n;
      return;
    }
  }
}

void DdsNeighbourExchange::Impl::on_event(const detail::ReaderEvent& ev) {
  auto& st = remotes[ev.writer];
  switch (ev.kind) {
    case detail::ReaderEvent::kMatched: st.matched = true; st.alive = true; break;
    case detail::ReaderEvent::kUnmatched: st.matched = false; break;
    case detail::ReaderEvent::kAlive: st.alive = true; break;
    case detail::ReaderEvent::kNotAlive: st.alive = false; break;
  }
}

std::string DdsNeighbourExchange::Impl::lost_reason(std::size_t i) const {
  if (!ever_matched[i]) return "";
  const int n = neighbours[i];
  bool any_writer = false, any_matched = false;
  for (const auto& [h, st] : remotes) {
    if (st.agent != n) continue;
    any_writer = true;
    if (st.matched) {
      any_matched = true;
      if (st.alive) return "";
    }
  }
  if (!any_writer) return "";
  return any_matched ? "liveliness_lost" : "unmatched";
}

void DdsNeighbourExchange::Impl::update_lost() {
  for (auto& [h, st] : remotes) {
    resolve(h, st);
    if (st.agent >= 0 && st.matched) ever_matched[index.at(st.agent)] = true;
  }
  for (std::size_t i = 0; i < neighbours.size(); ++i) {
    const std::string reason = lost_reason(i);
    if (!reason.empty() && !lost_logged[i]) {
      lost_logged[i] = true;
      // A writer that unmatches has usually been deleted by an agent that finished; a writer
      // that stops asserting liveliness belongs to a process that died or is frozen as a whole.
      runtime::log(reason == "unmatched" ? runtime::Level::kInfo : runtime::Level::kWarn, "peer_lost",
                   {{"neighbour", neighbours[i]}, {"reason", reason}});
    } else if (reason.empty() && lost_logged[i]) {
      lost_logged[i] = false;
      runtime::log_info("peer_recovered", {{"neighbour", neighbours[i]}});
    }
  }
}

void DdsNeighbourExchange::Impl::reject(const char* reason, const Wire& s, nlohmann::json extra) {
  const std::uint64_t n = ++rejected;
  if (n > kRejectLogBurst && n % 1000 != 0) return;
  extra["reason"] = reason;
  extra["sender"] = s.agent();
  extra["tag"] = tag_json({s.run(), s.epoch(), s.iteration()});
  extra["rejected_total"] = n;
  runtime::log_warn("sample_rejected", extra);
}

void DdsNeighbourExchange::Impl::on_sample(detail::Received<Wire>& r) {
  Wire& s = r.data;
  if (s.run_id().to_string() != run_id) return reject("wrong_run_id", s, {{"run_id", s.run_id().to_string()}, {"expected", run_id}});
  if (!index.count(s.agent())) return reject("not_a_neighbour", s, {{"neighbours", neighbours}});
  auto& st = remotes[r.writer];
  resolve(r.writer, st);
  if (st.agent >= 0 && st.agent != s.agent())
    return reject("sender_mismatch", s, {{"writer_partition_agent", st.agent}});
  if (s.phi().size() != static_cast<std::size_t>(dim))
    return reject("wrong_length", s, {{"length", s.phi().size()}, {"expected", dim}});
  if (!detail::all_finite(s.phi())) return reject("non_finite", s);
  if (st.agent < 0) {
    st.agent = s.agent();
    if (st.matched) ever_matched[index.at(st.agent)] = true;
  }

  const core::IterationTag tag{s.run(), s.epoch(), s.iteration()};
  if (have_floor && (tag < floor || (tag == floor && floor_done))) {
    if (tag == floor) {
      ++duplicates;
    } else {
      ++stale;
    }
    runtime::log_debug("sample_dropped", {{"reason", tag == floor ? "duplicate" : "stale"},
                                          {"sender", s.agent()},
                                          {"tag", tag_json(tag)}});
    return;
  }
  Key key{tag, s.agent()};
  if (buffer.count(key)) {
    ++duplicates;
    runtime::log_debug("sample_dropped", {{"reason", "duplicate"}, {"sender", s.agent()}, {"tag", tag_json(tag)}});
    return;
  }
  if (buffer.size() >= kMaxBuffered) return reject("buffer_full", s, {{"buffered", buffer.size()}});
  buffer.emplace(key, std::move(s.phi()));
  ++accepted;
}

std::vector<int> DdsNeighbourExchange::Impl::missing(const core::IterationTag& tag) const {
  std::vector<int> m;
  for (int n : neighbours)
    if (!buffer.count(Key{tag, n})) m.push_back(n);
  return m;
}

DdsNeighbourExchange::DdsNeighbourExchange(Participant& participant, const config::DdsConfig& cfg,
                                           std::string run_id, int agent, std::vector<int> neighbours, int dim) {
  core::ensure(agent >= 0, "agent id must be >= 0 (got " + std::to_string(agent) + ")");
  core::ensure(dim >= 1 && static_cast<std::size_t>(dim) <= detail::kMaxVector,
               "exchange dimension must be in 1.." + std::to_string(detail::kMaxVector) + " (got " +
                   std::to_string(dim) + ")");
  detail::check_bounded("run_id", run_id, detail::kMaxRunId);
  for (std::size_t i = 0; i < neighbours.size(); ++i) {
    core::ensure(neighbours[i] >= 0 && neighbours[i] != agent,
                 "neighbour ids must be >= 0 and differ from the agent's own (got " + std::to_string(neighbours[i]) +
                     ")");
    core::ensure(i == 0 || neighbours[i - 1] < neighbours[i], "neighbours must be ascending and unique");
  }
  impl_ = std::make_unique<Impl>(participant.impl(), cfg, std::move(run_id), agent, std::move(neighbours), dim);
  for (std::size_t i = 0; i < impl_->neighbours.size(); ++i) impl_->index[impl_->neighbours[i]] = i;
  impl_->ever_matched.assign(impl_->neighbours.size(), false);
  impl_->lost_logged.assign(impl_->neighbours.size(), false);
  impl_->start_deadline = detail::deadline_after(cfg.start_timeout_s);
  try {
    impl_->create_entities();
  } catch (...) {
    impl_->destroy_entities();
    throw;
  }
  runtime::log_info("exchange_created", {{"agent", agent},
                                         {"partition", partition_of(agent)},
                                         {"neighbours", impl_->neighbours},
                                         {"dim", dim},
                                         {"run_id", impl_->run_id}});
}

DdsNeighbourExchange::~DdsNeighbourExchange() {
  if (impl_) impl_->destroy_entities();
}

const std::vector<int>& DdsNeighbourExchange::neighbours() const { return impl_->neighbours; }

void DdsNeighbourExchange::publish(const core::IterationTag& tag, const std::vector<double>& phi) {
  auto& m = *impl_;
  core::ensure(phi.size() == static_cast<std::size_t>(m.dim), "phi must have " + std::to_string(m.dim) +
                                                                  " entries (got " + std::to_string(phi.size()) + ")");
  core::ensure(detail::all_finite(phi), "phi has a non-finite entry at " + tag.str());
  m.out.agent(m.agent);
  m.out.run_id(m.run_id);
  m.out.run(tag.run);
  m.out.epoch(tag.epoch);
  m.out.iteration(tag.iteration);
  m.out.phi(phi);
  if (!m.writer->write(&m.out))
    throw std::runtime_error("DDS write of the combine vector failed at " + tag.str());
  ++m.published;
}

core::ExchangeStatus DdsNeighbourExchange::collect(const core::IterationTag& tag, std::vector<const double*>& out) {
  auto& m = *impl_;
  out.clear();
  if (m.have_floor && tag == m.floor && m.floor_done) {  // asked again for the same round
    for (const auto& v : m.current) out.push_back(v.data());
    return core::ExchangeStatus::kOk;
  }
  m.current.clear();
  m.have_floor = true;
  m.floor_done = false;
  m.floor = tag;
  for (auto it = m.buffer.begin(); it != m.buffer.end() && it->first.tag < tag;) {
    ++m.stale;
    it = m.buffer.erase(it);
  }

  const auto start = Clock::now();
  // A neighbour publishes its first rounds only once its own start barrier (and that of its
  // neighbours, hop by hop) has passed, so while the swarm is starting a round may wait until
  // the start deadline; after that, iteration_timeout_s applies.
  const auto deadline = std::max(detail::deadline_after(m.cfg.iteration_timeout_s), m.start_deadline);
  const double interval = m.cfg.log_interval_s > 0 ? m.cfg.log_interval_s : 1e7;
  auto next_log = detail::deadline_after(interval);
  for (;;) {
    m.drain();
    if (m.is_stopped()) return core::ExchangeStatus::kStopped;
    const std::vector<int> miss = m.missing(tag);
    if (miss.empty()) {
      m.current.reserve(m.neighbours.size());
      for (int n : m.neighbours) {
        auto it = m.buffer.find(Impl::Key{tag, n});
        m.current.push_back(std::move(it->second));
        m.buffer.erase(it);
      }
      for (const auto& v : m.current) out.push_back(v.data());
      m.floor_done = true;
      return core::ExchangeStatus::kOk;
    }
    for (int n : miss) {
      const std::string reason = m.lost_reason(m.index.at(n));
      if (!reason.empty()) {
        runtime::log_error("exchange_failed", {{"for", "neighbour_vectors"},
                                               {"tag", tag_json(tag)},
                                               {"peer_lost", n},
                                               {"reason", reason},
                                               {"missing", miss}});
        return core::ExchangeStatus::kPeerLost;
      }
    }
    const auto now = Clock::now();
    const double waited = std::chrono::duration<double>(now - start).count();
    if (now >= deadline) {
      runtime::log_error("exchange_timeout", {{"for", "neighbour_vectors"},
                                              {"tag", tag_json(tag)},
                                              {"missing", miss},
                                              {"waited_s", waited}});
      return core::ExchangeStatus::kTimeout;
    }
    if (now >= next_log) {
      runtime::log_info("waiting", {{"for", "neighbour_vectors"},
                                     {"tag", tag_json(tag)},
                                     {"missing", miss},
                                     {"waited_s", waited},
                                     {"reader_matched", reader_matched()}});
      next_log = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(interval));
    }
    std::unique_lock<std::mutex> lk(m.box.mu);
    m.box.cv.wait_until(lk, std::min(deadline, next_log),
                        [&] { return m.box.stopped || !m.box.samples.empty() || !m.box.events.empty(); });
  }
}

bool DdsNeighbourExchange::wait_matched(double timeout_s) {
  auto& m = *impl_;
  const int d = m.degree();
  auto snapshot = [&] {
    std::lock_guard<std::mutex> lk(m.box.mu);
    return std::make_pair(m.box.writer_matched, m.box.reader_matched);
  };
  auto fields = [&](std::pair<int, int> c) {
    return nlohmann::json{{"for", "neighbour_matching"},
                          {"writer_matched", c.first},
                          {"reader_matched", c.second},
                          {"degree", d},
                          {"neighbours", m.neighbours}};
  };
  const bool ok = detail::wait_logged(
      m.box, timeout_s, m.cfg.log_interval_s, nullptr,
      [&] { return m.box.writer_matched >= d && m.box.reader_matched >= d; },
      [&] { runtime::log_info("waiting", fields(snapshot())); });
  if (ok) {
    runtime::log_info("neighbours_matched", fields(snapshot()));
  } else if (!m.is_stopped()) {
    auto f = fields(snapshot());
    f["timeout_s"] = timeout_s;
    runtime::log_error("matching_timeout", f);
  }
  return ok;
}

bool DdsNeighbourExchange::wait_acknowledged(double timeout_s) {
  auto& m = *impl_;
  const auto start = Clock::now();
  const auto deadline = detail::deadline_after(timeout_s);
  const double interval = m.cfg.log_interval_s > 0 ? m.cfg.log_interval_s : 1e7;
  auto next_log = detail::deadline_after(interval);
  for (;;) {
    if (m.is_stopped()) return false;
    // Short slices, so that stop() is honoured promptly.
    if (m.writer->wait_for_acknowledgments(detail::to_duration(0.1)) == ReturnCode_t::RETCODE_OK) return true;
    const auto now = Clock::now();
    const double waited = std::chrono::duration<double>(now - start).count();
    if (now >= deadline) {
      runtime::log_error("ack_timeout", {{"for", "acknowledgments"},
                                         {"writer_matched", writer_matched()},
                                         {"waited_s", waited}});
      return false;
    }
    if (now >= next_log) {
      runtime::log_info("waiting", {{"for", "acknowledgments"}, {"writer_matched", writer_matched()}, {"waited_s", waited}});
      next_log = now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(interval));
    }
  }
}

void DdsNeighbourExchange::stop() {
  {
    std::lock_guard<std::mutex> lk(impl_->box.mu);
    impl_->box.stopped = true;
  }
  impl_->box.cv.notify_all();
}

int DdsNeighbourExchange::agent() const { return impl_->agent; }
int DdsNeighbourExchange::dim() const { return impl_->dim; }
int DdsNeighbourExchange::degree() const { return impl_->degree(); }

int DdsNeighbourExchange::writer_matched() const {
  std::lock_guard<std::mutex> lk(impl_->box.mu);
  return impl_->box.writer_matched;
}

int DdsNeighbourExchange::reader_matched() const {
  std::lock_guard<std::mutex> lk(impl_->box.mu);
  return impl_->box.reader_matched;
}

ExchangeCounters DdsNeighbourExchange::counters() const {
  ExchangeCounters c;
  c.published = impl_->published.load();
  c.accepted = impl_->accepted.load();
  c.stale = impl_->stale.load();
  c.duplicates = impl_->duplicates.load();
  c.rejected = impl_->rejected.load();
  return c;
}

}  // namespace fdpe::dds
