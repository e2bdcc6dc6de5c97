#!/usr/bin/env python3
"""Convert a PyTorch nn.Sequential MLP (Linear, ReLU, ..., Linear) saved as safetensors into
esrl's tensor names, so `esrl check` can verify it.

    python3 scripts/from_sequential.py model.safetensors policy.safetensors \
        --env racetrack:maze --map maze

nn.Sequential names its layers by position ("0.weight", "2.weight", ...): the Linear layers
become hidden.0, hidden.1, ... and the last one becomes `out`. A dueling network of two
separate Sequentials named `value` and `advantage` (state_dict keys "value.0.weight", ...,
"advantage.0.weight", ...; the paper's eq. 13, Q = V + A - mean(A)) becomes esrl's two-stream
names value.hidden.i / value.out and advantage.hidden.i / advantage.out. Needs `numpy` and
`safetensors` (pip install numpy safetensors); torch is not needed.
"""
import argparse

from safetensors.numpy import load_file, save_file


def sequential(tensors, what):
    """An nn.Sequential's Linear layers as hidden.0, hidden.1, ..., out."""
    layers = sorted({int(k.split(".")[0]) for k in tensors if k.endswith(".weight")})
    if not layers:
        raise SystemExit(f"{what}: no '<index>.weight' tensors; is this an nn.Sequential state_dict?")
    out = {}
    for i, idx in enumerate(layers):
        name = "out" if i == len(layers) - 1 else f"hidden.{i}"
        out[f"{name}.weight"] = tensors[f"{idx}.weight"].astype("float32")
        out[f"{name}.bias"] = tensors[f"{idx}.bias"].astype("float32")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src")
    ap.add_argument("dst")
    ap.add_argument("--env", default="racetrack:maze", help="environment the policy is for")
    ap.add_argument("--map", default=None, help="Racetrack map name or .track path")
    ap.add_argument("--action-rule", default="greedy", choices=["greedy", "sample"])
    args = ap.parse_args()
    tensors = load_file(args.src)
    streams = {k.split(".")[0] for k in tensors}
    out = {}
    if streams == {"value", "advantage"}:
        for stream in ("advantage", "value"):
            sub = {k[len(stream) + 1:]: v for k, v in tensors.items() if k.startswith(stream + ".")}
            out.update({f"{stream}.{k}": v for k, v in sequential(sub, f"{args.src} ({stream})").items()})
        meta = {"head": "dueling-mean", "streams": "separate"}
    else:
        out = sequential(tensors, args.src)
        meta = {"head": "linear"}
    meta.update({"env": args.env, "action_rule": args.action_rule, "activation": "relu"})
    if args.map:
        meta["map"] = args.map
    save_file(out, args.dst, metadata=meta)


if __name__ == "__main__":
    main()
