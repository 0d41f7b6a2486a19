#!/usr/bin/python3
"""Off-policy logs of a robot fleet in a slippery corridor, in FDPE's dataset layout, with the truth.

fleet_logs.py writes, for K robots, one log file per robot in the layout that FDPE's
``scenario.kind: dataset`` reads (a Minari-style HDF5 file, a CSV file, or both), an FDPE config
for them, and the closed-form answers (the true value of the target policy and each robot's
state visitation), so that what FDPE estimates from the logs can be checked exactly.

Run it with Debian's interpreter (it needs numpy and h5py: python3-numpy, python3-h5py):

    /usr/bin/python3 scripts/fleet_logs.py --out DIR              6 robots, HDF5 logs, DIR/fleet.yaml
    /usr/bin/python3 scripts/fleet_logs.py --out DIR --format csv CSV logs instead
    /usr/bin/python3 scripts/fleet_logs.py --self-check            checks the generator and the closed forms

The output depends only on the options: the same options give the same files, byte for byte.


The MDP: a slippery corridor
----------------------------
* States. S non-terminal states 0, 1, ..., S-1 in a row (``--states``, default 20), and two
  absorbing terminal states: "crash", left of state 0, and "goal", right of state S-1. In the
  logs a terminal state is written as the number S (crash) or S+1 (goal), outside 0..S-1.
  No action is ever taken at a terminal state: it only appears as the next state of the
  episode's last step.
* Actions. 0 = step left, 1 = step right. An action moves one state the intended way with
  probability 1 - slip and one state the other way with probability slip (``--slip``,
  default 0.1). Moving left from state 0 enters crash; moving right from state S-1 enters goal.
* Rewards. A transition s -> s' is rewarded +1 when s' is goal, -1 when s' is crash, and
  step_reward otherwise (``--step-reward``, default -0.02). The reward depends only on s'.
* Discount gamma (``--gamma``, default 0.95).
* Episodes. Each episode draws a time limit T_max uniformly from the integers
  min_len..max_len (``--min-len``, ``--max-len``, defaults 4 and 12), and a start state (see
  robots). It runs until it enters a terminal state or has taken T_max steps, whichever comes
  first. Entering a terminal state ends it with terminal = 1 on that step (the step's next
  state is S or S+1, and a value estimate must not bootstrap from it). Reaching T_max steps at
  a non-terminal state ends it with truncated = 1 (terminal = 0) on that last step: that step
  does bootstrap, its next state is an ordinary state 0..S-1. Every other step has both flags 0.
  An episode has 1..max_len steps.
* Robots. K robots (``--robots``, default 6), numbered 0..K-1 as FDPE's agents are. The
  corridor is cut into R regions of (nearly) equal length (``--regions``, default R = K):
  region j holds the states floor(j S / R) .. floor((j+1) S / R) - 1. Robot k starts every
  episode at a state drawn uniformly from region k mod R, so each robot sees mostly its own
  part of the corridor: with short episodes no robot alone visits every state (with the
  defaults each robot visits 10 to 16 of the 20), while the fleet together does.
* Behaviour policies. Robot k acts with its own policy mu_k: mu_k(right | s) is drawn once per
  state, uniformly in [0.15, 0.85], and mu_k(left | s) = 1 - mu_k(right | s). Each logged step
  records behaviour_prob = mu_k(a_t | s_t), the probability of the action actually taken.
* The target policy pi, the new controller being evaluated (it is not in the logs; it goes
  into the FDPE config as a tabular policy):
      pi(left | s), pi(right | s) = 0.2, 0.8   for s <  S/2  (the left half: push right)
                                    0.4, 0.6   for s >= S/2  (the right half: more careful)
  Both actions keep a positive probability everywhere, so every importance weight
  pi(a|s) / mu_k(a|s) is finite: it lies in [0.2/0.85, 0.8/0.15] = [0.235, 5.33].
* Log sizes. Each robot logs the same number of episodes (``--episodes``, default 150), so the
  robots hold different numbers of transitions, as real robots do.
* Randomness. Robot k uses one numpy Generator, np.random.default_rng([seed, k]), and nothing
  else: it first draws mu_k(right | s) for s = 0..S-1, then the time limits of all its
  episodes, then their start states, then, for each step t = 0..max_len-1, one uniform number
  per episode for the action (right when u < mu_k(right | s)) and one for the slip (slip when
  v < slip), consumed by every episode whether or not it is still running. So robot k's logs do
  not depend on K or on the other robots. The target policy is fixed; nothing else is random.


The closed forms (truth.json)
-----------------------------
* v_pi, the value of the target policy on the non-terminal states 0..S-1:
      v_pi = (I - gamma P)^-1 r,
  with P the S x S matrix P[s, s'] = sum_a pi(a|s) p(s'|s,a) among the non-terminal states
  (substochastic: the probability of entering crash or goal leaves it), and
  r(s) = sum_a pi(a|s) sum_s' p(s'|s,a) R(s') over all next states, terminal ones included.
  A terminal state's value is 0. With one-hot features FDPE's theta estimates v_pi.
* visitation d_k, the distribution of the states at which robot k takes its logged steps
  (the expected share of robot k's transitions that start at s):
      d_k(s) proportional to E[steps at s per episode] = sum_{t >= 0} P(T_max > t) (mu0_k P_k^t)(s),
  with mu0_k uniform on robot k's region, P_k the S x S substochastic chain of mu_k among the
  non-terminal states, and P(T_max > t) = 1 for t < min_len, (max_len - t)/(max_len - min_len + 1)
  for min_len <= t < max_len, 0 after. truth.json holds d_k normalised to sum 1 (the sum before
  normalising is the expected episode length).


The files, in DIR (``--out``)
-----------------------------
robot-<k>.h5   (``--format hdf5`` or ``both``): robot k's log in the Minari episode layout.
    The root holds one group per episode, episode_0, episode_1, ... (FDPE reads them in the order
    of the number, not of the name). Episode group with T steps:
        observations              float64  (T+1, 1)  s_0 .. s_T as floats; s_T is the last step's
                                                     next state (S or S+1 if it terminated)
        actions                   int64    (T,)      a_t: 0 = left, 1 = right
        rewards                   float64  (T,)      r_t
        terminations              bool     (T,)      True only on a last step entering crash/goal
        truncations               bool     (T,)      True only on a last step cut by T_max
        infos/behaviour_prob      float64  (T+1,)    entry 0: NaN (the reset's info, which Minari
                                                     records first and FDPE skips); entry t+1:
                                                     mu_k(a_t | s_t) of step t
        attributes id (int64, the episode number) and total_steps (int64, T), as Minari writes.
    The bool datasets are numpy bool arrays, which h5py stores as an HDF5 enum over int8
    (FALSE = 0, TRUE = 1); FDPE also accepts integers there. The root also has the attributes
    total_episodes and total_steps (int64; informative, FDPE does not read them). Links and
    attributes are tracked in creation order (as Minari's track_order=True; h5py still lists
    episode_10 before episode_2), datasets are stored contiguous (Minari's are chunked; a reader
    sees no difference), and no object timestamps are stored, so the bytes depend only on the
    options.

robot-<k>.csv  (``--format csv`` or ``both``): the same steps (with ``both``, exactly those of
    robot-<k>.h5), one row per step, in episode order, with the header
        agent,state,action,reward,next_state,terminal,truncated,behaviour_prob
    agent is k; state, action and next_state are integers (next_state is S or S+1 on a terminal
    row); terminal and truncated are 0/1; reward and behaviour_prob are written with Python's
    repr(), the shortest text that reads back to the same double. An episode ends at the first
    row with terminal or truncated = 1.

fleet.yaml     an FDPE config for these logs: scenario.kind dataset, one_hot features over S
    states, path robot-{id}.h5 (FDPE replaces {id} by the agent id, and reads the path relative
    to the config's folder), the target policy as a tabular S x 2 table [pi(left|s), pi(right|s)]
    (written with repr(), so it reads back exactly), gamma, a random geometric network and a
    fast_diffusion run (each agent alone too: output.alone). With
    ``--format csv`` it reads robot-{id}.csv and names the CSV columns; with ``--format both``,
    fleet.yaml reads the HDF5 files and fleet-csv.yaml the CSV files.

truth.json     states, gamma, slip, step_reward, target_right (pi(right|s) per state), v_pi,
    robots, transitions_per_robot, visitation (d_k per robot, normalised), regions,
    terminal_states {"crash": S, "goal": S+1}, seed; and, beyond those: episodes, min_len,
    max_len, region_states ([first, last+1) of each robot's start region), behaviour_right
    (mu_k(right|s) per robot), expected_steps_per_episode (per robot), terminated_per_robot,
    truncated_per_robot. Floats are written with repr() (exact).

After writing, one line per robot: its transitions, episodes, terminated (crash, goal) and
truncated episodes.

--self-check generates fleets in a temporary folder and checks (PASS/FAIL lines, exit status 1
on any failure): (a) each robot's visit frequencies, read back from its CSV, against d_k
(per state; the states expected fewer than 200 visits pooled into one bin), with standard
errors from the independent episodes; (b) a tabular off-policy LSTD estimate of v_pi
(importance weights pi/mu, no bootstrap on terminal steps) from the pooled CSV logs against
v_pi, with sandwich standard errors; both within 5 standard errors; (c) the HDF5 files read back with h5py with the shapes, dtypes and
attributes above, and hold exactly the steps of the CSV files; (d) the same options give
byte-identical files.
"""
import argparse
import filecmp
import json
import math
import os
import sys
import tempfile
import time

