#!/usr/bin/env python3
"""The figures of docs/benchmarks.md: recorded in docs/benchmarks.json, rendered into the docs.

    python3 scripts/benchmarks.py record FILE.json [--command CMD]
    python3 scripts/benchmarks.py render
    python3 scripts/benchmarks.py check
    python3 scripts/benchmarks.py meta [--command CMD]

docs/benchmarks.json holds one entry per figure key: value, unit, command, date, commit, machine.
The layout below (TABLES, FIGURES, INLINE) says which keys each table of docs/benchmarks.md
shows, with which row labels, units and decimals.

record  merges a bench run's file, {"meta": {command, date, commit, machine}, "results": {key:
        value}} (what `make bench` and its variants write to build/bench/<variant>.json), into
        docs/benchmarks.json: every key that a table shows, each with the run's meta (--command
        overrides its command); the others are listed on stderr as ignored.
render  rewrites every generated region of README.md and docs/*.md from docs/benchmarks.json:
            <!-- bench:table NAME --> ... <!-- /bench:table -->     a table of the layout
            <!-- bench:KEY -->40.1 µs<!-- /bench -->               one figure, inline
check   exits 1, one line per problem, if a region differs from what render would write, if an
        inline figure is not shown in a table of docs/benchmarks.md, or if docs/benchmarks.json has
        a key that no table shows.
meta    prints the meta of a run on this checkout: date (UTC), commit (12 hex digits, -dirty with
        local changes to tracked files), machine (cores, OS, host), and the command if given.
        scripts/bench.py, bench_steps.py and sweep_auto_steps.py write their runs with
        write_run() here.

Standard library only.
"""
import glob
import json
import os
import re
import socket
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join("docs", "benchmarks.json")
BENCHMARKS_MD = os.path.join("docs", "benchmarks.md")

# ---- units -----------------------------------------------------------------------------------
# A value is stored in the unit its entry names; a figure is shown in the unit its layout names.
# Units of one dimension convert; any other unit must match exactly.
UNITS = {
    "s": ("time", 1.0), "ms": ("time", 1e-3), "µs": ("time", 1e-6), "min": ("time", 60.0),
    "B": ("bytes", 1.0), "kB": ("bytes", 1e3), "MB": ("bytes", 1e6), "KiB": ("bytes", 1024.0),
    "MiB": ("bytes", 1024.0 ** 2),
    "": ("count", 1.0), "k": ("count", 1e3), "M": ("count", 1e6),
    "agent-iterations/s": ("agent-iterations", 1.0), "M agent-iterations/s": ("agent-iterations", 1e6),
    "transitions/s": ("transitions", 1.0), "M transitions/s": ("transitions", 1e6),
}

# ---- the layout ------------------------------------------------------------------------------
# FIGURES: key -> how a figure is shown: the unit its value is recorded in (what the bench
# writes), the unit it is shown in ("min s": minutes and seconds; "bytes": B, kB or MB, three
# digits), its decimals, and a factor applied before showing it (the half round trip).
FIGURES = {}


def fig(key, unit, show=None, nd=0, factor=1.0, bare=None):
    """bare: the number without its unit (the row or column says it); iterations/s and epochs are."""
    FIGURES[key] = {"unit": unit, "show": unit if show is None else show, "nd": nd, "factor": factor,
                    "bare": unit in (IT, "epochs") if bare is None else bare}
    return key


IT = "iterations/s per agent"
US = "µs"

# TABLES: name -> {"head": the label columns, "cols": the value columns, "rows": [(labels,
# [cell per value column])]}. A cell is a key, None (empty), or a tuple (separator, key, key...)
# shown as the figures joined by the separator. Every table gets the columns command, date,
# commit and machine: those of the row's figures (distinct values joined by "; ").
TABLES = {}


def table(name, head, cols, rows):
    TABLES[name] = {"head": head, "cols": cols, "rows": [(labels if isinstance(labels, list) else [labels], cells)
                                                         for labels, cells in rows]}


def one(name, rows):
    """A table of one value column: | measure | value | command | date | commit | machine |."""
    table(name, ["measure"], ["value"], [(label, [cell]) for label, cell in rows])


def pair(a, b, sep=" / "):
    return (sep, a, b)


def span(a, b):
    return ("–", a, b)


one("simulator", [
    ("Fast Diffusion, agent-iterations/s, one thread", fig("sim_fast_diffusion_agent_iterations_per_s",
                                                           "agent-iterations/s", "M agent-iterations/s", 1)),
    ("Diffusion GTD2", fig("sim_gtd2_agent_iterations_per_s", "agent-iterations/s", "M agent-iterations/s", 1)),
    ("ALG2", fig("sim_alg2_agent_iterations_per_s", "agent-iterations/s", "M agent-iterations/s", 1)),
    ("Fast Diffusion, instructions per agent-iteration (callgrind)",
     fig("sim_fast_diffusion_instructions_per_agent_iteration", "instructions")),
])

one("dds_latency", [
    ("raw Fast DDS round trip (RTT)", fig("raw_pingpong_rtt_median_us", US, nd=1)),
    ("exchange round trip", fig("exchange_pingpong_rtt_median_us", US, nd=1)),
    ("raw Fast DDS K=2 round", fig("raw_k2_round_median_us", US, nd=1)),
    ("exchange K=2 round", fig("exchange_k2_round_median_us", US, nd=1)),
    ("pinned, one process per CPU: raw RTT", fig("raw_pingpong_rtt_median_us_pinned", US, nd=1)),
    ("pinned: raw K=2 round", fig("raw_k2_round_median_us_pinned", US, nd=1)),
    ("pinned: exchange K=2 round", fig("exchange_k2_round_median_us_pinned", US, nd=1)),
    ("K=2 swarm iteration (reliable, 300 epochs)", fig("k2_iteration_us", US, nd=1)),
    ("K=2 swarm, iterations/s per agent", fig("k2_iterations_per_s", "iterations/s")),
    ("K=2 iteration ÷ half the raw RTT", fig("k2_ratio_to_half_raw_rtt", "×", nd=2)),
    ("the floor on this host: raw K=2 round ÷ half the raw RTT", fig("raw_k2_round_ratio_to_half_raw_rtt", "×", nd=2)),
    ("BEST_EFFORT: raw RTT", fig("best_effort_raw_pingpong_rtt_median_us", US)),
    ("BEST_EFFORT: raw K=2 round", fig("best_effort_raw_k2_round_median_us", US)),
])

