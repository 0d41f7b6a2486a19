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
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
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

struct Shape {
  int rank = 0;
  hsize_t rows = 0, cols = 1;
};

class EpisodeReader {
 public:
  EpisodeReader(hid_t group, std::string where) : g_(group), where_(std::move(where)) {}

  bool has(const char* name) const { return H5Lexists(g_, name, H5P_DEFAULT) > 0; }

  Shape shape(const char* name, bool allow_enum) {
    if (!has(name)) refuse("has no dataset '" + std::string(name) + "'");
    H5O_info_t info;
    if (H5Oget_info_by_name(g_, name, &info, H5P_DEFAULT) < 0 || info.type != H5O_TYPE_DATASET)
      refuse(std::string(name) + " is not a dataset (a group: a dict or tuple space? flatten it into one array)");
    Id d(H5Dopen2(g_, name, H5P_DEFAULT), H5Dclose);
    if (!d) refuse("cannot open dataset " + std::string(name));
    Id type(H5Dget_type(d.id), H5Tclose);
    const H5T_class_t cls = type ? H5Tget_class(type.id) : H5T_NO_CLASS;
    if (!(cls == H5T_FLOAT || cls == H5T_INTEGER || (allow_enum && cls == H5T_ENUM)))
      refuse(std::string(name) + " holds no numbers (HDF5 type class " + std::to_string(static_cast<int>(cls)) + ")");
    Id space(H5Dget_space(d.id), H5Sclose);
    const int rank = space ? H5Sget_simple_extent_ndims(space.id) : -1;
    if (rank < 1 || rank > 2) refuse(std::string(name) + " has rank " + std::to_string(rank) + ", expected 1 or 2");
    hsize_t dims[2] = {0, 1};
    if (H5Sget_simple_extent_dims(space.id, dims, nullptr) < 0) refuse("cannot read the shape of " + std::string(name));
    Shape s;
    s.rank = rank;
    s.rows = dims[0];
    s.cols = rank == 2 ? dims[1] : 1;
    if (s.rows > kMaxValues || s.cols > kMaxValues || s.rows * s.cols > kMaxValues)
      refuse(std::string(name) + " claims " + std::to_string(s.rows) + " x " + std::to_string(s.cols) +
             " values: the file is corrupted");
    return s;
  }

  template <typename T>
  std::vector<T> read(const char* name, hid_t mem_type, std::size_t count) {
    std::vector<T> v(count);
    Id d(H5Dopen2(g_, name, H5P_DEFAULT), H5Dclose);
    if (!d || (count > 0 && H5Dread(d.id, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0))
      refuse("cannot read " + std::string(name) + " (truncated or corrupted data)");
    return v;
  }

  [[noreturn]] void refuse(const std::string& what) const { throw Refusal{where_ + ": " + what}; }

 private:
  hid_t g_;
  std::string where_;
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
    Id file(H5Fopen(rq.path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
    if (!file) throw Refusal{"cannot be opened as HDF5 (truncated or corrupted)"};
    const auto eps = episodes_of(file.id);
    if (eps.empty()) throw Refusal{"holds no episode_<n> groups: not the Minari episode layout (docs/datasets.md)"};
    for (const auto& [num, name] : eps) {
      Id g(H5Gopen2(file.id, name.c_str(), H5P_DEFAULT), H5Gclose);
      if (!g) throw Refusal{name + ": is not a group"};
      EpisodeReader ep(g.id, name);
      const Shape rw = ep.shape("rewards", false);
      if (rw.cols != 1) ep.refuse("rewards must be one value per step, got " + std::to_string(rw.cols) + " columns");
      const hsize_t T = rw.rows;
      const Shape ob = ep.shape("observations", false);
      if (ob.rows != T + 1)
        ep.refuse("observations has " + std::to_string(ob.rows) + " rows for " + std::to_string(T) +
                  " rewards: the Minari layout stores T + 1 (the last is s' of the last step)");
      if (static_cast<int>(ob.cols) != rq.state_dim)
        ep.refuse("observations has " + std::to_string(ob.cols) + " columns, scenario.dataset.state_dim is " +
                  std::to_string(rq.state_dim));
      int ad = 0;
      if (ep.has("actions")) {
        const Shape ac = ep.shape("actions", false);
        if (ac.rows != T) ep.refuse("actions has " + std::to_string(ac.rows) + " rows for " + std::to_string(T) + " steps");
        ad = static_cast<int>(ac.cols);
        if (rq.action_dim > 0 && ad != rq.action_dim)
          ep.refuse("actions has " + std::to_string(ad) + " columns, scenario.dataset.action_dim is " + std::to_string(rq.action_dim));
      } else if (rq.action_dim > 0) {
        ep.refuse("has no dataset 'actions' (the target policy reads them)");
      }
      for (const char* flag : {"terminations", "truncations"}) {
        const Shape f = ep.shape(flag, true);
        if (f.rows != T || f.cols != 1)
          ep.refuse(std::string(flag) + " has " + std::to_string(f.rows) + " values for " + std::to_string(T) + " steps");
      }
      std::vector<hsize_t> info_rows;
      for (const auto& n : rq.infos) {
        const std::string path = "infos/" + n;
        if (!ep.has("infos") || !ep.has(path.c_str()))
          ep.refuse("has no dataset '" + path + "' (scenario.dataset." + rq.info_keys[&n - rq.infos.data()] + ")");
        const Shape s = ep.shape(path.c_str(), false);
        if ((s.rows != T && s.rows != T + 1) || s.cols != 1)
          ep.refuse(path + " has " + std::to_string(s.rows) + " values for " + std::to_string(T) +
                    " steps: expected T, or T + 1 with the reset's info first");
        info_rows.push_back(s.rows);
      }
      const auto obs = ep.read<double>("observations", H5T_NATIVE_DOUBLE, static_cast<std::size_t>(ob.rows * ob.cols));
      const auto act = ad > 0 ? ep.read<double>("actions", H5T_NATIVE_DOUBLE, static_cast<std::size_t>(T) * static_cast<std::size_t>(ad))
                              : std::vector<double>();
      const auto rew = ep.read<double>("rewards", H5T_NATIVE_DOUBLE, static_cast<std::size_t>(T));
      const auto term = ep.read<std::uint8_t>("terminations", H5T_NATIVE_UINT8, static_cast<std::size_t>(T));
      const auto trunc = ep.read<std::uint8_t>("truncations", H5T_NATIVE_UINT8, static_cast<std::size_t>(T));
      w.put('E');
      w.text(name);
      w.put(static_cast<std::uint64_t>(T));
      w.put(static_cast<std::uint32_t>(ad));
      w.bytes(obs.data(), obs.size() * sizeof(double));
      w.bytes(act.data(), act.size() * sizeof(double));
      w.bytes(rew.data(), rew.size() * sizeof(double));
      w.bytes(term.data(), term.size());
      w.bytes(trunc.data(), trunc.size());
      for (std::size_t i = 0; i < rq.infos.size(); ++i) {
        const std::string path = "infos/" + rq.infos[i];
        const auto v = ep.read<double>(path.c_str(), H5T_NATIVE_DOUBLE, static_cast<std::size_t>(info_rows[i]));
        const std::size_t skip = info_rows[i] == T + 1 ? 1 : 0;  // Minari: entry t + 1 is step t's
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