import h5py
import numpy as np

# The target policy pi: (pi(left|s), pi(right|s)) in the left half (2 s < S) and the right half.
# Exact decimals whose pairs sum to exactly 1.0 in binary floating point.
TARGET_LEFT_HALF = (0.2, 0.8)
TARGET_RIGHT_HALF = (0.4, 0.6)
# Behaviour policies: mu_k(right | s) ~ U[BEHAVIOUR_MIN, BEHAVIOUR_MAX] per state.
BEHAVIOUR_MIN, BEHAVIOUR_MAX = 0.15, 0.85
CSV_HEADER = "agent,state,action,reward,next_state,terminal,truncated,behaviour_prob"

DEFAULTS = dict(robots=6, states=20, episodes=150, seed=2019, format="hdf5", gamma=0.95, slip=0.1,
                step_reward=-0.02, min_len=4, max_len=12, regions=None)


# ---- the MDP and its closed forms ---------------------------------------------------------------

class Corridor:
    """The corridor MDP: S states, crash = S, goal = S+1, the kernel, the rewards, pi."""

    def __init__(self, states, slip, step_reward, gamma):
        self.S, self.slip, self.step_reward, self.gamma = states, slip, step_reward, gamma
        self.crash, self.goal = states, states + 1
        S = states
        # p[s, a, j]: the probability that action a at state s enters j (j = 0..S-1, crash, goal).
        self.p = np.zeros((S, 2, S + 2))
        for s in range(S):
            for a, step in ((0, -1), (1, +1)):
                self.p[s, a, self.cell(s + step)] += 1.0 - slip
                self.p[s, a, self.cell(s - step)] += slip
        # R(j): the reward of entering j.
        self.reward_into = np.full(S + 2, step_reward)
        self.reward_into[self.crash] = -1.0
        self.reward_into[self.goal] = 1.0
        # pi as an S x 2 table [pi(left|s), pi(right|s)].
        self.target = np.array([TARGET_LEFT_HALF if 2 * s < S else TARGET_RIGHT_HALF for s in range(S)])

    def cell(self, x):
        """The state entered by moving to position x: -1 is crash, S is goal."""
        return self.crash if x < 0 else self.goal if x >= self.S else x

    def chain(self, right):
        """The S x (S+2) transition matrix of the policy with right-probabilities `right`."""
        right = np.asarray(right, dtype=float)
        return (1.0 - right)[:, None] * self.p[:, 0, :] + right[:, None] * self.p[:, 1, :]

    def v_pi(self):
        """v_pi = (I - gamma P)^-1 r on the non-terminal states."""
        full = self.target[:, 0:1] * self.p[:, 0, :] + self.target[:, 1:2] * self.p[:, 1, :]
        P, r = full[:, :self.S], full @ self.reward_into
        return np.linalg.solve(np.eye(self.S) - self.gamma * P, r)


