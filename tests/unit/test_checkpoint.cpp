// The checkpoint storage layer: durable writes, the verified checkpoint format and its fallbacks,
// the state-directory lock across processes, and SIGKILL at each point of a save (fault hook).
// Processes are synchronised through pipes and blocking waitpid, never sleeps.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <openssl/evp.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "fdpe/runtime/checkpoint_store.hpp"
#include "fdpe/runtime/durable_file.hpp"
#include "fdpe/runtime/state_dir.hpp"

extern char** environ;

namespace fs = std::filesystem;
using fdpe::runtime::CheckpointDefect;
using fdpe::runtime::CheckpointStore;
using fdpe::runtime::LoadResult;
using fdpe::runtime::StateDirLock;
using Bytes = std::vector<std::uint8_t>;

namespace {

constexpr char kKillHookVariable[] = "FDPE_TEST_KILL_IN_CHECKPOINT";

// A fresh folder under $TMPDIR, removed (with everything in it) on destruction.
class TempDir {
 public:
  TempDir() {
    std::string tmpl = (fs::temp_directory_path() / "fdpe-ckpt-XXXXXX").string();
    if (::mkdtemp(tmpl.data()) == nullptr) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

Bytes random_bytes(std::size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  Bytes b(n);
  for (auto& x : b) x = static_cast<std::uint8_t>(rng());
  return b;
}

fs::path ckpt(const fs::path& dir, std::uint64_t g) { return dir / fdpe::runtime::checkpoint_file_name(g); }

std::vector<std::string> names_in(const fs::path& dir) {
  std::vector<std::string> v;
  for (const auto& e : fs::directory_iterator(dir)) v.push_back(e.path().filename().string());
  std::sort(v.begin(), v.end());
  return v;
}

std::vector<fs::path> temporaries_in(const fs::path& dir) {
  std::vector<fs::path> v;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string().find(".tmp.") != std::string::npos) v.push_back(e.path());
  return v;
}

void patch(const fs::path& file, std::size_t offset, std::uint8_t xor_mask) {
  Bytes b = fdpe::runtime::read_file(file);
  ASSERT_LT(offset, b.size());
  b[offset] ^= xor_mask;
  fdpe::runtime::write_file_durably(file, b);
}

std::uint64_t le(const Bytes& b, std::size_t off, int n) {
  std::uint64_t v = 0;
  for (int i = 0; i < n; ++i) v |= static_cast<std::uint64_t>(b[off + static_cast<std::size_t>(i)]) << (8 * i);
  return v;
}

std::string reasons(const LoadResult& r) {
  std::string s;
  for (const auto& x : r.rejected) s += x.path.filename().string() + ":" + fdpe::runtime::to_string(x.reason) + " ";
  return s;
}

}  // namespace

// ---- durable_file ---------------------------------------------------------------------------

TEST(CheckpointDurableFile, WritesReplacesAndReadsBack) {
  TempDir t;
  const fs::path f = t.path() / "data.bin";
  const Bytes a = random_bytes(100000, 1);
  fdpe::runtime::write_file_durably(f, a);
  EXPECT_EQ(fdpe::runtime::read_file(f), a);
  fdpe::runtime::write_file_durably(f, std::string("hello"));
  EXPECT_EQ(fdpe::runtime::read_file(f), (Bytes{'h', 'e', 'l', 'l', 'o'}));
  fdpe::runtime::write_file_durably(f, Bytes{});
  EXPECT_TRUE(fdpe::runtime::read_file(f).empty());
  EXPECT_EQ(names_in(t.path()), std::vector<std::string>{"data.bin"});
}

TEST(CheckpointDurableFile, FailedWriteKeepsOldContentAndRemovesTemporary) {
  TempDir t;
  const fs::path f = t.path() / "data.bin";
  fdpe::runtime::write_file_durably(f, std::string("old"));
  const Bytes b = random_bytes(1000, 2);
  EXPECT_THROW(fdpe::runtime::write_file_durably(f, b.data(), b.size(),
                                                 [](fdpe::runtime::DurableWriteStep s) {
                                                   if (s == fdpe::runtime::DurableWriteStep::kTemporarySynced)
                                                     throw std::runtime_error("injected");
                                                 }),
               std::runtime_error);
  EXPECT_EQ(fdpe::runtime::read_file(f), (Bytes{'o', 'l', 'd'}));
  EXPECT_EQ(names_in(t.path()), std::vector<std::string>{"data.bin"});
}

TEST(CheckpointDurableFile, ErrorsNamePathAndReason) {
  TempDir t;
  const fs::path missing = t.path() / "no-such-folder" / "data.bin";
  try {
    fdpe::runtime::write_file_durably(missing, std::string("x"));
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find((t.path() / "no-such-folder").string()), std::string::npos) << m;
    EXPECT_NE(m.find(std::strerror(ENOENT)), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
  try {
    (void)fdpe::runtime::read_file(missing);
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), "cannot open " + missing.string() + ": " + std::strerror(ENOENT));
  }
}

