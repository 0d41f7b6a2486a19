#include "fdpe/agent/journal.hpp"

#include <fcntl.h>
#include <openssl/evp.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <string>

#include "fdpe/core/errors.hpp"
#include "fdpe/runtime/durable_file.hpp"

namespace fdpe::agent {

namespace {

constexpr char kMagic[8] = {'F', 'D', 'P', 'E', 'R', 'J', '0', '1'};
constexpr std::size_t kHeader = 16;
constexpr std::size_t kRecordHead = 16;     // run, index, length, zero
constexpr std::uint32_t kMaxLength = 1024;  // the wire's bound on a theta

void put_u32(std::vector<std::uint8_t>& b, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) b.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}
void put_u64(std::vector<std::uint8_t>& b, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) b.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}
std::uint32_t get_u32(const std::uint8_t* p) {
  std::uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= static_cast<std::uint32_t>(p[i]) << (8 * i);
  return v;
}
std::uint64_t get_u64(const std::uint8_t* p) {
  std::uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= static_cast<std::uint64_t>(p[i]) << (8 * i);
  return v;
}

std::string errno_text() { return std::strerror(errno); }

void write_all(int fd, const std::uint8_t* data, std::size_t size, const std::string& what) {
  while (size > 0) {
    const ssize_t n = ::write(fd, data, size);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw std::runtime_error("cannot write " + what + ": " + errno_text());
    data += n;
    size -= static_cast<std::size_t>(n);
  }
}

}  // namespace

/// SHA-256 fetched once and one context reused: OpenSSL 3 fetches the algorithm again at every
/// EVP_DigestInit_ex(EVP_sha256()), which made a record cost several microseconds.
struct ResultsJournal::Digest {
  EVP_MD* md = EVP_MD_fetch(nullptr, "SHA256", nullptr);
  EVP_MD_CTX* ctx = EVP_MD_CTX_new();
  Digest() {
    if (md == nullptr || ctx == nullptr) {
      EVP_MD_free(md);
      EVP_MD_CTX_free(ctx);
      throw std::runtime_error("results journal: OpenSSL has no SHA-256");
    }
  }
  ~Digest() {
    EVP_MD_CTX_free(ctx);
    EVP_MD_free(md);
  }
  Digest(const Digest&) = delete;
  Digest& operator=(const Digest&) = delete;

  /// First 8 bytes (little-endian) of SHA-256(previous || record).
  std::uint64_t next_chain(std::uint64_t previous, const std::uint8_t* record, std::size_t size) {
    std::uint8_t prev[8];
    for (int i = 0; i < 8; ++i) prev[i] = static_cast<std::uint8_t>(previous >> (8 * i));
    unsigned char out[EVP_MAX_MD_SIZE];
    unsigned int len = 0;
    const bool ok = EVP_DigestInit_ex2(ctx, md, nullptr) == 1 && EVP_DigestUpdate(ctx, prev, sizeof prev) == 1 &&
                    EVP_DigestUpdate(ctx, record, size) == 1 && EVP_DigestFinal_ex(ctx, out, &len) == 1 && len >= 8;
    if (!ok) throw std::runtime_error("results journal: SHA-256 failed");
    return get_u64(out);
  }
};

ResultsJournal::ResultsJournal(std::filesystem::path file) : path_(std::move(file)), digest_(std::make_unique<Digest>()) {
  fd_ = ::open(path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0640);
  if (fd_ < 0) throw std::runtime_error("cannot open results journal " + path_.string() + ": " + errno_text());
  struct stat st {};
  if (::fstat(fd_, &st) != 0) {
    const std::string why = errno_text();
    ::close(fd_);  // the destructor does not run for a constructor that throws
    throw std::runtime_error("cannot stat " + path_.string() + ": " + why);
  }
  if (st.st_size == 0) {
    try {
      reset();
    } catch (...) {
      ::close(fd_);
      throw;
    }
    return;
  }
  std::uint8_t head[kHeader] = {};
  std::uint8_t expected[kHeader] = {};
  std::memcpy(expected, kMagic, sizeof kMagic);
  header_ok_ = st.st_size >= static_cast<off_t>(kHeader) &&
               ::pread(fd_, head, kHeader, 0) == static_cast<ssize_t>(kHeader) &&
               std::memcmp(head, expected, kHeader) == 0;
  // Positioned by replay() or reset(): append() refuses until then (and replay() reports a bad
  // header, so that --fresh can still reset it).
  bytes_ = static_cast<std::uint64_t>(st.st_size);
}

ResultsJournal::~ResultsJournal() {
  if (fd_ >= 0) {
    // Best effort: records no checkpoint names are recomputed after a restart anyway.
    try {
      flush();
    } catch (const std::exception&) {
    }
    ::close(fd_);
  }
}

void ResultsJournal::truncate_to(std::uint64_t bytes) {
  pending_.clear();
  unwritten_ = 0;
  if (::ftruncate(fd_, static_cast<off_t>(bytes)) != 0)
    throw std::runtime_error("cannot truncate " + path_.string() + ": " + errno_text());
  if (::lseek(fd_, static_cast<off_t>(bytes), SEEK_SET) < 0)
    throw std::runtime_error("cannot seek in " + path_.string() + ": " + errno_text());
  bytes_ = bytes;
}

