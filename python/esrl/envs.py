"""Gymnasium environments over esrl's Rust models."""
from __future__ import annotations

import operator
from typing import Any, Dict, List, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _native

def _int(name: str, value: Any, lo: int = 0, hi: int = 2**63 - 1) -> int:
    """An integer argument in [lo, hi], or a ValueError/TypeError naming it."""
    if isinstance(value, bool):
        raise TypeError(f"{name} must be an integer, not a bool")
    try:
        v = operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an integer, not {type(value).__name__} {value!r}") from None
    if not lo <= v <= hi:
        raise ValueError(f"{name} = {v}: give {lo} to {hi}")
    return v


def _bool(name: str, value: Any) -> bool:
    """A True/False argument (Python's or NumPy's bool), or a TypeError naming it: a string
    such as "False" is true in Python and must not pass as one."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise TypeError(f"{name} must be True or False, not {type(value).__name__} {value!r}")


def _opt_float(name: str, value: Any) -> Optional[float]:
    """None, or a real number (not a bool) as a float, or a TypeError naming it."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, not {type(value).__name__} {value!r}")
    return float(value)


def _opt_int(name: str, value: Any, lo: int = 0, hi: int = 2**63 - 1) -> Optional[int]:
    return None if value is None else _int(name, value, lo, hi)


#: Gymnasium ids under which the environments are registered.
ENV_IDS = {"racetrack": "esrl/Racetrack-v0", "minigrid": "esrl/MiniGrid-DynamicObstacles-v0"}


class EsrlEnv(gym.Env):
    """One esrl environment as a ``gymnasium.Env``.

    Observations are float32 vectors (Racetrack: the paper's 15 numbers ``x, y, vx, vy,
    d0..d7, gdx, gdy, gdist``; MiniGrid: the 385-number full grid encoding with the step
    counter); actions are ``Discrete`` (Racetrack 9, ``a = (ay+1)*3 + (ax+1)``; MiniGrid 3).
    ``terminated`` is true at the goal or a crash/collision, ``truncated`` at the step limit
    T (100 by default) as Gymnasium defines them. A terminating step returns the
    observation of the state its action was taken in (a crash can end off the map, where
    no observation exists; learners do not bootstrap from a terminal state anyway). ``reset(seed=..., options=...)`` takes
    ``{"region": i}`` (a start region; by default one is drawn uniformly), ``{"start": (x,
    y)}`` (a start cell) or, for Racetrack, ``{"state": [x, y, vx, vy]}``.
    """

    metadata: Dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        kind: str,
        map: Optional[str] = None,
        noise: Optional[float] = None,
        obstacles: Optional[int] = None,
        horizon: Optional[int] = None,
    ) -> None:
        self._core = _native.Env(
            kind, map, _opt_float("noise", noise), _opt_int("obstacles", obstacles, 0, 255), _opt_int("horizon", horizon, 1, 10**9)
        )
        n = self._core.obs_len
        self.observation_space = spaces.Box(low=-np.inf, high=np.inf, shape=(n,), dtype=np.float32)
        self.action_space = spaces.Discrete(self._core.n_actions)

    @property
    def name(self) -> str:
        """The environment's name, e.g. ``racetrack:maze``."""
        return self._core.name

    @property
    def horizon(self) -> int:
        """Step limit T."""
        return self._core.horizon

    @property
    def region_cells(self) -> List[Tuple[int, int]]:
        """The cell of every start region."""
        return self._core.region_cells

    @property
    def selected(self) -> List[bool]:
        """Whether each region is one of the map's selected (hard) regions."""
        return self._core.selected

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"region", "start", "state"})
        if unknown:
            raise ValueError(f"reset options {unknown}: esrl takes 'region', 'start' or 'state'")
        seed = _opt_int("seed", seed, 0, 2**64 - 1)
        start = options.get("start")
        state = options.get("state")
        if start is not None and len(start) != 2:
            raise ValueError(f"start {start!r}: give a cell (x, y)")
        obs, region = self._core.reset(
            seed=seed,
            region=_opt_int("region", options.get("region"), 0, 2**32),
            start=None if start is None else (_int("start x", start[0], -(2**31), 2**31), _int("start y", start[1], -(2**31), 2**31)),
            state=None if state is None else [_int("state entry", v, -(2**31), 2**31) for v in state],
        )
        return obs, {"region": region, "state": self._core.state}

    def step(self, action):
        obs, reward, terminated, truncated, status = self._core.step(_int("action", action, 0, self.action_space.n - 1))
        return obs, float(reward), terminated, truncated, {"status": status}

    def observe(self, state: Sequence[int]) -> np.ndarray:
        """The observation of a Racetrack state ``[x, y, vx, vy]``."""
        return self._core.observe([_int("state entry", v, -(2**31), 2**31) for v in state])

    def transitions(self, state: Sequence[int], action: int) -> List[Dict[str, Any]]:
        """The exact successor distribution of a Racetrack state under an action: a list of
        ``{"p", "state", "reward", "status", "terminated"}`` (identical outcomes merged)."""
        return self._core.transitions(
            [_int("state entry", v, -(2**31), 2**31) for v in state], _int("action", action, 0, self.action_space.n - 1)
        )


