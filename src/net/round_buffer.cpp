#include "fdpe/net/round_buffer.hpp"

#include <algorithm>
#include <cstring>
#include <stdexcept>
#include <string>

#include "fdpe/core/errors.hpp"

namespace fdpe::net {

const char* to_string(Admission a) {
  switch (a) {
    case Admission::kAccepted: return "accepted";
    case Admission::kDuplicate: return "duplicate";
    case Admission::kReplayMismatch: return "replay_mismatch";
    case Admission::kStale: return "stale";
    case Admission::kOutsideWindow: return "outside_window";
    case Admission::kUnknownSender: return "not_a_neighbour";
    case Admission::kWrongLength: return "wrong_length";
  }
  return "?";
}

RoundBuffer::RoundBuffer(std::vector<int> senders, int dim, std::int64_t retention, std::int64_t ahead)
    : senders_(std::move(senders)), dim_(dim), retention_(retention), ahead_(ahead) {
  core::ensure(dim_ >= 1, "round buffer: dim must be >= 1 (got " + std::to_string(dim_) + ")");
  core::ensure(retention_ >= 0, "round buffer: retention must be >= 0");
  core::ensure(ahead_ >= 1, "round buffer: ahead must be >= 1");
  for (std::size_t i = 1; i < senders_.size(); ++i)
    core::ensure(senders_[i - 1] < senders_[i], "round buffer: senders must be ascending and unique");
  lanes_.resize(senders_.size());
  out_.assign(senders_.size(), nullptr);
}

int RoundBuffer::index_of(int sender) const {
  const auto it = std::lower_bound(senders_.begin(), senders_.end(), sender);
  if (it == senders_.end() || *it != sender) return -1;
  return static_cast<int>(it - senders_.begin());
}

std::int64_t RoundBuffer::window_end(int sender) const {
  const int i = index_of(sender);
  const std::int64_t normal = floor_ + ahead_;
  return i < 0 ? normal : std::max(normal, lanes_[static_cast<std::size_t>(i)].opened);
}

RoundBuffer::Slot* RoundBuffer::slot(Lane& lane, std::int64_t round) {
  if (lane.slots.empty()) {
    lane.first = round;
    lane.slots.push_back(Slot{round, {}});
    return &lane.slots.back();
  }
  if (round < lane.first) {
    // Only retained rounds lie below `first`; fill the gap downwards (bounded by the retention).
    while (lane.first > round) lane.slots.push_front(Slot{--lane.first, {}});
    return &lane.slots.front();
  }
  const auto offset = static_cast<std::size_t>(round - lane.first);
  while (lane.slots.size() <= offset) lane.slots.push_back(Slot{lane.first + static_cast<std::int64_t>(lane.slots.size()), {}});
  return &lane.slots[offset];
}

const RoundBuffer::Slot* RoundBuffer::slot(const Lane& lane, std::int64_t round) const {
  if (lane.slots.empty() || round < lane.first) return nullptr;
  const auto offset = static_cast<std::size_t>(round - lane.first);
  return offset < lane.slots.size() ? &lane.slots[offset] : nullptr;
}

void RoundBuffer::trim(Lane& lane) {
  const std::int64_t keep_from = floor_ - retention_;
  while (!lane.slots.empty() && lane.first < keep_from) {
    lane.slots.pop_front();
    ++lane.first;
  }
  if (lane.slots.empty()) lane.first = std::max(lane.first, keep_from);
}

Admission RoundBuffer::offer(int sender, std::int64_t round, const double* phi, std::size_t n) {
  const int i = index_of(sender);
  if (i < 0) return Admission::kUnknownSender;
  if (n != static_cast<std::size_t>(dim_)) return Admission::kWrongLength;
  Lane& lane = lanes_[static_cast<std::size_t>(i)];
  if (round < floor_ - retention_ || round < 0) return Admission::kStale;
  if (round > window_end(sender)) return Admission::kOutsideWindow;
  const Slot* existing = slot(static_cast<const Lane&>(lane), round);
  if (existing != nullptr && !existing->phi.empty())
    return std::memcmp(existing->phi.data(), phi, n * sizeof(double)) == 0 ? Admission::kDuplicate
                                                                          : Admission::kReplayMismatch;
  // A round already collected whose vector is not retained (the session resumed past it) cannot
  // be checked: drop it rather than keep it.
  if (round < floor_) return Admission::kStale;
  Slot* s = slot(lane, round);
  s->phi.assign(phi, phi + n);
  return Admission::kAccepted;
}

void RoundBuffer::open(int sender, std::int64_t last) {
  const int i = index_of(sender);
  if (i < 0) return;
  auto& lane = lanes_[static_cast<std::size_t>(i)];
  lane.opened = std::max(lane.opened, last);
}

bool RoundBuffer::seek(std::int64_t round) {
  core::ensure(round >= floor_, "round buffer: seek to round " + std::to_string(round) + " below the floor " +
                                    std::to_string(floor_));
  floor_ = round;
  for (auto& lane : lanes_) trim(lane);
  return complete();
}

bool RoundBuffer::complete() const {
  for (const auto& lane : lanes_) {
    const Slot* s = slot(lane, floor_);
    if (s == nullptr || s->phi.empty()) return false;
  }
  return true;
}

std::vector<int> RoundBuffer::missing() const {
  std::vector<int> m;
  for (std::size_t i = 0; i < lanes_.size(); ++i) {
    const Slot* s = slot(lanes_[i], floor_);
    if (s == nullptr || s->phi.empty()) m.push_back(senders_[i]);
  }
  return m;
}

const std::vector<const double*>& RoundBuffer::take() {
  for (std::size_t i = 0; i < lanes_.size(); ++i) {
    const Slot* s = slot(lanes_[i], floor_);
    core::ensure(s != nullptr && !s->phi.empty(), "round buffer: take() before every vector of round " +
                                                      std::to_string(floor_) + " is in");
    out_[i] = s->phi.data();
  }
  return out_;
}

void RoundBuffer::reset(std::int64_t round) {
  floor_ = round;
  for (auto& lane : lanes_) {
    lane.slots.clear();
    lane.first = round;
    lane.opened = -1;
  }
}

const std::vector<double>* RoundBuffer::find(int sender, std::int64_t round) const {
  const int i = index_of(sender);
  if (i < 0) return nullptr;
  const Slot* s = slot(lanes_[static_cast<std::size_t>(i)], round);
  return s != nullptr && !s->phi.empty() ? &s->phi : nullptr;
}

void RoundBuffer::retain(int sender, std::int64_t round, std::vector<double> phi) {
  const int i = index_of(sender);
  core::ensure(i >= 0, "round buffer: retain() for agent " + std::to_string(sender) + ", not a sender");
  core::ensure(round < floor_ && round >= floor_ - retention_ && phi.size() == static_cast<std::size_t>(dim_),
               "round buffer: retain() outside the retention window or with the wrong length");
  slot(lanes_[static_cast<std::size_t>(i)], round)->phi = std::move(phi);
}

}  // namespace fdpe::net
