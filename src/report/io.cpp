#include "io.hpp"

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <system_error>

#include "fdpe/report/report.hpp"

namespace fdpe::report {

namespace detail {

void ensure_directory(const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw std::runtime_error("cannot create directory " + dir.string() + ": " + ec.message());
  if (!std::filesystem::is_directory(dir, ec))
    throw std::runtime_error("cannot create directory " + dir.string() + ": exists and is not a directory");
}

void write_file(const std::filesystem::path& path, const std::string& content) {
  // stdio rather than iostreams: errno survives and says why a write failed.
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) throw std::runtime_error("cannot open " + path.string() + " for writing: " + std::strerror(errno));
  const std::size_t n = content.empty() ? 0 : std::fwrite(content.data(), 1, content.size(), f);
  const int write_errno = errno;
  if (n != content.size()) {
    std::fclose(f);
    throw std::runtime_error("cannot write " + path.string() + ": " + std::strerror(write_errno));
  }
  if (std::fclose(f) != 0) throw std::runtime_error("cannot write " + path.string() + ": " + std::strerror(errno));
}

void append_double(std::string& out, double v) {
  char buf[40];
  const int n = std::snprintf(buf, sizeof buf, "%.17g", v);
  out.append(buf, static_cast<std::size_t>(n));
}

nlohmann::json json_numbers(const Eigen::VectorXd& v) {
  nlohmann::json a = nlohmann::json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(v(i));
  return a;
}

nlohmann::json json_hexes(const Eigen::VectorXd& v) {
  nlohmann::json a = nlohmann::json::array();
  for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(double_hex(v(i)));
  return a;
}

nlohmann::json json_matrix(const Eigen::MatrixXd& m) {
  nlohmann::json rows = nlohmann::json::array();
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    nlohmann::json row = nlohmann::json::array();
    for (Eigen::Index j = 0; j < m.cols(); ++j) row.push_back(m(i, j));
    rows.push_back(std::move(row));
  }
  return rows;
}

}  // namespace detail

std::string format_double(double v) {
  std::string s;
  detail::append_double(s, v);
  return s;
}

std::string double_hex(double v) {
  std::uint64_t bits = 0;
  std::memcpy(&bits, &v, sizeof bits);
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(bits));
  return std::string(buf, 16);
}

double double_from_hex(const std::string& hex) {
  if (hex.size() != 16) throw std::invalid_argument("double_from_hex: expected 16 hex digits (got '" + hex + "')");
  std::uint64_t bits = 0;
  for (char c : hex) {
    int d = 0;
    if (c >= '0' && c <= '9') d = c - '0';
    else if (c >= 'a' && c <= 'f') d = c - 'a' + 10;
    else if (c >= 'A' && c <= 'F') d = c - 'A' + 10;
    else throw std::invalid_argument("double_from_hex: not a hex digit in '" + hex + "'");
    bits = (bits << 4) | static_cast<std::uint64_t>(d);
  }
  double v = 0.0;
  std::memcpy(&v, &bits, sizeof v);
  return v;
}

}  // namespace fdpe::report
