// make bench-load (docs/benchmarks.md, "Loading a robot's log"): how fast one agent loads 10^6
// logged transitions (episodes of 100 steps) from CSV and from HDF5 (the Minari layout), and
// how much memory the load takes at its peak against what the agent keeps afterwards.
//
// It writes the two files itself (into --dir): an AUV-like log, s = (y, z), one action, the
// reward, s', the terminal and truncated flags, mu and pi, every double as %.17g in the CSV.
// Each measurement runs in a fresh child process, so that its peak (VmHWM) is its own: the peak
// is reset after the child has started (/proc/self/clear_refs), the load runs, and the child
// reports the peak and the resident set with the loaded dataset still held, against its
// resident set before the load. Loads run --repeat times, interleaved (CSV, HDF5, CSV, ...),
// and the median is reported. Output: one JSON object per line (bench.py reads them).
//
// Bits: the CSV and the HDF5 file hold the same values, and both loads must give the same
// digest (checked: the benchmark fails otherwise).
#include <fcntl.h>
#include <malloc.h>
#include <hdf5.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/problem/dataset.hpp"
#include "fdpe/runtime/cli.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct Log {
  std::vector<double> s, a, r, s2, mu, pi;
  std::vector<std::uint8_t> term, trunc;
};

Log make_log(std::size_t n, int T) {
  Log L;
  std::mt19937_64 rng(2019);
  std::normal_distribution<double> nd;
  std::uniform_real_distribution<double> u(0.05, 0.95);
  double y = 0, z = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (i % static_cast<std::size_t>(T) == 0) y = 3 * nd(rng), z = 0;
    const double a = -8.3 * y - 5.8 * z + 0.05 * nd(rng);
    const double y2 = y + 0.1 * z, z2 = 0.98 * z + 0.05 * a;
    L.s.push_back(y), L.s.push_back(z);
    L.a.push_back(a);
    L.r.push_back(-y * y - 0.01 * a * a);
    L.s2.push_back(y2), L.s2.push_back(z2);
    const bool last = (i + 1) % static_cast<std::size_t>(T) == 0;
    L.term.push_back(last && (i / T) % 3 == 0);
    L.trunc.push_back(last && (i / T) % 3 != 0);
    L.mu.push_back(u(rng));
    L.pi.push_back(u(rng));
    y = y2, z = z2;
  }
  return L;
}

std::string g17(double v) {
  char b[32];
  const int k = std::snprintf(b, sizeof b, "%.17g", v);
  return std::string(b, static_cast<std::size_t>(k));
}

void write_csv(const fs::path& p, const Log& L) {
  std::string out = "y,z,a,reward,y2,z2,terminal,truncated,mu,pi\n";
  const std::size_t n = L.r.size();
  out.reserve(n * 200);
  for (std::size_t i = 0; i < n; ++i) {
    out += g17(L.s[2 * i]) + ',' + g17(L.s[2 * i + 1]) + ',' + g17(L.a[i]) + ',' + g17(L.r[i]) + ',' + g17(L.s2[2 * i]) +
           ',' + g17(L.s2[2 * i + 1]) + ',' + (L.term[i] ? '1' : '0') + ',' + (L.trunc[i] ? '1' : '0') + ',' + g17(L.mu[i]) +
           ',' + g17(L.pi[i]) + '\n';
  }
  std::ofstream(p, std::ios::binary) << out;
}

