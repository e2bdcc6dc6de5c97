#!/usr/bin/env python3
"""Convert a PyTorch nn.Sequential MLP (Linear, ReLU, ..., Linear) saved as safetensors into
esrl's tensor names, so `esrl check` can verify it.

    python3 scripts/from_sequential.py model.safetensors policy.safetensors \
        --env racetrack:maze --map maze

nn.Sequential names its layers by position ("0.weight", "2.weight", ...): the Linear layers
become hidden.0, hidden.1, ... and the last one becomes `out`. Needs `numpy` and `safetensors`
(pip install numpy safetensors); torch is not needed.
"""
import argparse

from safetensors.numpy import load_file, save_file


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src")
    ap.add_argument("dst")
    ap.add_argument("--env", default="racetrack:maze", help="environment the policy is for")
    ap.add_argument("--map", default=None, help="Racetrack map name or .track path")
    ap.add_argument("--action-rule", default="greedy", choices=["greedy", "sample"])
    args = ap.parse_args()
    tensors = load_file(args.src)
    layers = sorted({int(k.split(".")[0]) for k in tensors if k.endswith(".weight")})
    if not layers:
        raise SystemExit(f"{args.src}: no '<index>.weight' tensors; is this an nn.Sequential state_dict?")
    out = {}
    for i, idx in enumerate(layers):
        name = "out" if i == len(layers) - 1 else f"hidden.{i}"
        out[f"{name}.weight"] = tensors[f"{idx}.weight"].astype("float32")
        out[f"{name}.bias"] = tensors[f"{idx}.bias"].astype("float32")
    meta = {"env": args.env, "action_rule": args.action_rule, "activation": "relu", "head": "linear"}
    if args.map:
        meta["map"] = args.map
    save_file(out, args.dst, metadata=meta)


if __name__ == "__main__":
    main()
