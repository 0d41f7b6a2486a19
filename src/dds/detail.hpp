#pragma once
// Internal to fdpe_dds, never included outside src/dds (and the DDS tests): the Fast DDS
// entities behind the public pimpl classes, the QoS catalogue, and the listener -> queue
// plumbing every topic shares.
//
// Threading model: Fast DDS calls listeners on its own threads. A listener only copies what it
// got into a Mailbox under the Mailbox's mutex and notifies its condition variable and doorbell
// (Signals::notify); every check, conversion and log line happens later on the owner's thread.
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantListener.hpp>
#include <fastdds/dds/domain/qos/DomainParticipantQos.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/DataWriterListener.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/publisher/qos/DataWriterQos.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/subscriber/qos/DataReaderQos.hpp>
#include <fastdds/dds/topic/IContentFilterFactory.hpp>
#include <fastdds/dds/topic/Topic.hpp>

#include <semaphore.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <ctime>
#include <system_error>
#include <unordered_map>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <stdexcept>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/config/dds_config.hpp"
#include "fdpe/core/stop.hpp"
#include "fdpe/dds/participant.hpp"

namespace fdpe::dds::detail {

namespace fdds = eprosima::fastdds::dds;
using ReturnCode_t = eprosima::fastrtps::types::ReturnCode_t;
using Duration_t = eprosima::fastrtps::Duration_t;

// Wire bounds: the IDL's sequence/string bounds. fastddsgen does not check them when a field is
// set, so fdpe_dds checks them before every write.
inline constexpr std::size_t kMaxRunId = 64;
inline constexpr std::size_t kMaxState = 32;
inline constexpr std::size_t kMaxVector = 1024;       // phi, theta, theta_o, theta_emp, omega_emp
inline constexpr std::size_t kMaxBehaviour = 4096;  // finite_mdp: one probability per state (scenario.mdp.states <= 4096)
inline constexpr std::size_t kMaxTrajectory = 200000;  // states, actions, rewards, next_states
// The config refuses at load time what these bounds cannot carry (config.hpp): keep them in step.
static_assert(config::kMaxRunIdLength == kMaxRunId, "config::kMaxRunIdLength is the IDL's run_id bound");
static_assert(2 * static_cast<std::size_t>(config::kMaxFeatures) <= kMaxVector, "2M values must fit a combine vector");
static_assert(static_cast<std::size_t>(config::kMaxMdpStates) <= kMaxBehaviour,
              "finite_mdp's behaviour table (one value per state) must fit a trajectory message");
static_assert(2 * static_cast<std::size_t>(config::kMaxSamples) <= kMaxTrajectory,
              "config::kMaxSamples transitions (2 state values each) must fit a trajectory message");

/// The kinds of endpoints, each with its topic, XML profiles and built-in QoS.
/// kVectors: the combine vectors of dds.combine_protocol: lockstep (BEST_EFFORT, same type as
/// kCombine, which then carries hellos and re-requests only).
enum class Endpoint { kCombine, kTrajectory, kStatus, kReference, kVectors };

const char* topic_name(Endpoint e);
const char* writer_profile(Endpoint e);  ///< "fdpe_<topic>_writer"
const char* reader_profile(Endpoint e);  ///< "fdpe_<topic>_reader"

/// Built-in QoS, equivalent to config/dds/fdpe-profiles.xml (tests/integration/dds_profiles.cpp
/// checks that the two agree).
/// The built-in participant QoS (no XML profile): UDPv4 on loopback or every interface
/// (dds.interfaces), the discovery lease and announcements.
fdds::DomainParticipantQos builtin_participant_qos(const config::DdsConfig& cfg);
/// dds.discovery_servers: makes `qos` a Discovery Server client of every listed server (entry i
/// = server id i); returns how discovery runs, for the log ("simple", "servers ...", or
/// "servers from $ROS_DISCOVERY_SERVER ..." when Fast DDS will take them from the environment).
/// Throws std::runtime_error for a list Fast DDS cannot parse.
std::string apply_discovery(fdds::DomainParticipantQos& qos, const config::DdsConfig& cfg);
fdds::DataWriterQos builtin_writer_qos(Endpoint e);
/// The trajectory writer's fragments kept small enough for writer-side filtering's inline QoS
/// (ASYNCHRONOUS, with a flow controller; qos.cpp says why). Part of its built-in QoS and of
/// its XML profile, and applied over any profile by TrajectoryPublisher.
void bound_trajectory_fragments(fdds::DataWriterQos& q);
/// Its bound: 32 KiB per 1 ms period (the largest fragment).
inline constexpr std::uint32_t kTrajectoryBytesPerPeriod = 32u << 10;
fdds::DataReaderQos builtin_reader_qos(Endpoint e);

/// Applies the DdsConfig values that override any profile: heartbeat_ms (combine writer) and
/// liveliness_lease_s (combine writer and reader). A value <= 0 keeps the profile's.
void apply_config(fdds::DataWriterQos& qos, Endpoint e, const config::DdsConfig& cfg);
void apply_config(fdds::DataReaderQos& qos, Endpoint e, const config::DdsConfig& cfg);

Duration_t to_duration(double seconds);
double to_seconds(const Duration_t& d);

/// Why Fast DDS refused an endpoint, for the one-line error: "inconsistent QoS", or with
/// DDS-Security on, also "or not allowed by the permissions of <identity>" (Fast DDS logs which
/// rule as a fastdds line).
std::string refusal_reason(const Participant::Impl& p);

/// Content filter factory for the trajectory topic: "agent = %0" on the serialized sample
/// (trajectory.cpp). Registered under kAgentFilterClass in every participant.
class AgentFilterFactory final : public fdds::IContentFilterFactory {
 public:
  ReturnCode_t create_content_filter(const char* filter_class_name, const char* type_name,
                                     const fdds::TopicDataType* data_type, const char* filter_expression,
                                     const ParameterSeq& filter_parameters,
                                     fdds::IContentFilter*& filter_instance) override;
  ReturnCode_t delete_content_filter(const char* filter_class_name, fdds::IContentFilter* filter_instance) override;
  /// The filters this factory has made and not deleted: one per filtered reader matched by
  /// one of the participant's writers (and one per content-filtered topic of its own).
  int live() const { return live_.load(std::memory_order_acquire); }

