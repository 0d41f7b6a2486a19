#!/usr/bin/env python3
"""Independent check of FDPE's empirical saddle point theta_emp (paper eq. 36).

Reads an exported dataset (dataset/features.csv and dataset/meta.json, written by fdpe-sim when
output.export_dataset is true), rebuilds the network estimates

    A = sum_k tau_k mean_n xi_n x_n (x_n - gamma x'_n)^T
    b = sum_k tau_k mean_n xi_n x_n r_n
    C = sum_k tau_k mean_n x_n x_n^T
    U = (sum_k tau_k) I   (U = identity)   or   C   (U = C)

and solves

    theta = (A^T C^-1 A + eta U)^-1 (eta U theta_prior + A^T C^-1 b),  omega = C^-1 (b - A theta)

in exact rational arithmetic (fractions.Fraction of the parsed doubles, Gaussian elimination), so
the only rounding is the final conversion to float. It then compares with the theta_emp that the
project computed (meta.json) and prints both with the relative difference per component,
|project - exact| / |exact| (the absolute difference where exact is 0).

Exit status: 0 when the largest relative difference of theta is <= --tol (default 1e-9),
1 when it is larger, 2 on unreadable or inconsistent input. omega is printed for information.

Python standard library only.

Usage: check_theta_emp.py [--tol TOL] [--quiet] DIR
       DIR is a results folder (holding dataset/) or the dataset folder itself.
"""
import argparse
import csv
import json
import os
import sys
from fractions import Fraction


class InputError(Exception):
    pass


def exact(text):
    """The double that `text` denotes, as an exact rational (float() rounds correctly)."""
    return Fraction(float(text))


def zeros(r, c):
    return [[Fraction(0)] * c for _ in range(r)]


def matmul(a, b):
    n, m, p = len(a), len(b), len(b[0])
    return [[sum((a[i][k] * b[k][j] for k in range(m)), Fraction(0)) for j in range(p)] for i in range(n)]


def transpose(a):
    return [list(col) for col in zip(*a)]


def solve(a, rhs):
    """Solves a X = rhs exactly (a: n x n, rhs: n x p) by Gauss-Jordan elimination."""
    n = len(a)
    p = len(rhs[0])
    m = [list(a[i]) + list(rhs[i]) for i in range(n)]
    for col in range(n):
        piv = next((r for r in range(col, n) if m[r][col] != 0), None)
        if piv is None:
            raise InputError("matrix is singular (column %d)" % col)
        m[col], m[piv] = m[piv], m[col]
        pv = m[col][col]
        m[col] = [v / pv for v in m[col]]
        for r in range(n):
            if r != col and m[r][col] != 0:
                f = m[r][col]
                m[r] = [vr - f * vc for vr, vc in zip(m[r], m[col])]
    return [row[n:n + p] for row in m]


def column(v):
    return [[x] for x in v]


def numbers(meta, key):
    """meta[key] as exact rationals, preferring the %.17g texts of key_text."""
    if key + "_text" in meta:
        return [exact(s) for s in meta[key + "_text"]]
    if key in meta:
        return [Fraction(float(x)) for x in meta[key]]
    raise InputError("meta.json has no '%s'" % key)


def scalar(meta, key):
    if key + "_text" in meta:
        return exact(meta[key + "_text"])
    if key in meta:
        return Fraction(float(meta[key]))
    raise InputError("meta.json has no '%s'" % key)


def load(dataset_dir):
    meta_path = os.path.join(dataset_dir, "meta.json")
    feat_path = os.path.join(dataset_dir, "features.csv")
    try:
        with open(meta_path, encoding="utf-8") as f:
            meta = json.load(f)
    except (OSError, ValueError) as e:
        raise InputError("cannot read %s: %s" % (meta_path, e))
    M = int(meta["M"])
    K = int(meta["K"])
    sums = {}
    try:
        with open(feat_path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader)
            want = (["agent", "n"] + ["x_%d" % i for i in range(M)] + ["x_next_%d" % i for i in range(M)] +
                    ["r", "xi"])
            if header != want:
                raise InputError("%s: unexpected header %s (expected %s)" % (feat_path, header, want))
            gamma = scalar(meta, "gamma")
            for line, row in enumerate(reader, start=2):
                if len(row) != len(want):
                    raise InputError("%s:%d: %d fields, expected %d" % (feat_path, line, len(row), len(want)))
                k = int(row[0])
                x = [exact(v) for v in row[2:2 + M]]
                xn = [exact(v) for v in row[2 + M:2 + 2 * M]]
                r = exact(row[2 + 2 * M])
                xi = exact(row[3 + 2 * M])
                if k not in sums:
                    sums[k] = {"n": 0, "A": zeros(M, M), "b": [Fraction(0)] * M, "C": zeros(M, M)}
                s = sums[k]
                s["n"] += 1
                d = [x[j] - gamma * xn[j] for j in range(M)]
                for i in range(M):
                    s["b"][i] += xi * x[i] * r
                    for j in range(M):
                        s["A"][i][j] += xi * x[i] * d[j]
                        s["C"][i][j] += x[i] * x[j]
    except OSError as e:
        raise InputError("cannot read %s: %s" % (feat_path, e))
    except (ValueError, IndexError) as e:
        raise InputError("%s: malformed number: %s" % (feat_path, e))
    if sorted(sums) != list(range(K)):
        raise InputError("%s holds agents %s, meta.json says K = %d" % (feat_path, sorted(sums), K))
    return meta, M, K, sums