def region_bounds(S, regions, j):
    """[first, last+1) of region j of `regions` nearly equal regions of 0..S-1."""
    return (j * S) // regions, ((j + 1) * S) // regions


def survival(t, min_len, max_len):
    """P(T_max > t) for T_max uniform on the integers min_len..max_len."""
    return max(0, max_len - max(t, min_len - 1)) / (max_len - min_len + 1)


def expected_visits(corridor, mu_right, lo, hi, min_len, max_len):
    """E[steps at s per episode] = sum_t P(T_max > t) (mu0 P_mu^t)(s), mu0 uniform on [lo, hi)."""
    P = corridor.chain(mu_right)[:, :corridor.S]
    row = np.zeros(corridor.S)
    row[lo:hi] = 1.0 / (hi - lo)
    m = np.zeros(corridor.S)
    for t in range(max_len):
        m += survival(t, min_len, max_len) * row
        row = row @ P
    return m


# ---- the logs -----------------------------------------------------------------------------------

class RobotLog:
    """One robot's steps, flat in episode order; episode e is steps first[e] .. first[e+1]-1."""

    def __init__(self, robot, state, action, reward, next_state, terminal, truncated, prob, first, mu_right):
        self.robot = robot
        self.state, self.action, self.reward, self.next_state = state, action, reward, next_state
        self.terminal, self.truncated, self.prob = terminal, truncated, prob
        self.first, self.mu_right = first, mu_right

    @property
    def transitions(self):
        return int(self.state.size)

    @property
    def episodes(self):
        return int(self.first.size - 1)


def simulate_robot(corridor, robot, seed, episodes, lo, hi, min_len, max_len):
    """Robot `robot`'s episodes (all of them at once, step by step), from default_rng([seed, robot])."""
    S, E = corridor.S, episodes
    rng = np.random.default_rng([seed, robot])
    mu_right = rng.uniform(BEHAVIOUR_MIN, BEHAVIOUR_MAX, size=S)
    t_max = rng.integers(min_len, max_len, endpoint=True, size=E)
    s = rng.integers(lo, hi, size=E)  # hi excluded

    shape = (E, max_len)
    state = np.zeros(shape, dtype=np.int64)
    action = np.zeros(shape, dtype=np.int64)
    next_state = np.zeros(shape, dtype=np.int64)
    prob = np.zeros(shape)
    terminal = np.zeros(shape, dtype=bool)
    running = np.ones(E, dtype=bool)
    length = np.zeros(E, dtype=np.int64)
    for t in range(max_len):
        u, v = rng.random(E), rng.random(E)  # drawn for every episode: a fixed consumption order
        here = np.where(running, s, 0)       # finished episodes: park them at 0, their steps are dropped
        right = u < mu_right[here]
        a = right.astype(np.int64)
        step = np.where(right, 1, -1)
        moved = here + np.where(v < corridor.slip, -step, step)
        entered = np.where(moved < 0, corridor.crash, np.where(moved >= S, corridor.goal, moved))
        state[:, t], action[:, t], next_state[:, t] = here, a, entered
        prob[:, t] = np.where(right, mu_right[here], 1.0 - mu_right[here])
        terminal[:, t] = entered >= S
        length += running
        running = running & (entered < S) & (t + 1 < t_max)
        s = entered

    mask = np.arange(max_len)[None, :] < length[:, None]  # row-major: episode by episode
    last = np.zeros(shape, dtype=bool)
    last[np.arange(E), length - 1] = True
    term = terminal & mask
    trunc = last & ~terminal
    first = np.concatenate(([0], np.cumsum(length))).astype(np.int64)
    return RobotLog(robot, state[mask], action[mask], corridor.reward_into[next_state[mask]], next_state[mask],
                    term[mask], trunc[mask], prob[mask], first, mu_right)


