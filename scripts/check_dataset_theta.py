#!/usr/bin/python3
"""Recomputes, from the agents' own log files, the theta that an FDPE run of scenario.kind dataset
must reach, and compares it with what the run wrote (docs/datasets.md).

It reads the configuration (YAML) and every agent's file itself: CSV with the csv module, HDF5
(the Minari episode layout) with h5py. It does not read anything FDPE derived from them. Per
agent k, for each logged transition n:

    x_n  = f(s_n),  x'_n = f(s'_n), or 0 when the transition is terminal
    xi_n = exp(log pi(a_n|s_n) - log mu(a_n|s_n))   (or the log_ratio / xi columns, or 1)

then the network's estimates with tau_k = q J (q = algorithm.q, or 1/K):

    A = sum_k tau_k mean_n xi_n x_n (x_n - gamma x'_n)^T,  b = sum_k tau_k mean_n xi_n x_n r_n,
    C = sum_k tau_k mean_n x_n x_n^T,  U = (sum_k tau_k) I or C,

and the saddle point theta = (A^T C^-1 A + eta U)^-1 (eta U theta_prior + A^T C^-1 b), in numpy's
float64 (a condition number of H well below 1e6 leaves it exact to far better than 1e-9).

It compares that theta with the run's: summary.json's theta_emp and, per run, the agents' final
thetas (final_theta.csv), and prints the largest relative difference |run - here| / |here|.

Exit status: 0 when every compared theta is within --tol (default 1e-9), 1 when one is not, 2 on
unreadable or inconsistent input.

Usage: check_dataset_theta.py [--tol TOL] [--runs-too] CONFIG RESULTS_DIR
       --runs-too also checks every run's final thetas (converged runs only make sense).
"""
import argparse
import csv
import json
import math
import os
import sys

import numpy as np
import yaml


class InputError(Exception):
    pass


def columns_of(spec):
    """A column list as scenario.dataset writes it: a list, or one name with an {a..b} range."""
    if spec is None:
        return []
    if isinstance(spec, list):
        out = []
        for s in spec:
            out += columns_of(s)
        return out
    s = str(spec)
    if "{" in s and ".." in s:
        pre, rest = s.split("{", 1)
        rng, post = rest.split("}", 1)
        a, b = rng.split("..")
        return [pre + str(i) + post for i in range(int(a), int(b) + 1)]
    return [s]


def features(kind, fs, s):
    """f(s) for the feature maps of core/features.hpp."""
    s = [float(v) for v in s]
    n = len(s)
    if kind == "quadratic":
        return [s[i] * s[i] for i in range(n)] + [s[i] * s[j] for i in range(n) for j in range(i + 1, n)]
    if kind == "polynomial":
        out = [1.0] if fs.get("bias", False) else []
        for d in range(1, int(fs.get("degree", 2)) + 1):
            idx = [0] * d
            while True:
                v = s[idx[0]]
                for q in idx[1:]:
                    v *= s[q]
                out.append(v)
                p = d - 1
                while p >= 0 and idx[p] == n - 1:
                    p -= 1
                if p < 0:
                    break
                nv = idx[p] + 1
                for q in range(p, d):
                    idx[q] = nv
        return out
    if kind == "rbf":
        grid = fs["grid"]
        width = float(fs["width"])
        centres = [[]]
        for low, high, count in grid:
            pts = [0.5 * (low + high)] if count == 1 else [low + (high - low) * i / (count - 1) for i in range(count)]
            centres = [c + [p] for c in centres for p in pts]
        out = [math.exp(-sum((a - b) ** 2 for a, b in zip(s, c)) / (2 * width * width)) for c in centres]
        return out + ([1.0] if fs.get("bias", False) else [])
    if kind == "tiles":
        index, total = 0, 1
        for v, (low, high, count) in zip(s, fs["grid"]):
            c = int(math.floor((v - low) / (high - low) * count)) if v >= low else 0
            c = min(c, count - 1)
            index = index * count + c
            total *= count
        x = [0.0] * total
        x[index] = 1.0
        return x
    if kind == "one_hot":
        S = int(fs["states"])
        v = s[0]
        if v != math.floor(v) or not 0 <= v < S:
            raise InputError("state %r is not an index of the one_hot features" % v)
        x = [0.0] * S
        x[int(v)] = 1.0
        return x
    raise InputError("features.kind %s is not recomputed here" % kind)


