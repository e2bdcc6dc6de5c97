"""The checker from Python: a policy (file, PyTorch module, or callable) checked per start
region, with the command line's methods and guarantees."""
from __future__ import annotations

import json
import os
import struct
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Union

import numpy as np

from . import _native
from .envs import EsrlEnv, _bool, _int, _opt_float, make


@dataclass(frozen=True)
class Policy:
    """A policy file: its path, layer sizes and metadata (checked when loaded)."""

    path: str
    sizes: List[int]
    metadata: Dict[str, str] = field(default_factory=dict)


def load_policy(path: Union[str, os.PathLike]) -> Policy:
    """Reads and checks a safetensors policy file (names, shapes, finite weights)."""
    sizes, meta = _native.policy_info(os.fspath(path))
    return Policy(os.fspath(path), list(sizes), dict(meta))


def _is_torch_module(obj: Any) -> bool:
    """A real ``torch.nn.Module``: an object that only looks like one (``state_dict`` and
    ``modules`` of its own) is a callable like any other. Without torch imported, nothing is."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(obj, torch.nn.Module)


def _linear_layers(module: Any) -> List[Any]:
    """The leaf layers of a module in registration order (nested containers flattened)."""
    leaves = []
    for m in module.modules():
        if not any(True for _ in m.children()):
            leaves.append(m)
    return leaves


def _from_sequential(module: Any, what: str) -> Dict[str, np.ndarray]:
    """Linear, ReLU, Linear, ..., Linear (Flatten and Identity allowed anywhere) as
    ``hidden.i`` and ``out``; anything else in another order is refused."""
    import torch.nn as nn

    layers = [m for m in _linear_layers(module) if not isinstance(m, (nn.Flatten, nn.Identity))]
    kinds = ["L" if isinstance(m, nn.Linear) else "R" if isinstance(m, nn.ReLU) else type(m).__name__ for m in layers]
    pattern = "".join(k if len(k) == 1 else "?" for k in kinds)
    if "?" in pattern:
        other = next(k for k in kinds if len(k) > 1)
        raise ValueError(f"{what}: layer {other}: esrl checks MLPs of Linear layers with ReLU between them")
    if not pattern or pattern[0] != "L" or pattern[-1] != "L" or "LL" in pattern or "RR" in pattern:
        raise ValueError(
            f"{what}: layers {' '.join('Linear' if k == 'L' else 'ReLU' for k in pattern)}: esrl checks Linear, ReLU, Linear, ..., Linear"
        )
    linears = [m for m in layers if isinstance(m, nn.Linear)]
    out: Dict[str, np.ndarray] = {}
    for i, m in enumerate(linears):
        name = "out" if i == len(linears) - 1 else f"hidden.{i}"
        w = m.weight.detach().cpu().double().numpy()
        out[f"{name}.weight"] = w
        out[f"{name}.bias"] = (m.bias.detach().cpu().double().numpy() if m.bias is not None else np.zeros(w.shape[0]))
    return out


def _numpy_q(t: Dict[str, np.ndarray], x: np.ndarray, prefix: str = "") -> np.ndarray:
    """Forward pass of esrl's tensor layout in NumPy (float64)."""
    if f"{prefix}value.out.weight" in t or (not prefix and "value.hidden.0.weight" in t):
        a = _numpy_q(t, x, "advantage.")
        v = _numpy_q(t, x, "value.")
        return v + a - a.mean(axis=1, keepdims=True)
    i = 0
    while f"{prefix}hidden.{i}.weight" in t:
        x = np.maximum(x @ t[f"{prefix}hidden.{i}.weight"].T + t[f"{prefix}hidden.{i}.bias"], 0.0)
        i += 1
    if f"{prefix}out.weight" in t:
        return x @ t[f"{prefix}out.weight"].T + t[f"{prefix}out.bias"]
    a = x @ t["advantage.weight"].T + t["advantage.bias"]
    v = x @ t["value.weight"].T + t["value.bias"]
    return v + a - a.mean(axis=1, keepdims=True)