 private:
  std::atomic<int> live_{0};
};
inline constexpr const char* kAgentFilterClass = "FDPE_AGENT_FILTER";

using Clock = std::chrono::steady_clock;

/// Which repeats of a log message are written (the Fast DDS log bridge, participant.cpp): Fast
/// DDS can log one error per retry in a loop (1.5 million "Buffer too small" lines a minute,
/// before bound_trajectory_fragments), which would fill a robot's disk with one message. Per
/// message: the first kFirst of every kWindow, and every kEvery-th of all. Thread-safe.
class RepeatFilter {
 public:
  static constexpr std::uint64_t kFirst = 10;
  static constexpr std::uint64_t kEvery = 10000;
  static constexpr std::chrono::seconds kWindow{60};
  struct Verdict {
    bool write = false;
    std::uint64_t total = 0;      ///< this message's count so far, this one included
    std::uint64_t in_window = 0;  ///< its count in the current window
    std::uint64_t skipped = 0;    ///< repeats left out since the last one written
  };
  Verdict admit(const std::string& message, Clock::time_point now);

 private:
  struct Seen {
    std::uint64_t total = 0, in_window = 0, skipped = 0;
    Clock::time_point window_start;
  };
  static constexpr std::size_t kMaxDistinct = 4096;  ///< then counting starts afresh
  std::mutex mu_;
  std::unordered_map<std::string, Seen> seen_;
};

/// Participant::set_keepalive's call. Every fdpe_dds wait loop calls tick() (on the waiting
/// thread) and wakes no later than the time it returns; the exchange also ticks on every round.
/// The fast path, not due, is one atomic load.
class Keepalive {
 public:
  void set(double period_s, std::function<void()> fn);
  /// Runs the function when it is due; returns when it is next due (time_point::max() if unset).
  Clock::time_point tick(Clock::time_point now);