class Fleet:
    """K robots' logs and the closed forms, for one set of options."""

    def __init__(self, opts):
        self.opts = opts
        self.corridor = Corridor(opts.states, opts.slip, opts.step_reward, opts.gamma)
        self.regions = opts.regions if opts.regions is not None else opts.robots
        self.logs, self.bounds, self.visits = [], [], []
        for k in range(opts.robots):
            lo, hi = region_bounds(opts.states, self.regions, k % self.regions)
            log = simulate_robot(self.corridor, k, opts.seed, opts.episodes, lo, hi, opts.min_len, opts.max_len)
            self.logs.append(log)
            self.bounds.append((lo, hi))
            self.visits.append(expected_visits(self.corridor, log.mu_right, lo, hi, opts.min_len, opts.max_len))

    def truth(self):
        c, o = self.corridor, self.opts
        return {
            "states": c.S, "gamma": c.gamma, "slip": c.slip, "step_reward": c.step_reward,
            "target_right": c.target[:, 1].tolist(), "v_pi": c.v_pi().tolist(),
            "robots": o.robots, "transitions_per_robot": [lg.transitions for lg in self.logs],
            "visitation": [(m / m.sum()).tolist() for m in self.visits],
            "regions": self.regions, "terminal_states": {"crash": c.crash, "goal": c.goal}, "seed": o.seed,
            "episodes": o.episodes, "min_len": o.min_len, "max_len": o.max_len,
            "region_states": [list(b) for b in self.bounds],
            "behaviour_right": [lg.mu_right.tolist() for lg in self.logs],
            "expected_steps_per_episode": [float(m.sum()) for m in self.visits],
            "terminated_per_robot": [int(lg.terminal.sum()) for lg in self.logs],
            "truncated_per_robot": [int(lg.truncated.sum()) for lg in self.logs],
        }


# ---- writers ------------------------------------------------------------------------------------

_ORDER = h5py.h5p.CRT_ORDER_TRACKED | h5py.h5p.CRT_ORDER_INDEXED


def _no_times(plist):
    """A creation property list that lists links and attributes in creation order (as Minari's
    track_order=True) and stores no timestamps (so the same logs give the same bytes)."""
    plist.set_link_creation_order(_ORDER)
    plist.set_attr_creation_order(_ORDER)
    plist.set_obj_track_times(False)
    return plist


def _new_group(parent, name):
    gid = h5py.h5g.create(parent.id, name.encode(), gcpl=_no_times(h5py.h5p.create(h5py.h5p.GROUP_CREATE)))
    return h5py.Group(gid)


def write_hdf5(log, path):
    """robot-<k>.h5 in the Minari episode layout (module docstring)."""
    fcpl = _no_times(h5py.h5p.create(h5py.h5p.FILE_CREATE))
    with h5py.File(h5py.h5f.create(os.fsencode(path), h5py.h5f.ACC_TRUNC, fcpl=fcpl)) as f:
        f.attrs["total_episodes"] = np.int64(log.episodes)
        f.attrs["total_steps"] = np.int64(log.transitions)
        for e in range(log.episodes):
            a, b = int(log.first[e]), int(log.first[e + 1])
            g = _new_group(f, f"episode_{e}")
            g.attrs["id"] = np.int64(e)
            g.attrs["total_steps"] = np.int64(b - a)
            obs = np.append(log.state[a:b], log.next_state[b - 1]).astype(np.float64).reshape(-1, 1)
            g.create_dataset("observations", data=obs)
            g.create_dataset("actions", data=log.action[a:b].astype(np.int64))
            g.create_dataset("rewards", data=log.reward[a:b].astype(np.float64))
            g.create_dataset("terminations", data=log.terminal[a:b].astype(np.bool_))
            g.create_dataset("truncations", data=log.truncated[a:b].astype(np.bool_))
            infos = _new_group(g, "infos")
            infos.create_dataset("behaviour_prob", data=np.append(np.nan, log.prob[a:b]).astype(np.float64))


def write_csv(log, path):
    """robot-<k>.csv: one row per step (module docstring)."""
    k = log.robot
    rows = zip(log.state.tolist(), log.action.tolist(), log.reward.tolist(), log.next_state.tolist(),
               log.terminal.tolist(), log.truncated.tolist(), log.prob.tolist())
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write(CSV_HEADER + "\n")
        f.writelines(f"{k},{s},{a},{r!r},{n},{int(d)},{int(c)},{p!r}\n" for s, a, r, n, d, c, p in rows)


