#include "monitor_app.hpp"

#include <sys/ioctl.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>

#include "fdpe/config/config.hpp"
#include "fdpe/core/algorithm.hpp"
#include "fdpe/dds/participant.hpp"
#include "fdpe/dds/status.hpp"
#include "fdpe/monitor/follower.hpp"
#include "fdpe/monitor/model.hpp"
#include "fdpe/monitor/plot.hpp"
#include "fdpe/monitor/render.hpp"
#include "fdpe/runtime/exit_codes.hpp"
#include "fdpe/security/security.hpp"

namespace fdpe::services {

namespace {

double wall_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

void write_out(const std::string& s) {
  std::fwrite(s.data(), 1, s.size(), stdout);
  std::fflush(stdout);
}

/// Where updates go: a table redrawn in place on a terminal, else plain lines (or JSON lines).
class Screen {
 public:
  /// `source`: what is monitored, for the title line of the table on a terminal.
  Screen(const MonitorOptions& o, std::string source)
      : json_(o.json), tty_(!o.json && isatty(STDOUT_FILENO) == 1),
        colour_(tty_ && o.colour && std::getenv("NO_COLOR") == nullptr), source_(std::move(source)) {}

  void show(const monitor::Snapshot& s) {
    if (json_) {
      write_out(monitor::to_json(s).dump() + "\n");
      return;
    }
    if (!tty_) {
      write_out(changes_.update(s));
      return;
    }
    winsize ws{};
    int rows = 0, cols = 0;
    if (ioctl(STDOUT_FILENO, TIOCGWINSZ, &ws) == 0) {
      rows = ws.ws_row;
      cols = ws.ws_col;
    }
    monitor::TableStyle style;
    style.colour = colour_;
    style.width = cols > 1 ? cols - 1 : 0;              // never wrap: the redraw counts lines
    style.max_rows = rows > 5 ? rows - 5 : 0;          // title, header, summary, "more", the cursor line
    std::string title = "fdpe-monitor  " + monitor::format_timestamp(s.now).substr(11, 8) + " UTC  " + source_ +
                        "  (Ctrl-C ends)";
    if (style.width > 0 && title.size() > static_cast<std::size_t>(style.width)) title.resize(static_cast<std::size_t>(style.width));
    const std::string table = title + "\n" + monitor::render_table(s, style);
    std::string out;
    if (drawn_ > 0) out += "\033[" + std::to_string(drawn_) + "F";  // back to the table's first line
    out += "\033[J" + table;
    drawn_ = static_cast<int>(std::count(table.begin(), table.end(), '\n'));
    write_out(out);
  }

 private:
  bool json_, tty_, colour_;
  std::string source_;
  int drawn_ = 0;
  monitor::ChangeTracker changes_;
};

/// Sleeps until a deadline or a stop request, whichever comes first.
class Sleeper {
 public:
  explicit Sleeper(const core::StopToken& stop)
      : stop_(stop), wake_(stop, [this] {
          std::lock_guard<std::mutex> lk(mu_);
          cv_.notify_all();
        }) {}
  void sleep(double seconds) {
    std::unique_lock<std::mutex> lk(mu_);
    cv_.wait_for(lk, std::chrono::duration<double>(seconds), [&] { return stop_.stop_requested(); });
  }