one("k10", [
    ("K=10, a checkpoint every epoch (the default), " + IT, fig("k10_iterations_per_s_checkpoint_every_epoch", IT)),
    ("K=10, no periodic checkpoint, " + IT, fig("k10_iterations_per_s_no_periodic_checkpoint", IT)),
    ("K=10, peak RSS per agent (`max_rss_kb`), mean", fig("k10_rss_kb_mean", "KiB", "MB", 1)),
])

one("k100_reliable", [
    ("`SwarmScale.HundredAgentProcesses` (3 algorithms × 20 epochs): wall time", fig("k100_reliable_test_long_s", "s")),
    ("`SwarmScale.HundredAgentProcesses`: " + IT, fig("k100_reliable_test_long_iterations_per_s_per_agent", IT)),
    ("the same YAML under `fdpe-swarm up`: wall time", fig("k100_reliable_swarm_up_wall_s", "s")),
    ("of which start-up (discovery, trajectories, handshake)", fig("k100_reliable_startup_s", "s")),
    ("`bench.py --k100` (10 epochs, Fast Diffusion): " + IT, fig("k100_iterations_per_s_per_agent", IT, nd=1)),
    ("`bench.py --k100`: wall time, start-up included", fig("k100_wall_s", "s")),
])

one("k100_lockstep", [
    ("wall time", fig("k100_lockstep_wall_s", "s", "min s")),
    ("start-up: launch to the first epoch line, median over agents", fig("k100_lockstep_startup_s", "s", "min s")),
    ("200 epochs, median over agents", fig("k100_lockstep_epochs_s", "s", "min s")),
    ("iterations/s per agent (fdpe-swarm's figure)", fig("k100_lockstep_iterations_per_s_per_agent", IT)),
    ("CPU, all processes: user / system", pair(fig("k100_lockstep_cpu_user_s", "s"), fig("k100_lockstep_cpu_system_s", "s"))),
    ("CPU per delivered vector (6000 rounds × 972 directed edges), start-up included",
     fig("k100_lockstep_cpu_per_vector_ms", "ms", nd=2)),
    ("context switches: voluntary / involuntary", pair(fig("k100_lockstep_voluntary_switches", "", "M", 1),
                                                       fig("k100_lockstep_involuntary_switches", "", "M", 2))),
    ("re-send timeouts / re-sent vectors / duplicates received (sums)",
     (" / ", fig("k100_lockstep_retransmit_timeouts", "", "k", 1), fig("k100_lockstep_retransmitted", "", "k", 1),
      fig("k100_lockstep_duplicates", "", "M", 2))),
    ("rounds that raised the re-send factor (`unrepaired_timeouts`)", fig("k100_lockstep_unrepaired_timeouts", "", "k", 1)),
    ("`RESEND` requests", fig("k100_lockstep_resend_requests", "")),
    ("RSS per agent (`max_rss_kb`, VmHWM): median / max", pair(fig("k100_lockstep_rss_kb_median", "KiB", "MiB", 1),
                                                               fig("k100_lockstep_rss_kb_max", "KiB", "MiB", 1))),
    ("`SwarmScale.HundredLockstepAgentsRunThePapersNetworkFor200Epochs`: wall time",
     fig("k100_lockstep_test_long_s", "s", "min s")),
    ("the same test: " + IT, fig("k100_lockstep_test_long_iterations_per_s_per_agent", IT)),
])

one("durable", [
    ("recovery after a SIGKILL, 5 kills: median", fig("k10_recovery_s_median", "s", nd=2)),
    ("recovery: the slowest", fig("k10_recovery_s_max", "s", nd=2)),
    ("recoveries measured", fig("k10_recoveries", "")),
    ("checkpoint of a `config/small.yaml` agent (degree 3, J=30, every epoch), at any epoch",
     fig("checkpoint_bytes_small_yaml", "kB")),
    ("the final (`complete`) checkpoint", fig("checkpoint_complete_bytes_small_yaml", "kB", nd=1)),
    ("results journal, per recorded theta (M=3)", fig("journal_bytes_per_record", "B")),
    ("results journal of 3 runs × 1000 epochs", fig("journal_bytes_3x1000_epochs", "kB")),
])

