#!/usr/bin/env python3
"""mu_theta: auto / mu_omega: auto against a grid search of constant steps (issue 12, part 2).

    scripts/bench_steps.py BUILD_DIR [--quick] [--jobs N]

Writes one config per network of the declared grid below (from config/small.yaml, with Fast
Diffusion's steps set to auto and q = 1/K), runs build/tests/bench/bench_steps on each (the auto
steps, then a coordinate search of constant steps around them, in half octaves: see its header)
and prints the table of docs/benchmarks.md: epochs to a mean squared empirical error of 1e-10
with auto (which may take 4 times the budget) and with the best constant pair found within the
budget, and their ratio. Not part of CI: the whole grid takes about 20 minutes with --jobs 2 on 2
cores (--quick: the first five networks). Writes the run, {"meta", "results"}, to
BUILD_DIR/bench/steps.json: python3 scripts/benchmarks.py record BUILD_DIR/bench/steps.json.
"""
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))

# (name, agents, radius, samples, minibatch, heading_deg, epochs budget). The radius keeps the
# random geometric graph connected with a few neighbours per agent at each K.
GRID = [
    ("base K20 N60 B2 180deg", 20, 0.4, 60, 2, 180, 3000),
    ("K2", 2, 0.5, 60, 2, 180, 3000),
    ("K5", 5, 0.5, 60, 2, 180, 3000),
    ("K100 r0.2 (paper)", 100, 0.2, 60, 2, 180, 3000),
    ("K200", 200, 0.15, 60, 2, 180, 2000),
    ("N20", 20, 0.4, 20, 2, 180, 3000),
    ("N200", 20, 0.4, 200, 2, 180, 3000),
    ("N2000", 20, 0.4, 2000, 2, 180, 1000),
    ("B1", 20, 0.4, 60, 1, 180, 3000),
    ("B5", 20, 0.4, 60, 5, 180, 3000),
    ("B10", 20, 0.4, 60, 10, 180, 3000),
    ("heading 10deg", 20, 0.4, 60, 2, 10, 3000),
    ("heading 45deg", 20, 0.4, 60, 2, 45, 3000),
    ("heading 90deg", 20, 0.4, 60, 2, 90, 3000),
    ("K200 N2000 B1", 200, 0.15, 2000, 1, 180, 300),
    ("K2 N20 B10 10deg", 2, 0.5, 20, 10, 10, 3000),
    ("K50 N600 B5 30deg", 50, 0.25, 600, 5, 30, 2000),
]
# Presets, with Fast Diffusion's steps switched to auto (their own q and budgets).
PRESETS = [("small.yaml", 3000), ("auv-default.yaml", 2000), ("mdp-regions.yaml", 2000)]


def setkey(text, key, value):
    text, n = re.subn(r"(\n *%s: *)[^ #\n]+" % key, lambda m: m.group(1) + str(value), text, count=1)
    assert n == 1, key
    return text


def auto_fast_diffusion(text):
    text, n = re.subn(r"(algorithm: fast_diffusion[^\n]*\n\s+)mu_theta: [^\n]*\n(\s+)mu_omega: [^\n]*",
                      r"\1mu_theta: auto\n\2mu_omega: auto", text, count=1)
    assert n == 1, "no fast_diffusion run"
    return re.sub(r"(mu_omega: auto\n\s+)decay: [^\n]*", r"\1decay: 0", text, count=1)


def grid_config(tmp, name, agents, radius, samples, minibatch, heading, epochs):
    text = open(os.path.join(ROOT, "config", "small.yaml")).read()
    text = setkey(text, "agents", agents)
    text = setkey(text, "radius", radius)
    text = setkey(text, "samples", samples)
    text = setkey(text, "minibatch", minibatch)
    text = setkey(text, "epochs", epochs)
    text = setkey(text, "q", "auto")
    text = setkey(text, "dir", os.path.join(tmp, "out"))
    text = text.replace("\n  importance: on_policy", "\n  importance: on_policy\n  auv:\n    heading_range_deg: %s" % heading, 1)
    text = auto_fast_diffusion(text)
    path = os.path.join(tmp, re.sub(r"[^A-Za-z0-9]+", "_", name) + ".yaml")
    open(path, "w").write(text)
    return path


