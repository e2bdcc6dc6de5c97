#!/usr/bin/env python3
"""Cross-check esrl's MiniGrid against the Farama `minigrid` package (PyPI `minigrid`).

Farama's `DynamicObstaclesEnv.step` is the definition of the benchmark's rules. This script
runs it on esrl's zig-zag layout (a subclass only draws the layout; `step` is Farama's own)
and compares, for random states and every action:

* the fully observable encoding plus step counter with `esrl env observe --env minigrid`
  (exactly, number for number);
* the distribution of the successor with `esrl env transitions --env minigrid --samples K`:
  the agent's outcome (cell, direction, reward, status) and each obstacle's new cell, as
  empirical frequencies of K samples from each side, which must agree within 5 standard
  errors of a difference of two frequencies (plus 0.005).

Usage: minigrid_crosscheck.py ESRL_BINARY [--states N] [--samples K] [--seed S]
Exit status 0 when everything agrees; otherwise the first disagreements are printed.
Needs: pip install minigrid (it brings gymnasium and numpy).
"""

import argparse
import json
import math
import os
import random
import subprocess
import sys
from collections import Counter

from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Ball, Goal, Wall
from minigrid.envs.dynamicobstacles import DynamicObstaclesEnv
from minigrid.minigrid_env import MiniGridEnv
from gymnasium.spaces import Discrete

HERE = os.path.dirname(os.path.abspath(__file__))
LAYOUT = os.path.join(HERE, "..", "crates", "esrl-env", "layouts", "zigzag.track")


def read_layout(path):
    """esrl's .track format: `dim: H W`, then H rows of x (wall), . (free), g (goal)."""
    lines = [l.rstrip("\n") for l in open(path) if l.strip()]
    h, w = map(int, lines[0].split(":")[1].split())
    rows = lines[1 : 1 + h]
    assert len(rows) == h and all(len(r) == w for r in rows), "malformed layout"
    return w, h, rows


class ZigZag(DynamicObstaclesEnv):
    """Farama's DynamicObstaclesEnv (its own `step`) on esrl's layout."""

    def __init__(self, rows, n_obstacles):
        self.rows = rows
        self.agent_start_pos = None
        self.agent_start_dir = 0
        self.n_obstacles = n_obstacles
        MiniGridEnv.__init__(
            self,
            mission_space=MissionSpace(mission_func=lambda: "get to the green goal square"),
            width=len(rows[0]),
            height=len(rows),
            see_through_walls=True,
            max_steps=100,
        )
        self.action_space = Discrete(self.actions.forward + 1)

    def _gen_grid(self, width, height):
        self.grid = Grid(width, height)
        for y, row in enumerate(self.rows):
            for x, c in enumerate(row):
                if c == "x":
                    self.grid.set(x, y, Wall())
                elif c == "g":
                    self.grid.set(x, y, Goal())
        self.place_agent()
        self.obstacles = []
        for _ in range(self.n_obstacles):
            self.obstacles.append(Ball())
            self.place_obj(self.obstacles[-1], max_tries=100)
        self.mission = "get to the green goal square"

    def set_state(self, s):
        for b in self.obstacles:
            self.grid.set(*b.cur_pos, None)
        self.obstacles = []
        for x, y in s["obstacles"]:
            b = Ball()
            self.grid.set(x, y, b)
            b.init_pos = b.cur_pos = (x, y)
            self.obstacles.append(b)
        self.agent_pos = tuple(s["agent"])
        self.agent_dir = s["dir"]
        self.step_count = s["steps"]

    def observation(self):
        full = self.grid.encode()
        full[self.agent_pos[0]][self.agent_pos[1]] = [10, 0, self.agent_dir]
        return [float(v) for v in full.flatten()] + [float(self.step_count)]


def random_state(rng, free, n_obstacles):
    cells = rng.sample(free, n_obstacles + 1)
    return {
        "agent": list(cells[0]),
        "dir": rng.randrange(4),
        "obstacles": [list(c) for c in cells[1:]],
        "steps": rng.randrange(99),
    }