 private:
  core::StopToken stop_;
  std::mutex mu_;
  std::condition_variable cv_;
  core::StopCallback wake_;  // last: it may run at once, using the members above
};

void print_once(const MonitorOptions& o, const monitor::Snapshot& s) {
  if (o.json) {
    write_out(monitor::to_json(s).dump(2) + "\n");
    return;
  }
  monitor::TableStyle style;
  style.colour = o.colour && isatty(STDOUT_FILENO) == 1 && std::getenv("NO_COLOR") == nullptr;
  write_out(monitor::render_table(s, style));
}

/// Feeds the model the statuses that are new since the last call (*fed: the timestamp_ns of each
/// agent's status fed last).
void feed_new_statuses(const config::Config& cfg, int J, dds::StatusSubscriber& statuses,
                       std::map<int, std::int64_t>* fed, monitor::SwarmModel* model) {
  const double now = wall_now();
  for (const auto& [k, st] : statuses.latest()) {
    auto it = fed->find(k);
    if (it != fed->end() && it->second == st.timestamp_ns) continue;
    (*fed)[k] = st.timestamp_ns;
    monitor::StatusUpdate u;
    u.agent = k;
    u.incarnation = st.incarnation;
    u.run_index = static_cast<int>(st.run);
    const bool known = st.run < cfg.algorithm.runs.size();
    u.run = known ? cfg.algorithm.runs[st.run].name : "run " + std::to_string(st.run);
    u.algorithm = known ? core::to_string(cfg.algorithm.runs[st.run].kind) : "";
    u.runs = static_cast<int>(cfg.algorithm.runs.size());
    u.epoch = st.epoch;
    u.epochs = cfg.algorithm.epochs;
    u.state = st.state;
    u.sq_emp_error = st.sq_emp_error;
    u.sq_error = st.sq_error;
    u.ts = static_cast<double>(st.timestamp_ns) * 1e-9;
    u.iterations_per_epoch = J;
    model->feed_status(u, now);
  }
}

/// True when every agent still running has sent a status since `first` (the timestamp_ns fed
/// first): its second status gives its rate.
bool every_rate_known(const dds::StatusSubscriber::StatusMap& m, const std::map<int, std::int64_t>& first) {
  for (const auto& [k, st] : m) {
    const auto it = first.find(k);
    const bool over = st.state == "done" || st.state == "failed" || st.state == "stopped" || st.state == "no_data";
    if (!over && (it == first.end() || it->second == st.timestamp_ns)) return false;
  }
  return true;
}

}  // namespace

int run_log_monitor(const MonitorOptions& o, const core::StopToken& stop) {
  monitor::LogFollower::Options fo;
  fo.follow = !o.once;
  monitor::LogFollower follower(o.paths, fo);  // throws PathError
  monitor::ModelOptions mo;
  mo.stall_after_s = o.stall_after_s;
  monitor::SwarmModel model(mo);
  const auto feed = [&](std::string_view line, const std::string&) { model.feed(line, wall_now()); };
  if (o.once) {
    follower.read(feed);
    print_once(o, model.snapshot(wall_now()));
    return runtime::kExitOk;
  }
  core::StopCallback wake(stop, [&follower] { follower.wake(); });
  std::string source;
  for (const auto& p : o.paths) source += (source.empty() ? "" : " ") + (p == "-" ? std::string("stdin") : p);
  Screen screen(o, source);
  double next = 0.0;
  while (!stop.stop_requested()) {
    follower.read(feed);
    const double now = wall_now();
    const bool done = follower.exhausted();  // stdin only, and it has ended
    if (now >= next || done) {
      screen.show(model.snapshot(now));
      next = now + o.interval_s;
    }
    if (done) break;
    follower.wait(std::min(next - now, 0.5));  // 0.5 s: the poll interval without inotify
  }
  return runtime::kExitOk;
}

int run_dds_monitor(const MonitorOptions& o, const core::StopToken& stop) {
  const config::Config cfg = config::load_config(o.dds_config);  // throws ConfigError
  config::check_dds_files(cfg);
  const int K = cfg.swarm.agents;
  const int J = cfg.algorithm.minibatch > 0 ? cfg.scenario.samples() / cfg.algorithm.minibatch : 0;
  dds::Participant participant(cfg.dds, "fdpe-monitor", o.participant_id, security::kMonitorIdentity);
  dds::StatusSubscriber statuses(participant, cfg.dds, cfg.swarm.run_id);
  monitor::ModelOptions mo;
  mo.stall_after_s = o.stall_after_s;
  mo.agents = K;
  monitor::SwarmModel model(mo);
  std::map<int, std::int64_t> fed;  // agent -> timestamp_ns of the status fed last
  auto feed = [&] { feed_new_statuses(cfg, J, statuses, &fed, &model); };
  if (o.once) {
    statuses.wait_until([&](const dds::StatusSubscriber::StatusMap& m) { return static_cast<int>(m.size()) >= K; },
                        o.dds_wait_s, stop, "agent_status");
    feed();
    // A second status of each agent gives its rate (iterations/s): wait briefly for it.
    const std::map<int, std::int64_t> first = fed;
    statuses.wait_until([&](const dds::StatusSubscriber::StatusMap& m) { return every_rate_known(m, first); },
                        std::min(o.dds_wait_s, 3.0), stop, "agent_status");
    feed();
    print_once(o, model.snapshot(wall_now()));
    return runtime::kExitOk;
  }
  Screen screen(o, "DDS domain " + std::to_string(cfg.dds.domain) + ", run_id " + cfg.swarm.run_id);
  Sleeper sleeper(stop);
  while (!stop.stop_requested()) {
    feed();
    screen.show(model.snapshot(wall_now()));
    sleeper.sleep(o.interval_s);
  }
  return runtime::kExitOk;
}

int run_plot(const PlotCommand& p) {
  monitor::LogFollower::Options fo;
  fo.follow = false;
  monitor::LogFollower follower(p.paths, fo);  // throws PathError
  monitor::PlotCollector collector(p.stall_after_s);
  follower.read([&](std::string_view line, const std::string&) { collector.feed(line); });
  const monitor::PlotData data = collector.data();
  monitor::PlotOptions po;
  po.gnuplot = p.gnuplot;
  po.width = p.width;
  for (const auto& path : p.paths) po.title += (po.title.empty() ? "" : " ") + path;
  po.title = "fdpe-monitor plot: " + po.title;
  const std::string err = monitor::plot_png(data, p.output, po);
  if (!err.empty()) {
    std::fprintf(stderr, "fdpe-monitor: %s\n", err.c_str());
    return runtime::kExitError;
  }
  std::printf("wrote %s: %zu runs, %d agents, %zu restarts, %zu stalls (threshold %.1f s)\n", p.output.c_str(),
              data.runs.size(), data.agents, data.restarts.size(), data.stalls.size(), data.stall_after_s);
  return runtime::kExitOk;
}

}  // namespace fdpe::services