def torch_to_safetensors(module: Any, action_rule: str = "greedy") -> bytes:
    """A PyTorch MLP (Linear layers with ReLU between them) as esrl safetensors bytes. Takes
    an ``nn.Sequential`` (nested containers, Flatten and Identity allowed), a dueling pair
    ``value``/``advantage`` of such Sequentials (Q = V + A − mean A), or a module whose
    ``state_dict`` has esrl's own tensor names. The module's own forward pass is then run on
    random observations and must agree with the network the weights describe, so a module
    that computes something else (another activation in ``forward``, another order) is
    refused rather than checked as a different function."""
    import torch
    import torch.nn as nn

    what = type(module).__name__
    meta = {"activation": "relu", "action_rule": action_rule, "head": "linear"}
    children = dict(module.named_children())
    if set(children) == {"value", "advantage"} and all(isinstance(c, nn.Sequential) for c in children.values()):
        tensors: Dict[str, np.ndarray] = {}
        for s in ("advantage", "value"):
            tensors.update({f"{s}.{k}": v for k, v in _from_sequential(children[s], f"{what}.{s}").items()})
        meta.update({"head": "dueling-mean", "streams": "separate"})
    elif isinstance(module, nn.Sequential):
        tensors = _from_sequential(module, what)
    else:
        for m in _linear_layers(module):
            if not isinstance(m, (nn.Linear, nn.ReLU, nn.Flatten, nn.Identity)):
                raise ValueError(f"{what}: layer {type(m).__name__}: esrl checks MLPs of Linear layers with ReLU between them")
        tensors = {k: v.detach().cpu().double().numpy() for k, v in module.state_dict().items()}
        names = set(tensors)
        if not any(n.startswith(("hidden.", "out.", "advantage.", "value.")) for n in names):
            raise ValueError(
                f"{what}: its tensors ({', '.join(sorted(names)[:4])}, ...) are neither an nn.Sequential nor esrl's names "
                "(hidden.i, out, or a dueling value/advantage pair); see docs/pytorch.md"
            )
        if "advantage.weight" in tensors:
            meta["head"] = "dueling-mean"
        elif any(n.startswith("advantage.") for n in names):
            meta.update({"head": "dueling-mean", "streams": "separate"})
    # The module's forward against the network its weights describe.
    first = next(k for k in sorted(tensors) if k.endswith("hidden.0.weight") or k.endswith("out.weight"))
    n_in = tensors[first].shape[1]
    x = np.random.default_rng(0).standard_normal((64, n_in)) * 5.0
    with torch.no_grad():
        param = next(module.parameters())
        got = module(torch.from_numpy(x).to(dtype=param.dtype, device=param.device)).double().cpu().numpy()
    want = _numpy_q(tensors, x)
    if got.shape != want.shape or not np.allclose(got, want, rtol=1e-3, atol=1e-3 * (1.0 + np.abs(want).max())):
        raise ValueError(
            f"{what}: its forward pass is not the Linear/ReLU network its weights describe (checked on random "
            "observations); esrl checks MLPs with ReLU between Linear layers and a linear or dueling (V + A − mean A) head"
        )
    return _safetensors_bytes({k: v.astype(np.float32) for k, v in tensors.items()}, meta)


def _safetensors_bytes(tensors: Dict[str, np.ndarray], metadata: Dict[str, str]) -> bytes:
    """The safetensors format: 8-byte header length, JSON header, float32 data."""
    header: Dict[str, Any] = {"__metadata__": metadata}
    blobs = []
    offset = 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name], dtype="<f4")
        blobs.append(a.tobytes())
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [offset, offset + a.nbytes]}
        offset += a.nbytes
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + b"".join(blobs)


def _core(env: Any):
    if isinstance(env, str):
        env = make(env)
    unwrapped = getattr(env, "unwrapped", env)
    if not isinstance(unwrapped, EsrlEnv):
        raise TypeError("env must be an esrl environment (esrl.make(...) or gymnasium.make('esrl/...'))")
    # A TimeLimit wrapper that differs from the environment's own step limit would make the
    # check answer another question than the one the environment poses.
    e = env
    while e is not unwrapped and hasattr(e, "env"):
        limit = getattr(e, "_max_episode_steps", None)
        if limit is not None and limit != unwrapped._core.horizon:
            raise ValueError(
                f"env has a TimeLimit of {limit} steps but its step limit T is {unwrapped._core.horizon}; "
                f"make it with esrl.make(..., horizon={limit}) (or gymnasium.make(..., horizon={limit}))"
            )
        e = e.env
    return unwrapped._core


