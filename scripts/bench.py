#!/usr/bin/env python3
"""FDPE benchmarks: measures the figures of docs/benchmarks.md.

  python3 scripts/bench.py [BUILD_DIR] [--k100] [--lossy] [--secure]
  python3 scripts/bench.py [BUILD_DIR] --lossy-only | --secure-only | --lockstep-only | --memory-only | --load-only
                                      | --checkpoint-only | --k100-lockstep-only

Prints every figure, then one JSON line of them (the last line of stdout), and writes the run,
{"meta": {command, date, commit, machine}, "results": {...}}, to BUILD_DIR/bench/<variant>.json
(bench, lossy, secure, lockstep, memory, load, checkpoint; load-hugetlb under GLIBC_TUNABLES with
glibc.malloc.hugetlb). Record it in docs/benchmarks.json and the docs with
  python3 scripts/benchmarks.py record BUILD_DIR/bench/<variant>.json && python3 scripts/benchmarks.py render

1. Simulator throughput (Google Benchmark, single thread, the paper's K=100 scenario).
2. K=2 swarm iteration time against a raw Fast DDS ping-pong of the same message, same run,
   with the exchange's own round trip and its K=2 round pattern (also pinned one process per CPU).
3. Swarm throughput (iterations/s per agent) for K=10 (and K=100 with --k100).
4. Peak RSS per agent process (from the agents' agent_end log lines).
5. Durable agents, K=10: iterations/s with a checkpoint every epoch and without periodic
   checkpoints (alternating runs, medians), and the recovery time of SIGKILLed agents (from the
   kill to the restarted agent computing past the epoch where it died, as fdpe-swarm measures it).
6. (--lossy, or --lossy-only) Lossy links: K=10 over 10 network namespaces (fdpe-swarm up
   --hosts 10, needs root), iterations/s per agent at 0, 5, 20 and 40% UDP loss on every host,
   with the default dds settings and with the lossy-link ones of docs/networks.md, interleaved in
   one session; each run checked bit for bit against the simulator.
7. (--secure, or --secure-only) DDS-Security (docs/security.md): K=2 iteration time and K=10
   iterations/s per agent, both combine protocols, secure against not, interleaved, medians of 3 runs each, every run
   checked bit for bit against the simulator.
8. The combine protocols (dds.combine_protocol, docs/dds.md), always; --lockstep-only alone: the
   K=2 swarm iteration time with reliable and with lockstep, with a checkpoint every epoch and
   every 100 epochs, against half the raw reliable round trip and against the bare BEST_EFFORT
   K=2 round (the lockstep floor: its mean over as many rounds as a swarm runs, as a swarm's
   iteration time is a mean), five interleaved rounds of all, medians; every swarm checked
   bit for bit. In the same rounds, pinned one process per CPU (the swarm's agents through
   scripts/pinned-agent.sh): the floor, the lockstep exchange alone and the lockstep swarm, so
   that what FDPE adds is seen apart from the scheduler's placement of threads. As root also K=10 over 10 namespaced hosts at 20% loss: reliable with the
   defaults, reliable with the lossy-link settings, lockstep; interleaved, medians of 3.
9. (--memory-only) Memory against N (the O(1) claim): K=2 lockstep swarms at N = 60, 6000 and
   60 000 samples per agent (B=2, 3 epochs, a checkpoint every epoch), each agent's peak RSS, its
   RSS at the end of the run and its largest checkpoint's size, with agent.checkpoint_max_rounds at its default and uncapped
   (a checkpoint interval of whole epochs, J = N / 2 rounds), interleaved; every swarm checked
   bit for bit against the simulator.
10. (--load-only) Loading a robot's log: build/tests/bench/bench_load, 10^6 transitions from CSV
   and from HDF5 (the Minari layout), episodes of 100 and of 1000 steps, medians of 5 interleaved
   loads, each in a fresh process; its JSON lines in BUILD_DIR/bench/load-<T>.json as before.
11. (--checkpoint-only) What a checkpoint costs: build/tests/bench/bench_checkpoint (encode,
   encode and durable save, the retention window's copy) with glibc's allocator defaults and with
   --keep-freed-memory, medians of 3 repetitions, wall time per call.
12. (--k100-lockstep-only) The paper's network of 100 lockstep agent processes for 200 epochs
   (tests/bench/k100-lockstep.yaml, about 5-8 minutes): wall time, start-up and the epochs'
   time (medians over agents, from their logs), iterations/s, the CPU and context switches of
   every process (getrusage of the waited-for descendants), the protocol's re-send counters
   summed over the agents' results files, RSS per agent; checked bit for bit against fdpe-sim.
Standard library only. Every swarm runs on its own DDS domain in a temporary folder.
"""
import datetime
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
from benchmarks import build_arg, write_run  # noqa: E402  (the run's meta: docs/benchmarks.md, "How to measure and record")

