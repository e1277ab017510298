"""The cost of the ETDRK4 guard on the paper campaign: guarded ETDRK4 on today's grid against the
unguarded ETDRK4 on the former grid, warm batches side by side in one process.

    python benchmarks/etdrk4_guard.py                 # outputs every 60 s and 600 s, batches of 500
    python benchmarks/etdrk4_guard.py --output-dt 60 --batch 200 --reps 4

The batch is one compiled vmap over the README's dispersions (initial.l12 ~ U(40.5, 41.5) m,
initial.theta ~ N(0.1, 0.01) rad, seed 0) of the `paper` scenario (24 h). Cases:

- former: `etdrk4_solve` without any check, start steps 1 s for the first 1200 s (the defaults
  before the guard), then 300 s (at most the output interval);
- guarded, before: `etdrk4_guarded_solve` with 0.5 s start steps for 1200 s (the guard's first
  defaults);
- guarded, now: the campaign plan's grid (`campaign.plan`: 0.5 s for 300 s, then steps of at most
  0.2 t up to 300 s).

Each is compiled once (compile time printed), then timed ``--reps`` times, alternating the order;
the speed ratio is that of the medians against "former". The final states are compared with the
former's and with adaptive Dopri8 at rtol 1e-12 (the campaign's re-solve program at that rtol).
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from coulomb_formation.campaign import compute_batch, plan_for
from coulomb_formation.campaign.plan import flat_field, jacobian, rest_state
from coulomb_formation.integrators.etdrk4 import etdrk4_guarded_solve, etdrk4_solve
from coulomb_formation.integrators.fixed import fixed_grid, grid_steps
from coulomb_formation.scenario import load_scenario

README = [
    'dispersions."initial.l12"={dist="uniform",low=40.5,high=41.5}',
    'dispersions."initial.theta"={dist="normal",mean=0.1,std=0.01}',
]


def program(plan, segments, guarded: bool):
    """jit(vmap) of the final states of one batch on ``segments``."""
    constants = [jnp.asarray(leaf) for leaf in plan.leaves]

    def one(dispersed):
        loop, x0 = plan.run_loop(dispersed, constants)
        field, rest = flat_field(loop, x0.shape), rest_state(loop, cartesian=False)
        lin = jacobian(field, 0.0, rest.ravel())
        if guarded:
            return etdrk4_guarded_solve(field, lin, x0.ravel(), plan.ts, segments)[0][-1]
        return etdrk4_solve(field, lin, x0.ravel(), plan.ts, segments)[-1]

    return jax.jit(jax.vmap(one))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output-dt", type=float, nargs="+", default=[60.0, 600.0])
    ap.add_argument("--batch", type=int, default=500)
    ap.add_argument("--reps", type=int, default=6)
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}")
    for out_dt in args.output_dt:
        over = [f"output_dt_s={out_dt:g}", *README]
        sc = load_scenario("paper", over)
        plan, _ = plan_for(sc, args.batch)
        inputs = [jnp.asarray(v) for v in plan.sampled_inputs(0, np.arange(args.batch))]
        cases = {
            "former (unguarded, 1 s for 1200 s)": (fixed_grid(plan.ts, 1200, 1.0, plan.dt_s), 0),
            "guarded, before (0.5 s for 1200 s)": (fixed_grid(plan.ts, 1200, 0.5, plan.dt_s), 1),
            "guarded, now (campaign plan)": (plan.segments, 1),
        }
        compiled, finals, compile_s = {}, {}, {}
        for name, (segments, guarded) in cases.items():
            fn = program(plan, segments, bool(guarded))
            start = time.perf_counter()
            finals[name] = np.asarray(fn(inputs))
            compile_s[name] = time.perf_counter() - start
            compiled[name] = fn
        times: dict[str, list[float]] = {name: [] for name in cases}
        for rep in range(args.reps):
            for name in list(cases) if rep % 2 == 0 else list(cases)[::-1]:
                start = time.perf_counter()
                compiled[name](inputs).block_until_ready()
                times[name].append(time.perf_counter() - start)
        fine_sc = load_scenario("paper", [*over, "campaign.integrator=adaptive",
                                          "solver.method=dopri8", "solver.rtol=1e-12",
                                          "solver.atol=1e-14"])  # fmt: skip
        fine = compute_batch(fine_sc.to_toml(), 0, args.batch, 0)  # runs 0 ... B - 1, seed 0
        ref = np.asarray(fine.solution.states[:, -1, :4])
        base = float(np.median(times[next(iter(cases))]))
        print(f"paper, outputs every {out_dt:g} s, {args.batch} runs per batch, "
              f"load average {os.getloadavg()[0]:.1f}")  # fmt: skip
        for name, (segments, _) in cases.items():
            run = float(np.median(times[name]))
            err = np.abs(finals[name][:, :4] - ref)
            print(f"  {name:36s} {grid_steps(segments):5d} steps, compile {compile_s[name]:5.1f} s,"
                  f" batch {run:5.2f} s = {args.batch / run:6.0f} runs/s, {base / run:4.2f}x "
                  f"former; final state vs Dopri8 1e-12: {err[:, :2].max():.1e} rad, "
                  f"{err[:, 2:].max():.1e} m")  # fmt: skip


if __name__ == "__main__":
    main()