table("settings", ["setting", "what is measured"], ["before, or without", "after, or with (shipped)"], [
    (["simulator: `send()` and `receive()` runner by runner → `AgentRunner::lockstep_epoch`",
      "Fast Diffusion throughput ÷ the simulator before the runners (d568d3b), per-CPU medians, run at the same moments"],
     [fig("ab_sim_runner_by_runner_over_loop", "×"), fig("ab_sim_lockstep_epoch_over_loop", "×")]),
    (["combine durability: VOLATILE → TRANSIENT_LOCAL", "K=10, 300 epochs, " + IT],
     [fig("ab_k10_volatile_iterations_per_s", IT), fig("ab_k10_transient_local_iterations_per_s", IT)]),
    (["checkpoints: none periodic → every epoch", "K=10, 300 epochs, " + IT],
     ["k10_iterations_per_s_no_periodic_checkpoint", "k10_iterations_per_s_checkpoint_every_epoch"]),
    (["combine reader heartbeat response delay: 5 ms → 0.5 ms", "K=10 over 10 hosts, 20% loss, 5 ms heartbeat, " + IT],
     [fig("ab_heartbeat_response_5ms_iterations_per_s", IT), fig("ab_heartbeat_response_0_5ms_iterations_per_s", IT)]),
    (["participant announcements: every 5 s → every 2 s", "K=10, the slowest of the chaos kills' recoveries"],
     [fig("ab_announce_5s_recovery_s_max", "s", nd=2), "k10_recovery_s_max"]),
    (["participant announcements: every 2 s → every 1 s", "the same"],
     ["k10_recovery_s_max", fig("ab_announce_1s_recovery_s_max", "s", nd=2)]),
    (["lockstep re-send timeout: smoothed mean (RFC 6298) → shortest recent round",
      "K=10 over 10 hosts, 20% loss, lockstep, " + IT],
     [fig("ab_resend_rfc6298_iterations_per_s", IT), fig("ab_resend_shortest_round_iterations_per_s", IT)]),
    (["the same runs' reliable swarms", "reliable, defaults, " + IT],
     [fig("ab_resend_rfc6298_reliable_iterations_per_s", IT), fig("ab_resend_shortest_round_reliable_iterations_per_s", IT)]),
    (["lockstep re-send factor: fixed 2 → adaptive", "K=30 on one host, no loss, " + IT + ", 3 pairs"],
     [fig("ab_factor_k30_fixed_iterations_per_s", IT), fig("ab_factor_k30_adaptive_iterations_per_s", IT)]),
    (["the same", "K=30: re-send timeouts per agent and round"],
     [fig("ab_factor_k30_fixed_timeouts_per_round", ""), fig("ab_factor_k30_adaptive_timeouts_per_round", "", nd=2)]),
    (["the same", "K=30: duplicates received per agent and round"],
     [fig("ab_factor_k30_fixed_duplicates_per_round", ""), fig("ab_factor_k30_adaptive_duplicates_per_round", "")]),
    (["the same", "K=10 over 10 hosts, 20% loss, " + IT + ", median of 3 pairs"],
     [fig("ab_factor_loss20_fixed_iterations_per_s", IT, nd=1), fig("ab_factor_loss20_adaptive_iterations_per_s", IT, nd=1)]),
    (["the same", "20% loss: re-send timeouts per agent and round"],
     [fig("ab_factor_loss20_fixed_timeouts_per_round", ""), fig("ab_factor_loss20_adaptive_timeouts_per_round", "")]),
    (["the same", "K=10 over 10 hosts, 40% loss, " + IT + ", median of 6 pairs"],
     [fig("ab_factor_loss40_fixed_iterations_per_s", IT, nd=1), fig("ab_factor_loss40_adaptive_iterations_per_s", IT, nd=1)]),
    (["the same", "40% loss: re-send timeouts per agent and round"],
     [fig("ab_factor_loss40_fixed_timeouts_per_round", ""), fig("ab_factor_loss40_adaptive_timeouts_per_round", "")]),
    (["the same", "K=100 lockstep, 200 epochs, " + IT],
     [fig("ab_factor_k100_fixed_iterations_per_s", IT, nd=1), "k100_lockstep_iterations_per_s_per_agent"]),
    (["the same", "K=100 lockstep, 200 epochs, wall time"],
     [fig("ab_factor_k100_fixed_wall_s", "s", "min s"), "k100_lockstep_wall_s"]),
    (["status samples: one per epoch → at most one per 100 ms", "K=2 lockstep, a checkpoint every 100 epochs, " + IT + ", median of 10 pairs"],
     [fig("ab_status_every_epoch_iterations_per_s", IT), fig("ab_status_every_100ms_iterations_per_s", IT)]),
    (["checkpoint writer: nice 0 → nice 10", "K=2 lockstep, a checkpoint every 100 epochs, " + IT],
     [fig("ab_writer_nice0_iterations_per_s", IT), fig("ab_writer_nice10_iterations_per_s", IT)]),
    (["allocator: glibc's thresholds → M_MMAP_THRESHOLD 32 MiB, M_TRIM_THRESHOLD 64 MiB (writer at nice 10)", "the same"],
     ["ab_writer_nice10_iterations_per_s", fig("ab_writer_nice10_allocator_iterations_per_s", IT)]),
    (["agent binary: 3085686 → the supervisor, the exit mapping, the version, `epoch` lines at most 4 per second",
      "K=2 lockstep, a checkpoint every 100 epochs, " + IT + ", median of 7 alternating pairs"],
     [fig("ab_agent_before_k2_lockstep_iterations_per_s", IT), fig("ab_agent_after_k2_lockstep_iterations_per_s", IT)]),
    (["the same", "its spread over the 7 runs"],
     [fig("ab_agent_before_k2_lockstep_spread", IT), fig("ab_agent_after_k2_lockstep_spread", IT)]),
    (["the same", "K=10, 300 epochs, " + IT + ", median of 3 alternating pairs"],
     [fig("ab_agent_before_k10_iterations_per_s", IT, nd=1), fig("ab_agent_after_k10_iterations_per_s", IT, nd=1)]),
    (["the same", "its spread over the 3 runs"],
     [fig("ab_agent_before_k10_spread", IT), fig("ab_agent_after_k10_spread", IT)]),
    (["the same", "K=100, 10 epochs, " + IT + ", 2 alternating pairs"],
     [fig("ab_agent_before_k100_iterations_per_s", IT), fig("ab_agent_after_k100_iterations_per_s", IT)]),
    (["checkpoint: the retention window copied into a fresh state → into the last written one's",
      "K=2 lockstep, a checkpoint every 100 epochs, " + IT + ", medians of 9 pairs, before-first; after-first"],
     [fig("ab_ckpt_copy_fresh_k2_lockstep_iterations_per_s", IT), fig("ab_ckpt_copy_reused_k2_lockstep_iterations_per_s", IT)]),
    (["results journal: a `write()` and an OpenSSL fetch per epoch → one `write()` per checkpoint",
      "K=2 lockstep, a checkpoint every 100 epochs, pinned, µs per iteration, median of 7 alternating pairs"],
     [fig("ab_journal_per_epoch_k2_pinned_us", US, nd=2), fig("ab_journal_per_checkpoint_k2_pinned_us", US, nd=2)]),
    (["the exchange's wake-up: condition variable → semaphore (`detail::Doorbell`)",
      "K=2 lockstep exchange alone, pinned, µs per round, median of 7 alternating pairs"],
     [fig("ab_wake_cv_exchange_k2_pinned_us", US, nd=2), fig("ab_wake_doorbell_exchange_k2_pinned_us", US, nd=2)]),
    (["the same", "K=2 lockstep swarm as above, pinned, µs per iteration, median of 7 alternating pairs"],
     [fig("ab_wake_cv_swarm_k2_pinned_us", US, nd=2), fig("ab_wake_doorbell_swarm_k2_pinned_us", US, nd=2)]),
    (["the retransmit timer's floor on a quiet link: 2 ms → 10 ms (2 ms for 1 s after a repair)",
      "K=2 lockstep exchange alone, pinned, µs per round, median of 5 alternating pairs"],
     [fig("ab_timer_2ms_exchange_k2_pinned_us", US, nd=2), fig("ab_timer_quiet_exchange_k2_pinned_us", US, nd=2)]),
    (["the same", "K=2 lockstep swarm as above, pinned, µs per iteration, median of 5 alternating pairs"],
     [fig("ab_timer_2ms_swarm_k2_pinned_us", US, nd=2), fig("ab_timer_quiet_swarm_k2_pinned_us", US, nd=2)]),
    (["the same", "the same swarm unpinned, µs per iteration, median of 6 alternating pairs"],
     [fig("ab_timer_2ms_swarm_k2_us", US, nd=2), fig("ab_timer_quiet_swarm_k2_us", US, nd=2)]),
])