 private:
  std::mutex mu_;  // set() against a due tick()
  std::function<void()> fn_;
  Clock::duration period_{};
  std::atomic<Clock::rep> next_{Clock::time_point::max().time_since_epoch().count()};
};

/// "agent.<k>": the partition of agent k's combine and status writers.
std::string agent_partition(int k);
/// "agent.<n>" -> n; -1 for anything else.
int agent_of_partition(const std::string& p);
/// What status readers subscribe to: every agent's partition.
inline constexpr const char* kAllAgentPartitions = "agent.*";

/// A remote DataWriter as announced by discovery.
struct RemoteWriter {
  std::string topic;
  std::vector<std::string> partitions;  ///< as first discovered
  /// Its partitions changed after discovery. Fast DDS 2.9.1 applies such an update without a
  /// permission check (a failed check_remote_datawriter only logs), so a writer that moves is
  /// trusted to speak for no agent at all.
  bool moved = false;
};

/// Records every discovered DataWriter (topic and partitions), so that a publication handle in
/// a matched or liveliness status can be traced back to the agent that owns the writer.
class DiscoveryListener : public fdds::DomainParticipantListener {
 public:
  void on_publisher_discovery(fdds::DomainParticipant* participant,
                              eprosima::fastrtps::rtps::WriterDiscoveryInfo&& info) override;
  /// DDS-Security: one log line per remote participant's authentication outcome (refused ones
  /// at warn: an outsider, another CA, an expired certificate). A log line, like the Fast DDS
  /// log bridge's, is the one thing done on this thread besides copying.
  void onParticipantAuthentication(fdds::DomainParticipant* participant,
                                   eprosima::fastrtps::rtps::ParticipantAuthenticationInfo&& info) override;
  std::optional<RemoteWriter> find(const fdds::InstanceHandle_t& handle) const;
  /// The agent whose partition ("agent.<n>") the writer `handle` announced, -1 if none or unknown.
  int agent_of(const fdds::InstanceHandle_t& handle) const;

 private:
  mutable std::mutex mu_;
  std::map<fdds::InstanceHandle_t, RemoteWriter> writers_;
  std::map<std::string, int> refused_;  ///< refusals logged per remote participant (rate limit)
};

}  // namespace fdpe::dds::detail

namespace fdpe::dds {

struct Participant::Impl {
  config::DdsConfig cfg;
  std::string name;
  std::string qos_source;        ///< XML path, "$FASTRTPS_DEFAULT_PROFILES_FILE (...)" or "built-in"
  bool profiles_loaded = false;  ///< endpoint QoS come from XML profiles when they exist there
  std::string identity;          ///< the DDS-Security identity; empty when security is off
  detail::DiscoveryListener discovery;  // declared before `participant`: outlives it
  detail::Keepalive keepalive;
  eprosima::fastdds::dds::DomainParticipant* participant = nullptr;

  std::mutex topics_mu;
  std::map<detail::Endpoint, eprosima::fastdds::dds::Topic*> topics;
  int filter_counter = 0;  ///< makes content-filtered topic names unique
  /// The trajectory "agent = %0" filter factory (trajectory.cpp), registered on first use under
  /// one class name in every participant, so that the data generator's writer can filter on
  /// its side and send each agent only its own trajectory.
  std::unique_ptr<detail::AgentFilterFactory> agent_filter;
  /// Registers agent_filter if needed and returns its class name. Throws std::runtime_error.
  const char* agent_filter_class();

  /// The topic of `e`, created (and its type registered) on first use. Owned by the
  /// participant; deleted by delete_contained_entities(). Throws std::runtime_error.
  eprosima::fastdds::dds::Topic* topic(detail::Endpoint e);
  /// A fresh name for a content-filtered topic.
  std::string unique_filter_name(const std::string& base);

  /// QoS for a writer/reader of `e`: the XML profile when profiles are loaded and define it,
  /// else the built-in QoS; then the DdsConfig overrides.
  eprosima::fastdds::dds::DataWriterQos writer_qos(eprosima::fastdds::dds::Publisher* pub, detail::Endpoint e);
  eprosima::fastdds::dds::DataReaderQos reader_qos(eprosima::fastdds::dds::Subscriber* sub, detail::Endpoint e);
};

}  // namespace fdpe::dds

