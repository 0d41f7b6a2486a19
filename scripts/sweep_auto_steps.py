#!/usr/bin/env python3
"""mu_theta: auto on random networks inside the declared ranges (issue 12, part 2).

    scripts/sweep_auto_steps.py [BUILD_DIR] [--seed S] [--count N] [--jobs J] [--kind auv|mdp|both]
                                [--keep DIR]   (keep the drawn configs there, netI.yaml)

The grid of scripts/bench_steps.py is fixed; this draws networks that no test and no grid row
uses, the way a tester picks configurations inside the ranges: for the AUV plant K from 2 to
200, N from 20 to 2000, a minibatch from 1 to 10 that divides N, a heading range from 10 to 180
degrees (log-uniform draws), a combination rule, eta, U and the seeds; for the finite-MDP ring
the states, features (tiles or random), regions, episode length, slip, gamma and policies. Each
network runs Fast Diffusion with auto steps only (build/tests/bench/bench_steps --auto-only)
for a budget of epochs (up to 16 000) that keeps every run under about 3 minutes, and the table says whether it
diverged, the epoch it reached a squared empirical error of 1e-10, or the error when the budget
ended. Exit status 1 if any run diverged or failed. A drawn config that the loader refuses (for
example a finite MDP whose agents together leave a feature unvisited) is listed with the
loader's message and not run. Not part of CI: about 5 minutes for --count 24 with --jobs 2 on 2 cores.
Writes the run, {"meta", "results"}, to BUILD_DIR/bench/steps-sweep.json: python3
scripts/benchmarks.py record BUILD_DIR/bench/steps-sweep.json.
"""
import json
import math
import os
import random
import re
import statistics
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
from bench_steps import auto_fast_diffusion, setkey  # noqa: E402

# Agent-iterations per run (sim: about 20 M/s on this machine kind, so about 3 minutes at most).
WORK = 4.0e9
MAX_EPOCHS = 16000
MIN_EPOCHS = 300


def arg(name, default):
    return type(default)(sys.argv[sys.argv.index(name) + 1]) if name in sys.argv else default


def log_uniform_int(rng, lo, hi):
    return int(round(math.exp(rng.uniform(math.log(lo), math.log(hi)))))


def radius_for(k):
    """A radius that connects K random points in the unit square with a few neighbours each."""
    return round(min(0.9, math.sqrt(3.0 * math.log(max(k, 2)) / (math.pi * k)) + 0.02), 3)


def budget(k, n, b):
    per_epoch = k * n / b  # agent-iterations per epoch
    return int(max(MIN_EPOCHS, min(MAX_EPOCHS, WORK / per_epoch)))


def common(text, rng, k, n, b, out):
    text = setkey(text, "agents", k)
    text = setkey(text, "seed", rng.randrange(1, 1 << 30))
    text = setkey(text, "samples", n)
    text = setkey(text, "minibatch", b)
    text = setkey(text, "epochs", budget(k, n, b))
    text = setkey(text, "q", "auto")
    text = setkey(text, "eta", "%.1e" % math.exp(rng.uniform(math.log(1e-5), math.log(1e-2))))
    text = setkey(text, "U", rng.choice(["identity", "C"]))
    text = setkey(text, "dir", out)
    text = re.sub(r"\n  rule: [a-z_]+", "\n  rule: %s" % rng.choice(["metropolis", "laplacian", "max_degree"]), text, count=1)
    text = re.sub(r"\n  radius: [0-9.]+", "\n  radius: %s\n  max_attempts: 1000" % radius_for(k), text, count=1)
    return auto_fast_diffusion(text)


