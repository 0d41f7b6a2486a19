#pragma once
// Internal to fdpe_report: what its gnuplot figures (figure1.png, alone.png) share.
#include <filesystem>
#include <string>

#include "fdpe/problem/results.hpp"

namespace fdpe::report::detail {

/// gnuplot single-quoted string: no escapes except '' for a quote.
std::string gp_quote(const std::string& s);
inline std::string gp_quote(const std::filesystem::path& p) { return gp_quote(p.string()); }

/// The script's opening lines: UTF-8, the pngcairo terminal (png without it) of width x height
/// pixels, and `set output` to `png_name`.
std::string png_preamble(int width, int height, const std::string& png_name);

/// One curve's data file for a log axis: epoch/value pairs of `field`, only the values that are
/// finite and > 0.
struct Series {
  std::filesystem::path file;
  std::size_t points = 0;
  double last_epoch = 0.0, last_value = 0.0;
};
Series write_series(const std::filesystem::path& file, const problem::RunResult& r, double problem::EpochMetrics::*field);

/// Runs gnuplot in `dir` (the scripts name their files relative to the results folder, so the
/// folder stays relocatable). Returns "" on success, else what went wrong (runtime::run_gnuplot).
std::string run_gnuplot_in(const std::string& exe, const std::filesystem::path& dir, const std::filesystem::path& script,
                           const std::filesystem::path& log);

}  // namespace fdpe::report::detail