def theta_emp_exact(meta, M, K, sums):
    tau = numbers(meta, "tau")
    if len(tau) != K:
        raise InputError("meta.json: %d tau values for K = %d" % (len(tau), K))
    eta = scalar(meta, "eta")
    prior = numbers(meta, "theta_prior")
    if len(prior) != M:
        raise InputError("meta.json: theta_prior has %d entries, M = %d" % (len(prior), M))
    A, C, b = zeros(M, M), zeros(M, M), [Fraction(0)] * M
    for k in range(K):
        s = sums[k]
        w = tau[k] / s["n"]
        for i in range(M):
            b[i] += w * s["b"][i]
            for j in range(M):
                A[i][j] += w * s["A"][i][j]
                C[i][j] += w * s["C"][i][j]
    if meta.get("U", "identity") == "identity":
        total = sum(tau, Fraction(0))
        U = [[total if i == j else Fraction(0) for j in range(M)] for i in range(M)]
    elif meta["U"] == "C":
        U = [row[:] for row in C]
    else:
        raise InputError("meta.json: unknown U '%s'" % meta["U"])
    CiA = solve(C, A)
    Cib = solve(C, column(b))
    At = transpose(A)
    AtCiA = matmul(At, CiA)
    H = [[AtCiA[i][j] + eta * U[i][j] for j in range(M)] for i in range(M)]
    Up = matmul(U, column(prior))
    AtCib = matmul(At, Cib)
    rhs = [[eta * Up[i][0] + AtCib[i][0]] for i in range(M)]
    theta = [row[0] for row in solve(H, rhs)]
    Ath = matmul(A, column(theta))
    omega = [row[0] for row in solve(C, [[b[i] - Ath[i][0]] for i in range(M)])]
    return theta, omega


def rel_diff(project, ex):
    diff = abs(Fraction(project) - ex)
    return float(diff / abs(ex)) if ex != 0 else float(diff)


def compare(name, project, ex, out):
    worst = 0.0
    out.append("%s:" % name)
    out.append("  %-3s %-25s %-25s %s" % ("i", "project", "exact (rounded)", "rel. difference"))
    for i, (p, e) in enumerate(zip(project, ex)):
        r = rel_diff(p, e)
        worst = max(worst, r)
        out.append("  %-3d %-25.17g %-25.17g %.3e" % (i, p, float(e), r))
    return worst


def main(argv):
    ap = argparse.ArgumentParser(description="Recompute theta_emp (eq. 36) exactly from an FDPE dataset export.")
    ap.add_argument("dir", help="results folder (containing dataset/) or the dataset folder")
    ap.add_argument("--tol", type=float, default=1e-9, help="largest accepted relative difference (default 1e-9)")
    ap.add_argument("--quiet", action="store_true", help="print only the verdict line")
    args = ap.parse_args(argv)
    d = args.dir
    if not os.path.exists(os.path.join(d, "meta.json")) and os.path.isdir(os.path.join(d, "dataset")):
        d = os.path.join(d, "dataset")
    try:
        meta, M, K, sums = load(d)
        theta, omega = theta_emp_exact(meta, M, K, sums)
        proj_theta = [float(v) for v in (meta.get("theta_emp_text") or meta["theta_emp"])]
        proj_omega = [float(v) for v in (meta.get("omega_emp_text") or meta.get("omega_emp") or [])]
        if len(proj_theta) != M:
            raise InputError("meta.json: theta_emp has %d entries, M = %d" % (len(proj_theta), M))
    except (InputError, KeyError, ValueError) as e:
        print("check_theta_emp: error: %s" % e, file=sys.stderr)
        return 2
    out = ["dataset: %s (K = %d, N = %s, M = %d, U = %s)" % (d, K, meta.get("N"), M, meta.get("U"))]
    worst = compare("theta_emp", proj_theta, theta, out)
    if len(proj_omega) == M:
        w_omega = compare("omega_emp (information only)", proj_omega, omega, out)
        out.append("max relative difference omega: %.3e" % w_omega)
    ok = worst <= args.tol
    out.append("max relative difference theta: %.3e (tol %.1e): %s" % (worst, args.tol, "OK" if ok else "MISMATCH"))
    print("\n".join(out[-1:] if args.quiet else out))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
