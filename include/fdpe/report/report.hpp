#pragma once
// The results folder shared by fdpe-sim and the DDS swarm launcher: learning curves, final
// iterates (as text and as IEEE-754 hex), a JSON summary, the paper's Figure 1 and a plain-text
// export of the dataset that outside tools can use to check our numbers. File formats are
// documented in docs/outputs.md.
//
// Errors: every writer throws std::runtime_error with a one-line message naming the path on any
// I/O failure (cannot create a directory, open, write or close a file). plot_figure1 never
// throws: a missing or failing gnuplot is reported through its return value.
//
// Thread safety: the functions share no state; concurrent calls are safe when they write to
// different paths.
#include <Eigen/Dense>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "fdpe/config/config.hpp"
#include "fdpe/core/auv_lqr.hpp"
#include "fdpe/core/topology.hpp"
#include "fdpe/problem/scenario.hpp"
#include "fdpe/problem/results.hpp"

namespace fdpe::report {

/// Everything the summary and the figure need besides the runs. The simulator fills it from its
/// Scenario with make_report_context(); the DDS launcher, which may not hold a Scenario, fills the
/// fields it has by hand. Only `cfg` is required; every other field may be left empty and the
/// corresponding part of the output is then omitted (JSON null, or no dataset export).
struct ReportContext {
  /// The configuration of the run (required; must outlive the context).
  const config::Config* cfg = nullptr;
  /// Optional full scenario: the dataset export (write_results skips dataset/ without it) and
  /// summary.json's finite_mdp block. Must outlive the context.
  const problem::Scenario* scenario = nullptr;
  /// References: true parameters theta_o and the empirical saddle point (eq. 36). Empty = unknown.
  Eigen::VectorXd theta_o;
  Eigen::VectorXd theta_emp;
  Eigen::VectorXd omega_emp;
  /// LQR facts (gains, closed-loop eigenvalue, residuals) for the summary.
  std::optional<core::LqrSolution> lqr;
  /// The graph, for the summary and panel (a) of the figure. Without positions the nodes are
  /// drawn on a circle.
  std::optional<core::Graph> graph;
  /// Per-agent importance diagnostics (empty = not available).
  std::vector<core::ImportanceDiagnostics> importance;
  /// Iterations per epoch J; 0 = derive it as scenario.auv.samples / algorithm.minibatch.
  int J = 0;
  /// Anything else the caller wants recorded; stored under "extra" in summary.json (null = omitted).
  nlohmann::json extra = nullptr;
};

/// A context with every field taken from an in-process scenario (which must outlive it).
ReportContext make_report_context(const config::Config& cfg, const problem::Scenario& sc);

/// Writes `epoch,sq_error,sq_emp_error,disagreement`, one row per EpochMetrics of r.curve, doubles
/// as %.17g (they parse back to the same bits). Throws std::runtime_error naming the path.
void write_curve_csv(const std::filesystem::path& path, const problem::RunResult& r);

/// Writes `algorithm,agent,theta_0..theta_{M-1},hex_0..hex_{M-1}`: one row per run and agent, in
/// the order given; theta as %.17g and hex as the 16 lowercase hex digits of the IEEE-754 bit
/// pattern. M is taken from the first non-empty final_theta; a run whose thetas have another size
/// throws std::invalid_argument. Throws std::runtime_error naming the path on I/O failure.
void write_final_thetas_csv(const std::filesystem::path& path, const std::vector<problem::RunResult>& runs);

/// The summary as JSON (the contents of summary.json; see docs/outputs.md). Requires ctx.cfg.
/// `curve_files`, when given, has one relative path per run and is recorded as runs[i].curve_file.
nlohmann::json summary_json(const ReportContext& ctx, const std::vector<problem::RunResult>& runs,
                            const std::vector<std::string>& curve_files = {});

/// Writes summary_json(ctx, runs, curve_files) to path, indented. Throws std::runtime_error.
void write_summary_json(const std::filesystem::path& path, const ReportContext& ctx,
                        const std::vector<problem::RunResult>& runs, const std::vector<std::string>& curve_files = {});

/// Writes dir/dataset/: transitions.csv, features.csv, behaviour.csv, topology.csv,
/// positions.csv (generated graphs only), combination_matrix.csv and meta.json. Creates the
/// directories. Returns the files written. Throws std::runtime_error naming the path.
std::vector<std::filesystem::path> export_dataset(const std::filesystem::path& dir, const config::Config& cfg,
                                                  const problem::Scenario& sc);

/// Options of plot_figure1.
struct PlotOptions {
  std::string gnuplot = "gnuplot";  ///< executable, looked up on PATH when it has no '/'
  int width = 1800, height = 640;   ///< pixels
};

/// Writes dir/figure1.png, the paper's Figure 1: (a) the topology, (b) mean_k ||theta_k -
/// theta_o||^2 and (c) mean_k ||theta_k - theta_emp||^2 against the epoch on log axes, one curve
/// per run (fast diffusion blue, GTD2 orange, ALG2 red), with the dotted level
/// ||theta_emp - theta_o||^2 in (c). Points that are non-finite or <= 0 are left out, so a run
/// that diverged shows its curve up to divergence. Also leaves figure1.gp (the script),
/// figure1_*.dat (its data, named relative to dir, so `cd dir && gnuplot figure1.gp` redraws it)
/// and figure1.log (gnuplot's output) in dir. Uses the pngcairo terminal when gnuplot has it,
/// else png. Blocks until gnuplot exits.
/// Returns false with *message set (when message is not null) when gnuplot is missing or fails;
/// never throws.
bool plot_figure1(const std::filesystem::path& dir, const ReportContext& ctx, const std::vector<problem::RunResult>& runs,
                  std::string* message = nullptr, const PlotOptions& opts = {});

/// Writes the whole results folder: creates dir, then curves/<run>.csv per run, final_theta.csv,
/// summary.json, figure1.png (when cfg.output.plot) and dataset/ (when cfg.output.export_dataset
/// and ctx.scenario is set). Returns the files written (figure1.png only if the plot succeeded).
/// A plot failure does not throw: its message goes to *plot_error (cleared on success or when no
/// plot was asked for). Run names become file names with characters outside [A-Za-z0-9._-]
/// replaced by '_' (and a numeric suffix when two names collide). Throws std::runtime_error on
/// I/O failure.
std::vector<std::filesystem::path> write_results(const std::filesystem::path& dir, const ReportContext& ctx,
                                                 const std::vector<problem::RunResult>& runs,
                                                 std::string* plot_error = nullptr);

/// The 16 lowercase hex digits of the bit pattern of v.
std::string double_hex(double v);
/// Inverse of double_hex; throws std::invalid_argument on malformed input.
double double_from_hex(const std::string& hex);
/// v printed with %.17g.
std::string format_double(double v);

/// fdpe-sim's lone-agent comparison (output.alone): the network's run and each agent's run on
/// its own data (sim::run_alone), agent k's at position k.
struct AloneComparison {
  const problem::RunResult* network = nullptr;
  std::vector<problem::RunResult> alone;
  std::vector<double> step_scale;  ///< the factor each lone run used (sim::run_alone)
  /// False for logged data (no theta_o): alone.png then draws ||theta - theta_emp||^2, the
  /// distance to the network's solution from every agent's data.
  bool against_theta_o = true;
};
/// One agent's row: its data's reach (finite_mdp only, else -1), its own A_k and C_k, and the
/// final squared distance to theta_o of its lone theta and of its theta in the network.
struct AloneRow {
  int agent = 0;
  int states_seen = -1, features_seen = -1;
  core::Conditioning conditioning;
  bool diverged = false;
  double step_scale = 1.0;  ///< the factor of the lone run's steps (sim::run_alone)
  double alone_sq_error = NAN, alone_sq_emp_error = NAN, network_sq_error = NAN;
  /// ||theta_k - theta_o||^2 of its own regularised problem's solution (core::solve_saddle_point_pinv)
  double own_solution_sq_error = NAN;
};
std::vector<AloneRow> alone_rows(const problem::Scenario& sc, const config::Config& cfg, const AloneComparison& c);
/// alone.csv: one row per agent (docs/outputs.md); cond_C, cond_A are max/min (inf if singular).
void write_alone_csv(const std::filesystem::path& path, const std::vector<AloneRow>& rows);
/// The rows for summary.json ("extra": {"alone": [...]}), non-finite values as null.
nlohmann::json alone_json(const std::vector<AloneRow>& rows);
/// dir/alone.png (and alone.gp, alone_*.dat, alone.log): ||theta - theta_o||^2 (or
/// ||theta - theta_emp||^2, see AloneComparison) per epoch of the network (mean over agents)
/// and of each agent alone, log y. Returns false with one line in
/// *message when gnuplot fails; never throws.
bool plot_alone(const std::filesystem::path& dir, const AloneComparison& c, const std::string& title,
                std::string* message, const PlotOptions& opts = {});

}  // namespace fdpe::report