table("checkpoint_encode", ["ms per call"], ["glibc's defaults", "`--keep-freed-memory` (what the services set)"], [
    ("encode, 9002 rounds, 1 lane (0.94 MB)", [fig("ckpt_encode_9002_rounds_1_lane_ms", "ms", nd=2),
                                               fig("ckpt_encode_9002_rounds_1_lane_keep_ms", "ms", nd=2)]),
    ("encode, 9002 rounds, 10 lanes (5.2 MB)", [fig("ckpt_encode_9002_rounds_10_lanes_ms", "ms", nd=2),
                                                fig("ckpt_encode_9002_rounds_10_lanes_keep_ms", "ms", nd=2)]),
    ("encode and durable save, 9002 rounds, 1 lane (a K=2 agent, every 100 epochs, the cap lifted)",
     [fig("ckpt_save_9002_rounds_1_lane_ms", "ms", nd=2), fig("ckpt_save_9002_rounds_1_lane_keep_ms", "ms", nd=2)]),
    ("encode and durable save, 9002 rounds, 10 lanes", [fig("ckpt_save_9002_rounds_10_lanes_ms", "ms", nd=1),
                                                        fig("ckpt_save_9002_rounds_10_lanes_keep_ms", "ms", nd=1)]),
    ("encode, 92 rounds, 1 lane (a checkpoint every epoch)", [fig("ckpt_encode_92_rounds_1_lane_ms", "ms", nd=3),
                                                              fig("ckpt_encode_92_rounds_1_lane_keep_ms", "ms", nd=3)]),
])

table("checkpoint_copy", ["ms per call"], ["into a fresh state (a vector allocated per round)",
                                          "into vectors that have their storage (as the agent's save into the last written state)"], [
    ("copy the retention window, 9002 rounds, 1 lane", [fig("ckpt_copy_fresh_9002_rounds_1_lane_ms", "ms", nd=3),
                                                       fig("ckpt_copy_reused_9002_rounds_1_lane_ms", "ms", nd=3)]),
    ("the same, 10 lanes", [fig("ckpt_copy_fresh_9002_rounds_10_lanes_ms", "ms", nd=2),
                            fig("ckpt_copy_reused_9002_rounds_10_lanes_ms", "ms", nd=3)]),
])

table("lossy", ["loss"], ["defaults", "lossy-link settings", "same bits as fdpe-sim", "`peer_lost` lines"], [
    ("%d%%" % p, [fig("lossy_%dpct_default_iterations_per_s_per_agent" % p, IT),
                  fig("lossy_%dpct_lossy_link_iterations_per_s_per_agent" % p, IT),
                  pair(fig("lossy_%dpct_default_bit_identical" % p, "yes/no"),
                       fig("lossy_%dpct_lossy_link_bit_identical" % p, "yes/no")),
                  pair(fig("lossy_%dpct_default_peer_lost_events" % p, ""),
                       fig("lossy_%dpct_lossy_link_peer_lost_events" % p, ""))])
    for p in (0, 5, 20, 40)])

one("lockstep_k2", [
    ("reliable, a checkpoint every epoch: µs per iteration", fig("proto_k2_reliable_checkpoint_every_1_iteration_us", US, nd=1)),
    ("reliable, every 100 epochs", fig("proto_k2_reliable_checkpoint_every_100_iteration_us", US, nd=1)),
    ("lockstep, every epoch", fig("proto_k2_lockstep_checkpoint_every_1_iteration_us", US, nd=1)),
    ("lockstep, every 100 epochs", fig("proto_k2_lockstep_checkpoint_every_100_iteration_us", US, nd=1)),
    ("lockstep, every 100 epochs: spread over the five rounds",
     span(fig("proto_k2_lockstep_checkpoint_every_100_iteration_min_us", US, nd=1),
          fig("proto_k2_lockstep_checkpoint_every_100_iteration_max_us", US, nd=1))),
    ("half the raw reliable round trip", fig("proto_raw_pingpong_rtt_median_us", US, nd=1, factor=0.5)),
    ("the floor: bare BEST_EFFORT K=2 round, mean over 30 000 rounds", fig("proto_best_effort_k2_round_mean_us", US, nd=1)),
    ("the bare BEST_EFFORT K=2 round's median round", fig("proto_best_effort_k2_round_median_of_rounds_us", US, nd=1)),
    ("the floor's spread over the five rounds", span(fig("proto_best_effort_k2_round_min_us", US, nd=1),
                                                     fig("proto_best_effort_k2_round_max_us", US, nd=1))),
    ("the lockstep exchange alone, same pattern (`--path symmetric`), mean over 30 000 rounds",
     fig("proto_exchange_k2_lockstep_round_mean_us", US, nd=1)),
    ("the lockstep exchange alone ÷ the floor", fig("proto_exchange_k2_lockstep_ratio_to_best_effort_round", "×", nd=2)),
    ("reliable, every 100 epochs ÷ half the raw round trip",
     fig("proto_k2_reliable_checkpoint_every_100_ratio_to_half_raw_rtt", "×", nd=2)),
    ("lockstep, every 100 epochs ÷ half the raw round trip",
     fig("proto_k2_lockstep_checkpoint_every_100_ratio_to_half_raw_rtt", "×", nd=2)),
    ("lockstep, every 100 epochs ÷ the floor", fig("proto_k2_lockstep_checkpoint_every_100_ratio_to_best_effort_round", "×", nd=2)),
    ("lockstep, every 100 epochs ÷ the lockstep exchange alone",
     fig("proto_k2_lockstep_checkpoint_every_100_over_exchange", "×", nd=2)),
    ("pinned, one process per CPU (`scripts/pinned-agent.sh`): the floor",
     fig("proto_pinned_best_effort_k2_round_mean_us", US, nd=1)),
    ("pinned: the floor's spread over the five rounds", span(fig("proto_pinned_best_effort_k2_round_min_us", US, nd=1),
                                                             fig("proto_pinned_best_effort_k2_round_max_us", US, nd=1))),
    ("pinned: the lockstep exchange alone", fig("proto_pinned_exchange_k2_lockstep_round_mean_us", US, nd=1)),
    ("pinned: lockstep, every 100 epochs", fig("proto_pinned_k2_lockstep_checkpoint_every_100_iteration_us", US, nd=1)),
    ("pinned: lockstep, every 100 epochs: spread over the five rounds",
     span(fig("proto_pinned_k2_lockstep_checkpoint_every_100_iteration_min_us", US, nd=1),
          fig("proto_pinned_k2_lockstep_checkpoint_every_100_iteration_max_us", US, nd=1))),
    ("pinned: the lockstep exchange alone ÷ the floor",
     fig("proto_pinned_exchange_k2_lockstep_ratio_to_best_effort_round", "×", nd=2)),
    ("pinned: lockstep, every 100 epochs ÷ the floor",
     fig("proto_pinned_k2_lockstep_checkpoint_every_100_ratio_to_best_effort_round", "×", nd=2)),
    ("pinned: lockstep, every 100 epochs ÷ the lockstep exchange alone",
     fig("proto_pinned_k2_lockstep_checkpoint_every_100_over_exchange", "×", nd=2)),
    ("target met: lockstep within 1.05 × the floor", fig("proto_k2_lockstep_target_met", "yes/no")),
])