def fleet_yaml(fleet, fmt, command):
    """The FDPE config for the fleet's logs, as text; fmt is hdf5 or csv."""
    c, o = fleet.corridor, fleet.opts
    probs = ", ".join(f"[{row[0]!r}, {row[1]!r}]" for row in c.target.tolist())
    if fmt == "hdf5":
        files = [
            "    path: robot-{id}.h5          # {id} = the agent id; relative to this file's folder",
            "    state_dim: 1                 # observations: (T+1) x 1, the state index",
            "    action_dim: 1                # actions: T values, 0 = left, 1 = right",
        ]
    else:
        files = [
            "    path: robot-{id}.csv         # {id} = the agent id; relative to this file's folder",
            "    state: [state]",
            "    action: [action]",
            "    next_state: [next_state]",
            "    terminal: terminal           # 1: entered crash or goal (no bootstrap)",
            "    truncated: truncated         # 1: cut by the episode's time limit",
        ]
    lines = [
        f"# Written by {command}",
        f"# {o.robots} robots in a corridor of {c.S} states (scripts/fleet_logs.py documents the MDP);",
        "# the true v_pi and each robot's visitation are in truth.json.",
        f"swarm: {{agents: {o.robots}, seed: {o.seed}, run_id: fleet}}",
        "topology: {kind: random_geometric, radius: 0.6, rule: metropolis}",
        "scenario:",
        "  kind: dataset",
        f"  features: {{kind: one_hot, states: {c.S}}}",
        "  dataset:",
        *files,
        "    behaviour_prob: behaviour_prob   # mu_k(a|s) of the action taken",
        "    actions: discrete",
        f"    gamma: {c.gamma!r}",
        "    target_policy:               # pi: [pi(left|s), pi(right|s)] for s = 0..S-1",
        "      kind: tabular",
        f"      probabilities: [{probs}]",
        "algorithm:",
        "  epochs: 400",
        "  iterations: 20",
        "  eta: 1.0e-4",
        "  runs:",
        "    - {name: fast_diffusion, algorithm: fast_diffusion, mu_theta: auto, mu_omega: auto}",
        "output: {dir: results, plot: true, alone: true}",
        "dds: {domain: 0}",
    ]
    return "\n".join(lines) + "\n"


def write_fleet(fleet, out, fmt, command, quiet=False):
    """Writes the logs, truth.json and the config(s) into `out`; returns the paths written."""
    os.makedirs(out, exist_ok=True)
    written = []
    for log in fleet.logs:
        if fmt in ("hdf5", "both"):
            written.append(os.path.join(out, f"robot-{log.robot}.h5"))
            write_hdf5(log, written[-1])
        if fmt in ("csv", "both"):
            written.append(os.path.join(out, f"robot-{log.robot}.csv"))
            write_csv(log, written[-1])
    configs = {"hdf5": [("fleet.yaml", "hdf5")], "csv": [("fleet.yaml", "csv")],
               "both": [("fleet.yaml", "hdf5"), ("fleet-csv.yaml", "csv")]}[fmt]
    for name, kind in configs:
        written.append(os.path.join(out, name))
        with open(written[-1], "w", encoding="ascii", newline="\n") as f:
            f.write(fleet_yaml(fleet, kind, command))
    written.append(os.path.join(out, "truth.json"))
    with open(written[-1], "w", encoding="ascii", newline="\n") as f:
        # One key a line, its value compact; json writes floats with repr() (exact).
        f.write("{\n" + ",\n".join(f" {json.dumps(k)}: {json.dumps(v)}" for k, v in fleet.truth().items()) + "\n}\n")
    if not quiet:
        for log in fleet.logs:
            ends = log.next_state[log.first[1:] - 1]
            print(f"robot-{log.robot}: {log.transitions} transitions, {log.episodes} episodes, "
                  f"{int(log.terminal.sum())} terminated ({int((ends == fleet.corridor.crash).sum())} crash, "
                  f"{int((ends == fleet.corridor.goal).sum())} goal), {int(log.truncated.sum())} truncated")
    return written


# ---- self-check ---------------------------------------------------------------------------------

def read_csv(path):
    """A robot CSV file as a dict of columns (numpy arrays)."""
    with open(path, encoding="ascii") as f:
        header = f.readline().rstrip("\n")
        if header != CSV_HEADER:
            raise ValueError(f"{path}: header {header!r}, expected {CSV_HEADER!r}")
        table = np.loadtxt(f, delimiter=",", dtype=np.float64, ndmin=2)
    return {name: table[:, i] for i, name in enumerate(CSV_HEADER.split(","))}


def episodes_of(cols):
    """Episode index of every row: an episode ends at a row with terminal or truncated = 1."""
    ends = (cols["terminal"] + cols["truncated"]) > 0
    return np.concatenate(([0], np.cumsum(ends)[:-1])).astype(np.int64), int(ends.sum()), bool(ends[-1])


RARE = 200  # (a): states expected fewer visits than this are pooled


class Checker:
    """Prints PASS/FAIL lines and counts them."""

    def __init__(self):
        self.checks = self.failed = 0

    def report(self, ok, what):
        print(f"{'PASS' if ok else 'FAIL'} {what}")
        self.checks += 1
        self.failed += not ok


