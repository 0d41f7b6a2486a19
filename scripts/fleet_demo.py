#!/usr/bin/python3
"""make fleet-demo: a fleet of robots judges a new controller from its own logs, without pooling them.

1. scripts/fleet_logs.py writes one HDF5 log per robot (the Minari layout): six robots in a
   corridor world, each starting its episodes in its own part of the corridor under its own
   behaviour policy; some episodes end in a crash or at the goal (terminated), the others at a
   random time limit (truncated). The new controller (the target policy) is in the config as a
   table, since the logs cannot hold it.
2. fdpe-swarm runs one fdpe-agent process per robot over DDS; each reads only its own file. The
   stopping rule (algorithm.tolerance) ends the run when the agents agree that it has converged.
3. fdpe-sim runs the same network in one process (the swarm is bit-identical to it; fdpe-swarm
   checks this itself) and each robot alone on its own log (output.alone).
4. This script prints V(s) of the network (read from the swarm's value.json with fdpe-value), of
   each robot alone, and the true v_pi of the new controller from the closed form (truth.json),
   and writes the figure fleet-demo.png.

The network must beat every lone robot (root mean squared error against v_pi over all states):
exit 0 when it does, 1 when it does not, 2 when a step fails.

Usage: fleet_demo.py BUILD_DIR [OUT_DIR]   (OUT_DIR default: results/fleet-demo)
"""
import csv
import json
import math
import os
import re
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def run(argv, **kw):
    print("+ " + " ".join(argv), flush=True)
    r = subprocess.run(argv, **kw)
    if r.returncode != 0:
        print("fleet-demo: %s exited %d" % (os.path.basename(argv[0]), r.returncode), file=sys.stderr)
        sys.exit(2)
    return r


def logged_states(path):
    """The states a robot's HDF5 log holds (where it took an action)."""
    import h5py

    seen = set()
    with h5py.File(path, "r") as f:
        for name in f:
            if name.startswith("episode_"):
                obs = f[name]["observations"][()]
                seen.update(int(s) for s in obs[:-1].reshape(-1))
    return seen