def check(
    policy: Union[str, os.PathLike, Policy, bytes, Callable[[np.ndarray], Any], Any],
    env: Any,
    *,
    property: str = "goal",
    regions: Union[str, Sequence[int]] = "all",
    method: str = "auto",
    eps: float = 0.01,
    eps_return: Optional[float] = None,
    kappa: float = 0.05,
    seed: int = 1,
    simultaneous: bool = False,
    threads: Optional[int] = None,
    greedy: Optional[bool] = None,
    max_steps: float = 1e11,
    max_states: int = 5_000_000,
    out: Optional[Union[str, os.PathLike]] = None,
) -> Dict[str, np.ndarray]:
    """Checks ``policy`` on ``env`` from every requested start region.

    ``policy``: a safetensors path (or :class:`Policy`), safetensors bytes, a PyTorch MLP
    (read through its ``state_dict``), or a callable mapping a batch of observations
    (``batch × obs_len`` float32 array) to integer actions, called with whole batches.
    ``property``: ``"goal"``, ``"return"`` or ``"both"``. ``regions``: ``"all"``,
    ``"selected"`` or a list of region indices. ``method``: ``"auto"`` (exact on Racetrack,
    else ``"betting"``), ``"exact"``, ``"okamoto"``, ``"clopper-pearson"``,
    ``"bernstein"``, ``"betting"`` (a confidence sequence by betting), ``"wilson"``,
    ``"chow-robbins"``. ``eps``/``eps_return``: half-widths;
    ``kappa``: error probability, per region unless ``simultaneous``.

    Returns a dict of equal-length NumPy arrays, one entry per region (``pandas.DataFrame``
    takes it): ``region``, ``row``, ``column``, ``selected``, and per property its estimate,
    ``_lo``/``_hi`` interval, ``_runs`` and ``_guarantee`` (in words). With ``out``, also
    writes the files ``esrl check`` writes there (results.json, results.csv, heat maps).
    """
    core = _core(env)
    props = {"goal": ["goal"], "return": ["return"], "both": ["goal", "return"]}.get(property)
    if props is None:
        raise ValueError(f"property {property!r}: give 'goal', 'return' or 'both'")
    if isinstance(regions, str):
        if regions == "all":
            region_list = None
        elif regions == "selected":
            region_list = [i for i, s in enumerate(core.selected) if s]
            if not region_list:
                raise ValueError(f"{core.name} has no selected regions")
        else:
            raise ValueError(f"regions {regions!r}: give 'all', 'selected' or a list of region indices")
    else:
        region_list = [_int("region", r, 0, 2**32) for r in regions]
    if isinstance(policy, Policy):
        kind, arg = "path", policy.path
    elif isinstance(policy, (str, os.PathLike)):
        kind, arg = "path", os.fspath(policy)
    elif isinstance(policy, (bytes, bytearray)):
        kind, arg = "bytes", bytes(policy)
    elif _is_torch_module(policy):
        kind, arg = "bytes", torch_to_safetensors(policy)
    elif callable(policy):
        kind, arg = "callable", policy
    else:
        raise TypeError("policy must be a path, esrl.Policy, safetensors bytes, a PyTorch module or a callable")
    res = _native.check(
        core,
        arg,
        kind,
        props,
        region_list,
        method,
        _opt_float("eps", eps),
        _opt_float("eps_return", eps_return),
        _opt_float("kappa", kappa),
        _int("seed", seed, 0, 2**64 - 1),
        _bool("simultaneous", simultaneous),
        None if threads is None else _int("threads", threads, 1, 4096),
        _opt_float("max_steps", max_steps),
        _int("max_states", max_states, 1, 2**62),
        None if greedy is None else _bool("greedy", greedy),
        None if out is None else os.fspath(out),
        arg if kind == "path" else type(policy).__name__,
    )
    return {k: np.asarray(v) for k, v in res.items()}