args = [a for a in sys.argv[1:] if not a.startswith("--")]
BUILD = os.path.abspath(args[0] if args else os.path.join(ROOT, "build"))
K100 = "--k100" in sys.argv
LOSSY_ONLY = "--lossy-only" in sys.argv
LOSSY = LOSSY_ONLY or "--lossy" in sys.argv
SECURE_ONLY = "--secure-only" in sys.argv
SECURE = SECURE_ONLY or "--secure" in sys.argv
LOCKSTEP_ONLY = "--lockstep-only" in sys.argv
MEMORY_ONLY = "--memory-only" in sys.argv
LOAD_ONLY = "--load-only" in sys.argv
CHECKPOINT_ONLY = "--checkpoint-only" in sys.argv
K100_LOCKSTEP_ONLY = "--k100-lockstep-only" in sys.argv
HUGETLB = re.search(r"glibc\.malloc\.hugetlb=[12]\b", os.environ.get("GLIBC_TUNABLES", "")) is not None
PROFILES = os.path.join(ROOT, "config", "dds", "fdpe-profiles.xml")


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)


def set_yaml_key(text, key, value):
    """`text` with the first `key:` line's value replaced by `value` (its comment kept)."""
    text, n = re.subn(r"(\n *%s: *)[^ #\n]+" % key, lambda m: m.group(1) + str(value), text, count=1)
    assert n == 1, key
    return text


def small_yaml(tmp, name, agents, epochs, domain, edges=None, only_fd=True, radius=None, q=None, base="small.yaml",
               checkpoint_every=None, dds_extra="", samples=None, checkpoint_max_rounds=None):
    text = open(os.path.join(ROOT, "config", base)).read()

    def setkey(key, value):
        nonlocal text
        text = set_yaml_key(text, key, value)

    setkey("agents", agents)
    setkey("epochs", epochs)
    setkey("run_id", name)
    setkey("dir", os.path.join(tmp, name))
    setkey("domain", domain)
    setkey("profiles", PROFILES)
    if radius is not None:
        setkey("radius", radius)
    if q is not None:
        setkey("q", q)
    if samples is not None:
        setkey("samples", samples)
    if edges is not None:
        text = re.sub(r"\ntopology:\n(  .*\n)+", "\ntopology:\n  kind: explicit\n  edges: %s\n" % json.dumps(edges), text)
    if only_fd:
        text = re.sub(r"\n  runs:.*?(\n\S)", "\n  runs:\n    - {name: fast_diffusion, algorithm: fast_diffusion, mu_theta: 6.0e-7, mu_omega: 2.0e-7}\\1",
                      text, flags=re.S)
    text += dds_extra  # small.yaml ends inside its dds: section
    if checkpoint_every is not None or checkpoint_max_rounds is not None:
        text += "agent:\n"
    if checkpoint_every is not None:
        text += "  checkpoint_every_epochs: %d\n" % checkpoint_every
    if checkpoint_max_rounds is not None:
        text += "  checkpoint_max_rounds: %d\n" % checkpoint_max_rounds
    path = os.path.join(tmp, name + ".yaml")
    open(path, "w").write(text)
    return path


def swarm(yaml_path, out_dir, extra=(), events=None):
    t0 = time.time()
    p = run([os.path.join(BUILD, "services", "swarm", "fdpe-swarm"), "up", yaml_path, "--no-progress", "--no-compare"]
            + list(extra))
    wall = time.time() - t0
    if events is not None:
        for line in p.stderr.splitlines():
            if line.startswith("{"):
                events.append(json.loads(line))
    summary = json.load(open(os.path.join(out_dir, "summary.json")))
    rss = []
    logs = os.path.join(out_dir, "logs")
    for f in os.listdir(logs):
        if f.startswith("agent-"):
            for line in open(os.path.join(logs, f)):
                j = json.loads(line)
                if j.get("event") == "agent_end":
                    rss.append(j["max_rss_kb"])
    return summary, rss, wall


# The dds settings docs/networks.md recommends for lossy links (next to the defaults).
LOSSY_LINK_DDS = "  heartbeat_ms: 5\n  announce_period_s: 1\n"


def lossy(results, tmp):
    """Section 6: one fast_diffusion run of 30 epochs (900 rounds) per point, compared with the
    simulator bit for bit; the defaults against the lossy-link settings, interleaved."""
    for loss in (0, 5, 20, 40):
        for label, dds in (("default", ""), ("lossy_link", LOSSY_LINK_DDS)):
            name = "bench-loss-%d-%s" % (loss, label)
            # Traffic leaves each namespace: a security decision is required (docs/security.md);
            # these measure the protocol, so plain DDS, asked for.
            y = small_yaml(tmp, name, 10, 30, 224, dds_extra="  participant_profile: fdpe_participant_lan\n"
                           "  security: off\n" + dds)
            out = os.path.join(tmp, name)
            t0 = time.time()
            p = subprocess.run([os.path.join(BUILD, "services", "swarm", "fdpe-swarm"), "up", y, "--no-progress",
                                "--hosts", "10", "--loss", str(loss)], capture_output=True, text=True)
            wall = time.time() - t0
            summary = json.load(open(os.path.join(out, "summary.json")))
            lost = 0
            for f in os.listdir(os.path.join(out, "logs")):
                if f.startswith("agent-"):
                    lost += sum(1 for line in open(os.path.join(out, "logs", f)) if '"event":"peer_lost"' in line)
            rate = summary["extra"]["iterations_per_s"]["fast_diffusion"]
            same = p.returncode == 0 and summary["extra"]["bit_identical_to_simulator"]["fast_diffusion"]
            key = "lossy_%dpct_%s" % (loss, label)
            results[key + "_iterations_per_s_per_agent"] = rate
            results[key + "_wall_s"] = wall
            results[key + "_peer_lost_events"] = lost
            results[key + "_bit_identical"] = same
            print("  loss %2d%%, %-10s: %5.0f iterations/s per agent, %3d peer_lost lines, same bits: %s (%.0f s)" % (
                loss, label, rate, lost, "yes" if same else "NO", wall), file=sys.stderr, flush=True)