// ---- checkpoint_store -----------------------------------------------------------------------

TEST(CheckpointStore, RoundTrip) {
  TempDir t;
  CheckpointStore store(t.path());
  EXPECT_FALSE(store.load_latest().checkpoint);
  const Bytes p = random_bytes(4096, 3);
  EXPECT_EQ(store.save(p), 1u);
  const LoadResult r = CheckpointStore(t.path()).load_latest();
  ASSERT_TRUE(r.checkpoint);
  EXPECT_EQ(r.checkpoint->generation, 1u);
  EXPECT_EQ(r.checkpoint->payload, p);
  EXPECT_EQ(r.checkpoint->path, ckpt(t.path(), 1));
  EXPECT_TRUE(r.rejected.empty());
  EXPECT_TRUE(r.removed_temporaries.empty());

  EXPECT_EQ(store.save(Bytes{}), 2u);  // an empty payload is a valid checkpoint
  const LoadResult e = store.load_latest();
  ASSERT_TRUE(e.checkpoint);
  EXPECT_EQ(e.checkpoint->generation, 2u);
  EXPECT_TRUE(e.checkpoint->payload.empty());
}

TEST(CheckpointStore, FileFormatMatchesDocumentation) {
  TempDir t;
  CheckpointStore store(t.path());
  const Bytes p = random_bytes(777, 4);
  store.save(p);
  store.save(p);
  ASSERT_EQ(store.save(p), 3u);
  EXPECT_EQ(fdpe::runtime::checkpoint_file_name(3), "checkpoint-00000000000000000003.bin");
  EXPECT_EQ(fdpe::runtime::checkpoint_file_name(18446744073709551615ull), "checkpoint-18446744073709551615.bin");
  const Bytes b = fdpe::runtime::read_file(ckpt(t.path(), 3));
  ASSERT_EQ(b.size(), 64 + p.size());
  EXPECT_EQ(std::string(b.begin(), b.begin() + 8), "FDPECKPT");
  EXPECT_EQ(le(b, 8, 4), 1u);
  EXPECT_EQ(le(b, 12, 4), 0u);
  EXPECT_EQ(le(b, 16, 8), 3u);
  EXPECT_EQ(le(b, 24, 8), p.size());
  EXPECT_EQ(Bytes(b.begin() + 64, b.end()), p);
  // SHA-256 over bytes [0, 32) followed by the payload, computed here independently.
  Bytes msg(b.begin(), b.begin() + 32);
  msg.insert(msg.end(), p.begin(), p.end());
  unsigned char md[EVP_MAX_MD_SIZE];
  unsigned int md_len = 0;
  ASSERT_EQ(EVP_Digest(msg.data(), msg.size(), md, &md_len, EVP_sha256(), nullptr), 1);
  ASSERT_EQ(md_len, 32u);
  EXPECT_EQ(Bytes(b.begin() + 32, b.begin() + 64), Bytes(md, md + 32));
}