def outcome_keys(s, reward, status):
    """The marginals compared: the agent's outcome, and each obstacle's cell."""
    keys = [("agent", tuple(s["agent"]), s["dir"], reward, status)]
    keys += [("obstacle", k, tuple(o)) for k, o in enumerate(s["obstacles"])]
    return keys


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("esrl")
    ap.add_argument("--states", type=int, default=30)
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    w, h, rows = read_layout(LAYOUT)
    free = [(x, y) for y in range(h) for x in range(w) if rows[y][x] == "."]
    n_obs = 6
    env = ZigZag(rows, n_obs)
    env.reset(seed=a.seed)
    rng = random.Random(a.seed)
    states = [random_state(rng, free, n_obs) for _ in range(a.states)]
    # Obstacles next to the agent's front cell make the collision rules matter: add states
    # with an obstacle right ahead of the agent.
    dirs = [(1, 0), (0, 1), (-1, 0), (0, -1)]
    for s in states[: a.states // 2]:
        fx, fy = s["agent"][0] + dirs[s["dir"]][0], s["agent"][1] + dirs[s["dir"]][1]
        if (fx, fy) in free and [fx, fy] not in s["obstacles"]:
            s["obstacles"][0] = [fx, fy]

    # 1. Observations, exactly.
    obs_in = "".join(json.dumps({"state": s}) + "\n" for s in states)
    obs_out = subprocess.run(
        [a.esrl, "env", "observe", "--env", "minigrid"], input=obs_in, capture_output=True, text=True, check=True
    ).stdout.splitlines()
    problems = []
    for s, line in zip(states, obs_out):
        env.set_state(s)
        ours = json.loads(line)["obs"]
        theirs = env.observation()
        if ours != theirs:
            diff = [i for i, (p, q) in enumerate(zip(ours, theirs)) if p != q][:5]
            problems.append(f"observation of {s} differs at entries {diff}")

    # 2. Successor distributions.
    queries = [(s, act) for s in states for act in range(3)]
    tr_in = "".join(json.dumps({"state": s, "action": act}) + "\n" for s, act in queries)
    tr_out = subprocess.run(
        [a.esrl, "env", "transitions", "--env", "minigrid", "--samples", str(a.samples), "--seed", str(a.seed)],
        input=tr_in,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    k = a.samples
    worst = 0.0
    compared = 0
    for (s, act), line in zip(queries, tr_out):
        ours, theirs = Counter(), Counter()
        for smp in json.loads(line)["samples"]:
            ours.update(outcome_keys(smp["state"], int(smp["reward"]), smp["status"]))
        for _ in range(k):
            env.set_state(s)
            _, reward, _, _, _ = env.step(act)
            # Truncation at T belongs to the task, not to the step: esrl reports "running".
            status = "goal" if reward > 0 else "crash" if reward < 0 else "running"
            nxt = {
                "agent": list(map(int, env.agent_pos)),
                "dir": int(env.agent_dir),
                "obstacles": [list(map(int, b.cur_pos)) for b in env.obstacles],
            }
            theirs.update(outcome_keys(nxt, int(reward), status))
        for key in set(ours) | set(theirs):
            p, q = ours[key] / k, theirs[key] / k
            pooled = (ours[key] + theirs[key]) / (2 * k)
            tol = 5 * math.sqrt(max(pooled * (1 - pooled), 1e-12) * 2 / k) + 0.005
            compared += 1
            worst = max(worst, abs(p - q) / tol)
            if abs(p - q) > tol:
                problems.append(f"state {s}, action {act}: {key} esrl {p:.4f} vs Farama {q:.4f} (tolerance {tol:.4f})")
    print(
        f"{len(states)} states: observations {'identical' if not any('observation' in p for p in problems) else 'DIFFER'}; "
        f"{len(queries)} (state, action) pairs x {k} samples each side, {compared} outcome frequencies compared, "
        f"largest difference {worst:.2f} of its tolerance"
    )
    for p in problems[:20]:
        print("DISAGREE:", p)
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
