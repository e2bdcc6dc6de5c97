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
    if isinstance(args, (str, bytes)):
        raise TypeError("cli() takes a list of strings, e.g. esrl.cli(['maps'])")
    args = list(args)
    if not all(isinstance(a, str) for a in args):
        raise TypeError("cli() takes a list of strings, e.g. esrl.cli(['maps'])")
    return _native.run_cli(args)


def _toml(value, key: str) -> str:
    """A Python value as a TOML value for ``--set``."""
    import json
    import math

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # JSON's string escapes are TOML's
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v, key) for v in value) + "]"
    raise TypeError(f"set[{key!r}] = {value!r}: give a bool, number, string or list")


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
    ``policy.safetensors``, ``metrics.csv``, ``check/``, the TensorBoard event file
    ``events.out.tfevents.esrl`` ...). ``set`` holds further settings,
    e.g. ``{"dqn.lr": 1e-3}``. Raises ``ValueError`` with the command line's message when a
    setting is refused or training fails. Ctrl-C stops training at the next episode with a
    checkpoint (resume with ``esrl.cli(["train", "--resume", run])``) and raises the
    ``KeyboardInterrupt``."""
    import os

    args: List[str] = ["train"]
    if config is not None:
        args.append(os.fspath(config))
    # --flag=value, so a value that starts with '-' is never taken for a flag.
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
            args.append(f"{flag}={value}")
    for key, value in (set or {}).items():
        if not isinstance(key, str) or not key:
            raise TypeError(f"set: keys are dotted setting names such as 'dqn.lr', not {key!r}")
        args.append(f"--set={key}={_toml(value, key)}")
    if out is None:
        raise ValueError("train(out=...): give the run directory to write (e.g. out='runs/maze-dqn-seed1')")
    args.append(f"--out={os.fspath(out)}")
    from .envs import _bool

    if _bool("force", force):
        args.append("--force")
    if not _bool("check", check):
        args.append("--no-check")
    if _bool("quiet", quiet):
        args.append("--quiet")
    _native.run_cli_checked(args)
    return os.fspath(out)


def main() -> None:
    """The ``esrl`` console script: the command line, from the installed package."""
    # Not embedded: the command line's own Ctrl-C handling (checkpoint, exit 130).
    sys.exit(_native.run_cli(sys.argv[1:], embedded=False))