namespace fdpe::dds::detail {

/// Counts and events a component's listeners hand to its thread.
struct ReaderEvent {
  enum Kind { kMatched, kUnmatched, kAlive, kNotAlive } kind;
  fdds::InstanceHandle_t writer;
  int channel = 0;  ///< which reader of a shared mailbox saw it (ReaderListener's channel)
};

/// A wake-up without a mutex hand-off, for a thread that waits for its listeners and stop
/// callback. std::condition_variable re-locks its mutex on waking, and glibc marks the lock
/// contended when it does, so the waiter's unlock makes a FUTEX_WAKE system call every time. On
/// the lockstep round's critical path that was most of the 1.3 us from the agent thread's wake-up
/// to its first sample (docs/dds.md, "What lockstep costs and gains").
///
/// ring() from any thread (no lock needed, never blocks). wait_until() on one thread: returns
/// once a ring came since it last returned, or at `until`. A ring before the wait is kept, so a
/// waiter that checks its queue, then waits, misses nothing that was queued before a ring.
class Doorbell {
 public:
  Doorbell() {
    if (sem_init(&sem_, 0, 0) != 0) throw std::system_error(errno, std::generic_category(), "sem_init");
  }
  ~Doorbell() { sem_destroy(&sem_); }
  Doorbell(const Doorbell&) = delete;
  Doorbell& operator=(const Doorbell&) = delete;

  void ring() noexcept { sem_post(&sem_); }

  /// True on a ring (every ring so far is consumed), false at `until`.
  bool wait_until(std::chrono::steady_clock::time_point until) {
    for (;;) {
      int r = 0;
      if (until == std::chrono::steady_clock::time_point::max()) {
        r = sem_wait(&sem_);
      } else {
        // libstdc++'s steady_clock is CLOCK_MONOTONIC.
        const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(until.time_since_epoch()).count();
        timespec ts{};
        ts.tv_sec = static_cast<std::time_t>(ns / 1000000000);
        ts.tv_nsec = static_cast<long>(ns % 1000000000);  // steady_clock counts from boot: >= 0
        r = sem_clockwait(&sem_, CLOCK_MONOTONIC, &ts);
      }
      if (r == 0) {
        while (sem_trywait(&sem_) == 0) {
        }  // the rings that came meanwhile announce what the caller is about to read
        return true;
      }
      if (errno == EINTR) continue;
      if (errno == ETIMEDOUT) return false;
      throw std::system_error(errno, std::generic_category(), "sem_wait");
    }
  }

 private:
  sem_t sem_;
};

struct Signals {
  std::mutex mu;
  std::condition_variable cv;
  Doorbell bell;  ///< rung with cv by notify(): the exchange's thread waits on it
  /// Wakes the waiters of cv and bell. After the change, outside `mu`.
  void notify() {
    cv.notify_all();
    bell.ring();
  }
  bool stopped = false;
  int writer_matched = 0;  ///< PublicationMatchedStatus::current_count
  int reader_matched = 0;  ///< SubscriptionMatchedStatus::current_count
  int vectors_writer_matched = 0;  ///< the same, of the lockstep vector endpoints (exchange.cpp)
  int vectors_reader_matched = 0;
  std::deque<ReaderEvent> events;
};

template <class Wire>
struct Received {
  Wire data;
  fdds::InstanceHandle_t writer;
  int channel = 0;  ///< which reader of a shared mailbox took it (ReaderListener's channel)
};

template <class Wire>
struct Mailbox : Signals {
  std::deque<Received<Wire>> samples;
};

class WriterListener : public fdds::DataWriterListener {
 public:
  /// `count`: which matched count of `s` this writer's status updates.
  explicit WriterListener(Signals& s, int Signals::*count = &Signals::writer_matched) : s_(s), count_(count) {}
  void on_publication_matched(fdds::DataWriter*, const fdds::PublicationMatchedStatus& st) override {
    {
      std::lock_guard<std::mutex> lk(s_.mu);
      s_.*count_ = st.current_count;
    }
    s_.notify();
  }