TEST(CheckpointStore, GenerationsIncreaseAndOnlyKeepRemain) {
  TempDir t;
  {
    CheckpointStore store(t.path());  // keep = 2
    EXPECT_EQ(store.keep(), 2u);
    for (std::uint64_t g = 1; g <= 5; ++g) EXPECT_EQ(store.save(random_bytes(100, static_cast<unsigned>(g))), g);
    EXPECT_EQ(names_in(t.path()),
              (std::vector<std::string>{"checkpoint-00000000000000000004.bin", "checkpoint-00000000000000000005.bin"}));
  }
  CheckpointStore again(t.path(), 3);  // a restarted process continues the sequence
  EXPECT_EQ(again.save(Bytes{1}), 6u);
  EXPECT_EQ(again.save(Bytes{2}), 7u);
  EXPECT_EQ(names_in(t.path()),
            (std::vector<std::string>{"checkpoint-00000000000000000005.bin", "checkpoint-00000000000000000006.bin",
                                      "checkpoint-00000000000000000007.bin"}));
  CheckpointStore one(t.path(), 1);
  EXPECT_EQ(one.save(Bytes{3}), 8u);
  EXPECT_EQ(names_in(t.path()), std::vector<std::string>{"checkpoint-00000000000000000008.bin"});
  EXPECT_THROW(CheckpointStore(t.path(), 0), std::invalid_argument);
}

TEST(CheckpointStore, TruncatedNewestFallsBackToPrevious) {
  for (const std::size_t cut : {std::size_t{0}, std::size_t{5}, std::size_t{10}, std::size_t{40},
                                std::size_t{64 + 500}}) {
    TempDir t;
    CheckpointStore store(t.path());
    const Bytes p1 = random_bytes(1000, 5), p2 = random_bytes(1000, 6);
    store.save(p1);
    store.save(p2);
    fs::resize_file(ckpt(t.path(), 2), cut);
    const LoadResult r = store.load_latest();
    ASSERT_TRUE(r.checkpoint) << cut;
    EXPECT_EQ(r.checkpoint->generation, 1u);
    EXPECT_EQ(r.checkpoint->payload, p1);
    ASSERT_EQ(r.rejected.size(), 1u) << cut;
    EXPECT_EQ(r.rejected[0].path, ckpt(t.path(), 2));
    EXPECT_EQ(r.rejected[0].reason, CheckpointDefect::kTruncated) << cut << ": " << r.rejected[0].detail;
    EXPECT_STREQ(fdpe::runtime::to_string(r.rejected[0].reason), "truncated");
  }
}

TEST(CheckpointStore, FlippedPayloadBitIsChecksumMismatch) {
  TempDir t;
  CheckpointStore store(t.path());
  const Bytes p1 = random_bytes(1000, 7), p2 = random_bytes(1000, 8);
  store.save(p1);
  store.save(p2);
  patch(ckpt(t.path(), 2), 64 + 321, 0x10);
  const LoadResult r = store.load_latest();
  ASSERT_TRUE(r.checkpoint);
  EXPECT_EQ(r.checkpoint->generation, 1u);
  EXPECT_EQ(r.checkpoint->payload, p1);
  ASSERT_EQ(r.rejected.size(), 1u);
  EXPECT_EQ(r.rejected[0].reason, CheckpointDefect::kChecksumMismatch);
  EXPECT_STREQ(fdpe::runtime::to_string(r.rejected[0].reason), "checksum_mismatch");
}

TEST(CheckpointStore, FlippedHeaderBitsAreRejected) {
  // generation and length are covered by the checksum; a length beyond the file reads as truncated
  for (const std::size_t offset : {std::size_t{16}, std::size_t{24}, std::size_t{25}, std::size_t{40}}) {
    TempDir t;
    CheckpointStore store(t.path());
    store.save(Bytes{1, 2, 3});
    store.save(Bytes{4, 5, 6});
    patch(ckpt(t.path(), 2), offset, 0x01);
    const LoadResult r = store.load_latest();
    ASSERT_TRUE(r.checkpoint) << offset;
    EXPECT_EQ(r.checkpoint->generation, 1u) << offset;
    ASSERT_EQ(r.rejected.size(), 1u) << offset;
    EXPECT_EQ(r.rejected[0].reason, offset == 25 ? CheckpointDefect::kTruncated : CheckpointDefect::kChecksumMismatch)
        << offset << ": " << r.rejected[0].detail;
  }
}