def read_csv_log(path, d, agent, fleet):
    need = {}
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    agent_col = d.get("agent_column")
    out = []
    for row in rows:
        row = {k.strip().strip('"'): v for k, v in row.items()}
        if agent_col and agent_col in row and float(row[agent_col]) != agent:
            if fleet:
                continue
            raise InputError("%s: a row of agent %s" % (path, row[agent_col]))
        out.append(row)
    return out


def transitions(cfg, base, k):
    """Per transition: (s, a, r, s', terminal, weight source fields) of agent k."""
    d = cfg["scenario"]["dataset"]
    path = d["path"].replace("{id}", str(k))
    if not os.path.isabs(path):
        path = os.path.join(base, path)
    fmt = d.get("format") or ("csv" if path.endswith(".csv") else "hdf5")
    fleet = "{id}" not in d["path"]
    out = []
    if fmt == "csv":
        st, ac, nx = columns_of(d.get("state")), columns_of(d.get("action")), columns_of(d.get("next_state"))
        xc, xn = columns_of(d.get("x")), columns_of(d.get("x_next"))
        for row in read_csv_log(path, d, k, fleet):
            t = {
                "s": [float(row[c]) for c in st],
                "a": [float(row[c]) for c in ac],
                "s2": [float(row[c]) for c in nx],
                "r": float(row[d.get("reward", "reward")]),
                "terminal": d.get("terminal") and row[d["terminal"]].strip().lower() in ("1", "true", "1.0"),
                "x": [float(row[c]) for c in xc],
                "x2": [float(row[c]) for c in xn],
            }
            for key in ("behaviour_prob", "target_prob", "log_ratio", "xi"):
                name = d.get(key, key)
                if name in row:
                    t[key] = float(row[name])
            out.append(t)
        return out
    import h5py

    with h5py.File(path, "r") as f:
        eps = sorted((int(n[8:]), n) for n in f.keys() if n.startswith("episode_") and n[8:].isdigit())
        for _, name in eps:
            g = f[name]
            obs = np.asarray(g["observations"], dtype=np.float64).reshape(len(g["observations"]), -1)
            rew = np.asarray(g["rewards"], dtype=np.float64)
            T = len(rew)
            act = np.asarray(g["actions"], dtype=np.float64).reshape(T, -1) if "actions" in g else np.zeros((T, 0))
            term = np.asarray(g["terminations"]).astype(bool)
            infos = {}
            for key in ("behaviour_prob", "target_prob", "log_ratio", "xi"):
                nm = d.get(key, key)
                if "infos" in g and nm in g["infos"]:
                    v = np.asarray(g["infos"][nm], dtype=np.float64)
                    infos[key] = v[1:] if len(v) == T + 1 else v
            for t in range(T):
                tr = {"s": list(obs[t]), "a": list(act[t]), "s2": list(obs[t + 1]), "r": float(rew[t]),
                      "terminal": bool(term[t]), "x": [], "x2": []}
                for key, v in infos.items():
                    tr[key] = float(v[t])
                out.append(tr)
    return out


def log_target(d, s, a):
    tp = d.get("target_policy")
    if tp["kind"] == "tabular":
        p = float(tp["probabilities"][int(s[0])][int(a[0])])
        return math.log(p) if p > 0 else -math.inf
    K = np.array(tp["gain"], dtype=float)
    k0 = np.array(tp["offset"], dtype=float)
    S = np.array(tp["covariance"], dtype=float)
    m = K @ np.array(s) + k0
    z = np.array(a) - m
    _, logdet = np.linalg.slogdet(S)
    return float(-0.5 * z @ np.linalg.solve(S, z) - 0.5 * len(a) * math.log(2 * math.pi) - 0.5 * logdet)


