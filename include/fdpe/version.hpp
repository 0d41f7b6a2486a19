#pragma once
// Which FDPE this is: the version from CMake (project(fdpe VERSION ...)) and the git commit it
// was built from. Every binary prints them with --version, every service's first log line carries
// them, and summary.json and each agent's results file record them.
#include <string>

namespace fdpe {

/// "0.1.0": CMake's PROJECT_VERSION.
const char* version();

/// The git commit at build time: 12 hex digits, with "-dirty" when the checkout had uncommitted
/// changes to tracked files; "unknown" when built outside a git checkout.
const char* commit();

/// "<program> <version> (commit <commit>)", what --version prints.
std::string version_line(const std::string& program);

}  // namespace fdpe