def secure(results, tmp):
    """Section 7: fast_diffusion, K=2 (one edge, 60 epochs = 1800 rounds) and K=10 (30 epochs),
    both combine protocols, with dds.security on and off, alternating; medians of 3."""
    swarm_bin = os.path.join(BUILD, "services", "swarm", "fdpe-swarm")
    for protocol in ("reliable", "lockstep"):
        # The reliable keys keep their names of before the lockstep rows existed.
        prefix = "secure" if protocol == "reliable" else "secure_lockstep"
        for k, epochs, edges in ((2, 60, [[0, 1]]), (10, 30, None)):
            rates = {"plain": [], "secure": []}
            for rep in range(3):
                for label in ("plain", "secure"):
                    name = "bench-sec-%s-k%d-%s-%d" % (protocol, k, label, rep)
                    certs = os.path.join(tmp, name + "-certs")
                    extra = "  combine_protocol: %s\n" % protocol
                    extra += ("  security: %s\n" % certs) if label == "secure" else ""
                    y = small_yaml(tmp, name, k, epochs, 225, edges=edges, dds_extra=extra)
                    if label == "secure":
                        run([swarm_bin, "certs", y, certs])
                    p = subprocess.run([swarm_bin, "up", y, "--no-progress"], capture_output=True, text=True)
                    summary = json.load(open(os.path.join(tmp, name, "summary.json")))
                    same = p.returncode == 0 and summary["extra"]["bit_identical_to_simulator"]["fast_diffusion"]
                    if not same:
                        raise SystemExit("secure bench: %s did not end bit-identical (exit %d)" % (name, p.returncode))
                    rates[label].append(summary["extra"]["iterations_per_s"]["fast_diffusion"])
            for label in ("plain", "secure"):
                r = sorted(rates[label])[1]
                results["%s_k%d_%s_iterations_per_s_per_agent" % (prefix, k, label)] = r
                if k == 2:
                    results["%s_k2_%s_iteration_us" % (prefix, label)] = 1e6 / r
            plain = results["%s_k%d_plain_iterations_per_s_per_agent" % (prefix, k)]
            sec = results["%s_k%d_secure_iterations_per_s_per_agent" % (prefix, k)]
            results["%s_k%d_slowdown" % (prefix, k)] = plain / sec
            print("  %-8s K=%d: %6.0f iterations/s per agent plain, %6.0f secure (x%.2f slower)" % (
                protocol, k, plain, sec, plain / sec), file=sys.stderr, flush=True)


def pingpong_stats(path, pin=False, extra=(), samples=5000):
    """fdpe-dds-pingpong's JSON line: median_us, mean_us, p90_us, ... over `samples` rounds after 500."""
    cmd = [os.path.join(BUILD, "tests", "fdpe-dds-pingpong"), "--path", path, "--mode", "process",
           "--samples", str(samples), "--warmup", "500", "--profiles", PROFILES, "--domain", "223"]
    return json.loads(run(cmd + (["--pin"] if pin else []) + list(extra)).stdout.strip().splitlines()[-1])


def pingpong(path, pin=False, extra=()):
    return pingpong_stats(path, pin, extra)["median_us"]


PROTOCOLS = ("reliable", "lockstep")
# K=2 swarms of 1000 epochs x 30 rounds (about 2 s each): the agents' first epochs run beside the
# data generator's exit and the participants' initial announcements, which weigh on a run of
# 300 epochs (0.6 s) by about a tenth; the ping-pongs likewise drop their first 500 rounds.
K2_EPOCHS = 1000


def checked_swarm(y, out, what):
    p = subprocess.run([os.path.join(BUILD, "services", "swarm", "fdpe-swarm"), "up", y, "--no-progress"] + list(what[1:]),
                       capture_output=True, text=True)
    path = os.path.join(out, "summary.json")
    if p.returncode != 0 and not os.path.exists(path):
        raise SystemExit("bench: %s failed (exit %d)\n%s" % (what[0], p.returncode, p.stderr[-2000:]))
    summary = json.load(open(path))
    if p.returncode != 0 or not summary["extra"]["bit_identical_to_simulator"]["fast_diffusion"]:
        raise SystemExit("bench: %s did not end bit-identical (exit %d)\n%s" % (what[0], p.returncode, p.stderr[-2000:]))
    return summary["extra"]["iterations_per_s"]["fast_diffusion"]


