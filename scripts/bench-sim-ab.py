#!/usr/bin/env python3
"""Side-by-side simulator throughput of two bench_sim binaries, in one run.

  python3 scripts/bench-sim-ab.py PREVIOUS_BENCH_SIM [CURRENT_BENCH_SIM] [--pairs N] [--filter NAME]

Runs the two binaries alternately (previous, current, previous, ...) N times each (default 5) on
one benchmark (default fast_diffusion) and prints every sample, both medians, both maxima and
the ratio of the medians. Alternating spreads the host's noise over both binaries; the maxima
show what each reaches in the quietest moments. With --concurrent, each pair runs both binaries
at the same time, each pinned to its own CPU (swapping CPUs from pair to pair), so that both
see the same moments of a host whose speed changes in steps; it then also prints the median of
the per-pair ratios and, per CPU, the ratio of the two binaries' medians on that CPU (the two
vCPUs of a shared host can differ in speed by 40 %). Build the previous binary from a worktree:

  git worktree add /tmp/prev <commit> && cmake -S /tmp/prev -B /tmp/prev/build -DCMAKE_BUILD_TYPE=Release \\
    && cmake --build /tmp/prev/build -j2 --target bench_sim
"""
import argparse
import json
import os
import statistics
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def command(binary, name, min_time):
    return [binary, "--benchmark_filter=Simulator.*/" + name + "$", "--benchmark_format=json",
            "--benchmark_min_time=%g" % min_time]


def parse(binary, name, out):
    benches = json.loads(out)["benchmarks"]
    if not benches:
        sys.exit("bench-sim-ab: %s has no benchmark BM_SimulatorEpochs/%s" % (binary, name))
    return benches[0]["agent_iterations_per_s"]


def sample(binary, name, min_time):
    out = subprocess.run(command(binary, name, min_time), check=True, capture_output=True, text=True).stdout
    return parse(binary, name, out)


def concurrent_pair(binaries, cpus, name, min_time):
    """Both binaries at once, binaries[i] pinned to cpus[i]; returns their rates."""
    procs = [subprocess.Popen(command(b, name, min_time), stdout=subprocess.PIPE, text=True,
                              preexec_fn=lambda c=c: os.sched_setaffinity(0, {c}))
             for b, c in zip(binaries, cpus)]
    outs = [p.communicate()[0] for p in procs]
    for b, p in zip(binaries, procs):
        if p.returncode != 0:
            sys.exit("bench-sim-ab: %s exited with %d" % (b, p.returncode))
    return [parse(b, name, o) for b, o in zip(binaries, outs)]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("previous")
    p.add_argument("current", nargs="?", default=os.path.join(ROOT, "build", "tests", "bench", "bench_sim"))
    p.add_argument("--pairs", type=int, default=5)
    p.add_argument("--filter", default="fast_diffusion")
    p.add_argument("--min-time", type=float, default=1.0, help="seconds per sample (default 1)")
    p.add_argument("--concurrent", action="store_true", help="run each pair at once, one CPU each")
    a = p.parse_args()
    for b in (a.previous, a.current):
        if not os.access(b, os.X_OK):
            sys.exit("bench-sim-ab: %s is not an executable" % b)
    prev, cur = [], []
    cpus = sorted(os.sched_getaffinity(0))
    on_cpu = {}  # --concurrent: cpu -> ([previous rates], [current rates])
    if a.concurrent and len(cpus) < 2:
        sys.exit("bench-sim-ab: --concurrent needs two CPUs")
    for i in range(a.pairs):
        if a.concurrent:
            pinned = (cpus[0], cpus[1]) if i % 2 == 0 else (cpus[1], cpus[0])
            rp, rc = concurrent_pair((a.previous, a.current), pinned, a.filter, a.min_time)
            prev.append(rp)
            cur.append(rc)
            on_cpu.setdefault(pinned[0], ([], []))[0].append(rp)
            on_cpu.setdefault(pinned[1], ([], []))[1].append(rc)
        else:
            prev.append(sample(a.previous, a.filter, a.min_time))
            cur.append(sample(a.current, a.filter, a.min_time))
        print("pair %d: previous %.2f M  current %.2f M  (%.3f)" % (i + 1, prev[-1] / 1e6, cur[-1] / 1e6, cur[-1] / prev[-1]),
              flush=True)
    mp, mc = statistics.median(prev), statistics.median(cur)
    pair_ratio = statistics.median([c / q for c, q in zip(cur, prev)])
    load = open("/proc/loadavg").read().split()[0]
    print("previous: median %.2f M, max %.2f M" % (mp / 1e6, max(prev) / 1e6))
    print("current:  median %.2f M, max %.2f M" % (mc / 1e6, max(cur) / 1e6))
    print("current / previous: median %.3f, max %.3f, median of the pairs' ratios %.3f (load at the end %s)" %
          (mc / mp, max(cur) / max(prev), pair_ratio, load))
    # Two vCPUs of one host need not run at the same speed: compare each binary on the same CPU.
    per_cpu = {}
    for c, (p_rates, c_rates) in sorted(on_cpu.items()):
        if p_rates and c_rates:
            per_cpu[c] = statistics.median(c_rates) / statistics.median(p_rates)
            print("cpu %d: previous median %.2f M, current median %.2f M, ratio %.3f" %
                  (c, statistics.median(p_rates) / 1e6, statistics.median(c_rates) / 1e6, per_cpu[c]))
    print(json.dumps({"benchmark": a.filter, "concurrent": a.concurrent, "previous": prev, "current": cur,
                      "median_ratio": mc / mp, "max_ratio": max(cur) / max(prev), "pair_ratio_median": pair_ratio,
                      "per_cpu_ratio": per_cpu,
                      "load": float(load)}))


if __name__ == "__main__":
    main()
