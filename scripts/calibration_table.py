#!/usr/bin/env python3
"""The baseline calibration's table and choice (docs/decisions.md#baseline-calibration).

    esrl optimal --map maze --out opt-maze
    python3 scripts/calibration_table.py opt-maze/results.json sweeps/calibration-dqn/runs/* \
        --keys dqn.batch,dqn.train_every,dqn.loss

    # MiniGrid (no optimum: the goal probability alone), checked at the declared precision:
    for r in sweeps/calibration-minigrid/runs/*; do
      esrl check $r --method clopper-pearson --eps 0.01 --property goal --out $r/check-cp
      esrl check $r/policy-best.safetensors --method clopper-pearson --eps 0.01 --property goal \
        --out $r/check-best-cp; done
    python3 scripts/calibration_table.py none sweeps/calibration-minigrid/runs/* \
        --keys dqn.batch,dqn.train_every --check check-cp --check-best check-best-cp

Groups the finished runs by the settings named in --keys (read from each run's config.toml),
reads the checks of the final network (RUN/check/results.json, or --check) and of the best
network by the training window (RUN/check-best/results.json, or --check-best), and scores
each policy as the mean of its two shares of the optimum, (G/G* + R/R*)/2, where G and R are
the means over all start regions of the goal probability and the discounted return, and G*,
R* those of the optimum; with `none` for the optimum, by G alone.
Prints one markdown row per candidate (settings x {final, best}): seeds, G, R, their shares,
the score's mean, standard deviation and range, and then applies the pre-declared rule:
highest mean score; within 0.02 of it, the smallest spread; spreads within 0.005, the
candidate with the fewest settings changed from --today (final before best).
Standard library only.
"""
import argparse
import json
import statistics
import sys
import tomllib
from pathlib import Path


def dotted(cfg, key):
    v = cfg
    for part in key.split("."):
        v = v[part]
    return v


def means(results):
    goal = [r["goal"]["value"] for r in results["regions"]]
    ret = [r["ret"]["value"] for r in results["regions"] if r.get("ret")]
    return sum(goal) / len(goal), (sum(ret) / len(ret) if ret else float("nan"))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("optimum", help="results.json of esrl optimal on the runs' map")
    ap.add_argument("runs", nargs="+", help="run directories")
    ap.add_argument("--keys", required=True, help="comma-separated dotted settings that tell candidates apart")
    ap.add_argument("--today", default="", help="today's values of --keys, comma-separated (for the last tie-break)")
    ap.add_argument("--networks", default="final,best", help="which networks are candidates: final,best (DQN part) or final (DQNPR part, at the network the DQN part chose)")
    ap.add_argument("--check", default="check", help="the final network's check folder in each run")
    ap.add_argument("--check-best", default="check-best", help="the best network's check folder in each run")
    args = ap.parse_args()
    keys = args.keys.split(",")
    today = args.today.split(",") if args.today else None
    if today is not None and len(today) != len(keys):
        sys.exit("--today needs one value per key")
    goal_only = args.optimum == "none"
    if goal_only:
        g_opt, r_opt = 1.0, float("nan")
    else:
        opt = json.load(open(args.optimum))
        g_opt, r_opt = means(opt)
        if not (g_opt > 0 and r_opt > 0):
            sys.exit(f"{args.optimum}: the optimum's means must be positive to take shares of them")
    groups = {}
    skipped = []
    for run in map(Path, args.runs):
        cfg_file = run / "config.toml"
        if not cfg_file.exists():
            continue
        cfg = tomllib.loads(cfg_file.read_text())
        setting = tuple(str(dotted(cfg, k)) for k in keys)
        networks = args.networks.split(",")
        for policy, sub in [p for p in [("final", args.check), ("best", args.check_best)] if p[0] in networks]:
            f = run / sub / "results.json"
            if not f.exists():
                skipped.append(str(f))
                continue
            res = json.load(open(f))
            if not goal_only and (res["task"]["horizon"], res["task"]["gamma"]) != (opt["task"]["horizon"], opt["task"]["gamma"]):
                sys.exit(f"{f}: T and γ differ from the optimum's")
            g, r = means(res)
            score = g / g_opt if goal_only else (g / g_opt + r / r_opt) / 2
            group = groups.setdefault((setting, policy), [])
            if any(v[0] == cfg["seed"] for v in group):
                sys.exit(f"{run}: seed {cfg['seed']} appears twice for {setting}")
            group.append((cfg["seed"], g, r, score))
    print("score: the mean goal probability (no optimum)\n" if goal_only else f"optimum: G* = {g_opt:.4f}, R* = {r_opt:.3f}\n")
    print("| " + " | ".join(keys) + " | policy | seeds | G (mean) | R (mean) | G/G* | R/R* | score | spread (sd) | score range |")
    print("|" + "---|" * (len(keys) + 9))
    rows = []
    for (setting, policy), vals in sorted(groups.items()):
        vals.sort()
        scores = [v[3] for v in vals]
        g = statistics.mean(v[1] for v in vals)
        r = statistics.mean(v[2] for v in vals)
        sd = statistics.stdev(scores) if len(scores) > 1 else float("nan")
        mean = statistics.mean(scores)
        rows.append((setting, policy, len(vals), mean, sd))
        print(
            "| " + " | ".join(setting) + f" | {policy} | {len(vals)} ({','.join(str(v[0]) for v in vals)}) | {g:.4f} | {r:.2f} "
            f"| {g / g_opt:.3f} | {r / r_opt:.3f} | {mean:.3f} | {sd:.3f} | {min(scores):.3f}–{max(scores):.3f} |"
        )
    if skipped:
        print(f"\nnot yet checked: {len(skipped)} policies", file=sys.stderr)
    if not rows:
        sys.exit("no checked runs")
    seeds = {n for _, _, n, _, _ in rows}
    if len(seeds) != 1 or min(seeds) < 2:
        print(f"\ninterim: candidates have {sorted(seeds)} seeds; the rule is applied once all have the same number, at least 2")
        return
    top = max(r[3] for r in rows)
    tied = [r for r in rows if r[3] >= top - 0.02]
    least = min(r[4] for r in tied)
    tied = [r for r in tied if r[4] <= least + 0.005]

    def changes(r):
        changed = sum(a != b for a, b in zip(r[0], today)) if today else 0
        return (changed, r[1] != "final")

    winner = min(tied, key=changes)
    print(
        f"\nrule: highest score {top:.3f}; tied within 0.02 and spread within 0.005 of the least: "
        + "; ".join(f"{'/'.join(r[0])} {r[1]}" for r in tied)
    )
    print(f"choice: {', '.join(f'{k} = {v}' for k, v in zip(keys, winner[0]))}, {winner[1]} network")


if __name__ == "__main__":
    main()
