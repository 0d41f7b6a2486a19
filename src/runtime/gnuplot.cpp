#include "fdpe/runtime/gnuplot.hpp"

#include <signal.h>

#include <cstdio>
#include <fstream>
#include <iterator>
#include <optional>
#include <system_error>

#include "fdpe/runtime/subprocess.hpp"

namespace fdpe::runtime {

std::string file_tail(const std::filesystem::path& file, std::size_t max_chars) {
  std::ifstream in(file);
  std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (s.size() > max_chars) s = s.substr(s.size() - max_chars);  // the end holds the error
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

std::string run_gnuplot(const std::string& exe, const std::vector<std::string>& pre_args,
                        const std::filesystem::path& script, const std::filesystem::path& log, double timeout_s) {
  try {
    SpawnOptions so;
    so.argv = {exe};
    so.argv.insert(so.argv.end(), pre_args.begin(), pre_args.end());
    so.argv.push_back(script.string());
    so.search_path = true;
    so.stdout_path = log.string();
    so.stderr_to_stdout = true;
    std::optional<Subprocess> child;
    try {
      child.emplace(Subprocess::spawn(so));
    } catch (const std::system_error& e) {
      if (e.code() == std::errc::no_such_file_or_directory)
        return "gnuplot not found on PATH (install gnuplot-nox): cannot run '" + exe + "'";
      return e.what();
    }
    // A figure takes about a second; a gnuplot that hangs (e.g. a broken terminal driver) must
    // not hold anything hostage: kill it after timeout_s and say so.
    const std::optional<int> code = child->wait_for(timeout_s);
    char limit[32];
    std::snprintf(limit, sizeof limit, "%g", timeout_s);
    if (!code) {
      child->signal(SIGKILL);
      child->wait();
      return std::string("gnuplot did not finish within ") + limit + " s and was killed (see " + log.string() + ")";
    }
    if (*code == 0) return {};
    // posix_spawnp may report a missing executable through the child's exit status 127.
    if (*code == 127 && !child->signalled())
      return "gnuplot not found on PATH (install gnuplot-nox): cannot run '" + exe + "'";
    const std::string what = child->signalled() ? "was killed by signal " + std::to_string(*code - 128)
                                                : "exited with status " + std::to_string(*code);
    const std::string tail = file_tail(log, 400);
    return "gnuplot " + what + (tail.empty() ? std::string() : ": " + tail) + " (see " + log.string() + ")";
  } catch (const std::exception& e) {
    return e.what();
  }
}

}  // namespace fdpe::runtime