def draw_auv(rng, tmp, i):
    k = log_uniform_int(rng, 2, 200)
    b = rng.randint(1, 10)
    n = max(b, (log_uniform_int(rng, 20, 2000) // b) * b)
    n = n if n >= 20 else b * math.ceil(20 / b)
    heading = round(math.exp(rng.uniform(math.log(10), math.log(180))), 1)
    text = open(os.path.join(ROOT, "config", "small.yaml")).read()
    text = common(text, rng, k, n, b, os.path.join(tmp, "out%d" % i))
    text = text.replace("\n  importance: on_policy", "\n  importance: on_policy\n  auv:\n    heading_range_deg: %s" % heading, 1)
    return text, {"scenario": "auv_lqr", "K": k, "N": n, "B": b, "heading": heading}


def draw_mdp(rng, tmp, i):
    regions = rng.randint(2, 8)
    k = regions * rng.randint(1, 4)
    states = regions * rng.randint(3, 20)
    kind = rng.choice(["tiles", "random"])
    if kind == "tiles":  # tiles of equal width: M divides S
        features = rng.choice([m for m in range(2, min(32, states - 1) + 1) if states % m == 0] or [states])
    else:
        features = rng.randint(2, min(32, states - 1))
    length = rng.randint(2, 10)
    b = rng.choice([d for d in range(1, 11) if (length * 100) % d == 0])
    n = length * rng.randint(max(2, math.ceil(20 / length)), max(3, 2000 // length))
    n -= n % math.lcm(length, b)
    n = max(n, math.lcm(length, b) * math.ceil(20 / math.lcm(length, b)))
    lo = round(rng.uniform(0.05, 0.4), 2)
    mdp = {"states": states, "features": features, "feature_kind": kind, "slip": round(rng.uniform(0.0, 0.3), 2),
           "gamma": round(rng.uniform(0.5, 0.95), 2), "regions": regions, "episode_length": length,
           "behaviour_min": lo, "behaviour_max": round(1 - lo, 2)}
    text = open(os.path.join(ROOT, "config", "mdp-regions.yaml")).read()
    text = common(text, rng, k, n, b, os.path.join(tmp, "out%d" % i))
    for key, value in mdp.items():
        text = setkey(text, key, value)
    text = setkey(text, "alone", "false")
    return text, dict({"scenario": "finite_mdp", "K": k, "N": n, "B": b}, **mdp)


def main():
    build = sys.argv[1] if len(sys.argv) > 1 and not sys.argv[1].startswith("--") else os.path.join(ROOT, "build")
    seed, count, jobs, kind = arg("--seed", 1), arg("--count", 24), arg("--jobs", 2), arg("--kind", "both")
    tool = os.path.join(build, "tests", "bench", "bench_steps")
    rng = random.Random(seed)
    kinds = {"auv": [draw_auv], "mdp": [draw_mdp], "both": [draw_auv, draw_mdp]}[kind]
    keep = arg("--keep", "")
    if keep:
        os.makedirs(keep, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fdpe-sweep-auto-") as scratch:
        tmp = keep or scratch
        work = []
        for i in range(count):
            text, desc = kinds[i % len(kinds)](rng, tmp, i)
            path = os.path.join(tmp, "net%d.yaml" % i)
            open(path, "w").write(text.replace("profiles: dds/", "profiles: %s/config/dds/" % ROOT))
            desc["file"] = i
            work.append((desc, path))

        def one(item):
            desc, path = item
            p = subprocess.run([tool, "--auto-only", "--auto-budget", "1", path], capture_output=True, text=True)
            if p.returncode != 0:
                return desc, {"error": p.stderr.strip()[-300:]}
            return desc, json.loads(p.stdout.strip().splitlines()[-1])

        with ThreadPoolExecutor(max_workers=jobs) as ex:
            rows = list(ex.map(one, work))
    refused = [(d, j["refused"]) for d, j in rows if "refused" in j]
    rows = [(d, j) for d, j in rows if "refused" not in j]
    print("sweep seed %d: %d networks, %d drawn configs refused by the loader" % (seed, len(rows), len(refused)))
    for desc, why in refused:
        print("  refused net%d %s: %s" % (desc.pop("file"), json.dumps(desc), why))
    print("| net | scenario | K | N | B | other | auto (θ, ω) | budget | outcome |")
    print("|---|---|---|---|---|---|---|---|---|")
    bad = 0
    for desc, j in rows:
        i = desc["file"]
        other = ", ".join("%s %s" % (k, v) for k, v in desc.items() if k not in ("scenario", "K", "N", "B", "file"))
        if "error" in j:
            bad += 1
            print("| %d | %s | %d | %d | %d | %s | - | - | error: %s |" % (i, desc["scenario"], desc["K"], desc["N"], desc["B"], other, j["error"]))
            continue
        o = j["auto"]["outcome"]
        if o["diverged"]:
            bad += 1
            outcome = "**diverged**"
        elif o["epochs"] is not None:
            outcome = "1e-10 at epoch %d" % o["epochs"]
        else:
            outcome = "%.1e after the budget" % o["final_error"]
        print("| %d | %s | %d | %d | %d | %s | %.3g, %.3g | %d | %s |" % (
            i, desc["scenario"], desc["K"], desc["N"], desc["B"], other, j["auto"]["mu_theta"], j["auto"]["mu_omega"],
            j["budget_epochs"], outcome))
    print()
    print("diverged or failed: %d of %d" % (bad, len(rows)))
    reached = {"auv_lqr": [], "finite_mdp": []}
    not_reached = 0
    for desc, j in rows:
        if "error" not in j and not j["auto"]["outcome"]["diverged"]:
            epochs = j["auto"]["outcome"]["epochs"]
            if epochs is None:
                not_reached += 1
            else:
                reached[desc["scenario"]].append(epochs)
    results = {"steps_sweep_networks": len(rows), "steps_sweep_diverged": bad, "steps_sweep_not_reached": not_reached}
    for scenario, name in (("auv_lqr", "auv"), ("finite_mdp", "mdp")):
        if reached[scenario]:
            results["steps_sweep_%s_epochs_min" % name] = min(reached[scenario])
            results["steps_sweep_%s_epochs_median" % name] = statistics.median(reached[scenario])
            results["steps_sweep_%s_epochs_max" % name] = max(reached[scenario])
    from benchmarks import write_run  # noqa: E402  (the run's meta)
    default = count == 24 and kind == "both" and not keep
    write_run(os.path.join(build, "bench", "steps-sweep.json"), "make bench-steps-sweep SWEEP_SEED=%d" % seed if default
              else "python3 scripts/sweep_auto_steps.py %s" % " ".join(sys.argv[1:]), results)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
