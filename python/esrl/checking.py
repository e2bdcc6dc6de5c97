"""The checker from Python: a policy (file, PyTorch module, or callable) checked per start
region, with the command line's methods and guarantees."""
from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Union

import numpy as np

from . import _native
from .envs import EsrlEnv, make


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
    return hasattr(obj, "state_dict") and hasattr(obj, "modules") and callable(obj.state_dict)


def _sequential(tensors: Dict[str, np.ndarray], what: str) -> Dict[str, np.ndarray]:
    """An ``nn.Sequential``'s Linear layers (``0.weight``, ``2.weight``, ...) as ``hidden.i``
    and ``out``."""
    layers = sorted({int(k.split(".")[0]) for k in tensors if k.endswith(".weight") and k.split(".")[0].isdigit()})
    if not layers:
        raise ValueError(f"{what}: no Linear layers found (expected an nn.Sequential or esrl's tensor names)")
    out: Dict[str, np.ndarray] = {}
    for i, idx in enumerate(layers):
        name = "out" if i == len(layers) - 1 else f"hidden.{i}"
        out[f"{name}.weight"] = tensors[f"{idx}.weight"]
        out[f"{name}.bias"] = tensors[f"{idx}.bias"]
    return out


def torch_to_safetensors(module: Any, action_rule: str = "greedy") -> bytes:
    """A PyTorch MLP (Linear layers with ReLU between them) as esrl safetensors bytes. Takes
    esrl's own tensor names, an ``nn.Sequential``, or a dueling pair ``value``/``advantage`` of
    Sequentials (Q = V + A − mean A). Any layer but Linear and ReLU is refused."""
    import torch.nn as nn  # only when a module is given

    for m in module.modules():
        if m is module or isinstance(m, (nn.Sequential, nn.ModuleList, nn.ModuleDict, nn.Linear, nn.ReLU)):
            continue
        if any(True for _ in m.children()):
            continue  # a container of the caller's; its leaves are checked
        raise ValueError(
            f"layer {type(m).__name__}: esrl checks MLPs of Linear layers with ReLU between them; this module has another layer"
        )
    tensors = {k: v.detach().cpu().float().numpy() for k, v in module.state_dict().items()}
    streams = {k.split(".")[0] for k in tensors}
    meta = {"activation": "relu", "action_rule": action_rule, "head": "linear"}
    if streams == {"value", "advantage"}:
        out: Dict[str, np.ndarray] = {}
        for s in ("advantage", "value"):
            sub = {k[len(s) + 1 :]: v for k, v in tensors.items() if k.startswith(s + ".")}
            if any(k.startswith("hidden.") or k.startswith("out.") for k in sub):
                out.update({f"{s}.{k}": v for k, v in sub.items()})
            else:
                out.update({f"{s}.{k}": v for k, v in _sequential(sub, s).items()})
        meta.update({"head": "dueling-mean", "streams": "separate"})
    elif any(k.startswith("hidden.") or k.startswith("out.") or k.startswith("advantage.") for k in tensors):
        out = tensors
        if "advantage.weight" in tensors:
            meta["head"] = "dueling-mean"
    else:
        out = _sequential(tensors, type(module).__name__)
    return _safetensors_bytes(out, meta)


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
) -> Dict[str, np.ndarray]:
    """Checks ``policy`` on ``env`` from every requested start region.

    ``policy``: a safetensors path (or :class:`Policy`), safetensors bytes, a PyTorch MLP
    (read through its ``state_dict``), or a callable mapping a batch of observations
    (``batch × obs_len`` float32 array) to integer actions, called with whole batches.
    ``property``: ``"goal"``, ``"return"`` or ``"both"``. ``regions``: ``"all"``,
    ``"selected"`` or a list of region indices. ``method``: ``"auto"`` (exact on Racetrack,
    else sequential Clopper–Pearson), ``"exact"``, ``"okamoto"``, ``"clopper-pearson"``,
    ``"bernstein"``, ``"wilson"``, ``"chow-robbins"``. ``eps``/``eps_return``: half-widths;
    ``kappa``: error probability, per region unless ``simultaneous``.

    Returns a dict of equal-length NumPy arrays, one entry per region (``pandas.DataFrame``
    takes it): ``region``, ``row``, ``column``, ``selected``, and per property its estimate,
    ``_lo``/``_hi`` interval, ``_runs`` and ``_guarantee`` (in words).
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
        region_list = [int(r) for r in regions]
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
        float(eps),
        None if eps_return is None else float(eps_return),
        float(kappa),
        int(seed),
        bool(simultaneous),
        threads,
        float(max_steps),
        int(max_states),
        greedy,
    )
    return {k: np.asarray(v) for k, v in res.items()}
