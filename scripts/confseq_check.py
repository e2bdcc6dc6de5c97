#!/usr/bin/env python3
"""esrl's betting confidence sequences against the `confseq` package, on the same streams.

Reads the JSON that `crates/esrl-check/tests/confseq.rs` writes: sample streams in [0, 1],
α, a grid of candidate means, and esrl's results, for confseq's `hedged_cs` defaults (θ = 1/2,
truncation 1/2, predictable plug-in empirical-Bernstein bets) and for the width-tuned bets of
`esrl check --method betting` (λ = ε/σ̂², passed to confseq's `betting_cs` as its bets): the
log-capitals of both gamblers at every time for every candidate, and the interval after
every sample. Checks

* the capitals: esrl's ln K⁺ and ln K⁻ equal the logarithms of confseq's `betting_mart`
  (θ = 1 and θ = 0, as `hedged_cs` builds them) within 1e-9, wherever confseq's is finite;
* the intervals: confseq's `hedged_cs` / `betting_cs` (running intersection) reports the first and last
  grid point it admits, widened by one grid step, so l ≤ esrl's lower end ≤ l + 1/breaks
  and u − 1/breaks ≤ esrl's upper end ≤ u, within 1e-9.

confseq (PyPI, 0.0.11) needs a C++ build with Boost to install, but its betting code is pure
Python: point CONFSEQ_SRC at the `src` folder of its source distribution instead
(`pip download confseq==0.0.11 --no-deps --no-binary confseq` and unpack it), with numpy, scipy,
matplotlib and multiprocess installed. Exit status 0 when everything agrees.

    python3 scripts/confseq_check.py STREAMS.json
"""
import json
import math
import os
import sys

import numpy as np

# confseq 0.0.11 annotates with np.float_, which NumPy 2 removed.
if not hasattr(np, "float_"):
    np.float_ = np.float64
if os.environ.get("CONFSEQ_SRC"):
    sys.path.insert(0, os.environ["CONFSEQ_SRC"])
try:
    import matplotlib

    matplotlib.use("Agg")
    from confseq.betting import betting_cs, betting_mart, hedged_cs
    from confseq.betting_strategies import lambda_predmix_eb
except ImportError as e:
    # Exit status 3: the comparison cannot run here (the test skips unless CI).
    print(f"confseq_check: cannot import confseq ({e}); see this script's help", file=sys.stderr)
    sys.exit(3)

TOL = 1e-9


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    data = json.load(open(sys.argv[1]))
    alpha, breaks, grid = data["alpha"], data["breaks"], data["grid"]
    theta = 0.5
    worst_capital, worst_end, checked = 0.0, 0.0, 0
    for s in data["streams"]:
        x = np.array(s["x"], dtype=float)
        kind = s["bets"]["kind"]
        if kind == "anytime":
            bets = lambda xs, m: lambda_predmix_eb(xs, alpha=alpha * theta, prior_mean=0.5, prior_variance=0.25, fake_obs=1)
            trunc = 0.5
        else:
            # esrl's width-tuned bets in confseq's own machinery: λₜ = ε/σ̂²ₜ₋₁ with the same
            # regularised variance as lambda_predmix_eb, capped at `share` of the capital.
            eps, trunc = s["bets"]["eps"], s["bets"]["share"]
            def bets(xs, m, eps=eps):
                t = np.arange(1, len(xs) + 1)
                mu = np.minimum((0.5 + np.cumsum(xs)) / (t + 1), 1)
                var = (0.25 + np.cumsum((xs - mu) ** 2)) / (t + 1)
                return eps / np.append(0.25, var[:-1])
        for m, ours_up, ours_down in zip(grid, s["log_above"], s["log_below"]):
            for th, ours in ((1, ours_up), (0, ours_down)):
                theirs = betting_mart(x, m, alpha=alpha, lambdas_fn_positive=bets, lambdas_fn_negative=bets,
                                      theta=th, trunc_scale=trunc, m_trunc=True)
                for t, (a, b) in enumerate(zip(ours, theirs)):
                    if not (math.isfinite(b) and b > 0):
                        continue
                    d = abs(a - math.log(b))
                    worst_capital = max(worst_capital, d / max(1.0, abs(a)))
                    checked += 1
                    if d > TOL * max(1.0, abs(a)):
                        sys.exit(f"stream {s['name']}, m {m}, theta {th}, t {t + 1}: esrl ln K {a!r}, confseq {math.log(b)!r}")
        if kind == "anytime":
            lo, hi = hedged_cs(x, alpha=alpha, breaks=breaks, running_intersection=True)
        else:
            lo, hi = betting_cs(x, lambdas_fns_positive=[bets], lambdas_fns_negative=[bets], alpha=alpha,
                                breaks=breaks, running_intersection=True, theta=theta, trunc_scale=trunc,
                                m_trunc=True)
        step = 1.0 / breaks
        for t, (l, u, ol, ou) in enumerate(zip(lo, hi, s["lo"], s["hi"])):
            # confseq's ends are clipped to [0, 1] after widening.
            ok_lo = l - TOL <= ol <= min(1.0, l + step) + TOL or (l == 0.0 and ol <= step + TOL)
            ok_hi = max(0.0, u - step) - TOL <= ou <= u + TOL or (u == 1.0 and ou >= 1.0 - step - TOL)
            worst_end = max(worst_end, max(ol - l, u - ou))
            if not (ok_lo and ok_hi):
                sys.exit(f"stream {s['name']}, t {t + 1}: esrl [{ol}, {ou}], confseq [{l}, {u}] (grid {breaks})")
    print(f"confseq agrees: {len(data['streams'])} streams, {checked} capitals within {worst_capital:.1e} "
          f"(relative), every interval within confseq's grid step (largest gap {worst_end:.2e})")


if __name__ == "__main__":
    main()
