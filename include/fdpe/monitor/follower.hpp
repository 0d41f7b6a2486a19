#pragma once
// Reads log lines from files, folders and stdin, and follows them as they grow, like tail -F:
// every file is read from its beginning; a folder contributes every *.log file in it (also those
// that appear later) and, when it has a logs/ subfolder (a results folder), those in logs/ too; a
// file that is truncated is read again from its start, one that is replaced (a new inode under
// the same name, e.g. log rotation) is reopened (the rest of the old one is read first), and one
// that disappears is picked up again when it reappears. inotify wakes wait() when something
// changes in a watched folder; without inotify (or on file systems that do not report changes)
// wait()'s timeout is the poll interval.
//
// Thread safety: one thread uses a follower; only wake() may be called from another thread (or
// a signal-handling thread).
#include <cstddef>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "fdpe/core/errors.hpp"

namespace fdpe::monitor {

/// A path that cannot be read. what() is one line naming it: "cannot read <path>: <reason>".
class PathError : public core::Error {  // bad input: exit code 2 (runtime::exit_code_of)
 public:
  using core::Error::Error;
};

class LogFollower {
 public:
  /// `source`: the file a line came from ("-" for stdin).
  using Sink = std::function<void(std::string_view line, const std::string& source)>;
  struct Options {
    bool follow = true;  ///< false: read what the sources hold now (stdin up to its end), once
    /// A line longer than this without a newline is delivered in pieces (bounded memory).
    std::size_t max_line = 1 << 20;
  };

  /// `paths`: files, folders, or "-" (stdin, at most once). Throws PathError when a path does not
  /// exist or cannot be read (a folder must be listable), std::invalid_argument for no paths.
  LogFollower(const std::vector<std::string>& paths, Options opts);
  LogFollower(const std::vector<std::string>& paths);
  ~LogFollower();
  LogFollower(const LogFollower&) = delete;
  LogFollower& operator=(const LogFollower&) = delete;

  /// Delivers every complete line that is new since the last call (without its '\n'); once
  /// (follow false) also a last line without a newline. Rescans the folders first. Never blocks
  /// in follow mode; reads stdin to its end otherwise. Returns the number of lines delivered.
  /// A file that becomes unreadable is skipped until it is readable again.
  std::size_t read(const Sink& sink);
  /// Blocks until a watched folder or stdin reports something, wake() is called, or timeout_s
  /// passes. Returns false when woken by wake().
  bool wait(double timeout_s);
  /// Makes the current or next wait() return at once. Thread-safe and async-signal-safe.
  void wake();
  /// Whether every source is stdin and stdin has reached its end: nothing more can come.
  bool exhausted() const;
  /// The files being read now (folders expanded).
  std::vector<std::string> files() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fdpe::monitor
