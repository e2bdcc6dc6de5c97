#!/usr/bin/env python3
"""Confirm esrl's exact goal probabilities with the Storm model checker (stormpy).

    esrl export-chain RUN --out chain/
    esrl check RUN --method exact --out check/
    python3 scripts/storm_check.py chain/chain.drn check/results.json [--horizon 100]

    esrl optimal --map maze --drn --out opt/
    python3 scripts/storm_check.py opt/mdp.drn opt/results.json --pmax

Builds the model from Storm's DRN file (the policy's DTMC, or with --pmax the MDP of all
policies), checks P=? [F<=T "goal"] (Pmax=? for the MDP) in every state, and compares the
value in each region's start state (label start_<x>_<y>) with results.json. Exits 1 if any
differs by more than --tolerance. Needs `pip install stormpy`.
"""
import argparse
import json
import sys

import stormpy


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("drn")
    ap.add_argument("results")
    ap.add_argument("--horizon", type=int, default=None, help="step bound T (default: the results' own)")
    ap.add_argument("--tolerance", type=float, default=1e-9)
    ap.add_argument("--pmax", action="store_true", help="the DRN is an MDP (esrl optimal --drn): check Pmax")
    args = ap.parse_args()
    model = stormpy.build_model_from_drn(args.drn)
    if args.pmax != (model.model_type.name == "MDP"):
        sys.exit(f"{args.drn} holds a {model.model_type}: use --pmax exactly for an MDP")
    op = "Pmax" if args.pmax else "P"
    results = json.load(open(args.results))
    if args.horizon is None:
        args.horizon = results["task"]["horizon"]
    prop = stormpy.parse_properties(f'{op}=? [F<={args.horizon} "goal"]')[0]
    values = stormpy.model_checking(model, prop, only_initial_states=False).get_value_vector()
    worst = 0.0
    for reg in results["regions"]:
        x, y = reg["cell"]
        states = list(model.labeling.get_states(f"start_{x}_{y}"))
        if len(states) != 1:
            sys.exit(f"label start_{x}_{y}: {len(states)} states in {args.drn}")
        worst = max(worst, abs(values[states[0]] - reg["goal"]["value"]))
    print(f"{model.nr_states} states, {len(results['regions'])} regions: max |Storm - esrl| = {worst:.3g}")
    sys.exit(0 if worst <= args.tolerance else 1)


if __name__ == "__main__":
    main()