def check_visitation(chk, fleet, out, z_max):
    """(a) per-robot visit frequencies (from the CSV files) against the closed-form d_k."""
    S, truth = fleet.corridor.S, fleet.truth()
    for k in range(fleet.opts.robots):
        cols = read_csv(os.path.join(out, f"robot-{k}.csv"))
        ep, n_ep, closed = episodes_of(cols)
        s = cols["state"].astype(np.int64)
        counts = np.bincount(ep * S + s, minlength=n_ep * S).reshape(n_ep, S)  # c_e(s)
        length = counts.sum(axis=1)                                           # L_e
        d = np.array(truth["visitation"][k])
        freq = counts.sum(axis=0) / length.sum()
        # Under the model E[c_e(B) - d(B) L_e] = 0 for any set of states B, and the episodes are
        # independent: a z-score per bin B, with the standard error of the episodes' values. The
        # states expected fewer than RARE visits are pooled into one bin (a sample standard error
        # from a handful of visits understates the spread); a rare bin is not tested.
        rare = d * len(s) < RARE
        bins = [np.array([j]) for j in np.flatnonzero(~rare)]
        if d[rare].sum() * len(s) >= RARE:
            bins.append(np.flatnonzero(rare))
        score = []
        for b in bins:
            z = counts[:, b].sum(axis=1) - d[b].sum() * length
            score.append(abs(z.mean()) / max(z.std(ddof=1) / math.sqrt(n_ep), 1e-300))
        ok = closed and n_ep == fleet.opts.episodes and max(score) <= z_max
        note = f", {int(rare.sum())} rare state(s) pooled" if rare.any() else ""
        chk.report(ok, f"(a) robot-{k} visitation: {len(s)} steps, {n_ep} episodes; max |freq - d_k| = "
                       f"{np.max(np.abs(freq - d)):.2e}, max z = {max(score):.2f} (<= {z_max}) over {len(bins)} bins{note}")


def check_lstd(chk, fleet, out, z_max):
    """(b) tabular importance-weighted LSTD(0) from the pooled CSV logs against v_pi."""
    c = fleet.corridor
    S, gamma, pi = c.S, c.gamma, c.target
    cols = [read_csv(os.path.join(out, f"robot-{k}.csv")) for k in range(fleet.opts.robots)]
    s = np.concatenate([x["state"] for x in cols]).astype(np.int64)
    a = np.concatenate([x["action"] for x in cols]).astype(np.int64)
    r = np.concatenate([x["reward"] for x in cols])
    s2 = np.concatenate([x["next_state"] for x in cols]).astype(np.int64)
    term = np.concatenate([x["terminal"] for x in cols]) > 0
    mu = np.concatenate([x["behaviour_prob"] for x in cols])
    xi = pi[s, a] / mu
    # A = sum_n xi_n x_n (x_n - gamma x'_n)^T, b = sum_n xi_n x_n r_n; x' = 0 on terminal steps.
    boot = ~term
    A = np.zeros((S, S))
    np.add.at(A, (s, s), xi)
    np.add.at(A, (s[boot], s2[boot]), -gamma * xi[boot])
    b = np.bincount(s, weights=xi * r, minlength=S)
    theta = np.linalg.solve(A, b)
    # Sandwich standard errors: the TD errors xi_n delta_n are martingale differences, so
    # Cov(theta) ~ A^-1 diag(sum_{n: s_n = s} (xi_n delta_n)^2) A^-T (valid within episodes too).
    v_next = np.where(boot, theta[np.minimum(s2, S - 1)], 0.0)
    g = xi * (r + gamma * v_next - theta[s])
    Ainv = np.linalg.inv(A)
    cov = Ainv @ np.diag(np.bincount(s, weights=g * g, minlength=S)) @ Ainv.T
    se = np.sqrt(np.diag(cov))
    v = c.v_pi()
    err = np.abs(theta - v)
    score = err / se
    chk.report(bool(np.all(score <= z_max)),
               f"(b) LSTD from {len(s)} pooled steps: max |theta - v_pi| = {err.max():.2e} "
               f"(v_pi in [{v.min():.3f}, {v.max():.3f}], largest se {se.max():.1e}), max z = {score.max():.2f} (<= {z_max})")