TEST(CheckpointStore, BadMagic) {
  TempDir t;
  CheckpointStore store(t.path());
  store.save(Bytes{1});
  store.save(Bytes{2});
  patch(ckpt(t.path(), 2), 3, 0xff);
  const LoadResult r = store.load_latest();
  ASSERT_TRUE(r.checkpoint);
  EXPECT_EQ(r.checkpoint->payload, Bytes{1});
  ASSERT_EQ(r.rejected.size(), 1u);
  EXPECT_EQ(r.rejected[0].reason, CheckpointDefect::kBadMagic);
  EXPECT_STREQ(fdpe::runtime::to_string(r.rejected[0].reason), "bad_magic");
}

TEST(CheckpointStore, FutureVersionIsUnsupported) {
  TempDir t;
  CheckpointStore store(t.path());
  store.save(Bytes{1});
  store.save(Bytes{2});
  patch(ckpt(t.path(), 2), 8, 0x01 ^ 0x02);  // version 1 -> 2
  const LoadResult r = store.load_latest();
  ASSERT_TRUE(r.checkpoint);
  EXPECT_EQ(r.checkpoint->generation, 1u);
  ASSERT_EQ(r.rejected.size(), 1u);
  EXPECT_EQ(r.rejected[0].reason, CheckpointDefect::kUnsupportedVersion);
  EXPECT_STREQ(fdpe::runtime::to_string(r.rejected[0].reason), "unsupported_version");
  EXPECT_NE(r.rejected[0].detail.find("version 2"), std::string::npos) << r.rejected[0].detail;
}

TEST(CheckpointStore, RenamedFileIsGenerationMismatch) {
  TempDir t;
  CheckpointStore store(t.path());
  store.save(Bytes{1});
  store.save(Bytes{2});
  fs::copy_file(ckpt(t.path(), 1), ckpt(t.path(), 9));
  const LoadResult r = store.load_latest();
  ASSERT_TRUE(r.checkpoint);
  EXPECT_EQ(r.checkpoint->generation, 2u);
  ASSERT_EQ(r.rejected.size(), 1u);
  EXPECT_EQ(r.rejected[0].reason, CheckpointDefect::kGenerationMismatch);
}

TEST(CheckpointStore, EveryFileBadMeansNoCheckpointAndAllReasons) {
  TempDir t;
  CheckpointStore store(t.path(), 4);
  for (int i = 0; i < 4; ++i) store.save(random_bytes(200, static_cast<unsigned>(10 + i)));
  fs::resize_file(ckpt(t.path(), 4), 100);  // truncated
  patch(ckpt(t.path(), 3), 64 + 7, 0x80);   // checksum_mismatch
  patch(ckpt(t.path(), 2), 0, 0x20);        // bad_magic
  patch(ckpt(t.path(), 1), 9, 0x01);        // version 257: unsupported_version
  const LoadResult r = CheckpointStore(t.path()).load_latest();
  EXPECT_FALSE(r.checkpoint);
  EXPECT_EQ(reasons(r),
            "checkpoint-00000000000000000004.bin:truncated checkpoint-00000000000000000003.bin:checksum_mismatch "
            "checkpoint-00000000000000000002.bin:bad_magic checkpoint-00000000000000000001.bin:unsupported_version ");
  for (const auto& x : r.rejected) EXPECT_FALSE(x.detail.empty());
  // The bad files stay for inspection until a good checkpoint exists, and are never reused.
  EXPECT_EQ(names_in(t.path()).size(), 4u);
  CheckpointStore s2(t.path());
  EXPECT_EQ(s2.save(Bytes{42}), 5u);
  EXPECT_EQ(names_in(t.path()), std::vector<std::string>{"checkpoint-00000000000000000005.bin"});
}

TEST(CheckpointStore, PruningKeepsValidGenerationsAndDropsBadOnes) {
  TempDir t;
  CheckpointStore store(t.path());
  store.save(Bytes{1});
  store.save(Bytes{2});
  patch(ckpt(t.path(), 2), 64, 0x01);
  CheckpointStore restarted(t.path());
  const LoadResult r = restarted.load_latest();
  ASSERT_TRUE(r.checkpoint);
  ASSERT_EQ(r.checkpoint->generation, 1u);
  EXPECT_EQ(restarted.save(Bytes{3}), 3u);  // never reuses the bad generation's number
  EXPECT_EQ(names_in(t.path()),
            (std::vector<std::string>{"checkpoint-00000000000000000001.bin", "checkpoint-00000000000000000003.bin"}));
}