def main():
    if len(sys.argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    build = os.path.abspath(sys.argv[1])
    out = os.path.abspath(sys.argv[2] if len(sys.argv) > 2 else "results/fleet-demo")
    swarm_bin = os.path.join(build, "services/swarm/fdpe-swarm")
    sim_bin = os.path.join(build, "services/sim/fdpe-sim")
    value_bin = os.path.join(build, "services/value/fdpe-value")
    logs = os.path.join(out, "logs")
    shutil.rmtree(out, ignore_errors=True)
    os.makedirs(out)

    # 1. The robots' logs, written by a tool that is not FDPE.
    run(["/usr/bin/python3", os.path.join(HERE, "fleet_logs.py"), "--out", logs, "--format", "hdf5"])
    with open(os.path.join(logs, "truth.json")) as f:
        truth = json.load(f)
    S, K = truth["states"], truth["robots"]

    # The config fleet_logs.py wrote, with this demo's run settings: J = 100 minibatches per
    # epoch, the stopping rule instead of a fixed number of epochs, and a lighter regulariser
    # (eta U with U = sum_k tau_k I = J I: at J = 100 the tool's eta = 1e-4 pulls V towards 0 by
    # a few percent, more than the logs' own noise).
    text = open(os.path.join(logs, "fleet.yaml")).read()
    text = re.sub(r"\n  epochs: \d+", "\n  epochs: 2000\n  tolerance: 1.0e-4", text)
    text = re.sub(r"\n  iterations: \d+", "\n  iterations: 100", text)
    text = re.sub(r"\n  eta: [^\n]+", "\n  eta: 1.0e-6", text)
    text = re.sub(r"output: \{[^}]*\}", "output: {dir: %s, plot: true, alone: true}" % os.path.join(out, "swarm"), text)
    cfg = os.path.join(logs, "fleet-demo.yaml")
    with open(cfg, "w") as f:
        f.write(text)

    # 2. The swarm: one process per robot, each with its own file.
    run([swarm_bin, "up", cfg, "--no-progress"])
    # 3. The same network in one process, and each robot alone.
    run([sim_bin, "--config", cfg, "--out", os.path.join(out, "sim"), "--no-progress", "--alone"],
        stdout=subprocess.DEVNULL)

    # 4. V(s) of the network from the swarm's value.json, through fdpe-value.
    states = os.path.join(out, "states.csv")
    with open(states, "w") as f:
        f.write("s_0\n" + "".join("%d\n" % s for s in range(S)))
    v = subprocess.run([value_bin, os.path.join(out, "swarm", "value.json"), states, "--json"],
                       capture_output=True, text=True, check=True)
    network = json.loads(v.stdout)["values"]
    # Each robot alone: its own theta, and with one-hot features V(s) = theta_s.
    alone = {}
    with open(os.path.join(out, "sim", "alone_theta.csv")) as f:
        for row in csv.DictReader(f):
            alone[int(row["agent"])] = [float(row["theta_%d" % s]) for s in range(S)]
    visited = [logged_states(os.path.join(logs, "robot-%d.h5" % k)) for k in range(K)]
    seen = [[s in visited[k] for s in range(S)] for k in range(K)]
    v_pi = truth["v_pi"]

    def rmse(est):
        return math.sqrt(sum((a - b) ** 2 for a, b in zip(est, v_pi)) / S)

    with open(os.path.join(out, "swarm", "summary.json")) as f:
        summary = json.load(f)
    run0 = summary["runs"][0]
    print()
    print("The new controller's value V(s), judged from %d robots' logs without pooling them" % K)
    print("(network: %d fdpe-agent processes over DDS, stopped by the agents at epoch %s; '.' = a state the robot never logged)"
          % (K, run0.get("stopping", {}).get("stopped_epoch")))
    head = "%5s %9s %9s" % ("state", "v_pi", "network") + "".join(" %8s" % ("robot%d" % k) for k in range(K))
    print(head)
    for s in range(S):
        line = "%5d %9.4f %9.4f" % (s, v_pi[s], network[s])
        for k in range(K):
            line += " %8.4f" % alone[k][s] if seen[k][s] else " %8s" % "."
        print(line)
    net_err = rmse(network)
    errs = [rmse(alone[k]) for k in range(K)]
    print("%5s %9s %9.4f" % ("rmse", "", net_err) + "".join(" %8.4f" % e for e in errs))
    beats = all(net_err < e for e in errs)
    print("\nthe network beats every lone robot: %s (network %.4f, best lone robot %.4f)" %
          ("yes" if beats else "NO", net_err, min(errs)))
    print("bit-identical to fdpe-sim: %s" % summary["extra"]["bit_identical_to_simulator"]["fast_diffusion"])

    # The figure: v_pi, the network, each robot alone.
    dat = os.path.join(out, "fleet-demo.dat")
    with open(dat, "w") as f:
        for s in range(S):
            f.write("%d %.17g %.17g %s\n" % (s, v_pi[s], network[s],
                                             " ".join("%.17g" % alone[k][s] if seen[k][s] else "NaN" for k in range(K))))
    png = os.path.join(out, "fleet-demo.png")
    plots = ['"%s" using 1:2 with lines lw 3 lc rgb "black" title "true v_{/Symbol p} (closed form)"' % dat,
             '"%s" using 1:3 with linespoints lw 2 pt 7 lc rgb "#1f77b4" title "network (%d robots, FDPE)"' % (dat, K)]
    for k in range(K):
        plots.append('"%s" using 1:%d with points pt %d ps 1.2 title "robot %d alone"' % (dat, 4 + k, 1 + k, k))
    gp = "\n".join([
        'set terminal pngcairo size 1100,620 enhanced font ",11"',
        'set output "%s"' % png,
        'set title "V(s) of the new controller, judged from each robot'"'"'s own log"',
        'set xlabel "state (corridor position)"',
        'set ylabel "value"',
        'set key left top',
        'set grid',
        'set datafile missing "NaN"',
        "plot " + ", \\\n     ".join(plots), ""])
    with open(os.path.join(out, "fleet-demo.gp"), "w") as f:
        f.write(gp)
    g = subprocess.run(["gnuplot", os.path.join(out, "fleet-demo.gp")], capture_output=True, text=True)
    if g.returncode != 0:
        print("fleet-demo: gnuplot failed: %s" % g.stderr.strip(), file=sys.stderr)
        return 2
    print("figure: %s" % png)
    return 0 if beats else 1


if __name__ == "__main__":
    sys.exit(main())
