// What cooperation adds (output.alone): each agent's run on its own data next to the network's.
#include <cmath>
#include <sstream>
#include <string>
#include <system_error>

#include "fdpe/report/report.hpp"
#include "fdpe/runtime/gnuplot.hpp"
#include "io.hpp"

namespace fdpe::report {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::vector<AloneRow> alone_rows(const sim::Scenario& sc, const config::Config& cfg, const AloneComparison& c) {
  std::vector<AloneRow> rows;
  for (std::size_t k = 0; k < c.alone.size(); ++k) {
    AloneRow r;
    r.agent = static_cast<int>(k);
    if (k < sc.lone.size()) {
      r.conditioning = sc.lone[k].conditioning;
      r.states_seen = sc.lone[k].states_seen;
      r.features_seen = sc.lone[k].features_seen;
    }
    const core::Estimates own = core::local_estimates(*sc.agents[k].data, cfg.algorithm.U);
    if (k >= sc.lone.size()) r.conditioning = core::conditioning(own);
    r.own_solution_sq_error =
        (core::solve_saddle_point_pinv(own, cfg.algorithm.eta, sc.problem.theta_prior).theta - sc.theta_o).squaredNorm();
    r.step_scale = k < c.step_scale.size() ? c.step_scale[k] : sim::alone_step_scale(sc, static_cast<int>(k), cfg.algorithm.U);
    const sim::RunResult& a = c.alone[k];
    r.diverged = a.diverged;
    if (!a.final_theta.empty()) {
      r.alone_sq_error = (a.final_theta.front() - sc.theta_o).squaredNorm();
      r.alone_sq_emp_error = (a.final_theta.front() - sc.empirical.theta).squaredNorm();
    }
    if (c.network != nullptr && k < c.network->final_theta.size())
      r.network_sq_error = (c.network->final_theta[k] - sc.theta_o).squaredNorm();
    rows.push_back(r);
  }
  return rows;
}

namespace {
double ratio(double num, double den) { return den > 0 ? num / den : INFINITY; }
// gnuplot single-quoted string: '' for a quote, nothing else is special.
std::string gp_quote(const std::string& s) {
  std::string q = "'";
  for (char ch : s) q += ch == '\'' ? std::string("''") : std::string(1, ch);
  return q + "'";
}
}  // namespace

void write_alone_csv(const fs::path& path, const std::vector<AloneRow>& rows) {
  std::string out =
      "agent,states_seen,features_seen,rank_C,cond_C,cond_A,well_posed,own_solution_sq_error,step_scale,diverged,"
      "alone_sq_error,alone_sq_emp_error,network_sq_error\n";
  for (const auto& r : rows) {
    out += std::to_string(r.agent) + ',' + std::to_string(r.states_seen) + ',' + std::to_string(r.features_seen) + ',' +
           std::to_string(r.conditioning.rank_C) + ',';
    detail::append_double(out, ratio(r.conditioning.max_eig_C, r.conditioning.min_eig_C));
    out += ',';
    detail::append_double(out, ratio(r.conditioning.max_sv_A, r.conditioning.min_sv_A));
    out += std::string(",") + (r.conditioning.well_posed() ? "true" : "false") + ',';
    detail::append_double(out, r.own_solution_sq_error);
    out += ',';
    detail::append_double(out, r.step_scale);
    out += std::string(",") + (r.diverged ? "true" : "false") + ',';
    detail::append_double(out, r.alone_sq_error);
    out += ',';
    detail::append_double(out, r.alone_sq_emp_error);
    out += ',';
    detail::append_double(out, r.network_sq_error);
    out += '\n';
  }
  detail::write_file(path, out);
}

json alone_json(const std::vector<AloneRow>& rows) {
  json a = json::array();
  const auto finite_or_null = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  for (const auto& r : rows)
    a.push_back({{"agent", r.agent},
                 {"states_seen", r.states_seen},
                 {"features_seen", r.features_seen},
                 {"rank_C", r.conditioning.rank_C},
                 {"cond_C", finite_or_null(ratio(r.conditioning.max_eig_C, r.conditioning.min_eig_C))},
                 {"cond_A", finite_or_null(ratio(r.conditioning.max_sv_A, r.conditioning.min_sv_A))},
                 {"well_posed", r.conditioning.well_posed()},
                 {"own_solution_sq_error", finite_or_null(r.own_solution_sq_error)},
                 {"step_scale", r.step_scale},
                 {"diverged", r.diverged},
                 {"alone_sq_error", finite_or_null(r.alone_sq_error)},
                 {"alone_sq_emp_error", finite_or_null(r.alone_sq_emp_error)},
                 {"network_sq_error", finite_or_null(r.network_sq_error)}});
  return a;
}

bool plot_alone(const fs::path& out_dir, const AloneComparison& c, const std::string& title, std::string* message,
                const PlotOptions& opts) {
  auto fail = [&](const std::string& m) {
    if (message != nullptr) *message = "alone.png: " + m;
    return false;
  };
  try {
    const fs::path dir = fs::absolute(out_dir);
    detail::ensure_directory(dir);
    const auto series = [&](const fs::path& file, const sim::RunResult& r) {
      std::string out = "# epoch squared error to theta_o (" + r.name + ")\n";
      int points = 0;
      for (const auto& m : r.curve) {
        if (!std::isfinite(m.sq_error) || !(m.sq_error > 0.0)) continue;
        out += std::to_string(m.epoch) + ' ';
        detail::append_double(out, m.sq_error);
        out += '\n';
        ++points;
      }
      detail::write_file(file, out);
      return points;
    };
    std::ostringstream s;
    s << "# Generated by fdpe_report (plot_alone); re-run with  cd <results> && gnuplot alone.gp\n"
      << "set encoding utf8\n"
      << "if (strstrt(GPVAL_TERMINALS, 'pngcairo') > 0) {\n"
      << "  set terminal pngcairo size 1200,700 enhanced font 'Sans,12' linewidth 1.5\n"
      << "} else {\n"
      << "  set terminal png size 1200,700 enhanced\n"
      << "}\n"
      << "set output 'alone.png'\n"
      << "set title " << gp_quote(title) << " noenhanced\n"
      << "set xlabel 'epoch'\nset ylabel '||θ - θ°||^2'\nset logscale y\nset format y '10^{%L}'\n"
      << "set grid\nset key top right\n";
    std::string plot = "plot ";
    bool first = true;
    for (std::size_t k = 0; k < c.alone.size(); ++k) {
      const std::string f = "alone_agent" + std::to_string(k) + ".dat";
      if (series(dir / f, c.alone[k]) == 0) continue;
      plot += std::string(first ? "" : ", ") + "'" + f + "' using 1:2 with lines lc rgb '#999999' lw 0.8 " +
              (first ? "title 'each agent alone (its own data)'" : "notitle");
      first = false;
    }
    if (c.network != nullptr && series(dir / "alone_network.dat", *c.network) > 0) {
      plot += std::string(first ? "" : ", ") +
              "'alone_network.dat' using 1:2 with lines lc rgb '#1f77b4' lw 3 title 'the network (mean over agents)'";
      first = false;
    }
    if (first) return fail("no curve has a positive finite error to draw");
    s << plot << "\n";
    const fs::path script = dir / "alone.gp", png = dir / "alone.png";
    detail::write_file(script, s.str());
    std::error_code ec;
    fs::remove(png, ec);
    const std::string run = runtime::run_gnuplot(opts.gnuplot, {"-e", "cd " + gp_quote(dir.string())}, script,
                                                  dir / "alone.log", 120);
    if (!run.empty()) return fail(run);
    if (!fs::exists(png, ec) || fs::file_size(png, ec) == 0) return fail("gnuplot wrote no " + png.string());
    if (message != nullptr) message->clear();
    return true;
  } catch (const std::exception& e) {
    return fail(e.what());
  }
}

}  // namespace fdpe::report