TEST(CheckpointStore, LeftoverTemporariesAreIgnoredAndRemoved) {
  TempDir t;
  CheckpointStore store(t.path());
  store.save(Bytes{1});
  store.save(Bytes{2});
  const fs::path tmp3 = ckpt(t.path(), 3).string() + ".tmp.12345.0";
  const fs::path tmp2 = ckpt(t.path(), 2).string() + ".tmp.1.7";
  const fs::path unrelated = t.path() / "status.json.tmp.1.0";  // not ours: left alone
  fdpe::runtime::write_file_durably(tmp3, std::string("garbage"));
  fdpe::runtime::write_file_durably(tmp2, std::string("FDPECKPT and then nothing"));
  fdpe::runtime::write_file_durably(unrelated, std::string("{}"));
  const LoadResult r = store.load_latest();
  ASSERT_TRUE(r.checkpoint);
  EXPECT_EQ(r.checkpoint->generation, 2u);
  EXPECT_EQ(r.checkpoint->payload, Bytes{2});
  EXPECT_TRUE(r.rejected.empty()) << reasons(r);
  EXPECT_EQ(r.removed_temporaries.size(), 2u);
  EXPECT_FALSE(fs::exists(tmp3));
  EXPECT_FALSE(fs::exists(tmp2));
  EXPECT_TRUE(fs::exists(unrelated));
  EXPECT_EQ(store.save(Bytes{3}), 3u);
}

TEST(CheckpointStore, DiscardAllRemovesEveryCheckpoint) {
  TempDir t;
  const StateDirLock lock(t.path());
  CheckpointStore store(t.path(), 3);
  for (int i = 0; i < 3; ++i) store.save(Bytes{static_cast<std::uint8_t>(i)});
  fdpe::runtime::write_file_durably(ckpt(t.path(), 4).string() + ".tmp.9.9", std::string("x"));
  fdpe::runtime::write_file_durably(t.path() / "notes.txt", std::string("kept"));
  store.discard_all();
  EXPECT_EQ(names_in(t.path()), (std::vector<std::string>{"lock", "notes.txt"}));
  const LoadResult r = store.load_latest();
  EXPECT_FALSE(r.checkpoint);
  EXPECT_TRUE(r.rejected.empty());
  EXPECT_EQ(store.save(Bytes{9}), 1u);
}

TEST(CheckpointStore, MissingFolderIsAnError) {
  TempDir t;
  CheckpointStore store(t.path() / "absent");
  EXPECT_THROW(store.load_latest(), std::runtime_error);
  EXPECT_THROW(store.save(Bytes{1}), std::runtime_error);
}

// ---- state_dir ------------------------------------------------------------------------------

TEST(CheckpointStateDirLock, CreatesFolderAndWritesPid) {
  TempDir t;
  const fs::path dir = t.path() / "agents" / "agent-3";
  {
    const StateDirLock lock(dir);
    EXPECT_EQ(lock.dir(), dir);
    ASSERT_TRUE(fs::is_directory(dir));
    EXPECT_EQ(fs::status(dir).permissions() & fs::perms::all,
              fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec);
    const Bytes pid = fdpe::runtime::read_file(dir / "lock");
    EXPECT_EQ(std::string(pid.begin(), pid.end()), std::to_string(::getpid()) + "\n");
  }
  EXPECT_TRUE(fdpe::runtime::read_file(dir / "lock").empty());  // cleared on release
  const StateDirLock again(dir);                                 // released on destruction
}

TEST(CheckpointStateDirLock, SecondLockInSameProcessIsRefused) {
  TempDir t;
  const StateDirLock lock(t.path());
  try {
    const StateDirLock second(t.path());
    FAIL() << "second lock acquired";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), "state directory " + t.path().string() + " is in use by another process (pid " +
                                         std::to_string(::getpid()) + ")");
  }
}

