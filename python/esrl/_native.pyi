"""Type stubs of the native module (Rust, pyo3)."""
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import numpy.typing as npt

class Env:
    def __init__(
        self,
        kind: str,
        map: Optional[str] = None,
        noise: Optional[float] = None,
        obstacles: Optional[int] = None,
        horizon: Optional[int] = None,
    ) -> None: ...
    name: str
    kind: str
    obs_len: int
    n_actions: int
    horizon: int
    gamma: float
    region_cells: List[Tuple[int, int]]
    selected: List[bool]
    terminal_rewards: Tuple[float, float]
    state: Optional[List[int]]
    def reset(
        self,
        seed: Optional[int] = None,
        region: Optional[int] = None,
        start: Optional[Tuple[int, int]] = None,
        state: Optional[List[int]] = None,
    ) -> Tuple[npt.NDArray[np.float32], Optional[int]]: ...
    def step(self, action: int) -> Tuple[npt.NDArray[np.float32], float, bool, bool, str]: ...
    def observe(self, state: List[int]) -> npt.NDArray[np.float32]: ...
    def transitions(self, state: List[int], action: int) -> List[Dict[str, Any]]: ...

class VecEnv:
    def __init__(
        self,
        kind: str,
        num_envs: int,
        map: Optional[str] = None,
        noise: Optional[float] = None,
        obstacles: Optional[int] = None,
        horizon: Optional[int] = None,
    ) -> None: ...
    num_envs: int
    def reset(self, seeds: Optional[List[int]] = None) -> Tuple[npt.NDArray[np.float32], List[int]]: ...
    def step(
        self, actions: npt.NDArray[np.int64]
    ) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.float64], npt.NDArray[np.bool_], npt.NDArray[np.bool_]]: ...

def check(
    env: Env,
    policy: Any,
    kind: str,
    properties: Sequence[str],
    regions: Optional[Sequence[int]] = None,
    method: str = "auto",
    eps: float = 0.01,
    eps_return: Optional[float] = None,
    kappa: float = 0.05,
    seed: int = 1,
    simultaneous: bool = False,
    threads: Optional[int] = None,
    max_steps: float = 1e11,
    max_states: int = 5000000,
    greedy: Optional[bool] = None,
    out: Optional[str] = None,
    label: Optional[str] = None,
) -> Dict[str, List[Any]]: ...
def policy_info(path: str) -> Tuple[List[int], Dict[str, str]]: ...
def run_cli(args: List[str], embedded: bool = True) -> int: ...
def run_cli_checked(args: List[str]) -> None: ...
def version() -> str: ...