def preset_config(tmp, preset, epochs):
    text = open(os.path.join(ROOT, "config", preset)).read()
    text = setkey(text, "epochs", epochs)
    text = auto_fast_diffusion(text)
    path = os.path.join(tmp, "preset_" + preset)
    open(path, "w").write(text.replace("profiles: dds/", "profiles: %s/config/dds/" % ROOT))
    return path


def main():
    from benchmarks import build_arg, steps_slug, write_run  # the keys of docs/benchmarks.md's tables, the run's meta
    build = sys.argv[1] if len(sys.argv) > 1 and not sys.argv[1].startswith("--") else os.path.join(ROOT, "build")
    jobs = int(sys.argv[sys.argv.index("--jobs") + 1]) if "--jobs" in sys.argv else 2
    tool = os.path.join(build, "tests", "bench", "bench_steps")
    with tempfile.TemporaryDirectory(prefix="fdpe-bench-steps-") as tmp:
        work = [(n, grid_config(tmp, *g)) for g in GRID for n in [g[0]]]
        work += [(p + " (preset)", preset_config(tmp, p, e)) for p, e in PRESETS]
        if "--quick" in sys.argv:
            work = work[:5]

        def one(item):
            name, path = item
            out = subprocess.run([tool, path], check=True, capture_output=True, text=True).stdout
            j = json.loads(out.strip().splitlines()[-1])
            if "refused" in j:
                raise SystemExit("bench_steps: %s: %s" % (name, j["refused"]))
            return name, j

        with ThreadPoolExecutor(max_workers=jobs) as ex:
            rows = list(ex.map(one, work))
    print("| network | K | N | B | heading | auto: epochs to 1e-10 | best constant: epochs | best / auto steps (θ, ω) | auto ÷ best | constant pairs tried (diverged) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    results, ratios = {}, []
    for name, j in rows:
        a, b = j["auto"]["outcome"], j["best"]["outcome"]
        def cell(o, budget):
            if o["diverged"]:
                return "diverged"
            return str(o["epochs"]) if o["epochs"] is not None else "not in %d (%.1e)" % (budget, o["final_error"])
        if "ratio" in j:
            ratio = "%.2f" % j["ratio"]
            worst = max(worst, j["ratio"])
        elif a["epochs"] is None and not a["diverged"] and b["epochs"] is not None:
            ratio = "> %.1f" % (j["auto_budget_epochs"] / b["epochs"])
        elif a["epochs"] is not None and b["epochs"] is None and not a["diverged"]:
            ratio = "< %.2f" % (a["epochs"] / j["budget_epochs"])
        else:
            ratio = "n/a"
        factors = "2^%.1f, 2^%.1f" % (j["best"]["theta_half_octaves"] / 2, j["best"]["omega_half_octaves"] / 2)
        key = steps_slug(name)
        results[key + "_auto_epochs"] = a["epochs"] if a["epochs"] is not None else cell(a, j["auto_budget_epochs"])
        results[key + "_best_epochs"] = b["epochs"] if b["epochs"] is not None else cell(b, j["budget_epochs"])
        results[key + "_best_over_auto_steps"] = factors
        results[key + "_auto_over_best"] = j["ratio"] if "ratio" in j else ratio
        if "ratio" in j:
            ratios.append(j["ratio"])
        print("| %s | %d | %d | %d | %s | %s | %s | %s | %s | %d (%d) |" % (
            name, j["agents"], j["samples"], j["minibatch"], "%g°" % j["heading_range_deg"] if "heading_range_deg" in j else "-",
            cell(a, j["auto_budget_epochs"]), cell(b, j["budget_epochs"]), factors, ratio, j["grid_runs"], j["grid_diverged"]))
    diverged = [n for n, j in rows if j["auto"]["outcome"]["diverged"]]
    print()
    print("auto diverged on: %s" % (", ".join(diverged) if diverged else "none"))
    print("largest auto / best ratio where both reached the target: %.2f" % worst)
    results["steps_networks"] = len(rows)
    results["steps_auto_diverged"] = len(diverged)
    if ratios:
        results["steps_auto_over_best_min"] = min(ratios)
        results["steps_auto_over_best_median"] = statistics.median(ratios)
        results["steps_auto_over_best_max"] = max(ratios)
    quick = "--quick" in sys.argv
    write_run(os.path.join(build, "bench", "steps.json"), "python3 scripts/bench_steps.py %s --quick" % build_arg(build)
             if quick else "make bench-steps", results)
    return 1 if diverged else 0


if __name__ == "__main__":
    sys.exit(main())