TEST(CheckpointStateDirLock, RefusedInAnotherProcess) {
  TempDir t;
  const StateDirLock lock(t.path());
  const std::string expected =
      "state directory " + t.path().string() + " is in use by another process (pid " + std::to_string(::getpid()) + ")";
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    int code = 1;  // 1: acquired (wrong)
    try {
      const StateDirLock other(t.path());
    } catch (const std::runtime_error& e) {
      code = expected == e.what() ? 0 : 2;  // 2: refused with the wrong message
    } catch (...) {
      code = 3;
    }
    ::_exit(code);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
}

TEST(CheckpointStateDirLock, ReleasedWhenHolderDies) {
  TempDir t;
  int ready[2], hold[2];
  ASSERT_EQ(::pipe(ready), 0);
  ASSERT_EQ(::pipe(hold), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    ::close(ready[0]);
    ::close(hold[1]);
    char c = 'e';
    try {
      const StateDirLock lock(t.path());
      c = 'k';
      if (::write(ready[1], &c, 1) != 1) ::_exit(1);
      const ssize_t n = ::read(hold[0], &c, 1);  // blocks until the parent kills us
      ::_exit(n < 0 ? 1 : 0);
    } catch (...) {
      if (::write(ready[1], &c, 1) != 1) ::_exit(1);
    }
    ::_exit(1);
  }
  ::close(ready[1]);
  ::close(hold[0]);
  char c = 0;
  ASSERT_EQ(::read(ready[0], &c, 1), 1);
  ASSERT_EQ(c, 'k');
  try {
    const StateDirLock mine(t.path());
    ADD_FAILURE() << "lock acquired while the child holds it";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("(pid " + std::to_string(child) + ")"), std::string::npos) << e.what();
  }
  ::kill(child, SIGKILL);
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  ::close(ready[0]);
  ::close(hold[1]);
  EXPECT_NO_THROW(StateDirLock{t.path()});
}

// ---- fault hook: SIGKILL inside save() ------------------------------------------------------

namespace {

struct HelperRun {
  int status = 0;
  std::string err;
};

// Runs checkpoint_crash_helper <dir> <p1> <p2> with FDPE_TEST_KILL_IN_CHECKPOINT=<hook>.
HelperRun run_helper(const fs::path& dir, const fs::path& p1, const fs::path& p2, const std::string& hook,
                     const fs::path& err_file) {
  std::vector<std::string> env;
  for (char** e = environ; *e; ++e)
    if (std::strncmp(*e, "FDPE_TEST_KILL_IN_CHECKPOINT=", 29) != 0) env.emplace_back(*e);
  env.push_back(std::string(kKillHookVariable) + "=" + hook);
  std::vector<char*> envp;
  for (auto& e : env) envp.push_back(e.data());
  envp.push_back(nullptr);
  std::vector<std::string> args = {FDPE_CHECKPOINT_CRASH_HELPER, dir.string(), p1.string(), p2.string()};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);

  const pid_t child = ::fork();
  if (child < 0) throw std::runtime_error("fork failed");
  if (child == 0) {
    const int fd = ::open(err_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) ::dup2(fd, STDERR_FILENO);
    ::execve(argv[0], argv.data(), envp.data());
    ::_exit(127);
  }
  HelperRun r;
  while (::waitpid(child, &r.status, 0) < 0 && errno == EINTR) {
  }
  const Bytes e = fdpe::runtime::read_file(err_file);
  r.err.assign(e.begin(), e.end());
  return r;
}

