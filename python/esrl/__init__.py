"""esrl from Python: the Racetrack and MiniGrid (moving obstacles) benchmarks as Gymnasium
environments, a vectorised form stepped in Rust, and deep statistical model checking of a
policy per start region, with stated guarantees.

    import esrl
    env = esrl.make("racetrack", map="maze")          # a gymnasium.Env
    obs, info = env.reset(seed=1, options={"region": 0})
    venv = esrl.make_vec("racetrack", num_envs=1024)  # a gymnasium.vector.VectorEnv
    res = esrl.check("policy.safetensors", env, property="both")   # dict of NumPy arrays
    run = esrl.train(map="tiny", episodes=2000)       # the command line's training, in-process

The same code as the `esrl` command line (https://docs.rs is not needed: see the repository's
README and docs/).
"""
from __future__ import annotations

import sys
from typing import List, Optional

from . import _native
from .checking import Policy, check, load_policy
from .envs import ENV_IDS, EsrlEnv, MiniGridEnv, RacetrackEnv, VectorEnv, make, make_vec

__version__: str = _native.version()

__all__ = [
    "ENV_IDS",
    "EsrlEnv",
    "MiniGridEnv",
    "Policy",
    "RacetrackEnv",
    "VectorEnv",
    "check",
    "cli",
    "load_policy",
    "main",
    "make",
    "make_vec",
    "train",
]


def cli(args: List[str]) -> int:
    """Runs an ``esrl`` command line in this process (``args`` without the program name, e.g.
    ``["maps"]``) and returns its exit status; output goes to this process's stdout/stderr."""
    if isinstance(args, str) or not all(isinstance(a, str) for a in args):
        raise TypeError("cli() takes a list of strings, e.g. esrl.cli(['maps'])")
    return _native.run_cli(list(args))


def train(
    *,
    map: Optional[str] = None,
    env: Optional[str] = None,
    algo: Optional[str] = None,
    episodes: Optional[int] = None,
    seed: Optional[int] = None,
    stages: Optional[str] = None,
    objective: Optional[str] = None,
    out: Optional[str] = None,
    set: Optional[dict] = None,
    config: Optional[str] = None,
    force: bool = False,
    check: bool = True,
    quiet: bool = True,
    threads: Optional[int] = None,
) -> str:
    """Trains a policy exactly as ``esrl train`` does and returns the run directory (its
    ``policy.safetensors``, ``metrics.csv``, ``check/`` ...). ``set`` holds further settings,
    e.g. ``{"dqn.lr": 1e-3}``. Raises ``ValueError`` with the command line's message when a
    setting is refused or training fails, ``RuntimeError`` when it was interrupted."""
    import os

    args: List[str] = ["train"]
    if config is not None:
        args.append(os.fspath(config))
    for flag, value in [
        ("--env", env),
        ("--map", map),
        ("--algo", algo),
        ("--episodes", episodes),
        ("--seed", seed),
        ("--stages", stages),
        ("--objective", objective),
        ("--threads", threads),
    ]:
        if value is not None:
            args += [flag, str(value)]
    for key, value in (set or {}).items():
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, str):
            text = '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
        else:
            text = str(list(value)) if isinstance(value, (list, tuple)) else str(value)
        args += ["--set", f"{key}={text}"]
    if out is None:
        raise ValueError("train(out=...): give the run directory to write (e.g. out='runs/maze-dqn-seed1')")
    args += ["--out", os.fspath(out)]
    if force:
        args.append("--force")
    if not check:
        args.append("--no-check")
    if quiet:
        args.append("--quiet")
    _native.run_cli_checked(args)
    return os.fspath(out)


def main() -> None:
    """The ``esrl`` console script: the command line, from the installed package."""
    sys.exit(cli(sys.argv[1:]))
