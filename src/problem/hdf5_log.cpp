// The HDF5 log reader (problem/dataset.hpp): the Minari episode layout, read in a child process.
//
// Layout (docs/datasets.md): the root holds one group per episode, named episode_<n> (read in
// the order of n, not of the names: Minari's files list episode_10 before episode_2). Each holds
//   observations  (T+1) x state_dim   s_0 .. s_T (the last is s' of the last step)
//   actions       T x action_dim, or T
//   rewards       T
//   terminations  T   booleans (h5py writes an enum over int8; integers are accepted)
//   truncations   T
//   infos/<name>  T, or T+1 as Minari records them (the reset's info first: entry t+1 is step t's)
// Numbers of any HDF5 integer or float type are converted to double by the library (exactly,
// for float32 and for integers below 2^53).
#include <fcntl.h>
#include <hdf5.h>
#include <poll.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/problem/dataset.hpp"
#include "fdpe/runtime/subprocess.hpp"
#include "hdf5_log.hpp"

namespace fdpe::problem {

namespace {

// ---- the child: libhdf5, and a framed stream to the parent ------------------------------------

/// A message for the parent (one line); the child then exits 2.
struct Refusal {
  std::string message;
};

class Writer {
 public:
  explicit Writer(int fd) : fd_(fd) {}
  void bytes(const void* p, std::size_t n) {
    const char* c = static_cast<const char*>(p);
    while (n > 0) {
      const ssize_t w = ::write(fd_, c, n);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) ::_exit(3);  // the parent is gone
      c += w;
      n -= static_cast<std::size_t>(w);
    }
  }
  template <typename T>
  void put(const T& v) {
    bytes(&v, sizeof v);
  }
  void text(const std::string& s) {
    put(static_cast<std::uint32_t>(s.size()));
    bytes(s.data(), s.size());
  }

 private:
  int fd_;
};

/// Closes an HDF5 identifier at scope exit.
struct Id {
  hid_t id = -1;
  herr_t (*close)(hid_t) = nullptr;
  Id(hid_t i, herr_t (*c)(hid_t)) : id(i), close(c) {}
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
  ~Id() {
    if (id >= 0 && close) close(id);
  }
  explicit operator bool() const { return id >= 0; }
};

constexpr hsize_t kMaxValues = hsize_t{1} << 31;  // per dataset: beyond this a header is corrupt
constexpr std::uint64_t kCoreVfdBytes = std::uint64_t{512} << 20;


/// One opened dataset of an episode: its shape, and its values read in one call.
class Dataset {
 public:
  /// Opens `name` in `group` (a path such as infos/mu). A missing one is refused with `missing`
  /// (what it is for); the look-ups behind the messages run only when the open failed.
  Dataset(hid_t group, const char* name, bool allow_enum, const std::string& where, hid_t dxpl,
          const std::string& missing = "")
      : name_(name), where_(where), dxpl_(dxpl) {
    id_ = H5Dopen2(group, name, H5P_DEFAULT);
    if (id_ < 0) {
      if (!exists(group, name)) throw Refusal{where_ + ": has no dataset '" + name_ + "'" + missing};
      H5O_info_t info;
      if (H5Oget_info_by_name(group, name, &info, H5P_DEFAULT) >= 0 && info.type != H5O_TYPE_DATASET)
        refuse("is not a dataset (a group: a dict or tuple space? flatten it into one array)");
      refuse("cannot be opened (truncated or corrupted)");
    }
    type_ = H5Dget_type(id_);
    cls_ = type_ >= 0 ? H5Tget_class(type_) : H5T_NO_CLASS;
    if (!(cls_ == H5T_FLOAT || cls_ == H5T_INTEGER || (allow_enum && cls_ == H5T_ENUM)))
      refuse("holds no numbers (HDF5 type class " + std::to_string(static_cast<int>(cls_)) + ")");
    const hid_t space = H5Dget_space(id_);
    const int rank = space >= 0 ? H5Sget_simple_extent_ndims(space) : -1;
    hsize_t dims[2] = {0, 1};
    const bool ok = rank >= 1 && rank <= 2 && H5Sget_simple_extent_dims(space, dims, nullptr) >= 0;
    if (space >= 0) H5Sclose(space);
    if (!ok) refuse("has rank " + std::to_string(rank) + ", expected 1 or 2");
    rows = dims[0];
    cols = rank == 2 ? dims[1] : 1;
    if (rows > kMaxValues || cols > kMaxValues || rows * cols > kMaxValues)
      refuse("claims " + std::to_string(rows) + " x " + std::to_string(cols) + " values: the file is corrupted");
  }
  Dataset(const Dataset&) = delete;
  Dataset& operator=(const Dataset&) = delete;
  ~Dataset() {
    if (type_ >= 0) H5Tclose(type_);
    if (id_ >= 0) H5Dclose(id_);
  }
  /// All values as doubles (the library converts integers and float32 exactly).
  std::vector<double> doubles() { return read<double>(H5T_NATIVE_DOUBLE); }
  /// 0/1 flags: an enum of one byte (h5py's booleans) is read as it is stored, with no
  /// conversion (HDF5 would allocate and clear a 1 MB conversion buffer per read); integers are
  /// converted.
  std::vector<std::uint8_t> flags() {
    if (cls_ == H5T_ENUM && H5Tget_size(type_) == 1) {
      const hid_t native = H5Tget_native_type(type_, H5T_DIR_ASCEND);
      auto v = read<std::uint8_t>(native);
      H5Tclose(native);
      return v;
    }
    return read<std::uint8_t>(H5T_NATIVE_UINT8);
  }
  hsize_t rows = 0, cols = 1;