def protocols(results, tmp):
    """Section 8: K=2 with both combine protocols against the raw round trips, interleaved; with a
    checkpoint every epoch (the default: at K=2 an epoch lasts about 2 ms, so the fsync rate
    bounds the iteration) and every 100 epochs."""
    med = lambda v: sorted(v)[len(v) // 2]
    raw, floor, floor_median, exchange = [], [], [], []
    variants = [(proto, every) for every in (1, 100) for proto in PROTOCOLS]
    rates = {v: [] for v in variants}
    # The same three pinned, one process per CPU (the swarm's agents through scripts/pinned-agent.sh):
    # on two vCPUs, where the scheduler puts the six hot threads moves a run's mean by a third
    # (docs/dds.md, "What lockstep costs and gains"); pinned, what FDPE adds is seen apart from that.
    pinned = {"floor": [], "exchange": [], "swarm": []}
    os.environ["FDPE_PINNED_AGENT_BIN"] = os.path.join(BUILD, "services", "agent", "fdpe-agent")
    pinned_agent = os.path.join(ROOT, "scripts", "pinned-agent.sh")
    for rep in range(5):
        raw.append(pingpong("raw"))
        # The floor as the swarm's figure is: a swarm's iteration time is its run's duration over
        # its rounds (1e6 / iterations_per_s), a mean, so the floor is the mean round of as many
        # rounds (K2_EPOCHS x 30) on bare Fast DDS. Its median is recorded beside it: on these
        # VMs a tail of slow rounds puts the mean well above the median, for FDPE and bare DDS alike.
        f = pingpong_stats("raw-symmetric", extra=["--best-effort"], samples=K2_EPOCHS * 30)
        floor.append(f["mean_us"])
        floor_median.append(f["median_us"])
        # Between the two: FDPE's lockstep exchange alone in the same pattern, no agent around it.
        exchange.append(pingpong_stats("symmetric", extra=["--combine-protocol", "lockstep"],
                                       samples=K2_EPOCHS * 30)["mean_us"])
        for proto, every in variants:
            name = "bench-proto-k2-%s-%d-%d" % (proto, every, rep)
            # The cap lifted to the interval itself: every 100 epochs means 3000 rounds here.
            y = small_yaml(tmp, name, 2, K2_EPOCHS, 220, edges=[[0, 1]], q=0.005, checkpoint_every=every,
                           checkpoint_max_rounds=every * 30, dds_extra="  combine_protocol: %s\n" % proto)
            rates[(proto, every)].append(checked_swarm(y, os.path.join(tmp, name), (name,)))
        pinned["floor"].append(pingpong_stats("raw-symmetric", pin=True, extra=["--best-effort"],
                                              samples=K2_EPOCHS * 30)["mean_us"])
        pinned["exchange"].append(pingpong_stats("symmetric", pin=True, extra=["--combine-protocol", "lockstep"],
                                                 samples=K2_EPOCHS * 30)["mean_us"])
        name = "bench-proto-k2-lockstep-100-pinned-%d" % rep
        y = small_yaml(tmp, name, 2, K2_EPOCHS, 220, edges=[[0, 1]], q=0.005, checkpoint_every=100,
                       checkpoint_max_rounds=100 * 30, dds_extra="  combine_protocol: lockstep\n")
        pinned["swarm"].append(1e6 / checked_swarm(y, os.path.join(tmp, name), (name, "--agent-bin", pinned_agent)))
    half = med(raw) / 2
    results["proto_raw_pingpong_rtt_median_us"] = med(raw)
    results["proto_best_effort_k2_round_mean_us"] = med(floor)
    results["proto_best_effort_k2_round_median_of_rounds_us"] = med(floor_median)
    results["proto_exchange_k2_lockstep_round_mean_us"] = med(exchange)
    results["proto_exchange_k2_lockstep_ratio_to_best_effort_round"] = med(exchange) / med(floor)
    for proto, every in variants:
        us = 1e6 / med(rates[(proto, every)])
        key = "proto_k2_%s_checkpoint_every_%d" % (proto, every)
        results[key + "_iteration_us"] = us
        results[key + "_ratio_to_half_raw_rtt"] = us / half
        results[key + "_ratio_to_best_effort_round"] = us / med(floor)
        print("  K=2 %-8s, checkpoint every %3d epochs: %6.1f us per iteration = %.2f x half the raw reliable "
              "round trip (%.1f us), %.2f x the bare BEST_EFFORT K=2 round (%.1f us)" % (
                  proto, every, us, us / half, half, us / med(floor), med(floor)), file=sys.stderr, flush=True)
    # The K=2 target: the lockstep iteration within 5% of the bare BEST_EFFORT K=2 round, with the
    # checkpoint interval that leaves the disk out of the round (with one every epoch, each 2 ms
    # epoch pays a file and a folder fsync: docs/benchmarks.md). Both are medians of 5 means of
    # 30 000 rounds; the floor's own spread over the five is printed beside it: on these shared
    # VMs it moves from run to run.
    key = "proto_k2_lockstep_checkpoint_every_100"
    ratio = results[key + "_ratio_to_best_effort_round"]
    lock_us = sorted(1e6 / v for v in rates[("lockstep", 100)])
    results["proto_best_effort_k2_round_min_us"] = min(floor)
    results["proto_best_effort_k2_round_max_us"] = max(floor)
    results[key + "_iteration_min_us"] = lock_us[0]
    results[key + "_iteration_max_us"] = lock_us[-1]
    results["proto_k2_lockstep_target_met"] = ratio <= 1.05
    print("  K=2 lockstep target (<= 1.05 x the bare BEST_EFFORT K=2 round, checkpoint every 100 epochs, "
          "means of %d rounds): %.3f, %s (lockstep %.1f us, %.1f..%.1f; floor %.1f us, %.1f..%.1f over %d runs, "
          "its median round %.1f us; the lockstep exchange alone %.1f us, %.2f x)" % (
              K2_EPOCHS * 30, ratio, "met" if ratio <= 1.05 else "NOT met", results[key + "_iteration_us"], lock_us[0],
              lock_us[-1], med(floor), min(floor), max(floor), len(floor), med(floor_median), med(exchange),
              med(exchange) / med(floor)), file=sys.stderr, flush=True)
    results["proto_k2_lockstep_checkpoint_every_100_over_exchange"] = results[key + "_iteration_us"] / med(exchange)
    pf, pe, ps = med(pinned["floor"]), med(pinned["exchange"]), med(pinned["swarm"])
    results["proto_pinned_best_effort_k2_round_mean_us"] = pf
    results["proto_pinned_best_effort_k2_round_min_us"] = min(pinned["floor"])
    results["proto_pinned_best_effort_k2_round_max_us"] = max(pinned["floor"])
    results["proto_pinned_exchange_k2_lockstep_round_mean_us"] = pe
    results["proto_pinned_k2_lockstep_checkpoint_every_100_iteration_us"] = ps
    results["proto_pinned_k2_lockstep_checkpoint_every_100_iteration_min_us"] = min(pinned["swarm"])
    results["proto_pinned_k2_lockstep_checkpoint_every_100_iteration_max_us"] = max(pinned["swarm"])
    results["proto_pinned_exchange_k2_lockstep_ratio_to_best_effort_round"] = pe / pf
    results["proto_pinned_k2_lockstep_checkpoint_every_100_ratio_to_best_effort_round"] = ps / pf
    results["proto_pinned_k2_lockstep_checkpoint_every_100_over_exchange"] = ps / pe
    print("  Pinned, one process per CPU (the same, medians of %d): floor %.1f us (%.1f..%.1f), lockstep exchange "
          "alone %.1f us (%.2f x), lockstep swarm %.1f us (%.1f..%.1f; %.2f x the floor, %.2f x its exchange alone); "
          "unpinned the swarm is %.2f x its exchange alone" % (
              len(pinned["floor"]), pf, min(pinned["floor"]), max(pinned["floor"]), pe, pe / pf, ps,
              min(pinned["swarm"]), max(pinned["swarm"]), ps / pf, ps / pe,
              results["proto_k2_lockstep_checkpoint_every_100_over_exchange"]), file=sys.stderr, flush=True)
    if os.geteuid() != 0:
        return
    lossy_variants = (("reliable", ""), ("reliable_lossy_link", LOSSY_LINK_DDS), ("lockstep", ""))
    lossy_rates = {v: [] for v, _ in lossy_variants}
    for rep in range(3):
        for label, extra in lossy_variants:
            proto = "lockstep" if label == "lockstep" else "reliable"
            name = "bench-proto-loss20-%s-%d" % (label, rep)
            y = small_yaml(tmp, name, 10, 30, 224, dds_extra="  participant_profile: fdpe_participant_lan\n"
                           "  security: off\n  combine_protocol: %s\n" % proto + extra)
            lossy_rates[label].append(checked_swarm(y, os.path.join(tmp, name), (name, "--hosts", "10", "--loss", "20")))
    for label, _ in lossy_variants:
        results["proto_loss20_k10_%s_iterations_per_s_per_agent" % label] = med(lossy_rates[label])
    lock = med(lossy_rates["lockstep"])
    for label in ("reliable", "reliable_lossy_link"):
        results["proto_loss20_k10_lockstep_over_%s" % label] = lock / med(lossy_rates[label])
    print("  K=10, 10 hosts, 20%% loss: reliable %.0f, reliable with the lossy-link settings %.0f, lockstep %.0f "
          "iterations/s per agent (x%.2f, x%.2f)" % (
              med(lossy_rates["reliable"]), med(lossy_rates["reliable_lossy_link"]), lock,
              lock / med(lossy_rates["reliable"]), lock / med(lossy_rates["reliable_lossy_link"])),
          file=sys.stderr, flush=True)


def memory(results, tmp):
    """Section 9: an agent's peak RSS against N, the checkpoint interval capped (the default) and
    uncapped, interleaved; the growth per added sample from N = 60."""
    ns = (60, 6000, 60000)
    variants = (("capped", None), ("uncapped", 2 ** 62))
    for n in ns:
        for label, cap in variants:
            name = "bench-mem-%d-%s" % (n, label)
            y = small_yaml(tmp, name, 2, 3, 225, edges=[[0, 1]], q=0.005, checkpoint_every=1, samples=n,
                           checkpoint_max_rounds=cap, dds_extra="  combine_protocol: lockstep\n")
            out = os.path.join(tmp, name)
            checked_swarm(y, out, (name,))
            rss, end = [], []
            for f in os.listdir(os.path.join(out, "logs")):
                if f.startswith("agent-"):
                    for line in open(os.path.join(out, "logs", f)):
                        if '"event":"agent_end"' in line:
                            rss.append(json.loads(line)["max_rss_kb"])
                            end.append(json.loads(line)["rss_kb"])
            ckpts = os.path.join(out, "state", "agent-0", "checkpoints")
            # The largest generation kept: the run end's, the retention window without the algorithm's
            # state (the newest is the small "complete" one).
            largest = max(os.path.getsize(os.path.join(ckpts, f)) for f in os.listdir(ckpts) if f.endswith(".bin"))
            results["mem_n%d_%s_peak_rss_kb" % (n, label)] = max(rss)
            results["mem_n%d_%s_end_rss_kb" % (n, label)] = max(end)
            results["mem_n%d_%s_checkpoint_bytes" % (n, label)] = largest
            shutil.rmtree(out)  # the 60 000-sample folders hold tens of MB of dataset copies
    for label, _ in variants:
        for what in ("peak", "end"):
            base = results["mem_n60_%s_%s_rss_kb" % (label, what)]
            for n in ns[1:]:
                results["mem_n%d_%s_%s_bytes_per_added_sample" % (n, label, what)] = (
                    (results["mem_n%d_%s_%s_rss_kb" % (n, label, what)] - base) * 1024.0 / (n - 60))
    # From N = 6000 on the retention window no longer grows (the checkpoint cap): what remains is the data.
    results["mem_n6000_to_n60000_capped_end_bytes_per_added_sample"] = (
        (results["mem_n60000_capped_end_rss_kb"] - results["mem_n6000_capped_end_rss_kb"]) * 1024.0 / (60000 - 6000))
    for what in ("peak", "end"):
        print("  %s RSS per agent (MiB), N = %s: capped %s; uncapped %s" % (
            what, ", ".join(str(n) for n in ns),
            " / ".join("%.1f" % (results["mem_n%d_capped_%s_rss_kb" % (n, what)] / 1024) for n in ns),
            " / ".join("%.1f" % (results["mem_n%d_uncapped_%s_rss_kb" % (n, what)] / 1024) for n in ns)),
            file=sys.stderr, flush=True)


def load(results, tmp):
    """Section 10: bench_load for episodes of 100 and of 1000 steps; its JSON lines (one per load,
    then the summary) in BUILD/bench/load-<T>.json, its summary's figures as load_t<T>_<name>
    (load_hugetlb_t<T>_<name> under GLIBC_TUNABLES=glibc.malloc.hugetlb=1)."""
    out = os.path.join(BUILD, "bench")
    os.makedirs(out, exist_ok=True)
    prefix = "load_hugetlb" if HUGETLB else "load"
    for t in (100, 1000):
        p = subprocess.run([os.path.join(BUILD, "tests", "bench", "bench_load"), "--episode", str(t), "--repeat", "5",
                            "--dir", os.path.join(out, "load-files")], stdout=subprocess.PIPE, text=True)
        open(os.path.join(out, "load-%d.json" % t), "w").write(p.stdout)
        if p.returncode != 0:
            raise SystemExit("bench: bench_load --episode %d failed (exit %d)" % (t, p.returncode))
        summary = json.loads(p.stdout.strip().splitlines()[-1])
        print(json.dumps(summary), file=sys.stderr, flush=True)
        for k, v in summary.items():
            if k not in ("summary", "transitions", "episode_steps", "repeat"):
                results["%s_t%d_%s" % (prefix, t, k)] = v


def checkpoint(results, tmp):
    """Section 11: build/tests/bench/bench_checkpoint with glibc's allocator defaults and with
    --keep-freed-memory (what the services set), medians of 3 repetitions each, in ms per call:
    encode, encode and durable save (wall time: it waits for the disk), the retention window's copy
    into a fresh state and into one that has its storage. Keys ckpt_<what>_<R>_rounds_<L>_lane(s)
    [_keep]_ms; the copies with --keep-freed-memory only."""
    del tmp
    for keep in (False, True):
        p = run([os.path.join(BUILD, "tests", "bench", "bench_checkpoint"), "--benchmark_repetitions=3",
                 "--benchmark_report_aggregates_only=true", "--benchmark_format=json"] +
                (["--keep-freed-memory"] if keep else []))
        for b in json.loads(p.stdout)["benchmarks"]:
            if b.get("aggregate_name") != "median":
                continue
            m = re.match(r"(\w+)/rounds:(\d+)/lanes:(\d+)", b["run_name"])
            what = {"Encode": "encode", "EncodeAndSave": "save", "Copy": "copy_fresh", "CopyIntoReused": "copy_reused"}
            if not m or m.group(1) not in what or b["time_unit"] != "ms":
                raise SystemExit("bench: unexpected bench_checkpoint result %s (%s)" % (b["run_name"], b["time_unit"]))
            if what[m.group(1)].startswith("copy") and not keep:
                continue
            lanes = "1_lane" if m.group(3) == "1" else "%s_lanes" % m.group(3)
            key = "ckpt_%s_%s_rounds_%s%s_ms" % (what[m.group(1)], m.group(2), lanes,
                                                 "_keep" if keep and not what[m.group(1)].startswith("copy") else "")
            results[key] = b["real_time"]


def k100_lockstep(results, tmp):
    """Section 12: tests/bench/k100-lockstep.yaml under fdpe-swarm up, in `tmp`, on domain 226.
    Keys k100_lockstep_*."""
    text = open(os.path.join(ROOT, "tests", "bench", "k100-lockstep.yaml")).read()
    out = os.path.join(tmp, "k100-lockstep")
    for key, value in (("dir", out), ("domain", 226), ("profiles", PROFILES)):
        text = set_yaml_key(text, key, value)
    y = os.path.join(tmp, "k100-lockstep.yaml")
    open(y, "w").write(text)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    p = subprocess.run([os.path.join(BUILD, "services", "swarm", "fdpe-swarm"), "up", y, "--no-progress"],
                       capture_output=True, text=True)
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    summary_path = os.path.join(out, "summary.json")
    if not os.path.exists(summary_path):
        raise SystemExit("bench: the K=100 lockstep swarm failed (exit %d)\n%s" % (p.returncode, p.stderr[-2000:]))
    summary = json.load(open(summary_path))
    if p.returncode != 0 or not summary["extra"]["bit_identical_to_simulator"]["fast_diffusion"]:
        raise SystemExit("bench: the K=100 lockstep swarm did not end bit-identical (exit %d)" % p.returncode)
    med = lambda v: sorted(v)[len(v) // 2]
    stamp = lambda j: datetime.datetime.strptime(j["ts"].rstrip("Z"), "%Y-%m-%dT%H:%M:%S.%f")
    logs = os.path.join(out, "logs")
    launch = stamp(json.loads(open(os.path.join(logs, "swarm.log")).readline()))
    startup, epochs, rss = [], [], []
    for f in os.listdir(logs):
        if not f.startswith("agent-"):
            continue
        first = end = None
        for line in open(os.path.join(logs, f)):
            j = json.loads(line)
            if j.get("event") == "epoch" and first is None:
                first = stamp(j)
            elif j.get("event") == "run_end":
                end = stamp(j)
            elif j.get("event") == "agent_end":
                rss.append(j["max_rss_kb"])
        startup.append((first - launch).total_seconds())
        epochs.append((end - first).total_seconds())
    counters = {k: 0 for k in ("retransmit_timeouts", "retransmitted", "duplicates", "unrepaired_timeouts",
                               "resend_requests", "published")}
    edges = 0
    agents = os.path.join(out, "agents")
    for f in os.listdir(agents):
        a = json.load(open(os.path.join(agents, f)))
        edges += a["degree"]
        for k in counters:
            counters[k] += a["counters"][k]
    user = after.ru_utime - before.ru_utime
    system = after.ru_stime - before.ru_stime
    rounds = counters.pop("published") // len(os.listdir(agents))  # every agent publishes every round once
    results["k100_lockstep_wall_s"] = wall
    results["k100_lockstep_startup_s"] = med(startup)
    results["k100_lockstep_epochs_s"] = med(epochs)
    results["k100_lockstep_iterations_per_s_per_agent"] = summary["extra"]["iterations_per_s"]["fast_diffusion"]
    results["k100_lockstep_cpu_user_s"] = user
    results["k100_lockstep_cpu_system_s"] = system
    results["k100_lockstep_cpu_per_vector_ms"] = 1e3 * (user + system) / (rounds * edges)
    results["k100_lockstep_voluntary_switches"] = after.ru_nvcsw - before.ru_nvcsw
    results["k100_lockstep_involuntary_switches"] = after.ru_nivcsw - before.ru_nivcsw
    for k, v in counters.items():
        results["k100_lockstep_" + k] = v
    results["k100_lockstep_rss_kb_median"] = med(rss)
    results["k100_lockstep_rss_kb_max"] = max(rss)
    print("  K=100 lockstep, 200 epochs: %.0f iterations/s per agent, wall %.0f s (start-up %.0f s, epochs %.0f s), "
          "CPU %.0f s user + %.0f s system, %d rounds x %d directed edges" % (
              results["k100_lockstep_iterations_per_s_per_agent"], wall, med(startup), med(epochs), user, system,
              rounds, edges), file=sys.stderr, flush=True)


# The make target of each variant: the command recorded with its figures.
VARIANTS = {"--lossy-only": ("lossy", "make bench-lossy"), "--secure-only": ("secure", "make bench-secure"),
            "--lockstep-only": ("lockstep", "make bench-lockstep"), "--memory-only": ("memory", "make bench-memory"),
            "--load-only": ("load", "make bench-load"), "--checkpoint-only": ("checkpoint", "make bench-checkpoint"),
            "--k100-lockstep-only": ("k100-lockstep", "make bench-k100-lockstep")}


def record_run(results):
    """Writes BUILD/bench/<variant>.json ({"meta", "results"}) for scripts/benchmarks.py record."""
    flags = [a for a in sys.argv[1:] if a.startswith("--")]
    only_flags = [f for f in flags if f in VARIANTS]
    variant, command = VARIANTS[only_flags[0]] if only_flags else ("bench", "make bench")
    if flags and flags != only_flags[:1]:  # not what a make target runs
        command = "python3 scripts/bench.py %s %s" % (build_arg(BUILD), " ".join(flags))
    if variant == "load" and HUGETLB:
        variant = "load-hugetlb"
    if os.environ.get("GLIBC_TUNABLES"):
        command = "GLIBC_TUNABLES=%s %s" % (os.environ["GLIBC_TUNABLES"], command)
    write_run(os.path.join(BUILD, "bench", variant + ".json"), command, results)


def only(section):
    """Runs one section alone (--lossy-only, --secure-only, ...) and prints its figures."""
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        section(results, tmp)
    for k, v in results.items():
        print("%-48s %s" % (k, ("%.4g" % v) if isinstance(v, float) else v))
    record_run(results)
    print(json.dumps(results))


def main():
    only_flags = [a for a in sys.argv[1:] if a in VARIANTS]
    if len(only_flags) > 1:
        raise SystemExit("bench.py: one --*-only section at a time, not %s" % " and ".join(only_flags))
    if SECURE_ONLY or LOSSY_ONLY or LOCKSTEP_ONLY or MEMORY_ONLY or LOAD_ONLY or CHECKPOINT_ONLY or K100_LOCKSTEP_ONLY:
        only(secure if SECURE_ONLY else lossy if LOSSY_ONLY else memory if MEMORY_ONLY else load if LOAD_ONLY
             else checkpoint if CHECKPOINT_ONLY else k100_lockstep if K100_LOCKSTEP_ONLY else protocols)
        return
    results = {}
    # 1. simulator
    out = run([os.path.join(BUILD, "tests", "bench", "bench_sim"), "--benchmark_filter=Simulator",
               "--benchmark_repetitions=5", "--benchmark_report_aggregates_only=true",
               "--benchmark_format=json"]).stdout
    for b in json.loads(out)["benchmarks"]:
        if b.get("aggregate_name") == "median":
            results["sim_" + b["run_name"].split("/")[-1] + "_agent_iterations_per_s"] = b["agent_iterations_per_s"]
    # 2. K=2 iteration time against a raw Fast DDS ping-pong of the same message, same run.
    #    Domains 220..223 stay clear of the tests' locked domains (100..219).
    raw = pingpong("raw")
    results["raw_pingpong_rtt_median_us"] = raw
    results["exchange_pingpong_rtt_median_us"] = pingpong("exchange")
    results["exchange_k2_round_median_us"] = pingpong("symmetric")
    results["raw_k2_round_median_us"] = pingpong("raw-symmetric")
    results["raw_pingpong_rtt_median_us_pinned"] = pingpong("raw", pin=True)
    results["exchange_k2_round_median_us_pinned"] = pingpong("symmetric", pin=True)
    results["raw_k2_round_median_us_pinned"] = pingpong("raw-symmetric", pin=True)
    with tempfile.TemporaryDirectory() as tmp:
        y = small_yaml(tmp, "bench-k2", 2, 300, 220, edges=[[0, 1]], q=0.005)  # two agents need a smaller q
        summary, rss, _ = swarm(y, os.path.join(tmp, "bench-k2"))
        rate = summary["extra"]["iterations_per_s"]["fast_diffusion"]
        results["k2_iterations_per_s"] = rate
        results["k2_iteration_us"] = 1e6 / rate
        results["k2_ratio_to_half_raw_rtt"] = (1e6 / rate) / (raw / 2)
        # The floor of that ratio on this host: the same round pattern on bare Fast DDS.
        results["raw_k2_round_ratio_to_half_raw_rtt"] = results["raw_k2_round_median_us"] / (raw / 2)
        results["k2_rss_kb_max"] = max(rss)
        y = small_yaml(tmp, "bench-k10", 10, 100, 221)
        summary, rss, wall = swarm(y, os.path.join(tmp, "bench-k10"))
        results["k10_iterations_per_s_per_agent"] = summary["extra"]["iterations_per_s"]["fast_diffusion"]
        results["k10_rss_kb_mean"] = sum(rss) / len(rss)
        results["k10_wall_s"] = wall
        if K100:
            # Discovery of 101 participants on 2 vCPUs can take longer than the default 120 s.
            y = small_yaml(tmp, "bench-k100", 100, 10, 3, radius=0.2, q=0.01,
                           dds_extra="  start_timeout_s: 600\n  datagen_linger_s: 600\n")
            summary, rss, wall = swarm(y, os.path.join(tmp, "bench-k100"))
            results["k100_iterations_per_s_per_agent"] = summary["extra"]["iterations_per_s"]["fast_diffusion"]
            results["k100_rss_kb_mean"] = sum(rss) / len(rss)
            results["k100_wall_s"] = wall
        # 5. durable agents
        with_ckpt, without = [], []
        for i in range(3):
            for every, into in ((1, with_ckpt), (100000, without)):
                name = "bench-ckpt-%d-%d" % (every, i)
                y = small_yaml(tmp, name, 10, 300, 222, checkpoint_every=every, checkpoint_max_rounds=every * 30)
                summary, _, _ = swarm(y, os.path.join(tmp, name))
                into.append(summary["extra"]["iterations_per_s"]["fast_diffusion"])
        med = lambda v: sorted(v)[len(v) // 2]
        results["k10_iterations_per_s_checkpoint_every_epoch"] = med(with_ckpt)
        results["k10_iterations_per_s_no_periodic_checkpoint"] = med(without)
        results["k10_checkpoint_cost_fraction"] = 1 - med(with_ckpt) / med(without)
        events = []
        y = small_yaml(tmp, "bench-chaos", 10, 300, 222)
        swarm(y, os.path.join(tmp, "bench-chaos"), ["--restart", "on-failure", "--chaos-kills", "5", "--chaos-seed", "7"],
              events)
        downs = sorted(e["down_s"] for e in events if e.get("event") == "recovered")
        if downs:
            results["k10_recovery_s_median"] = med(downs)
            results["k10_recovery_s_max"] = downs[-1]
            results["k10_recoveries"] = len(downs)
        protocols(results, tmp)
        if LOSSY:
            lossy(results, tmp)
        if SECURE:
            secure(results, tmp)
    for k, v in results.items():
        print("%-40s %s" % (k, ("%.4g" % v) if isinstance(v, float) else v))
    record_run(results)
    print(json.dumps(results))


if __name__ == "__main__":
    main()
