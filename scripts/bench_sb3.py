#!/usr/bin/env python3
"""esrl's DQN training loop against Stable-Baselines3's, side by side on one core.

Both train DQN on Racetrack Maze in esrl's default regime: a 15-64-64-9 ReLU network, batch
512 with a learning step every 4 environment steps (docs/decisions.md, baseline
calibration), learning rate 8e-4, γ = 0.99, a soft target update with τ = 0.001 after every
learning step, learning from step 512 on. `--regime per-step` compares the earlier regime
instead: batch 64, a learning step every step, from step 64. esrl runs its own loop (`esrl
bench train`, which prints the regime it ran, checked here); SB3 trains on esrl's Gymnasium
environment with torch on one thread, the CPU device. Each side is timed `--repeats` times,
alternating, and the median rate is reported, then the ratio.

    pip install . stable-baselines3 && python3 scripts/bench_sb3.py [--esrl PATH]
"""
import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import time


# (batch, learning step every N environment steps, first learning step)
REGIMES = {"default": (512, 4, 512), "per-step": (64, 1, 64)}


def esrl_rate(binary, episodes, regime):
    """Steps per second of `esrl bench train` on maze (it prints one line with the rate)."""
    batch, every, start = regime
    sets = [f"dqn.batch={batch}", f"dqn.train_every={every}", f"dqn.learn_start={start}"]
    out = subprocess.run(
        [binary, "bench", "train", "--env", "racetrack", "--map", "maze", "--episodes", str(episodes)]
        + [x for kv in sets for x in ("--set", kv)],
        check=True,
        capture_output=True,
        text=True,
        env={**os.environ, "RAYON_NUM_THREADS": "1"},
    ).stdout
    m = re.search(r"\((\d+) episodes, (\d+) steps, batch (\d+), a learning step every (\d+) steps\): (\d+) steps/s", out)
    if not m:
        sys.exit(f"bench_sb3: cannot read the rate from `esrl bench train`:\n{out}")
    if (int(m.group(3)), int(m.group(4))) != (batch, every):
        sys.exit(f"bench_sb3: esrl ran batch {m.group(3)} every {m.group(4)}, not {batch} every {every}")
    return float(m.group(5)), int(m.group(2))


def sb3_rate(steps, regime):
    """Steps per second of SB3's DQN on esrl's Racetrack maze, after a warm-up."""
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.logger import Logger

    import esrl

    torch.set_num_threads(1)
    env = esrl.make("racetrack", map="maze")
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=8e-4,
        buffer_size=1_000_000,
        learning_starts=regime[2],
        batch_size=regime[0],
        tau=0.001,
        gamma=0.99,
        train_freq=regime[1],
        gradient_steps=1,
        target_update_interval=1,
        exploration_fraction=0.5,
        policy_kwargs={"net_arch": [64, 64], "activation_fn": torch.nn.ReLU},
        device="cpu",
        seed=1,
        verbose=0,
    )
    # A logger that writes nowhere (SB3's default makes an empty SB3-* folder in /tmp per call).
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=regime[2] + 500)
    t = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = os.path.dirname(os.path.abspath(__file__))
    built = os.path.join(here, "..", "target", "release", "esrl")
    p.add_argument("--esrl", default=built if os.path.exists(built) else shutil.which("esrl"),
                   help="the esrl binary (default: target/release/esrl, else esrl on PATH)")
    p.add_argument("--episodes", type=int, default=3000, help="episodes esrl trains per repeat")
    p.add_argument("--sb3-steps", type=int, default=3000, help="environment steps SB3 trains per repeat")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--regime", choices=sorted(REGIMES), default="default",
                   help="default: batch 512 every 4 steps (esrl's default); per-step: batch 64 every step")
    a = p.parse_args()
    if not a.esrl:
        sys.exit("bench_sb3: no esrl binary: build it (cargo build --release) or pass --esrl PATH")
    import stable_baselines3
    import torch

    regime = REGIMES[a.regime]
    ours, theirs = [], []
    for _ in range(a.repeats):
        ours.append(esrl_rate(a.esrl, a.episodes, regime))
        theirs.append(sb3_rate(a.sb3_steps, regime))
    e = statistics.median(r for r, _ in ours)
    s = statistics.median(theirs)
    print(f"regime: batch {regime[0]}, a learning step every {regime[1]} environment steps, from step {regime[2]}")
    print(f"esrl DQN on maze, one core: {e:,.0f} steps/s (median of {a.repeats}; "
          f"{ours[0][1]:,} steps each; runs {', '.join(f'{r:,.0f}' for r, _ in ours)})")
    print(f"Stable-Baselines3 {stable_baselines3.__version__} DQN (torch {torch.__version__}, 1 thread, cpu): "
          f"{s:,.0f} steps/s (median of {a.repeats}; {a.sb3_steps:,} steps each; "
          f"runs {', '.join(f'{r:,.0f}' for r in theirs)})")
    print(f"ratio: esrl is {e / s:.1f}x Stable-Baselines3 (medians; best against best: "
          f"{max(r for r, _ in ours) / max(theirs):.1f}x)")


if __name__ == "__main__":
    main()