 private:
  Signals& s_;
  int Signals::*count_;
};

template <class Wire>
class ReaderListener : public fdds::DataReaderListener {
 public:
  /// `count`: which matched count of `m` this reader's status updates; `channel` tags its
  /// samples and events (several readers may share one mailbox).
  explicit ReaderListener(Mailbox<Wire>& m, int Signals::*count = &Signals::reader_matched, int channel = 0)
      : m_(m), count_(count), channel_(channel) {}

  void on_data_available(fdds::DataReader* reader) override {
    std::vector<Received<Wire>> got;
    for (;;) {
      Received<Wire> r;
      fdds::SampleInfo info;
      if (reader->take_next_sample(&r.data, &info) != ReturnCode_t::RETCODE_OK) break;
      if (!info.valid_data) continue;
      r.writer = info.publication_handle;
      r.channel = channel_;
      got.push_back(std::move(r));
    }
    if (got.empty()) return;
    {
      std::lock_guard<std::mutex> lk(m_.mu);
      for (auto& r : got) m_.samples.push_back(std::move(r));
    }
    m_.notify();
  }

  void on_subscription_matched(fdds::DataReader*, const fdds::SubscriptionMatchedStatus& st) override {
    {
      std::lock_guard<std::mutex> lk(m_.mu);
      m_.*count_ = st.current_count;
      if (st.current_count_change != 0)
        m_.events.push_back({st.current_count_change > 0 ? ReaderEvent::kMatched : ReaderEvent::kUnmatched,
                             st.last_publication_handle, channel_});
    }
    m_.notify();
  }

  void on_liveliness_changed(fdds::DataReader*, const fdds::LivelinessChangedStatus& st) override {
    {
      std::lock_guard<std::mutex> lk(m_.mu);
      if (st.not_alive_count_change > 0)
        m_.events.push_back({ReaderEvent::kNotAlive, st.last_publication_handle, channel_});
      if (st.alive_count_change > 0) m_.events.push_back({ReaderEvent::kAlive, st.last_publication_handle, channel_});
    }
    m_.notify();
  }

 private:
  Mailbox<Wire>& m_;
  int Signals::*count_;
  int channel_;
};

/// Notifies `cv` after taking and releasing `mu`: a waiter that checked its condition under `mu`
/// is then either already waiting (and wakes) or will see the new state. For stop callbacks.
inline void notify_under_lock(std::mutex& mu, std::condition_variable& cv) {
  { std::lock_guard<std::mutex> lk(mu); }
  cv.notify_all();
}

/// Deadline `seconds` from now; +inf or huge values saturate.
Clock::time_point deadline_after(double seconds);

/// Waits on `s` until ready() (called with s.mu held) is true. Every `log_interval_s` calls
/// on_log() without the lock held. Returns true when ready, false on timeout, s.stopped, or a
/// stop of `stop` (which wakes the wait at once).
/// Wakes for `keepalive` too.
bool wait_logged(Signals& s, Keepalive& keepalive, double timeout_s, double log_interval_s, const core::StopToken& stop,
                 const std::function<bool()>& ready, const std::function<void()>& on_log);

/// "fdpe-run" style checks for strings that go on the wire. Throws core::InvalidArgument.
void check_bounded(const std::string& what, const std::string& value, std::size_t bound);
void check_bounded(const std::string& what, std::size_t size, std::size_t bound);

/// True when every value is finite.
bool all_finite(const std::vector<double>& v);

/// Nanoseconds since the Unix epoch (system clock).
long long now_ns();

/// Throws std::runtime_error("<what>: <detail>") when p is null; returns p.
template <class T>
T* ensure_created(T* p, const std::string& what) {
  if (p == nullptr) throw std::runtime_error(what);
  return p;
}

/// A publisher + writer of one endpoint kind, with its matched count (status, reference,
/// trajectory).
class WriterEndpoint {
 public:
  /// `partition`: the publisher's one partition; empty = the default one. `adjust` may change
  /// the writer's QoS (from the profile) before it is created.
  WriterEndpoint(Participant::Impl& p, Endpoint e, const std::string& partition = {},
                 const std::function<void(fdds::DataWriterQos&)>& adjust = {});
  ~WriterEndpoint();
  WriterEndpoint(const WriterEndpoint&) = delete;
  WriterEndpoint& operator=(const WriterEndpoint&) = delete;
  /// Throws std::runtime_error("<what> failed") when the write fails.
  void write(void* sample, const std::string& what);
  int matched() const;
  /// wait_for_acknowledgments in 100 ms slices; logs {"for": what} every log_interval_s.
  bool wait_acknowledged(double timeout_s, const core::StopToken& stop, const std::string& what);
  /// Until `count` readers matched (true), the timeout or a stop (false); on_log() every
  /// log_interval_s while waiting.
  bool wait_matched(int count, double timeout_s, const core::StopToken& stop, const std::function<void()>& on_log);

