#!/usr/bin/env python3
"""Runs each statistical method needs on a trained policy, against the oracle.

For the goal probability of every region of RUN, `esrl check` is run with okamoto,
clopper-pearson (sequential) and betting at the given ε and κ, and the oracle's runs are
computed: a fixed-n Clopper–Pearson interval that knows the region's probability p in advance
and takes the smallest n whose interval at k = round(n·p) has half-width ≤ ε. p is the exact
probability (`esrl check --method exact`) on finite models, else a reference estimate
(`--reference-eps`, sequential Clopper–Pearson) whose own error is stated with the table.
Prints one row per method: total runs, ratio to the oracle, the largest count in a region
and the regions where it exceeds Okamoto's, and misses against p.

    python3 scripts/runs_table.py RUN [--esrl PATH] [--eps 0.05] [--kappa 0.05] [--reference-eps 0.005]
"""
import argparse
import csv
import os
import shutil
import subprocess
import sys
import tempfile

from scipy.stats import beta


def cp(k, n, kappa):
    lo = 0.0 if k == 0 else beta.ppf(kappa / 2, k, n - k + 1)
    hi = 1.0 if k == n else beta.ppf(1 - kappa / 2, k + 1, n - k)
    return lo, hi


def narrow(n, p, eps, kappa):
    lo, hi = cp(round(n * p), n, kappa)
    return (hi - lo) / 2 <= eps


def oracle(p, eps, kappa):
    """The smallest n whose interval at k = round(n p) has half-width <= eps. The half-width
    falls with n up to rounding wiggles: bisect for a narrow n, then take any narrow n among
    the 64 below it."""
    lo, hi = 0, 1
    while not narrow(hi, p, eps, kappa):
        lo, hi = hi, hi * 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if narrow(mid, p, eps, kappa) else (mid, hi)
    return min([m for m in range(max(1, hi - 64), hi) if narrow(m, p, eps, kappa)] + [hi])


def check(esrl, run, method, eps, kappa, out):
    subprocess.run([esrl, "check", run, "--method", method, "--eps", str(eps), "--kappa", str(kappa),
                    "--property", "goal", "--out", out, "--quiet"], check=True, capture_output=True)
    return {int(r["region"]): r for r in csv.DictReader(open(os.path.join(out, "results.csv")))}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = os.path.dirname(os.path.abspath(__file__))
    built = os.path.join(here, "..", "target", "release", "esrl")
    p.add_argument("run", help="a run directory or policy file")
    p.add_argument("--esrl", default=built if os.path.exists(built) else shutil.which("esrl"))
    p.add_argument("--eps", type=float, default=0.05)
    p.add_argument("--kappa", type=float, default=0.05)
    p.add_argument("--reference-eps", type=float, default=0.005,
                   help="half-width of the reference estimate of p where no exact answer exists")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        try:
            truth = check(a.esrl, a.run, "exact", a.eps, a.kappa, os.path.join(tmp, "exact"))
            source = "exact"
        except subprocess.CalledProcessError:
            truth = check(a.esrl, a.run, "clopper-pearson", a.reference_eps, a.kappa, os.path.join(tmp, "ref"))
            source = f"sequential Clopper-Pearson at eps {a.reference_eps}"
        cache = {}
        total = 0
        for r in truth.values():
            q = round(float(r["goal"]), 12)
            if q not in cache:
                cache[q] = oracle(q, a.eps, a.kappa)
            total += cache[q]
        print(f"{len(truth)} regions, goal, eps {a.eps}, kappa {a.kappa} per region; p from {source}")
        print(f"{'oracle (fixed-n Clopper-Pearson knowing p)':45} {total:>10,}")
        okamoto = None
        for method in ["okamoto", "clopper-pearson", "betting"]:
            rs = check(a.esrl, a.run, method, a.eps, a.kappa, os.path.join(tmp, method))
            runs = {i: int(r["goal_runs"]) for i, r in rs.items()}
            if method == "okamoto":
                okamoto = runs
            n = sum(runs.values())
            over = sum(1 for i in runs if runs[i] > okamoto[i])
            miss = sum(1 for i, r in rs.items()
                       if not float(r["goal_lo"]) - 1e-12 <= float(truth[i]["goal"]) <= float(r["goal_hi"]) + 1e-12)
            print(f"{method:45} {n:>10,}  {n / total:5.2f}x oracle  max {max(runs.values()):,} in a region, "
                  f"{over} regions above okamoto, {miss} intervals miss p")


if __name__ == "__main__":
    sys.exit(main())
