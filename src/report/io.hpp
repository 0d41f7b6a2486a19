#pragma once
// Internal helpers of fdpe_report: formatting and checked file writes.
#include <Eigen/Dense>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

namespace fdpe::report::detail {

/// Creates dir and its parents; throws std::runtime_error("cannot create directory <dir>: ...").
void ensure_directory(const std::filesystem::path& dir);

/// Writes `content` to path in one go (truncating); throws std::runtime_error naming the path
/// when the file cannot be opened, written or closed.
void write_file(const std::filesystem::path& path, const std::string& content);

/// Appends v printed with %.17g to out.
void append_double(std::string& out, double v);

/// JSON arrays of a vector's values, of their IEEE-754 hex, and of a matrix's rows.
nlohmann::json json_numbers(const Eigen::VectorXd& v);
nlohmann::json json_hexes(const Eigen::VectorXd& v);
nlohmann::json json_matrix(const Eigen::MatrixXd& m);

}  // namespace fdpe::report::detail
