#pragma once
// Runs gnuplot on a script: the one place FDPE starts it (Figure 1 of a results folder, and
// fdpe-monitor plot). stdin from /dev/null, stdout and stderr into a log file.
#include <filesystem>
#include <string>
#include <vector>

namespace fdpe::runtime {

/// Runs `exe [pre_args...] script`, looked up on PATH. Returns "" on success, else one line
/// saying what went wrong: "gnuplot not found on PATH (install gnuplot-nox): cannot run 'EXE'",
/// "gnuplot did not finish within T s and was killed (see LOG)", or "gnuplot exited with status
/// N: <the end of its log> (see LOG)". Never throws.
std::string run_gnuplot(const std::string& exe, const std::vector<std::string>& pre_args,
                        const std::filesystem::path& script, const std::filesystem::path& log, double timeout_s);

/// The last `max_chars` characters of a file on one line (newlines as spaces), "" if unreadable.
std::string file_tail(const std::filesystem::path& file, std::size_t max_chars);

}  // namespace fdpe::runtime
