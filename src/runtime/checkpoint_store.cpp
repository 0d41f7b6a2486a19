#include "fdpe/runtime/checkpoint_store.hpp"

#include <openssl/evp.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <stdexcept>
#include <system_error>
#include <utility>

#include "fdpe/runtime/durable_file.hpp"

namespace fdpe::runtime {
namespace {

namespace fs = std::filesystem;

constexpr char kMagic[8] = {'F', 'D', 'P', 'E', 'C', 'K', 'P', 'T'};
constexpr std::uint32_t kFormatVersion = 1;
constexpr std::size_t kDigestOffset = 32;  // the digest covers [0, 32) and the payload
constexpr std::size_t kHeaderSize = 64;
constexpr char kNamePrefix[] = "checkpoint-";
constexpr char kNameSuffix[] = ".bin";
constexpr std::size_t kNameDigits = 20;
constexpr char kKillHookVariable[] = "FDPE_TEST_KILL_IN_CHECKPOINT";

using Digest = std::array<std::uint8_t, 32>;

void put_le(std::uint8_t* p, std::uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}

std::uint64_t get_le(const std::uint8_t* p, int bytes) {
  std::uint64_t v = 0;
  for (int i = 0; i < bytes; ++i) v |= static_cast<std::uint64_t>(p[i]) << (8 * i);
  return v;
}

Digest sha256(const std::uint8_t* header, std::size_t header_size, const std::uint8_t* payload,
              std::size_t payload_size) {
  std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> ctx(EVP_MD_CTX_new(), &EVP_MD_CTX_free);
  Digest out{};
  unsigned int len = 0;
  if (!ctx || EVP_DigestInit_ex(ctx.get(), EVP_sha256(), nullptr) != 1 ||
      EVP_DigestUpdate(ctx.get(), header, header_size) != 1 ||
      EVP_DigestUpdate(ctx.get(), payload, payload_size) != 1 ||
      EVP_DigestFinal_ex(ctx.get(), out.data(), &len) != 1 || len != out.size())
    throw std::runtime_error("checkpoint: SHA-256 computation failed (OpenSSL EVP)");
  return out;
}

std::vector<std::uint8_t> encode(std::uint64_t generation, const std::vector<std::uint8_t>& payload) {
  std::vector<std::uint8_t> out(kHeaderSize + payload.size());
  std::memcpy(out.data(), kMagic, sizeof kMagic);
  put_le(out.data() + 8, kFormatVersion, 4);
  put_le(out.data() + 12, 0, 4);
  put_le(out.data() + 16, generation, 8);
  put_le(out.data() + 24, payload.size(), 8);
  std::copy(payload.begin(), payload.end(), out.begin() + kHeaderSize);
  const Digest d = sha256(out.data(), kDigestOffset, out.data() + kHeaderSize, payload.size());
  std::copy(d.begin(), d.end(), out.begin() + kDigestOffset);
  return out;
}

// "checkpoint-<20 digits>.bin" -> generation; anything else (including overflow) -> nullopt.
std::optional<std::uint64_t> parse_checkpoint_name(const std::string& name) {
  const std::size_t pre = sizeof kNamePrefix - 1, suf = sizeof kNameSuffix - 1;
  if (name.size() != pre + kNameDigits + suf || name.compare(0, pre, kNamePrefix) != 0 ||
      name.compare(pre + kNameDigits, suf, kNameSuffix) != 0)
    return std::nullopt;
  std::uint64_t g = 0;
  for (std::size_t i = pre; i < pre + kNameDigits; ++i) {
    const char c = name[i];
    if (c < '0' || c > '9') return std::nullopt;
    const auto digit = static_cast<std::uint64_t>(c - '0');
    if (g > (std::numeric_limits<std::uint64_t>::max() - digit) / 10) return std::nullopt;
    g = g * 10 + digit;
  }
  return g;
}

// Temporaries of write_file_durably() for a checkpoint file: "checkpoint-<...>.bin.tmp.<...>".
bool is_checkpoint_temporary(const std::string& name) {
  return name.compare(0, sizeof kNamePrefix - 1, kNamePrefix) == 0 && name.find(".bin.tmp.") != std::string::npos;
}

struct Listing {
  std::vector<std::pair<std::uint64_t, fs::path>> files;  // newest first
  std::vector<fs::path> temporaries;
};

Listing list_folder(const fs::path& dir) {
  Listing l;
  std::error_code ec;
  fs::directory_iterator it(dir, ec);
  for (const fs::directory_iterator end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (const auto g = parse_checkpoint_name(name))
      l.files.emplace_back(*g, it->path());
    else if (is_checkpoint_temporary(name))
      l.temporaries.push_back(it->path());
  }
  if (ec) throw std::runtime_error("cannot list state directory " + dir.string() + ": " + ec.message());
  std::sort(l.files.begin(), l.files.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  return l;
}

// A file already gone (ENOENT) is fine; any other error throws.
void remove_file(const fs::path& path, const char* what) {
  if (::unlink(path.c_str()) != 0 && errno != ENOENT)
    throw std::runtime_error(std::string("cannot remove ") + what + " " + path.string() + ": " + std::strerror(errno));
}

std::optional<RejectedCheckpoint> verify(const fs::path& path, std::uint64_t expected_generation, Checkpoint* out) {
  std::vector<std::uint8_t> b;
  try {
    b = read_file(path);
  } catch (const std::runtime_error& e) {
    return RejectedCheckpoint{path, CheckpointDefect::kUnreadable, e.what()};
  }
  return verify_checkpoint_bytes(path, b, expected_generation, out);
}

// ---- test-only fault hook -------------------------------------------------------------------

struct KillHook {
  std::uint64_t save_number;
  DurableWriteStep step;
};

std::optional<KillHook> parse_kill_hook() {
  const char* raw = std::getenv(kKillHookVariable);
  if (raw == nullptr || *raw == '\0') return std::nullopt;
  const std::string v(raw);
  const auto malformed = [&]() {
    return std::invalid_argument(std::string(kKillHookVariable) + ": malformed value \"" + v +
                                 "\" (expected <n>:<point>, n >= 1, point one of mid_write, before_rename, "
                                 "after_rename)");
  };
  const std::size_t colon = v.find(':');
  if (colon == std::string::npos || colon == 0 || colon > 18) throw malformed();
  std::uint64_t n = 0;
  for (std::size_t i = 0; i < colon; ++i) {
    if (v[i] < '0' || v[i] > '9') throw malformed();
    n = n * 10 + static_cast<std::uint64_t>(v[i] - '0');
  }
  if (n == 0) throw malformed();
  const std::string point = v.substr(colon + 1);
  if (point == "mid_write") return KillHook{n, DurableWriteStep::kHalfWritten};
  if (point == "before_rename") return KillHook{n, DurableWriteStep::kTemporarySynced};
  if (point == "after_rename") return KillHook{n, DurableWriteStep::kRenamed};
  throw malformed();
}

const std::optional<KillHook>& kill_hook() {
  static const std::optional<KillHook> hook = parse_kill_hook();  // retried (and rethrown) if it threw
  return hook;
}

std::atomic<std::uint64_t> g_save_calls{0};

}  // namespace

std::optional<RejectedCheckpoint> verify_checkpoint_bytes(const std::filesystem::path& path,
                                                          const std::vector<std::uint8_t>& b,
                                                          std::uint64_t expected_generation, Checkpoint* out) {
  auto reject = [&](CheckpointDefect d, std::string detail) {
    return std::optional<RejectedCheckpoint>(RejectedCheckpoint{path, d, std::move(detail)});
  };
  const std::size_t size = b.size();
  const std::string size_text = "file is " + std::to_string(size) + " bytes";
  if (size > 0 && std::memcmp(b.data(), kMagic, std::min(size, sizeof kMagic)) != 0)
    return reject(CheckpointDefect::kBadMagic, "does not start with \"FDPECKPT\"");
  if (size < 12) return reject(CheckpointDefect::kTruncated, size_text + ", header needs 64");
  const auto version = static_cast<std::uint32_t>(get_le(b.data() + 8, 4));
  if (version != kFormatVersion)
    return reject(CheckpointDefect::kUnsupportedVersion,
                  "format version " + std::to_string(version) + ", this build reads version 1");
  if (size < kHeaderSize) return reject(CheckpointDefect::kTruncated, size_text + ", header needs 64");
  const auto flags = static_cast<std::uint32_t>(get_le(b.data() + 12, 4));
  const std::uint64_t generation = get_le(b.data() + 16, 8);
  const std::uint64_t length = get_le(b.data() + 24, 8);
  if (length > size - kHeaderSize)
    return reject(CheckpointDefect::kTruncated,
                  size_text + ", header declares a payload of " + std::to_string(length) + " bytes");
  const Digest d = sha256(b.data(), kDigestOffset, b.data() + kHeaderSize, static_cast<std::size_t>(length));
  if (!std::equal(d.begin(), d.end(), b.begin() + kDigestOffset))
    return reject(CheckpointDefect::kChecksumMismatch, "SHA-256 of header and payload differs from the stored one");
  if (size != kHeaderSize + length)
    return reject(CheckpointDefect::kChecksumMismatch,
                  std::to_string(size - kHeaderSize - length) + " bytes after the payload (not covered by the checksum)");
  if (flags != 0)
    return reject(CheckpointDefect::kUnsupportedVersion, "unknown flags " + std::to_string(flags));
  if (generation != expected_generation)
    return reject(CheckpointDefect::kGenerationMismatch,
                  "header says generation " + std::to_string(generation) + ", file name says " +
                      std::to_string(expected_generation));
  if (out) {
    out->generation = generation;
    out->path = path;
    out->payload.assign(b.begin() + kHeaderSize, b.end());
  }
  return std::nullopt;
}

const char* to_string(CheckpointDefect defect) {
  switch (defect) {
    case CheckpointDefect::kTruncated: return "truncated";
    case CheckpointDefect::kBadMagic: return "bad_magic";
    case CheckpointDefect::kUnsupportedVersion: return "unsupported_version";
    case CheckpointDefect::kChecksumMismatch: return "checksum_mismatch";
    case CheckpointDefect::kGenerationMismatch: return "generation_mismatch";
    case CheckpointDefect::kUnreadable: return "unreadable";
  }
  return "unknown";
}

std::string checkpoint_file_name(std::uint64_t generation) {
  std::string digits = std::to_string(generation);
  return kNamePrefix + std::string(kNameDigits - digits.size(), '0') + digits + kNameSuffix;
}

CheckpointStore::CheckpointStore(fs::path dir, std::size_t keep) : dir_(std::move(dir)), keep_(keep) {
  if (keep_ < 1) throw std::invalid_argument("CheckpointStore: keep must be >= 1 (got 0)");
  kill_hook();
}

std::uint64_t CheckpointStore::save(const std::vector<std::uint8_t>& payload) {
  const std::uint64_t call = ++g_save_calls;
  Listing l = list_folder(dir_);
  std::uint64_t last = last_saved_;
  if (!l.files.empty()) last = std::max(last, l.files.front().first);
  if (last == std::numeric_limits<std::uint64_t>::max())
    throw std::runtime_error("cannot save a checkpoint in " + dir_.string() + ": generation counter exhausted");
  const std::uint64_t generation = last + 1;
  const fs::path path = dir_ / checkpoint_file_name(generation);

  DurableWriteObserver observe;
  if (const auto& hook = kill_hook(); hook && hook->save_number == call) {
    observe = [step = hook->step](DurableWriteStep s) {
      if (s == step) std::raise(SIGKILL);
    };
  }
  const std::vector<std::uint8_t> bytes = encode(generation, payload);
  write_file_durably(path, bytes.data(), bytes.size(), observe);
  last_saved_ = generation;
  known_valid_.insert(generation);

  // The new file is durable: now prune, newest first, keeping `keep` valid generations.
  l.files.insert(l.files.begin(), {generation, path});
  std::size_t valid = 0;
  for (const auto& [g, p] : l.files) {
    bool keep_it = false;
    if (valid < keep_) {
      keep_it = known_valid_.count(g) > 0 || !verify(p, g, nullptr);
      if (keep_it) {
        known_valid_.insert(g);
        ++valid;
      }
    }
    if (!keep_it) {
      remove_file(p, "old checkpoint");
      known_valid_.erase(g);
    }
  }
  // No folder fsync after pruning: an unlink lost in a crash only brings back an old file, which
  // the next save prunes again and load_latest never prefers over a newer valid one.
  return generation;
}

LoadResult CheckpointStore::load_latest() {
  LoadResult r;
  Listing l = list_folder(dir_);
  for (const auto& t : l.temporaries) {
    if (::unlink(t.c_str()) == 0) r.removed_temporaries.push_back(t);  // best effort: they are ignored anyway
  }
  for (const auto& [g, p] : l.files) {
    Checkpoint c;
    if (auto rejected = verify(p, g, &c)) {
      r.rejected.push_back(std::move(*rejected));
      known_valid_.erase(g);
      continue;
    }
    known_valid_.insert(g);
    r.checkpoint = std::move(c);
    break;
  }
  return r;
}

void CheckpointStore::discard_all() {
  const Listing l = list_folder(dir_);
  for (const auto& t : l.temporaries) remove_file(t, "checkpoint temporary");
  for (const auto& f : l.files) remove_file(f.second, "checkpoint");
  fsync_directory(dir_);
  last_saved_ = 0;
  known_valid_.clear();
}

}  // namespace fdpe::runtime
