#include "gnuplot_script.hpp"

#include <cmath>
#include <sstream>

#include "fdpe/runtime/gnuplot.hpp"
#include "io.hpp"

namespace fdpe::report::detail {

std::string gp_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) {
    if (c == '\'') q += '\'';
    q += c;
  }
  return q + "'";
}

std::string png_preamble(int width, int height, const std::string& png_name) {
  std::ostringstream s;
  s << "set encoding utf8\n"
    << "if (strstrt(GPVAL_TERMINALS, 'pngcairo') > 0) {\n"
    << "  set terminal pngcairo size " << width << "," << height << " enhanced font 'Sans,12' linewidth 1.5\n"
    << "} else {\n"
    << "  set terminal png size " << width << "," << height << " enhanced\n"
    << "}\n"
    << "set output " << gp_quote(png_name) << "\n";
  return s.str();
}

Series write_series(const std::filesystem::path& file, const problem::RunResult& r, double problem::EpochMetrics::*field) {
  Series s;
  s.file = file;
  std::string out = "# epoch value (" + r.name + ")\n";
  for (const auto& m : r.curve) {
    const double v = m.*field;
    if (!std::isfinite(v) || !(v > 0.0)) continue;
    out += std::to_string(m.epoch);
    out += ' ';
    append_double(out, v);
    out += '\n';
    ++s.points;
    s.last_epoch = static_cast<double>(m.epoch);
    s.last_value = v;
  }
  write_file(file, out);
  return s;
}

std::string run_gnuplot_in(const std::string& exe, const std::filesystem::path& dir, const std::filesystem::path& script,
                           const std::filesystem::path& log) {
  constexpr double kGnuplotTimeoutS = 120;
  return runtime::run_gnuplot(exe, {"-e", "cd " + gp_quote(dir)}, script, log, kGnuplotTimeoutS);
}

}  // namespace fdpe::report::detail
