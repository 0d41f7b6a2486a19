// fdpe-value: evaluates a value function (value.json, written by fdpe-agent, fdpe-sim and
// fdpe-swarm) on the states of a CSV file: V(s) = theta^T f(s), one line per row. See
// docs/outputs.md ("value.json").
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

#include "fdpe/core/errors.hpp"
#include "fdpe/problem/dataset.hpp"
#include "fdpe/report/report.hpp"
#include "fdpe/report/value_file.hpp"
#include "fdpe/runtime/cli.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/runtime/service.hpp"

int main(int argc, char** argv) {
  using namespace fdpe;
  CLI::App cli{"fdpe-value: V(s) of a value file (value.json) for each row of a CSV of states.\n"
               "The CSV needs a header with the value file's state_columns (the x columns for columns features).\n"
               "Exit codes: 0 ok, 1 error, 2 bad input (one line naming the file, line and column)."};
  std::string value_path, states_path, run;
  bool as_json = false;
  cli.add_option("value_file", value_path, "value.json (or agents/agent-<k>.value.json)")->required();
  cli.add_option("states", states_path, "CSV file of states, with a header")->required();
  cli.add_option("--run", run, "the run to evaluate (default: the first in the file)");
  cli.add_flag("--json", as_json, "print one JSON object instead of CSV");
  runtime::add_version_flag(cli, "fdpe-value");
  if (const auto rc = runtime::parse_cli(cli, argc, argv)) return *rc;
  try {
    const report::ValueFunction vf = report::read_value_file(value_path);
    const std::size_t r = vf.run_index(run);
    const problem::CsvColumns states = problem::read_csv_columns(states_path, vf.state_columns);
    const std::size_t n = vf.state_columns.size();
    std::vector<double> values;
    values.reserve(states.rows());
    for (std::size_t i = 0; i < states.rows(); ++i) {
      try {
        values.push_back(vf.value(r, states.values.data() + i * n));
      } catch (const core::InvalidArgument& e) {
        throw core::InvalidArgument(states_path + ":" + std::to_string(states.lines[i]) + ": " + e.what());
      }
    }
    if (as_json) {
      nlohmann::json j = {{"run", vf.runs[r].name}, {"state_columns", vf.state_columns}, {"values", values}};
      std::printf("%s\n", j.dump().c_str());
    } else {
      std::string header;
      for (const auto& c : vf.state_columns) header += c + ",";
      std::printf("%svalue\n", header.c_str());
      for (std::size_t i = 0; i < states.rows(); ++i) {
        std::string row;
        for (std::size_t c = 0; c < n; ++c) row += report::format_double(states.values[i * n + c]) + ",";
        std::printf("%s%s\n", row.c_str(), report::format_double(values[i]).c_str());
      }
    }
    return runtime::kExitOk;
  } catch (const std::exception& e) {
    return runtime::exit_on("fdpe-value", e, runtime::Stage::kRunning);
  }
}
