#!/usr/bin/env python3
"""Speed of the esrl Python package on this machine, one core:

* the vectorised Racetrack (1,024 environments, random actions): steps per second;
* `esrl.check` of a 15-64-64-9 network on maze, okamoto at the paper's stage precision
  (ε = κ = 0.05), with a Python callable doing the NumPy forward pass, and natively.

    pip install . && python3 scripts/bench_python.py
"""
import time

import numpy as np

import esrl


def vector_env(n=1024, steps=3000):
    venv = esrl.make_vec("racetrack", n, map="maze")
    venv.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 9, size=(steps, n))
    best = 0.0
    for _ in range(3):
        t = time.perf_counter()
        for k in range(steps):
            venv.step(actions[k])
        best = max(best, n * steps / (time.perf_counter() - t))
    print(f"vector Racetrack, {n} environments, random actions: {best / 1e6:.2f} M steps/s")


def network(rng):
    sizes = [15, 64, 64, 9]
    t = {}
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        name = "out" if i == len(sizes) - 2 else f"hidden.{i}"
        t[f"{name}.weight"] = (rng.standard_normal((b, a)) / np.sqrt(a)).astype(np.float32)
        t[f"{name}.bias"] = (0.1 * rng.standard_normal(b)).astype(np.float32)
    return t


def check_speed():
    t = network(np.random.default_rng(7))
    steps = [0]

    def act(obs):
        steps[0] += len(obs)
        x = np.maximum(obs @ t["hidden.0.weight"].T + t["hidden.0.bias"], 0)
        x = np.maximum(x @ t["hidden.1.weight"].T + t["hidden.1.bias"], 0)
        return (x @ t["out.weight"].T + t["out.bias"]).argmax(axis=1)

    env = esrl.make("racetrack", map="maze")
    kw = dict(property="goal", method="okamoto", eps=0.05, kappa=0.05)
    t0 = time.perf_counter()
    py = esrl.check(act, env, **kw)
    secs = time.perf_counter() - t0
    print(f"esrl.check, Python callable (NumPy forward): {steps[0]} steps in {secs:.2f} s: {steps[0] / secs / 1e6:.2f} M steps/s")
    from esrl.checking import _safetensors_bytes

    blob = _safetensors_bytes(t, {"activation": "relu", "action_rule": "greedy", "head": "linear"})
    t0 = time.perf_counter()
    native = esrl.check(blob, env, threads=1, **kw)
    secs = time.perf_counter() - t0
    print(f"esrl.check, the same network natively (1 thread): {secs:.2f} s: {steps[0] / secs / 1e6:.2f} M steps/s")
    import os
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "net.safetensors")
        with open(path, "wb") as f:
            f.write(blob)
        args = ["check", path, "--map", "maze", "--property", "goal", "--method", "okamoto", "--eps", "0.05"]
        args += ["--threads", "1", "--out", os.path.join(d, "check"), "--quiet"]
        t0 = time.perf_counter()
        assert esrl.cli(args) == 0
        secs = time.perf_counter() - t0
    print(f"esrl check (the command line, in-process, 1 thread, files written): {secs:.2f} s: {steps[0] / secs / 1e6:.2f} M steps/s")
    same = np.mean(py["goal"] == native["goal"])
    print(f"regions with identical estimates: {same:.1%} (a NumPy and a Rust forward pass round differently; ties in argmax may differ)")


if __name__ == "__main__":
    vector_env()
    check_speed()
