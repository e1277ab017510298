"""Gain grids on the tuner's fixed-grid closed loop: the settle time of every set, vmapped.

    python benchmarks/tune_grid.py MODEL GRID [--set KEY=VALUE ...]

MODEL is collinear (reduced) or cartesian (truth); GRID a JSON object of controller keys and
value lists, e.g. '{"kappa_psi": [1.0, 1.1], "kappa_theta": [0.34, 0.35]}' (every combination;
the other gains are the scenario's). Each set is run 96 h on `keeping`'s fixed grid
(`tuning.TuningProblem.trajectory`, the cost's 600 s samples, all sets in one `jax.vmap`) and
printed, earliest first: the time from which all four keeping targets (0.02 / 0.01 rad, 0.5 m)
hold to the end, the last-6-h maxima of |theta|, |psi|, |l12 - 40|, |l23 - 30|, and whether every
charge is finite and within its limit. The grids of docs/tuning.md ("Results") were run with it;
adaptive-solver checks of a chosen set: benchmarks/tune.py --tuned.
"""

import argparse
import itertools
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from coulomb_formation.scenario import load_scenario
from coulomb_formation.tuning.run import problems_for

TOL = np.array([0.02, 0.01, 0.5, 0.5])  # theta, psi rad; l12, l23 m


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("model", choices=["collinear", "cartesian"])
    ap.add_argument("grid", type=json.loads)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    keys = list(args.grid)
    sets = [dict(zip(keys, v, strict=True)) for v in itertools.product(*args.grid.values())]
    sc = load_scenario("keeping", args.overrides)
    st = sc.controller_settings().model_dump()
    # the trajectory takes the gains as they are (no optimiser variables): keys on a bound too
    pb = problems_for(sc, ["c"], models=[args.model])[0]
    pb.keys = keys
    gains = jnp.asarray([[s[k] for k in keys] for s in sets], dtype=float)
    print(f"load average {os.getloadavg()}; {len(sets)} sets; other gains: "
          + ", ".join(f"{k}={v}" for k, v in st.items() if k not in keys))  # fmt: skip
    t0 = time.perf_counter()
    run = jax.jit(jax.vmap(lambda g: pb.trajectory(g, jnp.asarray(pb.x0[0]))))
    xs, q = (np.asarray(a) for a in run(gains))
    ts = np.asarray(pb.ts) / 3600.0
    last = ts >= ts[-1] - 6.0
    rows = []
    for i, s in enumerate(sets):
        bad = np.flatnonzero((np.abs(xs[i, :, :4] - pb._target) / TOL > 1).any(axis=1))
        hold = 0.0 if not bad.size else (ts[bad[-1] + 1] if bad[-1] + 1 < len(ts) else np.inf)
        ok = bool(np.all(np.isfinite(q[i])) and np.all(np.abs(q[i]) <= pb.q_max * (1 + 1e-9)))
        err = np.abs(xs[i, last, :4] - pb._target).max(axis=0)
        rows.append((hold, err, ok, s))
    for hold, err, ok, s in sorted(rows, key=lambda r: (r[0], r[1][0])):
        print(
            f"hold {hold:5.1f} h  |th| {err[0]:.2e}  |psi| {err[1]:.1e}  |dl12| {err[2]:.2f}  "
            f"|dl23| {err[3]:.2f}  charges {'ok' if ok else 'NO'}  {s}"
        )
    print(f"{time.perf_counter() - t0:.0f} s (compilation included)")


if __name__ == "__main__":
    main()