class RacetrackEnv(EsrlEnv):
    """Racetrack (``map`` a shipped map name such as ``"maze"`` or a ``.track`` file)."""

    def __init__(self, map: str = "maze", noise: Optional[float] = None, horizon: Optional[int] = None) -> None:
        super().__init__("racetrack", map=map, noise=noise, horizon=horizon)


class MiniGridEnv(EsrlEnv):
    """MiniGrid with moving obstacles (the zig-zag layout with six obstacles by default)."""

    def __init__(self, map: Optional[str] = None, obstacles: int = 6, horizon: Optional[int] = None) -> None:
        super().__init__("minigrid", map=map, obstacles=obstacles, horizon=horizon)


def make(kind: str, **kwargs: Any) -> EsrlEnv:
    """``make("racetrack", map="maze", noise=0.1)`` or ``make("minigrid")``."""
    if kind not in ENV_IDS:
        raise ValueError(f"environment {kind!r}: give 'racetrack' or 'minigrid'")
    return EsrlEnv(kind, **kwargs)


class VectorEnv(gym.vector.VectorEnv):
    """``num_envs`` environments stepped together in Rust, observations in one NumPy array
    (``num_envs × obs_len`` float32). Autoreset as Gymnasium's default ("next step"): the
    step after a sub-environment's episode ends resets it and ignores its action."""

    def __init__(self, kind: str, num_envs: int, **kwargs: Any) -> None:
        if kind not in ENV_IDS:
            raise ValueError(f"environment {kind!r}: give 'racetrack' or 'minigrid'")
        num_envs = _int("num_envs", num_envs, 1, 2**20)
        for k in ("obstacles", "horizon"):
            if kwargs.get(k) is not None:
                kwargs[k] = _int(k, kwargs[k], 1 if k == "horizon" else 0, 10**9)
        if "noise" in kwargs:
            kwargs["noise"] = _opt_float("noise", kwargs["noise"])
        self._core = _native.VecEnv(kind, num_envs, **kwargs)
        one = _native.Env(kind, **kwargs)
        self.num_envs = num_envs
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(one.obs_len,), dtype=np.float32)
        self.single_action_space = spaces.Discrete(one.n_actions)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        mode = getattr(gym.vector, "AutoresetMode", None)
        self.metadata = {"autoreset_mode": mode.NEXT_STEP if mode is not None else "next-step"}

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None):
        if options:
            raise ValueError("the vector environment takes no reset options")
        if seed is None:
            seeds = None  # every sub-environment continues its own stream
        elif isinstance(seed, (list, tuple, np.ndarray)):
            seeds = [_int("seed", s, 0, 2**64 - 1) for s in seed]
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} environments")
        else:
            base = _int("seed", seed, 0, 2**64 - 1 - self.num_envs)
            seeds = [base + i for i in range(self.num_envs)]
        obs, regions = self._core.reset(seeds)
        return obs, {"region": np.asarray(regions), "_region": np.ones(self.num_envs, dtype=bool)}

    def step(self, actions):
        a = np.asarray(actions)
        if a.dtype == np.bool_ or not np.issubdtype(a.dtype, np.integer):
            raise TypeError(f"actions must be integers, not {a.dtype}")
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions has shape {a.shape}; give one action per environment: ({self.num_envs},)")
        n = self.single_action_space.n
        if a.size and (a.min() < 0 or a.max() >= n):
            bad = a[(a < 0) | (a >= n)][0]
            raise ValueError(f"action {bad}: the environment has actions 0 to {n - 1}")
        obs, rewards, terminated, truncated = self._core.step(np.ascontiguousarray(a, dtype=np.int64))
        return obs, rewards, terminated, truncated, {}


def make_vec(kind: str, num_envs: int, **kwargs: Any) -> VectorEnv:
    """``make_vec("racetrack", num_envs=1024, map="maze")``."""
    return VectorEnv(kind, num_envs, **kwargs)


gym.register(id=ENV_IDS["racetrack"], entry_point="esrl.envs:RacetrackEnv")
gym.register(id=ENV_IDS["minigrid"], entry_point="esrl.envs:MiniGridEnv")