 private:
  Participant::Impl& p_;
  mutable Signals sig_;
  WriterListener listener_{sig_};
  fdds::Publisher* publisher_ = nullptr;
  fdds::DataWriter* writer_ = nullptr;
};

/// A subscriber + reader of one endpoint kind feeding a Mailbox.
template <class Wire>
class ReaderEndpoint {
 public:
  /// `partition`: the subscriber's one partition (wildcards allowed); empty = the default one.
  /// `description`: what to read instead of the endpoint's topic (a content-filtered topic of
  /// it, which must outlive this reader); null = the topic.
  ReaderEndpoint(Participant::Impl& p, Endpoint e, const std::string& partition = {},
                 fdds::TopicDescription* description = nullptr)
      : p_(p) {
    fdds::SubscriberQos sq = fdds::SUBSCRIBER_QOS_DEFAULT;
    if (!partition.empty()) sq.partition().push_back(partition.c_str());
    subscriber_ = ensure_created(p.participant->create_subscriber(sq),
                                 std::string("cannot create DDS subscriber for ") + topic_name(e));
    fdds::StatusMask mask = fdds::StatusMask::data_available();
    mask << fdds::StatusMask::subscription_matched();
    reader_ = subscriber_->create_datareader(description != nullptr ? description : p.topic(e),
                                             p.reader_qos(subscriber_, e), &listener_, mask);
    if (reader_ == nullptr) {
      p.participant->delete_subscriber(subscriber_);
      throw std::runtime_error(std::string("cannot create DataReader on ") + topic_name(e) + " (profile " +
                               reader_profile(e) + "): " + refusal_reason(p));
    }
  }
  ~ReaderEndpoint() {
    reader_->set_listener(nullptr);
    subscriber_->delete_datareader(reader_);
    p_.participant->delete_subscriber(subscriber_);
  }
  ReaderEndpoint(const ReaderEndpoint&) = delete;
  ReaderEndpoint& operator=(const ReaderEndpoint&) = delete;

  /// Everything queued so far.
  std::deque<Received<Wire>> take_all() {
    std::deque<Received<Wire>> out;
    std::lock_guard<std::mutex> lk(box_.mu);
    out.swap(box_.samples);
    box_.events.clear();
    return out;
  }
  /// Blocks until a sample is queued, `until`, a stop, or the participant's keepalive is due
  /// (which this runs first).
  void wait_sample(Clock::time_point until, const core::StopToken& stop) {
    until = std::min(until, p_.keepalive.tick(Clock::now()));
    const core::StopCallback wake(stop, [this] { notify_under_lock(box_.mu, box_.cv); });
    std::unique_lock<std::mutex> lk(box_.mu);
    box_.cv.wait_until(lk, until, [&] { return !box_.samples.empty() || stop.stop_requested(); });
  }
  int matched() const {
    std::lock_guard<std::mutex> lk(box_.mu);
    return box_.reader_matched;
  }

 private:
  Participant::Impl& p_;
  mutable Mailbox<Wire> box_;
  ReaderListener<Wire> listener_{box_};
  fdds::Subscriber* subscriber_ = nullptr;
  fdds::DataReader* reader_ = nullptr;
};

}  // namespace fdpe::dds::detail