void expect_killed_at(const std::string& point, std::uint64_t expected_generation) {
  TempDir state, inputs;
  const Bytes p1 = random_bytes(300000, 21), p2 = random_bytes(300001, 22);
  fdpe::runtime::write_file_durably(inputs.path() / "p1", p1);
  fdpe::runtime::write_file_durably(inputs.path() / "p2", p2);
  const HelperRun run =
      run_helper(state.path(), inputs.path() / "p1", inputs.path() / "p2", "2:" + point, inputs.path() / "err");
  ASSERT_TRUE(WIFSIGNALED(run.status) && WTERMSIG(run.status) == SIGKILL)
      << point << ": status " << run.status << ", stderr: " << run.err;

  // What the crash left on disk.
  const std::vector<fs::path> tmps = temporaries_in(state.path());
  const std::size_t file2_size = 64 + p2.size();
  if (point == "after_rename") {
    EXPECT_TRUE(tmps.empty());
    EXPECT_TRUE(fs::exists(ckpt(state.path(), 1)));  // not yet pruned
    EXPECT_TRUE(fs::exists(ckpt(state.path(), 2)));
  } else {
    ASSERT_EQ(tmps.size(), 1u) << point;
    EXPECT_EQ(fs::file_size(tmps[0]), point == "mid_write" ? file2_size / 2 : file2_size);
    EXPECT_FALSE(fs::exists(ckpt(state.path(), 2)));
  }

  const StateDirLock lock(state.path());  // the dead holder's lock is gone
  CheckpointStore store(state.path());
  const LoadResult r = store.load_latest();
  ASSERT_TRUE(r.checkpoint) << point;
  EXPECT_EQ(r.checkpoint->generation, expected_generation) << point;
  EXPECT_EQ(r.checkpoint->payload, expected_generation == 1 ? p1 : p2) << point;
  EXPECT_TRUE(r.rejected.empty()) << point << ": " << reasons(r);
  EXPECT_EQ(r.removed_temporaries.size(), tmps.size());
  EXPECT_TRUE(temporaries_in(state.path()).empty());

  // The restarted agent carries on.
  EXPECT_EQ(store.save(Bytes{7}), expected_generation + 1);
  const LoadResult after = store.load_latest();
  ASSERT_TRUE(after.checkpoint);
  EXPECT_EQ(after.checkpoint->payload, Bytes{7});
}

}  // namespace

TEST(CheckpointFaultHook, KilledMidWriteResumesFromPrevious) { expect_killed_at("mid_write", 1); }

TEST(CheckpointFaultHook, KilledBeforeRenameResumesFromPrevious) { expect_killed_at("before_rename", 1); }

TEST(CheckpointFaultHook, KilledAfterRenameResumesFromNew) { expect_killed_at("after_rename", 2); }

TEST(CheckpointFaultHook, HookOnLaterSaveHasNoEffect) {
  TempDir state, inputs;
  fdpe::runtime::write_file_durably(inputs.path() / "p1", std::string("one"));
  fdpe::runtime::write_file_durably(inputs.path() / "p2", std::string("two"));
  const HelperRun run =
      run_helper(state.path(), inputs.path() / "p1", inputs.path() / "p2", "3:mid_write", inputs.path() / "err");
  ASSERT_TRUE(WIFEXITED(run.status)) << run.status;
  EXPECT_EQ(WEXITSTATUS(run.status), 0) << run.err;
  const LoadResult r = CheckpointStore(state.path()).load_latest();
  ASSERT_TRUE(r.checkpoint);
  EXPECT_EQ(r.checkpoint->generation, 2u);
  EXPECT_EQ(r.checkpoint->payload, (Bytes{'t', 'w', 'o'}));
}

TEST(CheckpointFaultHook, MalformedValueIsRejectedNamingTheVariable) {
  for (const std::string bad : {"x", "mid_write", "0:mid_write", "-1:mid_write", "2:", "2:sideways", ":after_rename",
                                "2:mid_write:extra", "1 :mid_write"}) {
    TempDir state, inputs;
    fdpe::runtime::write_file_durably(inputs.path() / "p1", std::string("one"));
    fdpe::runtime::write_file_durably(inputs.path() / "p2", std::string("two"));
    const HelperRun run = run_helper(state.path(), inputs.path() / "p1", inputs.path() / "p2", bad, inputs.path() / "err");
    ASSERT_TRUE(WIFEXITED(run.status)) << bad;
    EXPECT_EQ(WEXITSTATUS(run.status), 3) << bad << ": " << run.err;
    EXPECT_NE(run.err.find(kKillHookVariable), std::string::npos) << run.err;
    EXPECT_FALSE(CheckpointStore(state.path()).load_latest().checkpoint) << bad;
  }
}