one("lockstep_loss", [
    ("reliable, defaults", fig("proto_loss20_k10_reliable_iterations_per_s_per_agent", IT)),
    ("reliable, lossy-link settings (`heartbeat_ms: 5`, `announce_period_s: 1`)",
     fig("proto_loss20_k10_reliable_lossy_link_iterations_per_s_per_agent", IT)),
    ("lockstep", fig("proto_loss20_k10_lockstep_iterations_per_s_per_agent", IT)),
    ("lockstep ÷ reliable, defaults", fig("proto_loss20_k10_lockstep_over_reliable", "×", nd=2)),
    ("lockstep ÷ reliable, lossy-link settings", fig("proto_loss20_k10_lockstep_over_reliable_lossy_link", "×", nd=2)),
])


def mem(n, variant, what):
    return fig("mem_n%d_%s_%s_rss_kb" % (n, variant, what), "KiB", "MiB", 1)


def mem_ckpt(n, variant):
    return fig("mem_n%d_%s_checkpoint_bytes" % (n, variant), "B", "bytes")


table("memory_n", ["N"], ["uncapped: peak", "capped: peak", "capped: at the end", "checkpoint, capped", "checkpoint, uncapped"], [
    ("{:,}".format(n).replace(",", " "), [mem(n, "uncapped", "peak"), mem(n, "capped", "peak"), mem(n, "capped", "end"),
                                          mem_ckpt(n, "capped"), mem_ckpt(n, "uncapped")])
    for n in (60, 6000, 60000)] + [
    ("per sample added from N = 60, at N = %s" % "{:,}".format(n).replace(",", " "),
     [fig("mem_n%d_uncapped_peak_bytes_per_added_sample" % n, "B", "bytes"),
      fig("mem_n%d_capped_peak_bytes_per_added_sample" % n, "B", "bytes") if n == 60000 else None,
      fig("mem_n%d_capped_end_bytes_per_added_sample" % n, "B", "bytes") if n == 60000 else None, None, None])
    for n in (6000, 60000)] + [
    ("per sample added from N = 6 000 to 60 000", [None, None, fig("mem_n6000_to_n60000_capped_end_bytes_per_added_sample", "B"),
                                                   None, None]),
])

table("secure", ["swarm"], ["plain", "secure", "plain ÷ secure, iterations/s"], [
    ("reliable, K=2: µs per iteration", [fig("secure_k2_plain_iteration_us", US), fig("secure_k2_secure_iteration_us", US),
                                          fig("secure_k2_slowdown", "×", nd=2)]),
    ("reliable, K=10: " + IT, [fig("secure_k10_plain_iterations_per_s_per_agent", IT),
                               fig("secure_k10_secure_iterations_per_s_per_agent", IT), fig("secure_k10_slowdown", "×", nd=2)]),
    ("lockstep, K=2: µs per iteration", [fig("secure_lockstep_k2_plain_iteration_us", US),
                                          fig("secure_lockstep_k2_secure_iteration_us", US),
                                          fig("secure_lockstep_k2_slowdown", "×", nd=2)]),
    ("lockstep, K=10: " + IT, [fig("secure_lockstep_k10_plain_iterations_per_s_per_agent", IT),
                               fig("secure_lockstep_k10_secure_iterations_per_s_per_agent", IT),
                               fig("secure_lockstep_k10_slowdown", "×", nd=2)]),
])


def load(prefix, what, unit, show=None, nd=0, only=None):
    cells = []
    for t in (100, 1000):
        for fmt in ("csv", "hdf5"):
            if only is not None and (t, fmt) not in only:
                cells.append(None)
            else:
                cells.append(fig("%s_t%d_%s_%s" % (prefix, t, fmt, what), unit, show, nd))
    return cells


table("load", ["measure"], ["CSV, T = 100", "HDF5, T = 100", "CSV, T = 1000", "HDF5, T = 1000"], [
    ("file size", load("load", "mb", "MB")),
    ("load time", load("load", "seconds", "s", nd=2)),
    ("file rate", load("load", "mb_per_s", "MB/s", only=[(100, "csv"), (1000, "csv")])),
    ("transitions/s", load("load", "transitions_per_s", "transitions/s", "M transitions/s", 2)),
    ("HDF5 ÷ CSV, transitions/s", [None, fig("load_t100_hdf5_over_csv", "×", nd=2), None,
                                   fig("load_t1000_hdf5_over_csv", "×", nd=2)]),
    ("peak ÷ kept (resident set above the one before the load)", load("load", "peak_over_kept", "×", nd=2)),
    ("kept per transition", load("load", "kept_bytes_per_transition", "B")),
    ("huge pages for malloc (`GLIBC_TUNABLES=glibc.malloc.hugetlb=1`): load time",
     load("load_hugetlb", "seconds", "s", nd=2, only=[(100, "csv"), (100, "hdf5")])),
    ("huge pages: file rate", load("load_hugetlb", "mb_per_s", "MB/s", only=[(100, "csv")])),
    ("huge pages: peak ÷ kept", load("load_hugetlb", "peak_over_kept", "×", nd=2, only=[(100, "csv"), (100, "hdf5")])),
    ("h5py reading every dataset of the file, no conversion", [None, fig("load_t100_h5py_read_seconds", "s", nd=1), None, None]),
])

one("demos", [
    ("`make demo` (K=10, 900 epochs × 30 iterations × 3 algorithms; built): wall time", fig("demo_wall_s", "s")),
    ("`make demo`: " + IT, fig("demo_iterations_per_s_per_agent", IT)),
    ("`make sim-demo` (K=100 in one process, 2000 epochs): wall time", fig("sim_demo_wall_s", "s")),
    ("`make fleet-demo` (six robots' logs, a swarm, each robot alone): wall time", fig("fleet_demo_wall_s", "s")),
    ("`make test-long` (both K=100 tests, after the build): wall time", fig("test_long_wall_s", "s")),
])