void ResultsJournal::reset() {
  truncate_to(0);
  std::vector<std::uint8_t> head(kMagic, kMagic + sizeof kMagic);
  head.resize(kHeader, 0);
  write_all(fd_, head.data(), head.size(), path_.string());
  bytes_ = kHeader;
  records_ = 0;
  chain_ = 0;
  header_ok_ = true;
  sync();
  runtime::fsync_directory(path_.parent_path());  // the file itself survives a crash
  ready_ = true;
}

void ResultsJournal::replay(std::uint64_t count, std::uint64_t chain, std::vector<report::AgentRunResult>& runs) {
  const std::string where = "results journal " + path_.string();
  if (!header_ok_) throw core::StateError(where + " is not an FDPE results journal (bad header)");
  // Record by record, reading only what the checkpoint names: a damaged or hostile length can
  // neither make it allocate more than one record nor read past the file.
  auto read_at = [&](std::uint8_t* into, std::size_t size, std::uint64_t offset) {
    std::size_t got = 0;
    while (got < size) {
      const ssize_t n = ::pread(fd_, into + got, size - got, static_cast<off_t>(offset + got));
      if (n < 0 && errno == EINTR) continue;
      if (n < 0) throw core::StateError("cannot read " + where + ": " + errno_text());
      if (n == 0) return false;  // the file ends first
      got += static_cast<std::size_t>(n);
    }
    return true;
  };
  for (auto& r : runs) r.theta_per_epoch.clear();
  std::vector<std::uint8_t> rec;
  std::uint64_t at = kHeader;
  std::uint64_t h = 0;
  std::uint32_t last_run = 0;
  for (std::uint64_t i = 0; i < count; ++i) {
    const std::string what = where + ": record " + std::to_string(i) + " of the checkpoint's " + std::to_string(count);
    rec.resize(kRecordHead);
    if (at + kRecordHead > bytes_ || !read_at(rec.data(), kRecordHead, at))
      throw core::StateError(what + " is missing (the file ends first)");
    const std::uint32_t run = get_u32(&rec[0]);
    const std::uint32_t index = get_u32(&rec[4]);
    const std::uint32_t length = get_u32(&rec[8]);
    if (get_u32(&rec[12]) != 0 || length == 0 || length > kMaxLength)
      throw core::StateError(what + " is damaged (bad record header)");
    const std::size_t body = kRecordHead + 8u * length;
    rec.resize(body + 8);
    if (at + body + 8 > bytes_ || !read_at(rec.data() + kRecordHead, body + 8 - kRecordHead, at + kRecordHead))
      throw core::StateError(what + " is missing (the file ends first)");
    h = digest_->next_chain(h, rec.data(), body);
    if (get_u64(&rec[body]) != h) throw core::StateError(what + " is damaged (hash chain broken)");
    if (run >= runs.size() || run < last_run || index != runs[run].theta_per_epoch.size())
      throw core::StateError(what + " is out of order (run " + std::to_string(run) + ", index " + std::to_string(index) + ")");
    std::vector<double> theta(length);
    for (std::uint32_t m = 0; m < length; ++m) {
      const std::uint64_t bits = get_u64(&rec[kRecordHead + 8u * m]);
      std::memcpy(&theta[m], &bits, sizeof bits);
    }
    runs[run].theta_per_epoch.push_back(std::move(theta));
    last_run = run;
    at += body + 8;
  }
  if (h != chain)
    throw core::StateError(where + ": its first " + std::to_string(count) +
                           " records are not the ones the checkpoint was written with (hash chain differs)");
  records_ = count;
  chain_ = h;
  truncate_to(at);  // records after the checkpoint are recomputed, and appended again
  ready_ = true;
}

void ResultsJournal::append(std::uint32_t run, std::uint32_t index, const std::vector<double>& theta) {
  if (!ready_) throw std::logic_error("results journal " + path_.string() + ": append() before replay() or reset()");
  if (theta.empty() || theta.size() > kMaxLength)
    throw std::invalid_argument("results journal: a theta of " + std::to_string(theta.size()) + " values");
  const std::size_t at = pending_.size();
  pending_.reserve(at + kRecordHead + 8 * theta.size() + 8);
  put_u32(pending_, run);
  put_u32(pending_, index);
  put_u32(pending_, static_cast<std::uint32_t>(theta.size()));
  put_u32(pending_, 0);
  for (double v : theta) {
    std::uint64_t bits = 0;
    std::memcpy(&bits, &v, sizeof bits);
    put_u64(pending_, bits);
  }
  const std::uint64_t h = digest_->next_chain(chain_, pending_.data() + at, pending_.size() - at);
  put_u64(pending_, h);
  ++records_;
  ++unwritten_;
  chain_ = h;
  if (pending_.size() >= kFlushBytes) flush();
}

void ResultsJournal::flush() {
  if (pending_.empty()) return;
  write_all(fd_, pending_.data(), pending_.size(), path_.string());
  bytes_ += pending_.size();
  pending_.clear();
  unwritten_ = 0;
}

void ResultsJournal::sync() {
  if (::fdatasync(fd_) != 0) throw std::runtime_error("cannot fdatasync " + path_.string() + ": " + errno_text());
}

}  // namespace fdpe::agent