def check_hdf5(chk, fleet, out):
    """(c) the HDF5 files: shapes, dtypes, attributes, the step rules, and equal to the CSV files."""
    c = fleet.corridor
    S = c.S
    problems = []

    def need(cond, what):
        if not cond and len(problems) < 5:
            problems.append(what)

    for log in fleet.logs:
        k = log.robot
        path = os.path.join(out, f"robot-{k}.h5")
        cols = read_csv(os.path.join(out, f"robot-{k}.csv"))
        rows = {name: [] for name in ("state", "action", "reward", "next_state", "terminal", "truncated", "behaviour_prob")}
        with h5py.File(path, "r") as f:
            names = [n for n in f.keys() if n.startswith("episode_")]
            need(sorted(names, key=lambda n: int(n[8:])) == [f"episode_{e}" for e in range(fleet.opts.episodes)],
                 f"{path}: episode groups are not episode_0..episode_{fleet.opts.episodes - 1}")
            need(int(f.attrs["total_steps"]) == log.transitions, f"{path}: root total_steps")
            for e in range(fleet.opts.episodes):
                name = f"episode_{e}"
                g = f[name]
                where = f"{path}:{name}"
                T = int(g["rewards"].shape[0])
                expect = {"observations": ((T + 1, 1), np.float64), "actions": ((T,), np.int64),
                          "rewards": ((T,), np.float64), "terminations": ((T,), np.bool_),
                          "truncations": ((T,), np.bool_), "infos/behaviour_prob": ((T + 1,), np.float64)}
                for key, (shape, dtype) in expect.items():
                    need(g[key].shape == shape and g[key].dtype == dtype,
                         f"{where}/{key}: {g[key].shape} {g[key].dtype}, expected {shape} {np.dtype(dtype)}")
                for key in ("terminations", "truncations"):
                    need(g[key].id.get_type().get_class() == h5py.h5t.ENUM, f"{where}/{key} is not an HDF5 enum")
                need(g.attrs["id"] == e and g.attrs["id"].dtype == np.int64, f"{where}: attribute id")
                need(g.attrs["total_steps"] == T and g.attrs["total_steps"].dtype == np.int64, f"{where}: total_steps")
                obs = g["observations"][:, 0]
                act, rew = g["actions"][:], g["rewards"][:]
                term, trunc = g["terminations"][:], g["truncations"][:]
                prob = g["infos/behaviour_prob"][:]
                need(1 <= T <= fleet.opts.max_len, f"{where}: {T} steps")
                need(math.isnan(prob[0]), f"{where}: infos/behaviour_prob[0] is not NaN (the reset's info)")
                need(not term[:-1].any() and not trunc[:-1].any() and (term[-1] != trunc[-1]),
                     f"{where}: the last step, and only it, must be terminal or truncated")
                need(bool(term[-1]) == (obs[-1] >= S) and np.all(obs[:-1] < S) and np.all(obs == np.floor(obs)),
                     f"{where}: observations (terminal states only last, as S or S+1)")
                need(not trunc[-1] or T >= fleet.opts.min_len, f"{where}: truncated before min_len")
                st, nx = obs[:-1].astype(np.int64), obs[1:].astype(np.int64)
                moved = np.where(nx == c.crash, -1, np.where(nx == c.goal, S, nx)) - st
                need(np.all(np.abs(moved) == 1), f"{where}: a step that is not one state left or right")
                need(np.array_equal(rew, c.reward_into[nx]), f"{where}: rewards are not R(s')")
                mu_a = np.where(act == 1, log.mu_right[st], 1.0 - log.mu_right[st])
                need(np.array_equal(prob[1:], mu_a), f"{where}: behaviour_prob is not mu_k(a_t|s_t)")
                for key, value in (("state", st), ("action", act), ("reward", rew), ("next_state", nx),
                                   ("terminal", term), ("truncated", trunc), ("behaviour_prob", prob[1:])):
                    rows[key].append(value)
        same = all(np.array_equal(np.concatenate(rows[key]).astype(np.float64), cols[key]) for key in rows)
        need(same and np.all(cols["agent"] == k), f"{path}: its steps differ from robot-{k}.csv")
    chk.report(not problems, f"(c) HDF5 layout of {len(fleet.logs)} files read back with h5py (shapes, dtypes, "
                             f"enum flags, attributes, step rules) and equal to the CSV files"
                             + ("" if not problems else ": " + "; ".join(problems)))


def check_outputs(chk, fleet, out, again):
    """(d) determinism (byte-identical files) and the configs (the {id} paths, the exact table)."""
    names = sorted(os.listdir(out))
    match, mismatch, errors = filecmp.cmpfiles(out, again, names, shallow=False)
    chk.report(not mismatch and not errors and sorted(os.listdir(again)) == names,
               f"(d) the same options write byte-identical files ({len(match)} files"
               + (f"; differ: {mismatch + errors}" if mismatch or errors else "") + ")")
    problems = []
    for name, path_line, has_dims in (("fleet.yaml", "path: robot-{id}.h5", True),
                                      ("fleet-csv.yaml", "path: robot-{id}.csv", False)):
        with open(os.path.join(out, name), encoding="ascii") as f:
            text = f.read()
        prob_line = [ln for ln in text.splitlines() if ln.strip().startswith("probabilities:")]
        table = json.loads(prob_line[0].split(":", 1)[1]) if len(prob_line) == 1 else None
        if path_line not in text:
            problems.append(f"{name}: no '{path_line}'")
        if ("state_dim: 1" in text) != has_dims or ("action_dim: 1" in text) != has_dims:
            problems.append(f"{name}: state_dim/action_dim")
        if not has_dims and not all(k in text for k in ("state: [state]", "next_state: [next_state]", "terminal: terminal")):
            problems.append(f"{name}: CSV columns")
        if table is None or not np.array_equal(np.array(table), fleet.corridor.target):
            problems.append(f"{name}: target probabilities do not read back exactly")
    chk.report(not problems, "(d) fleet.yaml (HDF5) and fleet-csv.yaml (CSV): {id} paths, the files' keys, "
                             "the target table reads back exactly" + ("" if not problems else ": " + "; ".join(problems)))


def guarded(chk, label, check, *args):
    """Runs a check; an exception (a missing dataset, an unreadable file) is a FAIL, not a crash."""
    try:
        check(*args)
    except Exception as e:  # noqa: BLE001 -- any error of a check is its failure
        chk.report(False, f"{label} {check.__name__}: {type(e).__name__}: {e}")