def steps_grid():
    """The networks of the steps table: scripts/bench_steps.py's GRID (name, K, N, B, heading), then
    its PRESETS, whose K, N, B and heading are their configs' (bench_steps does not declare them)."""
    import bench_steps  # its module level declares the grid and does nothing else
    preset_shape = {"small.yaml": (10, 60, 2, "180°"), "auv-default.yaml": (100, 60, 2, "180°"),
                    "mdp-regions.yaml": (12, 2000, 2, "-")}
    rows = [(name, k, n, b, "%g°" % h) for name, k, _radius, n, b, h, _budget in bench_steps.GRID]
    return rows + [(p + " (preset)",) + preset_shape[p] for p, _ in bench_steps.PRESETS]


def steps_slug(name):
    """The key stem of a network of scripts/bench_steps.py's grid."""
    return "steps_" + re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")


table("steps_grid", ["network", "K", "N", "B", "heading"],
      ["auto: epochs to 1e-10", "best constant: epochs", "best / auto steps (θ, ω)", "auto ÷ best"], [
    ([name, str(k), str(n), str(b), h], [fig(steps_slug(name) + "_auto_epochs", "epochs"),
                                         fig(steps_slug(name) + "_best_epochs", "epochs"),
                                         fig(steps_slug(name) + "_best_over_auto_steps", ""),
                                         fig(steps_slug(name) + "_auto_over_best", "×", nd=2)])
    for name, k, n, b, h in steps_grid()])

one("steps", [
    ("networks of the grid (presets included)", fig("steps_networks", "")),
    ("networks on which auto diverged", fig("steps_auto_diverged", "")),
    ("auto ÷ best constant, epochs: smallest", fig("steps_auto_over_best_min", "×", nd=2)),
    ("auto ÷ best constant: median", fig("steps_auto_over_best_median", "×", nd=2)),
    ("auto ÷ best constant: largest", fig("steps_auto_over_best_max", "×", nd=2)),
    ("auto ÷ the preset's own steps, epochs to 1e-10: `small.yaml`", fig("steps_preset_small_auto_over_tuned", "×", nd=2)),
    ("the same: `auv-default.yaml`", fig("steps_preset_auv_default_auto_over_tuned", "×", nd=2)),
    ("the same: `mdp-regions.yaml`", fig("steps_preset_mdp_regions_auto_over_tuned", "×", nd=2)),
])

one("steps_sweep", [
    ("networks drawn", fig("steps_sweep_networks", "")),
    ("networks on which auto diverged or failed", fig("steps_sweep_diverged", "")),
    ("networks that did not reach 1e-10 within the budget", fig("steps_sweep_not_reached", "")),
    ("AUV networks, epochs to 1e-10: median", fig("steps_sweep_auv_epochs_median", "epochs")),
    ("AUV networks: range", span(fig("steps_sweep_auv_epochs_min", "epochs"), fig("steps_sweep_auv_epochs_max", "epochs"))),
    ("finite-MDP rings, epochs to 1e-10: median", fig("steps_sweep_mdp_epochs_median", "epochs")),
    ("finite-MDP rings: range", span(fig("steps_sweep_mdp_epochs_min", "epochs"), fig("steps_sweep_mdp_epochs_max", "epochs"))),
    ("the four slowest draws: best constant pair's speedup over auto, largest (at least: the search's edge)",
     fig("steps_sweep_best_constant_speedup_max", "×", nd=1)),
])

one("image", [
    ("`fdpe-live:test`, the runtime stage installing the fdpe package", fig("image_bytes", "MB", "MB")),
])

# INLINE: figures of the prose that are made of several keys: a range "a–b" of their values
# (smallest to largest), each shown with its layout's decimals (or nd), the unit after the range.
INLINE = {
    "steps_auto_over_best_range": {"keys": ["steps_auto_over_best_min", "steps_auto_over_best_max"]},
    "steps_presets_auto_over_tuned_range": {"keys": ["steps_preset_small_auto_over_tuned",
                                                     "steps_preset_auv_default_auto_over_tuned",
                                                     "steps_preset_mdp_regions_auto_over_tuned"], "nd": 1},
}


def table_keys(name):
    keys = []
    for _, cells in TABLES[name]["rows"]:
        for c in cells:
            if isinstance(c, tuple):
                keys.extend(c[1:])
            elif c is not None:
                keys.append(c)
    return keys


# ---- formatting ------------------------------------------------------------------------------

def group(digits):
    """12345 -> '12 345' (the docs' thousands separator), for integers of five digits or more."""
    neg, digits = digits.startswith("-"), digits.lstrip("-")
    if "." in digits or len(digits) < 5:
        return ("-" if neg else "") + digits
    out = ""
    while len(digits) > 3:
        out, digits = " " + digits[-3:] + out, digits[:-3]
    return ("-" if neg else "") + digits + out