void dataset(hid_t g, const char* name, hid_t ftype, hid_t mtype, int rank, const hsize_t* dims, const void* data) {
  const hid_t sp = H5Screate_simple(rank, dims, nullptr);
  const hid_t d = H5Dcreate2(g, name, ftype, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  H5Dwrite(d, mtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, data);
  H5Dclose(d);
  H5Sclose(sp);
}

void write_h5(const fs::path& p, const Log& L, int T) {
  const hid_t f = H5Fcreate(p.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  const hid_t b = H5Tenum_create(H5T_NATIVE_INT8);
  const signed char no = 0, yes = 1;
  H5Tenum_insert(b, "FALSE", &no);
  H5Tenum_insert(b, "TRUE", &yes);
  const std::size_t n = L.r.size(), E = n / static_cast<std::size_t>(T);
  for (std::size_t e = 0; e < E; ++e) {
    const std::size_t o = e * static_cast<std::size_t>(T);
    const hid_t g = H5Gcreate2(f, ("episode_" + std::to_string(e)).c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    std::vector<double> obs(L.s.begin() + static_cast<std::ptrdiff_t>(2 * o), L.s.begin() + static_cast<std::ptrdiff_t>(2 * (o + T)));
    obs.push_back(L.s2[2 * (o + T - 1)]);
    obs.push_back(L.s2[2 * (o + T - 1) + 1]);
    const hsize_t od[2] = {static_cast<hsize_t>(T + 1), 2}, t1 = static_cast<hsize_t>(T), t2 = t1 + 1;
    dataset(g, "observations", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 2, od, obs.data());
    dataset(g, "actions", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &t1, L.a.data() + o);
    dataset(g, "rewards", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &t1, L.r.data() + o);
    std::vector<signed char> te(L.term.begin() + static_cast<std::ptrdiff_t>(o), L.term.begin() + static_cast<std::ptrdiff_t>(o + T));
    std::vector<signed char> tr(L.trunc.begin() + static_cast<std::ptrdiff_t>(o), L.trunc.begin() + static_cast<std::ptrdiff_t>(o + T));
    dataset(g, "terminations", b, b, 1, &t1, te.data());
    dataset(g, "truncations", b, b, 1, &t1, tr.data());
    const hid_t inf = H5Gcreate2(g, "infos", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    std::vector<double> mu = {std::nan("")}, pi = {std::nan("")};
    mu.insert(mu.end(), L.mu.begin() + static_cast<std::ptrdiff_t>(o), L.mu.begin() + static_cast<std::ptrdiff_t>(o + T));
    pi.insert(pi.end(), L.pi.begin() + static_cast<std::ptrdiff_t>(o), L.pi.begin() + static_cast<std::ptrdiff_t>(o + T));
    dataset(inf, "mu", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &t2, mu.data());
    dataset(inf, "pi", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, 1, &t2, pi.data());
    H5Gclose(inf);
    H5Gclose(g);
  }
  H5Tclose(b);
  H5Fclose(f);
}

std::string config_text(const fs::path& file, bool csv) {
  std::string t =
      "swarm: {agents: 1}\nscenario:\n  kind: dataset\n  features: {kind: quadratic}\n  dataset:\n    path: " + file.string() +
      "\n    behaviour_prob: mu\n    target_prob: pi\n    gamma: 0.99\n";
  if (csv)
    t += "    state: [y, z]\n    action: [a]\n    next_state: [y2, z2]\n    terminal: terminal\n    truncated: truncated\n";
  else
    t += "    state_dim: 2\n";
  return t + "algorithm: {iterations: 1000}\n";
}

long status_kb(const char* key) {
  std::ifstream f("/proc/self/status");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind(key, 0) == 0) return std::stol(line.substr(std::strlen(key)));
  return -1;
}

/// One load in a fresh child; its report as JSON.
json measure(const fdpe::config::Config& cfg, const std::string& format) {
  int p[2];
  if (::pipe(p) != 0) throw std::runtime_error("pipe");
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(p[0]);
    json out;
    try {
      std::ofstream("/proc/self/clear_refs") << "5";  // resets VmHWM to the current RSS
      const long before = status_kb("VmRSS:");
      const auto t0 = std::chrono::steady_clock::now();
      fdpe::problem::LoadedLog l = fdpe::problem::load_agent_log(cfg, 0);
      const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      ::malloc_trim(0);  // as the agent does after its load (runtime::release_freed_memory)
      const long after = status_kb("VmRSS:"), peak = status_kb("VmHWM:");
      out = {{"format", format},
             {"seconds", secs},
             {"transitions", l.data.size()},
             {"rss_before_kb", before},
             {"rss_after_kb", after},
             {"peak_kb", peak},
             {"digest", l.digest}};
    } catch (const std::exception& e) {
      out = {{"error", e.what()}};
    }
    const std::string s = out.dump();
    (void)!::write(p[1], s.data(), s.size());
    ::_exit(0);
  }
  ::close(p[1]);
  std::string s;
  char buf[4096];
  for (ssize_t n; (n = ::read(p[0], buf, sizeof buf)) > 0;) s.append(buf, static_cast<std::size_t>(n));
  ::close(p[0]);
  int st = 0;
  ::waitpid(pid, &st, 0);
  return json::parse(s);
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? NAN : v[v.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App cli{"bench_load: load 10^6 logged transitions from CSV and from HDF5, time and peak memory"};
  std::string dir = (fs::temp_directory_path() / "fdpe-bench-load").string();
  std::size_t n = 1000000;
  int T = 100, repeat = 5;
  cli.add_option("--dir", dir, "where the two files are written");
  cli.add_option("--transitions", n, "transitions in the log (default 10^6)");
  cli.add_option("--episode", T, "steps per episode (default 100)");
  cli.add_option("--repeat", repeat, "loads of each format, interleaved; the median is reported (default 5)");
  if (const auto rc = fdpe::runtime::parse_cli(cli, argc, argv)) return *rc;
  fs::create_directories(dir);
  const fs::path csv = fs::path(dir) / "log.csv", h5 = fs::path(dir) / "log.h5";
  {
    const Log L = make_log(n, T);
    write_csv(csv, L);
    write_h5(h5, L, T);
  }
  const auto cfg_csv = fdpe::config::parse_config(config_text(csv, true), "bench-csv.yaml");
  const auto cfg_h5 = fdpe::config::parse_config(config_text(h5, false), "bench-h5.yaml");
  const double csv_mb = static_cast<double>(fs::file_size(csv)) / 1e6, h5_mb = static_cast<double>(fs::file_size(h5)) / 1e6;
  std::vector<double> t_csv, t_h5, peak_csv, peak_h5, kept_csv, kept_h5;
  std::string digest_csv, digest_h5;
  for (int i = 0; i < repeat; ++i) {
    for (const bool is_csv : {true, false}) {
      const json r = measure(is_csv ? cfg_csv : cfg_h5, is_csv ? "csv" : "hdf5");
      if (r.contains("error")) {
        std::fprintf(stderr, "bench_load: %s\n", r["error"].get<std::string>().c_str());
        return 1;
      }
      std::printf("%s\n", r.dump().c_str());
      const double before = r["rss_before_kb"].get<double>();
      (is_csv ? t_csv : t_h5).push_back(r["seconds"].get<double>());
      (is_csv ? peak_csv : peak_h5).push_back((r["peak_kb"].get<double>() - before) * 1024.0 / static_cast<double>(n));
      (is_csv ? kept_csv : kept_h5).push_back((r["rss_after_kb"].get<double>() - before) * 1024.0 / static_cast<double>(n));
      (is_csv ? digest_csv : digest_h5) = r["digest"].get<std::string>();
    }
  }
  const double tc = median(t_csv), th = median(t_h5);
  json s = {{"summary", true},
            {"transitions", n},
            {"episode_steps", T},
            {"repeat", repeat},
            {"csv_mb", csv_mb},
            {"hdf5_mb", h5_mb},
            {"csv_seconds", tc},
            {"hdf5_seconds", th},
            {"csv_mb_per_s", csv_mb / tc},
            {"csv_transitions_per_s", static_cast<double>(n) / tc},
            {"hdf5_transitions_per_s", static_cast<double>(n) / th},
            {"hdf5_over_csv", tc / th},
            {"csv_peak_bytes_per_transition", median(peak_csv)},
            {"csv_kept_bytes_per_transition", median(kept_csv)},
            {"hdf5_peak_bytes_per_transition", median(peak_h5)},
            {"hdf5_kept_bytes_per_transition", median(kept_h5)},
            {"csv_peak_over_kept", median(peak_csv) / median(kept_csv)},
            {"hdf5_peak_over_kept", median(peak_h5) / median(kept_h5)},
            {"same_digest", digest_csv == digest_h5}};
  std::printf("%s\n", s.dump().c_str());
  if (digest_csv != digest_h5) {
    std::fprintf(stderr, "bench_load: the CSV and HDF5 loads give different data (digests %s, %s)\n", digest_csv.c_str(),
                 digest_h5.c_str());
    return 1;
  }
  return 0;
}
