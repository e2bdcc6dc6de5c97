#!/usr/bin/env python3
"""Reads an esrl run's TensorBoard event file with TensorBoard's own reader and checks it
against the run's other files.

* train/*: every 100 episodes (and at the last), the window's means recomputed here from
  metrics.csv (return, discounted return, goal share, loss; ε at the window's end);
* stage/*: each stage's mean E (overall and selected) and seconds from stages/stage-NN/stage.json;
* check/*: the final check's means and variances from check/results.json;
* no tag has a step twice.

With a second run directory, both event files must hold the same steps and values for
every tag but the wall-clock rate (train/steps_per_second): a killed and resumed run
continues the stream of an uninterrupted one.

    pip install tensorboard && python3 scripts/tensorboard_check.py RUN [RUN2]
"""
import csv
import glob
import json
import math
import os
import sys

from tensorboard.backend.event_processing import event_accumulator

WINDOW = 100


def scalars(run):
    files = glob.glob(os.path.join(run, "*tfevents*"))
    if len(files) != 1:
        sys.exit(f"{run}: expected one event file, found {files}")
    acc = event_accumulator.EventAccumulator(run, size_guidance={event_accumulator.SCALARS: 0})
    acc.Reload()
    out = {}
    for tag in acc.Tags()["scalars"]:
        events = acc.Scalars(tag)
        steps = [e.step for e in events]
        if len(set(steps)) != len(steps):
            sys.exit(f"{run}: tag {tag} has a step twice: {steps}")
        out[tag] = {e.step: e.value for e in events}
    return out


def close(a, b, what, rel=2e-6, abs_tol=2e-6):
    if not math.isclose(a, b, rel_tol=rel, abs_tol=abs_tol):
        sys.exit(f"{what}: event file {a!r}, expected {b!r}")


def expected_windows(run):
    with open(os.path.join(run, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    out = {}
    for end in range(1, len(rows) + 1):
        if end % WINDOW and end != len(rows):
            continue
        w = rows[max(0, end - WINDOW) : end]
        mean = lambda key: sum(float(r[key]) for r in w) / len(w)
        losses = [float(r["mean_loss"]) for r in w if r["mean_loss"]]
        exp = {
            "train/return": mean("return"),
            "train/discounted_return": mean("discounted_return"),
            "train/goal_share": sum(r["outcome"] == "goal" for r in w) / len(w),
        }
        if losses:
            exp["train/loss"] = sum(losses) / len(losses)
        if w[-1]["epsilon"]:
            exp["train/epsilon"] = float(w[-1]["epsilon"])
        out[end] = exp
    return out, len(rows)


def check_run(run):
    got = scalars(run)
    windows, episodes = expected_windows(run)
    n = 0
    for step, exp in windows.items():
        for tag, value in exp.items():
            if step not in got.get(tag, {}):
                sys.exit(f"{run}: no {tag} at episode {step}")
            # metrics.csv keeps 6 decimals; the event file a 32-bit float.
            close(got[tag][step], value, f"{run}: {tag} at episode {step}", rel=1e-5, abs_tol=1e-5)
            n += 1
    for tag in [t for t in got if t.startswith("train/")]:
        extra = set(got[tag]) - set(windows)
        if extra:
            sys.exit(f"{run}: {tag} at episodes no window ends at: {sorted(extra)}")
    for path in sorted(glob.glob(os.path.join(run, "stages", "stage-*", "stage.json"))):
        with open(path) as f:
            s = json.load(f)
        for tag, key in [("stage/mean_E", "mean_E"), ("stage/mean_E_selected", "mean_E_selected"), ("stage/seconds", "seconds")]:
            if s.get(key) is None:
                continue
            close(got[tag][s["episode"]], s[key], f"{path}: {tag}")
            n += 1
        kind = s["distribution_kind"]
        dist = s["distribution"]
        h = -sum(p * math.log(p) for p in dist if p > 0) / math.log(len(dist))
        close(got[f"stage/{kind}_entropy"][s["episode"]], h, f"{path}: {kind} entropy")
        n += 1
    results = os.path.join(run, "check", "results.json")
    if os.path.exists(results):
        with open(results) as f:
            r = json.load(f)
        for name in ["goal", "return"]:
            s = r.get(f"{name}_summary")
            if not s:
                continue
            for key in ["mean", "variance", "mean_selected"]:
                if s.get(key) is None:
                    continue
                close(got[f"check/final_{name}_{key}"][episodes], s[key], f"{results}: {name} {key}", rel=1e-6)
                n += 1
    return got, n


def main():
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__)
    first, n = check_run(sys.argv[1])
    print(f"{sys.argv[1]}: {n} values agree with metrics.csv, the stage files and the final check")
    if len(sys.argv) == 3:
        second, _ = check_run(sys.argv[2])
        tags = lambda g: sorted(t for t in g if t != "train/steps_per_second")
        if tags(first) != tags(second):
            sys.exit(f"the two runs have other tags: {tags(first)} / {tags(second)}")
        for tag in tags(first):
            if tag == "stage/seconds":
                if sorted(first[tag]) != sorted(second[tag]):
                    sys.exit(f"{tag}: other steps")
                continue
            if first[tag] != second[tag]:
                sys.exit(f"{tag} differs between the runs: {first[tag]} / {second[tag]}")
        print(f"{sys.argv[2]}: the same steps and values as {sys.argv[1]}")


if __name__ == "__main__":
    main()