def number(key, entry):
    """(the number of one figure as text, its unit), or raises ValueError."""
    f = FIGURES[key]
    value, unit = entry["value"], entry.get("unit", f["unit"])
    if isinstance(value, bool):
        return ("yes" if value else "no"), ""
    if isinstance(value, str):
        target = f["show"] if f["show"] not in ("min s", "bytes") else unit
        if unit != target:
            raise ValueError("%s: a text value in %r cannot be shown in %r" % (key, unit, target))
        return value, unit
    if not isinstance(value, (int, float)):
        raise ValueError("%s: value %r is neither a number nor a text" % (key, value))
    target = {"min s": "s", "bytes": "B"}.get(f["show"], f["show"])
    if unit != target:
        if unit not in UNITS or target not in UNITS or UNITS[unit][0] != UNITS[target][0]:
            raise ValueError("%s: %r does not convert to %r" % (key, unit, target))
        value = value * UNITS[unit][1] / UNITS[target][1]
    value *= f["factor"]
    if f["show"] == "min s":
        s = int(round(value))
        return ("%d min %d s" % (s // 60, s % 60) if s >= 60 else "%d s" % s), ""
    if f["show"] == "bytes":
        for limit, name in ((1e3, "B"), (1e6, "kB"), (1e9, "MB"), (float("inf"), "GB")):
            if abs(value) < limit:
                return "%.3g" % (value / (limit / 1e3)), name
    return group("%.*f" % (f["nd"], value)), target


def show(key, entry):
    text, unit = number(key, entry)
    return text + (" " + unit if unit and not FIGURES[key]["bare"] else "")


def show_inline(name, data):
    if name not in INLINE:
        return show(name, data[name]) if name in data else "—"
    spec = INLINE[name]
    if not all(k in data for k in spec["keys"]):
        return "—"
    entries = sorted(((k, data[k]) for k in spec["keys"]), key=lambda e: float(number(*e)[0].replace(" ", "")))
    ends = []
    for k, e in (entries[0], entries[-1]):
        text, unit = number(k, e)
        if "nd" in spec:
            text = "%.*f" % (spec["nd"], float(text.replace(" ", "")))
        ends.append(text)
    return "%s–%s" % tuple(ends) + (" " + unit if unit and not FIGURES[entries[0][0]]["bare"] else "")


def esc(text):
    return text.replace("|", "\\|")


def cell_text(cell, data):
    if cell is None:
        return ""
    if not isinstance(cell, tuple):
        return show(cell, data[cell]) if cell in data else "—"
    sep, keys = cell[0], cell[1:]
    if not any(k in data for k in keys):
        return "—"
    if sep == "–" and all(k in data for k in keys):  # a span a–b: its unit once
        parts = [number(k, data[k]) for k in keys]
        if len(set(u for _, u in parts)) == 1:
            unit = parts[0][1]
            return sep.join(t for t, _ in parts) + (" " + unit if unit and not FIGURES[keys[0]]["bare"] else "")
    return sep.join(show(k, data[k]) if k in data else "—" for k in keys)


def render_table(name, data):
    t = TABLES[name]
    head = t["head"] + t["cols"] + ["command", "date", "commit", "machine"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for labels, cells in t["rows"]:
        keys = []
        for c in cells:
            keys.extend(c[1:] if isinstance(c, tuple) else [c] if c is not None else [])
        meta = []
        for field in ("command", "date", "commit", "machine"):
            seen = []
            for k in keys:
                v = data.get(k, {}).get(field)
                if v and v not in seen:
                    seen.append(v)
            if field == "command":
                meta.append("; ".join("`%s`" % v for v in seen) or "—")
            else:
                meta.append("; ".join(seen) or "—")
        row = list(labels) + [cell_text(c, data) for c in cells] + meta
        lines.append("| " + " | ".join(esc(x) for x in row) + " |")
    return "\n".join(lines)


# ---- documents -------------------------------------------------------------------------------
TABLE_RE = re.compile(r"(<!-- bench:table ([A-Za-z0-9_]+) -->\n)(.*?)(<!-- /bench:table -->)", re.S)
INLINE_RE = re.compile(r"(<!-- bench:(?!table )([A-Za-z0-9_]+) -->)([^\n]*?)(<!-- /bench -->)")


def documents(root):
    paths = [os.path.join(root, "README.md")] + sorted(glob.glob(os.path.join(root, "docs", "*.md")))
    return [p for p in paths if os.path.exists(p)]


def render_text(text, data, problems, where):
    def table_sub(m):
        name = m.group(2)
        if name not in TABLES:
            problems.append("%s: no table %r in the layout (scripts/benchmarks.py)" % (where, name))
            return m.group(0)
        return m.group(1) + render_table(name, data) + "\n" + m.group(4)

    def inline_sub(m):
        name = m.group(2)
        if name not in FIGURES and name not in INLINE:
            problems.append("%s: no figure %r in the layout (scripts/benchmarks.py)" % (where, name))
            return m.group(0)
        return m.group(1) + show_inline(name, data) + m.group(4)

    text = TABLE_RE.sub(table_sub, text)
    return INLINE_RE.sub(inline_sub, text)


def load_data(root):
    path = os.path.join(root, DATA)
    return json.load(open(path, encoding="utf-8")) if os.path.exists(path) else {}


def write_data(root, data):
    with open(os.path.join(root, DATA), "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, sort_keys=True, ensure_ascii=False)
        f.write("\n")


def rendered(root, data, problems):
    """{path: (old text, new text)} of every document."""
    out = {}
    for path in documents(root):
        old = open(path, encoding="utf-8").read()
        try:
            new = render_text(old, data, problems, os.path.relpath(path, root))
        except ValueError as e:
            problems.append("%s: %s" % (os.path.relpath(path, root), e))
            new = old
        out[path] = (old, new)
    return out


def cmd_render(root):
    problems = []
    for path, (old, new) in rendered(root, load_data(root), problems).items():
        if new != old:
            open(path, "w", encoding="utf-8").write(new)
            print("rendered %s" % os.path.relpath(path, root))
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


def region_differences(where, text, data):
    """One line per generated region of `text` that differs from what render writes."""
    out = []
    line = lambda pos: text.count("\n", 0, pos) + 1
    for m in TABLE_RE.finditer(text):
        if m.group(2) in TABLES and m.group(3) != render_table(m.group(2), data) + "\n":
            new = (render_table(m.group(2), data) + "\n").splitlines()
            old = m.group(3).splitlines()
            i = next((i for i, (a, b) in enumerate(zip(old, new)) if a != b), min(len(old), len(new)))
            out.append("%s:%d: table %s differs from docs/benchmarks.json (run `python3 scripts/benchmarks.py render`): "
                       "%r, rendered %r" % (where, line(m.start(3)) + i, m.group(2), old[i] if i < len(old) else "",
                                            new[i] if i < len(new) else ""))
    for m in INLINE_RE.finditer(text):
        name = m.group(2)
        if (name in FIGURES or name in INLINE) and m.group(3) != show_inline(name, data):
            out.append("%s:%d: figure %s reads %r, docs/benchmarks.json gives %r (run `python3 scripts/benchmarks.py "
                       "render`)" % (where, line(m.start()), name, m.group(3), show_inline(name, data)))
    return out


MARKER_RE = re.compile(r"<!-- /?bench")


def stray_markers(where, text):
    """One line per marker that no region uses: a malformed opening (a trailing space, CRLF, a
    wrapped inline figure) or a missing closing marker, which render would otherwise skip, or
    let a table run on to the next table's end and swallow it."""
    out = []
    line = lambda pos: text.count("\n", 0, pos) + 1
    used = set()
    for m in TABLE_RE.finditer(text):
        used.update((m.start(1), m.start(4)))
        inner = MARKER_RE.search(m.group(3))
        if inner:
            out.append("%s:%d: table %s holds another marker before its end (a missing <!-- /bench:table -->?)"
                       % (where, line(m.start(3) + inner.start()), m.group(2)))
    for m in INLINE_RE.finditer(text):
        used.update((m.start(1), m.start(4)))
    for m in MARKER_RE.finditer(text):
        if m.start() not in used and not any(a < m.start() < b for a, b in
                                              ((t.start(3), t.end(3)) for t in TABLE_RE.finditer(text))):
            out.append("%s:%d: a bench marker that no region uses (malformed, or without its other half): %r"
                       % (where, line(m.start()), text[m.start():text.find("\n", m.start())][:60]))
    return out


def cmd_check(root):
    problems = []
    data = load_data(root)
    docs = rendered(root, data, problems)
    for path, (old, _) in docs.items():
        problems.extend(stray_markers(os.path.relpath(path, root), old))
    for path, (old, new) in docs.items():
        if new != old:
            problems.extend(region_differences(os.path.relpath(path, root), old, data))
    bench = docs.get(os.path.join(root, BENCHMARKS_MD), ("", ""))[0]
    in_bench = set(m.group(2) for m in TABLE_RE.finditer(bench))
    shown = set(k for name in in_bench if name in TABLES for k in table_keys(name))
    everywhere = set(m.group(2) for _, (old, _) in docs.items() for m in TABLE_RE.finditer(old))
    for name in TABLES:
        if name not in everywhere:
            problems.append("table %r of the layout is in no document" % name)
    for path, (old, _) in docs.items():
        for m in INLINE_RE.finditer(old):
            name = m.group(2)
            keys = INLINE[name]["keys"] if name in INLINE else [name]
            for k in keys:
                if k in FIGURES and k not in shown:
                    problems.append("%s: figure %r is shown in no table of %s" % (os.path.relpath(path, root), k, BENCHMARKS_MD))
    for key, entry in sorted(data.items()):
        if key not in shown:
            problems.append("%s: key %r is shown in no table of %s" % (DATA, key, BENCHMARKS_MD))
            continue
        for field in ("value", "unit", "command", "date", "commit", "machine"):
            if field not in entry:
                problems.append("%s: %s has no %s" % (DATA, key, field))
        if "date" in entry and not re.fullmatch(r"\d{4}-\d\d-\d\d", str(entry["date"])):
            problems.append("%s: %s: date %r is not YYYY-MM-DD" % (DATA, key, entry["date"]))
        if "value" in entry:
            try:
                show(key, entry)
            except ValueError as e:
                problems.append("%s: %s" % (DATA, e))
    for p in problems:
        print(p)
    return 1 if problems else 0


def known_keys():
    return set(k for name in TABLES for k in table_keys(name))


def cmd_record(root, path, command=None):
    run_file = json.load(open(path, encoding="utf-8"))
    meta, results = run_file.get("meta"), run_file.get("results")
    if not isinstance(meta, dict) or not isinstance(results, dict):
        print("%s: not a bench run's file ({\"meta\": {...}, \"results\": {...}})" % path, file=sys.stderr)
        return 2
    if command:
        meta = dict(meta, command=command)
    for field in ("command", "date", "commit", "machine"):
        if not meta.get(field):
            print("%s: meta has no %s" % (path, field), file=sys.stderr)
            return 2
    data, known = load_data(root), known_keys()
    recorded, ignored, newer = [], [], []
    for key, value in sorted(results.items()):
        if key not in known:
            ignored.append(key)
            continue
        # An old run file (make bench-record records every one in build/bench) must not replace a
        # figure measured later: dates are YYYY-MM-DD, so they compare as strings.
        if key in data and str(data[key].get("date", "")) > meta["date"]:
            newer.append(key)
            continue
        data[key] = {"value": value, "unit": FIGURES[key]["unit"], "command": meta["command"], "date": meta["date"],
                     "commit": meta["commit"], "machine": meta["machine"]}
        recorded.append(key)
    write_data(root, data)
    print("recorded %d figures from %s (%s, %s)" % (len(recorded), path, meta["command"], meta["date"]))
    if ignored:
        print("ignored (no table shows them): %s" % ", ".join(ignored), file=sys.stderr)
    if newer:
        print("kept (benchmarks.json has a later figure; edit it by hand to go back): %s" % ", ".join(newer),
              file=sys.stderr)
    return 0


def run_meta(command):
    """The meta of a bench run on this checkout: {command, date, commit, machine}."""
    def git(*a):
        return subprocess.run(["git", "-C", ROOT] + list(a), capture_output=True, text=True)
    rev = git("rev-parse", "--short=12", "HEAD")
    commit = rev.stdout.strip() if rev.returncode == 0 else "unknown"
    if rev.returncode == 0 and git("diff", "--quiet", "HEAD", "--").returncode != 0:
        commit += "-dirty"
    pretty = "Linux"
    try:
        for line in open("/etc/os-release"):
            if line.startswith("PRETTY_NAME="):
                pretty = line.split("=", 1)[1].strip().strip('"')
    except OSError:
        pass
    cpu = "CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"command": command, "date": time.strftime("%Y-%m-%d", time.gmtime()), "commit": commit,
            "machine": "%d-core %s, %s, host %s" % (cores, cpu, pretty, socket.gethostname())}


def build_arg(build):
    """BUILD_DIR as a command line would name it: relative to the checkout when inside it."""
    rel = os.path.relpath(os.path.abspath(build), ROOT)
    return os.path.abspath(build) if rel.startswith("..") else rel


def write_run(path, command, results):
    """Writes a bench run's file, {"meta", "results"}, for `record`."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        json.dump({"meta": run_meta(command), "results": results}, f, indent=2, sort_keys=True, ensure_ascii=False)
        f.write("\n")
    print("wrote %s: python3 scripts/benchmarks.py record %s && python3 scripts/benchmarks.py render" % (path, path),
          file=sys.stderr)


def main(argv):
    root = ROOT
    if "--root" in argv:
        i = argv.index("--root")
        root = os.path.abspath(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    cmd = argv[0]
    if cmd == "render" and len(argv) == 1:
        return cmd_render(root)
    if cmd == "check" and len(argv) == 1:
        return cmd_check(root)
    if cmd == "meta" and (len(argv) == 1 or (len(argv) == 3 and argv[1] == "--command")):
        meta = run_meta(argv[2] if len(argv) == 3 else None)
        print(json.dumps({k: v for k, v in meta.items() if v is not None}, ensure_ascii=False))
        return 0
    if cmd == "record" and len(argv) in (2, 4) and (len(argv) == 2 or argv[2] == "--command"):
        return cmd_record(root, argv[1], argv[3] if len(argv) == 4 else None)
    print("usage: benchmarks.py record FILE.json [--command CMD] | render | check | meta [--command CMD]", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
