#pragma once
// Bit-for-bit comparison of two saved exchange states (net::PeerProtocol::State), for the tests of
// checkpoints: their encode/decode round trip (test_driver) and save() into a reused state
// (test_faults). Bit for bit: -0.0 differs from 0.0, and a NaN equals the same NaN.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "fdpe/net/protocol.hpp"

namespace fdpe::test {

inline ::testing::AssertionResult same_vector_bits(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return ::testing::AssertionFailure() << "sizes " << a.size() << " and " << b.size();
  for (std::size_t i = 0; i < a.size(); ++i)
    if (std::memcmp(&a[i], &b[i], sizeof(double)) != 0)
      return ::testing::AssertionFailure() << "entry " << i << ": " << a[i] << " vs " << b[i];
  return ::testing::AssertionSuccess();
}

inline ::testing::AssertionResult same_exchange_state(const net::PeerProtocol::State& a,
                                                      const net::PeerProtocol::State& b) {
  if (a.sent_first != b.sent_first)
    return ::testing::AssertionFailure() << "sent_first " << a.sent_first << " and " << b.sent_first;
  if (a.sent.size() != b.sent.size())
    return ::testing::AssertionFailure() << a.sent.size() << " and " << b.sent.size() << " sent vectors";
  for (std::size_t i = 0; i < a.sent.size(); ++i)
    if (auto r = same_vector_bits(a.sent[i], b.sent[i]); !r) return r << " (sent " << i << ")";
  if (a.received.size() != b.received.size())
    return ::testing::AssertionFailure() << a.received.size() << " and " << b.received.size() << " lanes";
  for (std::size_t i = 0; i < a.received.size(); ++i) {
    const auto& x = a.received[i];
    const auto& y = b.received[i];
    if (x.agent != y.agent || x.first != y.first || x.rounds.size() != y.rounds.size())
      return ::testing::AssertionFailure() << "lane " << i << ": agent " << x.agent << "/" << y.agent << ", first "
                                           << x.first << "/" << y.first << ", " << x.rounds.size() << "/"
                                           << y.rounds.size() << " rounds";
    for (std::size_t j = 0; j < x.rounds.size(); ++j)
      if (auto r = same_vector_bits(x.rounds[j], y.rounds[j]); !r) return r << " (lane " << i << ", round " << j << ")";
  }
  return ::testing::AssertionSuccess();
}

}  // namespace fdpe::test
