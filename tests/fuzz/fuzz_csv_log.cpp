// Fuzzes the CSV log reader of scenario.kind: dataset (docs/fuzzing.md). An input is
//   u8 split, then the bytes of a CSV file
// The file is fed to a problem::CsvLogParser, told the file's size, in pieces chosen by `split`
// (so that the lines the parser carries from one feed() to the next are fuzzed too), with the
// fleet layout of fuzz_support.hpp (agent 1's rows of a fleet file, every role of the
// probabilities mode). A log that parses is converted as load_agent_log does it: log_digest,
// then core::to_local_dataset (quadratic features, gamma 0.9, pi / mu, discrete actions), and a
// SampleError is located with LogOrigin::where. The same file is then parsed and converted with
// the columns layout (features.csv: x_0..x_2, x_next_0..x_next_2, r, xi, agent 0's own file), and
// read by problem::read_csv_columns (fdpe-value's states, from a scratch file).
// Answers: the readers throw DatasetError, the conversion core::InvalidArgument (SampleError and
// others). Any other exception, a crash, a sanitizer report, or a result that breaks the
// readers' contract (sizes, line numbers, a sample index outside the log, a value of an accepted
// dataset that is not finite) is a finding.
// To read an artifact as a CSV file, drop its first byte: tail -c +2 crash-... > log.csv
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "fdpe/core/errors.hpp"
#include "fdpe/core/logged.hpp"
#include "fdpe/problem/dataset.hpp"
#include "fuzz_support.hpp"

namespace {

using namespace fdpe;

/// Larger files only take longer: the parser's work is linear in the bytes (libFuzzer keeps to
/// 4 KiB anyway unless told otherwise).
constexpr std::size_t kMaxInput = 64 * 1024;

void check(bool ok, const char* what) {
  if (ok) return;
  std::fprintf(stderr, "fuzz_csv_log: broken contract: %s\n", what);
  std::abort();
}

/// split & 0x80: pieces of (split & 0x7f) + 1 bytes. Else two pieces, cut at split/127 of the
/// file, with an empty feed() between them.
void feed(problem::CsvLogParser& p, std::uint8_t split, const char* file, std::size_t n) {
  if (split & 0x80) {
    const std::size_t piece = (split & 0x7fu) + 1u;
    for (std::size_t at = 0; at < n; at += piece) p.feed(file + at, std::min(piece, n - at));
    return;
  }
  const std::size_t cut = n * split / 127u;
  p.feed(file, cut);
  p.feed(file + cut, 0);
  p.feed(file + cut, n - cut);
}

/// Parses with `layout`, checks the log against the layout, converts it.
void parse_and_convert(const problem::CsvLayout& layout, const core::LogConversion& conv, std::uint8_t split,
                       const char* file, std::size_t n) {
  problem::CsvLogParser parser(layout, "fuzz.csv");
  if (n > 0) parser.expect_bytes(n);  // as read_csv_file does with the file's size
  problem::AgentLog parsed;
  try {
    feed(parser, split, file, n);
    parsed = parser.finish();
  } catch (const problem::DatasetError&) {
    return;
  }
  const core::LoggedData& d = parsed.data;
  const std::size_t N = d.size();
  const auto per_row = [N](const std::vector<std::string>& cols) { return N * cols.size(); };
  check(N > 0, "finish() returned a log without rows");
  check(d.agent == layout.agent, "the log's agent is not the layout's");
  check(d.states.size() == per_row(layout.state) && d.next_states.size() == per_row(layout.next_state) &&
            d.actions.size() == per_row(layout.action) && d.x.size() == per_row(layout.x) &&
            d.x_next.size() == per_row(layout.x_next),
        "a multi-column field has the wrong length");
  const auto column = [N](const std::string& name, std::size_t size) { return size == (name.empty() ? 0 : N); };
  check(column(layout.terminal, d.terminal.size()) && column(layout.truncated, d.truncated.size()) &&
            column(layout.behaviour_prob, d.behaviour_prob.size()) && column(layout.target_prob, d.target_prob.size()) &&
            column(layout.log_ratio, d.log_ratio.size()) && column(layout.xi, d.xi.size()),
        "a column has the wrong length");
  for (const auto* flags : {&d.terminal, &d.truncated})
    for (std::uint8_t f : *flags) check(f <= 1, "a flag other than 0 and 1");
  check(parsed.origin.lines.size() == N, "not one line number per row");
  for (std::size_t i = 0; i < N; ++i)
    check(parsed.origin.lines[i] >= 2 && (i == 0 || parsed.origin.lines[i] > parsed.origin.lines[i - 1]),
          "row line numbers are not increasing after the header");

  (void)problem::log_digest(d);
  core::ImportanceDiagnostics diag;
  core::LogSummary summary;
  try {
    const core::LocalDataset out = core::to_local_dataset(std::move(parsed.data), conv, &diag, &summary);
    check(static_cast<std::size_t>(out.size()) == N && out.M == 3 && summary.transitions == N,
          "the converted dataset has the wrong size");
    // What is accepted is finite in every term the algorithms form from it.
    for (const std::vector<double>* v : {&out.x, &out.x_next, &out.d, &out.r, &out.xi, &out.paired})
      check(std::all_of(v->begin(), v->end(), [](double x) { return std::isfinite(x); }),
            "an accepted dataset holds a value that is not finite");
  } catch (const core::SampleError& e) {
    check(e.sample() < N, "a SampleError names a sample outside the log");
    (void)parsed.origin.where(e.sample());
  } catch (const core::InvalidArgument&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 1 || size > kMaxInput) return 0;
  fuzz::quiet_logging();
  static const problem::CsvLayout fleet = fuzz::csv_fleet_layout();
  static const problem::CsvLayout columns = fuzz::csv_columns_layout();
  static const core::LogConversion fleet_conv = fuzz::csv_fleet_conversion();
  static const core::LogConversion columns_conv = fuzz::csv_columns_conversion();
  const std::uint8_t split = data[0];
  const char* file = reinterpret_cast<const char*>(data + 1);
  const std::size_t n = size - 1;
  parse_and_convert(fleet, fleet_conv, split, file, n);
  parse_and_convert(columns, columns_conv, split, file, n);

  static const std::filesystem::path path = fuzz::scratch_dir("fuzz-csv-log") / "states.csv";
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(file, static_cast<std::streamsize>(n));
  }
  try {
    const problem::CsvColumns c = problem::read_csv_columns(path.string(), fuzz::csv_value_columns());
    check(c.values.size() == c.rows() * fuzz::csv_value_columns().size(), "read_csv_columns: not one value per row and name");
    for (double v : c.values) check(std::isfinite(v), "read_csv_columns returned a non-finite value");
  } catch (const problem::DatasetError&) {
  }
  return 0;
}