def agent_estimates(cfg, base, k):
    sc = cfg["scenario"]
    d = sc["dataset"]
    fs = sc["features"]
    kind = fs["kind"]
    gamma = float(d["gamma"])
    weights = d.get("weights", "probabilities")
    A = b = C = None
    trs = transitions(cfg, base, k)
    for t in trs:
        x = np.array(t["x"] if kind == "columns" else features(kind, fs, t["s"]))
        x2 = np.zeros_like(x) if t["terminal"] else np.array(t["x2"] if kind == "columns" else features(kind, fs, t["s2"]))
        if weights == "on_policy":
            xi = 1.0
        elif weights == "xi":
            xi = t["xi"]
        elif weights == "log_ratio":
            xi = math.exp(t["log_ratio"])
        else:
            lp = log_target(d, t["s"], t["a"]) if d.get("target_policy") else (
                math.log(t["target_prob"]) if t["target_prob"] > 0 else -math.inf)
            xi = math.exp(lp - math.log(t["behaviour_prob"]))
        if A is None:
            M = len(x)
            A, b, C = np.zeros((M, M)), np.zeros(M), np.zeros((M, M))
        A += xi * np.outer(x, x - gamma * x2)
        b += xi * x * t["r"]
        C += np.outer(x, x)
    n = len(trs)
    return A / n, b / n, C / n


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config")
    ap.add_argument("results")
    ap.add_argument("--tol", type=float, default=1e-9)
    ap.add_argument("--runs-too", action="store_true")
    args = ap.parse_args()
    try:
        with open(args.config) as f:
            cfg = yaml.safe_load(f)
        base = os.path.dirname(os.path.abspath(args.config))
        K = int(cfg["swarm"]["agents"])
        al = cfg.get("algorithm", {})
        J = int(al["iterations"])
        q = al.get("q", "auto")
        q = 1.0 / K if q in (None, "auto") else float(q)
        tau = q * J
        eta = float(al.get("eta", 1e-4))
        Acc = bcc = Ccc = None
        for k in range(K):
            A, b, C = agent_estimates(cfg, base, k)
            Acc = tau * A if Acc is None else Acc + tau * A
            bcc = tau * b if bcc is None else bcc + tau * b
            Ccc = tau * C if Ccc is None else Ccc + tau * C
        M = len(bcc)
        U = K * tau * np.eye(M) if al.get("U", "identity") == "identity" else Ccc
        prior = np.array(al.get("theta_prior", [0.0] * M), dtype=float)
        CA = np.linalg.solve(Ccc, Acc)
        H = Acc.T @ CA + eta * U
        theta = np.linalg.solve(H, eta * U @ prior + Acc.T @ np.linalg.solve(Ccc, bcc))
        print("condition number of H: %.4g" % np.linalg.cond(H))
        with open(os.path.join(args.results, "summary.json")) as f:
            summary = json.load(f)
    except (OSError, KeyError, ValueError, InputError) as e:
        print("check_dataset_theta: %s" % e, file=sys.stderr)
        return 2
    worst = 0.0

    def compare(name, got):
        nonlocal worst
        got = np.array(got, dtype=float)
        rel = np.linalg.norm(got - theta) / np.linalg.norm(theta)
        worst = max(worst, rel)
        print("%-40s relative difference %.3e" % (name, rel))

    if summary.get("theta_emp") is not None:
        compare("summary.json theta_emp", summary["theta_emp"])
    if args.runs_too:
        with open(os.path.join(args.results, "final_theta.csv")) as f:
            for row in csv.DictReader(f):
                compare("%s agent %s" % (row["algorithm"], row["agent"]), [float(row["theta_%d" % i]) for i in range(M)])
    print("theta here: %s" % " ".join("%.17g" % v for v in theta))
    print("largest relative difference %.3e (tolerance %.1e): %s" % (worst, args.tol, "ok" if worst <= args.tol else "NOT within"))
    return 0 if worst <= args.tol else 1


if __name__ == "__main__":
    sys.exit(main())