def self_check():
    """Runs (a)-(d); returns the exit status."""
    start = time.monotonic()
    chk = Checker()
    z_max = 5.0
    with tempfile.TemporaryDirectory(prefix="fleet-logs-check-") as tmp:
        big = options(robots=5, states=10, episodes=20000, seed=7, format="csv")
        fleet = Fleet(big)
        out = os.path.join(tmp, "big")
        write_fleet(fleet, out, "csv", "fleet_logs.py --self-check", quiet=True)
        truth = fleet.truth()
        print(f"fleet: {big.robots} robots, {big.states} states, {big.episodes} episodes each "
              f"({sum(truth['transitions_per_robot'])} steps; {sum(truth['terminated_per_robot'])} terminated, "
              f"{sum(truth['truncated_per_robot'])} truncated), gamma {big.gamma}, slip {big.slip}, seed {big.seed}")
        guarded(chk, "(a)", check_visitation, chk, fleet, out, z_max)
        guarded(chk, "(b)", check_lstd, chk, fleet, out, z_max)

        small = options(robots=3, states=8, episodes=300, seed=11, format="both", regions=2)
        fleet = Fleet(small)
        out, again = os.path.join(tmp, "small"), os.path.join(tmp, "small-again")
        write_fleet(fleet, out, "both", "fleet_logs.py --self-check", quiet=True)
        write_fleet(Fleet(small), again, "both", "fleet_logs.py --self-check", quiet=True)
        print(f"fleet: {small.robots} robots, {small.states} states, {small.episodes} episodes each, "
              f"{fleet.regions} regions, seed {small.seed}, format both (written twice)")
        guarded(chk, "(c)", check_hdf5, chk, fleet, out)
        guarded(chk, "(d)", check_outputs, chk, fleet, out, again)
    verdict = f"FAIL: {chk.failed} of {chk.checks} checks failed" if chk.failed else f"PASS: all {chk.checks} checks passed"
    print(f"{verdict} ({time.monotonic() - start:.1f} s)")
    return 1 if chk.failed else 0


# ---- command line -------------------------------------------------------------------------------

def options(**kw):
    """An options namespace with the defaults, overridden by kw (for the self-check)."""
    o = dict(DEFAULTS)
    o.update(kw)
    return argparse.Namespace(**o)


def validate(o, fail):
    if o.robots < 1:
        fail("--robots must be >= 1")
    if o.states < 2:
        fail("--states must be >= 2")
    if o.episodes < 1:
        fail("--episodes must be >= 1")
    if not 0 <= o.seed < 2**64:
        fail("--seed must be in 0 .. 2^64-1 (it is also FDPE's swarm.seed, a uint64)")
    if not 0.0 < o.gamma < 1.0:
        fail("--gamma must be in (0, 1)")
    if not 0.0 <= o.slip < 1.0:
        fail("--slip must be in [0, 1)")
    if not math.isfinite(o.step_reward):
        fail("--step-reward must be finite")
    if not 1 <= o.min_len <= o.max_len:
        fail("--min-len and --max-len must satisfy 1 <= min-len <= max-len")
    regions = o.regions if o.regions is not None else o.robots
    if not 1 <= regions <= o.states:
        fail(f"--regions (default: --robots) must be in 1..--states, got {regions}")


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Shows the defaults, except for options without one (None) and flags."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def main(argv=None):
    ap = argparse.ArgumentParser(
        description="Write per-robot off-policy logs of a slippery corridor MDP in FDPE's dataset layout "
                    "(Minari-style HDF5 and/or CSV), an FDPE config, and the closed-form truth. "
                    "The module docstring documents the MDP and the files.",
        formatter_class=_Help)
    ap.add_argument("--out", metavar="DIR", help="output folder (created if missing; its files are overwritten)")
    ap.add_argument("--robots", type=int, default=DEFAULTS["robots"], metavar="K", help="number of robots (FDPE agents)")
    ap.add_argument("--states", type=int, default=DEFAULTS["states"], metavar="S", help="non-terminal states")
    ap.add_argument("--episodes", type=int, default=DEFAULTS["episodes"], metavar="E", help="episodes per robot")
    ap.add_argument("--seed", type=int, default=DEFAULTS["seed"], metavar="N",
                    help="robot k draws from np.random.default_rng([N, k]); also the config's swarm.seed")
    ap.add_argument("--format", choices=("hdf5", "csv", "both"), default=DEFAULTS["format"], help="log file format")
    ap.add_argument("--gamma", type=float, default=DEFAULTS["gamma"], metavar="G", help="discount")
    ap.add_argument("--slip", type=float, default=DEFAULTS["slip"], metavar="P", help="probability that an action moves the other way")
    ap.add_argument("--step-reward", type=float, default=DEFAULTS["step_reward"], metavar="R",
                    help="reward of a step that enters no terminal state")
    ap.add_argument("--min-len", type=int, default=DEFAULTS["min_len"], metavar="T", help="shortest episode time limit T_max")
    ap.add_argument("--max-len", type=int, default=DEFAULTS["max_len"], metavar="T", help="longest episode time limit T_max")
    ap.add_argument("--regions", type=int, default=None, metavar="R",
                    help="start regions; robot k starts in region k mod R (default: K, one per robot)")
    ap.add_argument("--quiet", action="store_true", help="do not print the per-robot lines")
    ap.add_argument("--self-check", action="store_true",
                    help="check the generator and the closed forms on fleets in a temporary folder, then exit "
                         "(0: all PASS, 1: a FAIL); ignores the other options")
    o = ap.parse_args(argv)
    if o.self_check:
        return self_check()
    if not o.out:
        ap.error("--out DIR is required (or --self-check)")
    validate(o, ap.error)
    # The options, canonical and without --out: the files do not depend on where they are written.
    command = (f"scripts/fleet_logs.py --robots {o.robots} --states {o.states} --episodes {o.episodes} "
               f"--seed {o.seed} --format {o.format} --gamma {o.gamma!r} --slip {o.slip!r} "
               f"--step-reward {o.step_reward!r} --min-len {o.min_len} --max-len {o.max_len}"
               + (f" --regions {o.regions}" if o.regions is not None else ""))
    fleet = Fleet(o)
    written = write_fleet(fleet, o.out, o.format, command, quiet=o.quiet)
    if not o.quiet:
        print(f"wrote {len(written)} files to {o.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