  [[noreturn]] void refuse(const std::string& what) const { throw Refusal{where_ + ": " + name_ + " " + what}; }

 private:
  /// Whether every link of the path exists (H5Lexists wants each parent to exist).
  static bool exists(hid_t group, const std::string& path) {
    for (std::size_t at = path.find('/'); ; at = path.find('/', at + 1)) {
      if (H5Lexists(group, path.substr(0, at).c_str(), H5P_DEFAULT) <= 0) return false;
      if (at == std::string::npos) return true;
    }
  }
  template <typename T>
  std::vector<T> read(hid_t mem_type) {
    std::vector<T> v(static_cast<std::size_t>(rows * cols));
    const herr_t rc = v.empty() ? 0 : H5Dread(id_, mem_type, H5S_ALL, H5S_ALL, dxpl_, v.data());
    if (rc < 0) refuse("cannot be read (truncated or corrupted data)");
    return v;
  }
  std::string name_, where_;
  hid_t dxpl_;
  hid_t id_ = -1, type_ = -1;
  H5T_class_t cls_ = H5T_NO_CLASS;
};

herr_t collect_link(hid_t, const char* name, const H5L_info_t*, void* out) {
  static_cast<std::vector<std::string>*>(out)->emplace_back(name);
  return 0;
}

/// The episodes of the root group: episode_<n>, by n.
std::vector<std::pair<long long, std::string>> episodes_of(hid_t file) {
  std::vector<std::string> names;
  hsize_t idx = 0;
  if (H5Literate(file, H5_INDEX_NAME, H5_ITER_INC, &idx, collect_link, &names) < 0)
    throw Refusal{"cannot list the root group (truncated or corrupted file)"};
  std::vector<std::pair<long long, std::string>> eps;
  for (auto& n : names) {
    if (n.rfind("episode_", 0) != 0 || n.size() == 8) continue;
    long long id = 0;
    bool digits = true;
    for (std::size_t i = 8; i < n.size() && digits; ++i) digits = n[i] >= '0' && n[i] <= '9';
    if (!digits || n.size() > 26) continue;
    id = std::stoll(n.substr(8));
    eps.emplace_back(id, std::move(n));
  }
  std::sort(eps.begin(), eps.end());
  return eps;
}

int child_main(const Hdf5Request& rq, int fd) {
  Writer w(fd);
  try {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    if (H5Fis_hdf5(rq.path.c_str()) <= 0) throw Refusal{"is not an HDF5 file (or it is truncated)"};
    // A file of up to kCoreVfdBytes is read into the child's memory at once (the core driver):
    // HDF5's per-dataset reads then cost no system call (a third faster with 100-step episodes).
    Id fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
    struct stat st {};
    if (::stat(rq.path.c_str(), &st) == 0 && static_cast<std::uint64_t>(st.st_size) <= kCoreVfdBytes)
      H5Pset_fapl_core(fapl.id, 1 << 20, 0);
    Id file(H5Fopen(rq.path.c_str(), H5F_ACC_RDONLY, fapl.id), H5Fclose);
    if (!file) throw Refusal{"cannot be opened as HDF5 (truncated or corrupted)"};
    const auto eps = episodes_of(file.id);
    // One transfer list for every read, with a type-conversion buffer sized for an episode (the
    // default, 1 MB, is allocated and cleared by every converting read).
    Id dxpl(H5Pcreate(H5P_DATASET_XFER), H5Pclose);
    H5Pset_buffer(dxpl.id, 1 << 16, nullptr, nullptr);
    if (eps.empty()) throw Refusal{"holds no episode_<n> groups: not the Minari episode layout (docs/datasets.md)"};
    for (const auto& [num, name] : eps) {
      Id g(H5Gopen2(file.id, name.c_str(), H5P_DEFAULT), H5Gclose);
      if (!g) throw Refusal{name + ": is not a group"};
      Dataset rw(g.id, "rewards", false, name, dxpl.id);
      if (rw.cols != 1) rw.refuse("must be one value per step, got " + std::to_string(rw.cols) + " columns");
      const hsize_t T = rw.rows;
      Dataset ob(g.id, "observations", false, name, dxpl.id);
      if (ob.rows != T + 1)
        ob.refuse("has " + std::to_string(ob.rows) + " rows for " + std::to_string(T) +
                  " rewards: the Minari layout stores T + 1 (the last is s' of the last step)");
      if (static_cast<int>(ob.cols) != rq.state_dim)
        ob.refuse("has " + std::to_string(ob.cols) + " columns, scenario.dataset.state_dim is " + std::to_string(rq.state_dim));
      // Actions are read when present (the digest covers them), required by a target policy.
      std::optional<Dataset> ac;
      int ad = 0;
      if (rq.action_dim > 0 || H5Lexists(g.id, "actions", H5P_DEFAULT) > 0) {
        ac.emplace(g.id, "actions", false, name, dxpl.id, " (the target policy reads them)");
        if (ac->rows != T) ac->refuse("has " + std::to_string(ac->rows) + " rows for " + std::to_string(T) + " steps");
        ad = static_cast<int>(ac->cols);
        if (rq.action_dim > 0 && ad != rq.action_dim)
          ac->refuse("has " + std::to_string(ad) + " columns, scenario.dataset.action_dim is " + std::to_string(rq.action_dim));
      }
      Dataset te(g.id, "terminations", true, name, dxpl.id);
      Dataset tr(g.id, "truncations", true, name, dxpl.id);
      for (const Dataset* f : {&te, &tr})
        if (f->rows != T || f->cols != 1)
          f->refuse("has " + std::to_string(f->rows) + " values for " + std::to_string(T) + " steps");
      std::vector<std::unique_ptr<Dataset>> infos;
      for (std::size_t i = 0; i < rq.infos.size(); ++i) {
        const std::string path = "infos/" + rq.infos[i];
        infos.push_back(std::make_unique<Dataset>(g.id, path.c_str(), false, name, dxpl.id,
                                                  " (scenario.dataset." + rq.info_keys[i] + ")"));
        const Dataset& s = *infos.back();
        if ((s.rows != T && s.rows != T + 1) || s.cols != 1)
          s.refuse("has " + std::to_string(s.rows) + " values for " + std::to_string(T) +
                   " steps: expected T, or T + 1 with the reset's info first");
      }
      const auto obs = ob.doubles();
      const auto act = ac ? ac->doubles() : std::vector<double>();
      const auto rew = rw.doubles();
      const auto term = te.flags();
      const auto trunc = tr.flags();
      w.put('E');
      w.text(name);
      w.put(static_cast<std::uint64_t>(T));
      w.put(static_cast<std::uint32_t>(ad));
      w.bytes(obs.data(), obs.size() * sizeof(double));
      w.bytes(act.data(), act.size() * sizeof(double));
      w.bytes(rew.data(), rew.size() * sizeof(double));
      w.bytes(term.data(), term.size());
      w.bytes(trunc.data(), trunc.size());
      for (auto& d : infos) {
        const auto v = d->doubles();
        const std::size_t skip = d->rows == T + 1 ? 1 : 0;  // Minari: entry t + 1 is step t's
        w.bytes(v.data() + skip, static_cast<std::size_t>(T) * sizeof(double));
      }
    }
    w.put('D');
    return 0;
  } catch (const Refusal& r) {
    w.put('X');
    w.text(r.message);
    return 2;
  }
}

// ---- the parent: read the stream, with a silence limit -----------------------------------------

class Reader {
 public:
  Reader(int fd, std::string file) : fd_(fd), file_(std::move(file)) {}
  void bytes(void* p, std::size_t n) {
    char* c = static_cast<char*>(p);
    while (n > 0) {
      pollfd pf{fd_, POLLIN, 0};
      const int pr = ::poll(&pf, 1, static_cast<int>(kHdf5SilenceS * 1000));
      if (pr < 0 && errno == EINTR) continue;
      if (pr == 0)
        throw DatasetError(file_ + ": the HDF5 reader sent nothing for " + std::to_string(static_cast<int>(kHdf5SilenceS)) +
                           " s: libhdf5 hangs on this file (corrupted?)");
      const ssize_t r = ::read(fd_, c, n);
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) throw Eof{};
      c += r;
      n -= static_cast<std::size_t>(r);
    }
  }
  template <typename T>
  T get() {
    T v;
    bytes(&v, sizeof v);
    return v;
  }
  std::string text() {
    const auto n = get<std::uint32_t>();
    if (n > (1u << 20)) throw Eof{};
    std::string s(n, '\0');
    bytes(s.data(), n);
    return s;
  }
  template <typename T>
  void append(std::vector<T>& v, std::size_t n) {
    const std::size_t at = v.size();
    v.resize(at + n);
    bytes(v.data() + at, n * sizeof(T));
  }
  struct Eof {};

 private:
  int fd_;
  std::string file_;
};

}  // namespace

AgentLog read_hdf5_log(const Hdf5Request& rq) {
  int p[2];
  if (::pipe2(p, O_CLOEXEC) != 0) throw DatasetError(rq.path + ": cannot start the HDF5 reader (" + std::strerror(errno) + ")");
  runtime::Subprocess child = runtime::Subprocess::fork_call("the HDF5 reader of " + rq.path, [&]() {
    ::close(p[0]);
    return child_main(rq, p[1]);
  });
  ::close(p[1]);
  struct Close {
    int fd;
    ~Close() { ::close(fd); }
  } close_read{p[0]};

  AgentLog log;
  core::LoggedData& d = log.data;
  d.agent = rq.agent;
  d.state_dim = rq.state_dim;
  log.origin.file = rq.path;
  std::vector<std::vector<double>*> infos;
  for (const auto& key : rq.info_keys) {
    if (key == "behaviour_prob") infos.push_back(&d.behaviour_prob);
    else if (key == "target_prob") infos.push_back(&d.target_prob);
    else if (key == "log_ratio") infos.push_back(&d.log_ratio);
    else infos.push_back(&d.xi);
  }
  Reader r(p[0], rq.path);
  std::string refusal;
  bool done = false;
  std::vector<double> obs;
  try {
    while (!done) {
      const char kind = r.get<char>();
      if (kind == 'D') {
        done = true;
      } else if (kind == 'X') {
        refusal = r.text();
        done = true;
      } else if (kind == 'E') {
        const std::string name = r.text();
        const auto T = static_cast<std::size_t>(r.get<std::uint64_t>());
        const auto ad = static_cast<int>(r.get<std::uint32_t>());
        if (log.episodes == 0) d.action_dim = ad;
        if (ad != d.action_dim)
          throw DatasetError(rq.path + ": " + name + ": actions has " + std::to_string(ad) + " columns, earlier episodes " +
                             std::to_string(d.action_dim));
        const std::size_t sd = static_cast<std::size_t>(rq.state_dim);
        log.origin.episodes.push_back({name, d.rewards.size()});
        obs.clear();
        r.append(obs, (T + 1) * sd);
        d.states.insert(d.states.end(), obs.begin(), obs.end() - static_cast<std::ptrdiff_t>(sd));
        d.next_states.insert(d.next_states.end(), obs.begin() + static_cast<std::ptrdiff_t>(sd), obs.end());
        r.append(d.actions, T * static_cast<std::size_t>(ad));
        r.append(d.rewards, T);
        r.append(d.terminal, T);
        r.append(d.truncated, T);
        for (auto* v : infos) r.append(*v, T);
        ++log.episodes;
      } else {
        throw Reader::Eof{};
      }
    }
  } catch (const Reader::Eof&) {
    // The child died mid-stream: its exit status says how (below).
  } catch (const DatasetError&) {
    child.stop(1.0);
    throw;
  }
  const std::optional<int> code = child.wait_for(done ? 30.0 : 5.0);
  if (!code) {
    child.stop(1.0);
    throw DatasetError(rq.path + ": the HDF5 reader did not exit: libhdf5 hangs on this file (corrupted?)");
  }
  if (!refusal.empty()) throw DatasetError(rq.path + ": " + refusal);
  if (child.signalled())
    throw DatasetError(rq.path + ": libhdf5 crashed reading this file (signal " + std::to_string(*code - 128) +
                       "): it is corrupted or not an HDF5 file FDPE can read");
  if (!done || *code != 0)
    throw DatasetError(rq.path + ": the HDF5 reader failed (exit " + std::to_string(*code) + "): the file is truncated or corrupted");
  if (d.rewards.empty()) throw DatasetError(rq.path + ": its episodes hold no steps");
  return log;
}

}  // namespace fdpe::problem
