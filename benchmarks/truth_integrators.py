"""Which batch integrator can do the truth model's `keeping` runs to the campaign's guarantee?
(The measurements behind `campaign.plan.choose_integrator`'s "safe" for the truth model.)

    python benchmarks/truth_integrators.py            # 8 dispersed runs of 96 h
    python benchmarks/truth_integrators.py --runs 4 --hours 48

1. The reference: diffrax Dopri8 at rtol 1e-12 (atol 1e-14) of `keeping` on the truth model
   (outputs every 600 s, keeping's own dispersions, seed 0), vmapped.
2. Each candidate, vmapped over the same runs in this process, compiled, then timed warm: the
   largest difference from the reference over every sample (θ, ψ in rad; l12, l23 and the craft
   positions in m) in units of the default guarantee (1e-5 rad, 1e-3 m), its largest error
   estimate in the same units where it has one, and its warm run-days per second:
   - the campaign's fixed grids at their stability limit (Bosh3, the former default; Tsit5),
     with their estimate (embedded estimates carried by the linearised flow, `fixed_grid_solve`);
   - ETDRK4 (`etdrk4_guarded_solve`, L the Jacobian at the target at rest) with 60 s steps;
   - adaptive Dopri8 at rtol 1e-8, 1e-9 (the safe integrator's for this guarantee), 1e-10.
3. How much the closed loop magnifies local errors: Bosh3's signed embedded estimates carried
   by the exact linearised step map (a Jacobian-vector product through every step of each output
   interval): the resulting estimate against the actual error at 24, 48, 72 and 96 h.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

GUARANTEE = (1e-5, 1e-3)  # rad, m: the default campaign.error_angle_rad / error_length_m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--hours", type=float, default=96.0)
    args = ap.parse_args()

    import diffrax
    import jax
    import jax.numpy as jnp

    from coulomb_formation import campaign as cp
    from coulomb_formation.campaign.batch import _exponential_solve
    from coulomb_formation.integrators.error_control import error_measure
    from coulomb_formation.integrators.fixed import FIXED_METHODS, fixed_grid_solve, grid_steps
    from coulomb_formation.models.conversions import cartesian_to_reduced, reduced_to_cartesian
    from coulomb_formation.scenario import load_scenario

    base = ["output_dt_s=600", "formation.model=cartesian", f"duration_h={args.hours:g}"]
    sc = load_scenario("keeping", base)
    plan0, _ = cp.plan_for(sc, args.runs)
    inputs = plan0.sampled_inputs(0, np.arange(args.runs))
    ts = jnp.asarray(plan0.ts)
    days = args.runs * args.hours / 24
    print(f"{args.runs} truth-model keeping runs of {args.hours:g} h, outputs every 600 s; "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip

    def builder(plan):
        consts = [jnp.asarray(v) for v in plan.leaves]

        def build(dispersed):
            loop, x0 = plan.run_loop(dispersed, consts)
            return loop, reduced_to_cartesian(x0)

        return build

    build0 = builder(plan0)

    def adaptive(method, rtol, atol):
        def one(d):
            loop, y0 = build0(d)
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(loop), getattr(diffrax, method)(), ts[0], ts[-1], None, y0,
                saveat=diffrax.SaveAt(ts=ts), max_steps=4_000_000, throw=False,
                stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
            )  # fmt: skip
            return sol.ys, jnp.full(ts.shape, jnp.nan)

        return one

    def grid(overrides):
        plan, _ = cp.plan_for(load_scenario("keeping", base + overrides), args.runs)
        build = builder(plan)

        def one(d):
            loop, y0 = build(d)
            if plan.integrator == "exponential":
                ys, eps = _exponential_solve(plan, loop, y0, plan.ts)
            else:
                method = plan.scenario.campaign.method
                ys, eps = fixed_grid_solve(loop, y0, ts, plan.segments, method)
            return ys, error_measure(ys, eps, *GUARANTEE, cartesian=True)

        return one, f"dt {plan.dt_s:.3g} s, {grid_steps(plan.segments)} steps"

    red = jax.jit(jax.vmap(jax.vmap(cartesian_to_reduced)))
    start = time.perf_counter()
    y_ref = np.asarray(jax.jit(jax.vmap(adaptive("Dopri8", 1e-12, 1e-14)))(inputs)[0])
    print(f"reference Dopri8 rtol 1e-12: {time.perf_counter() - start:.1f} s", flush=True)
    r_ref = np.asarray(red(y_ref))

    def actual(ys):
        """(runs, T) the largest error at each sample in units of the guarantee."""
        r = np.asarray(red(ys))
        ang = np.abs(r[..., :2] - r_ref[..., :2]).max(-1) / GUARANTEE[0]
        length = np.abs(r[..., 2:4] - r_ref[..., 2:4]).max(-1) / GUARANTEE[1]
        pos = np.abs(np.asarray(ys)[..., :3] - y_ref[..., :3]).max((-1, -2)) / GUARANTEE[1]
        return np.maximum(np.maximum(ang, length), pos), ang.max(), max(length.max(), pos.max())

    bosh3, bosh3_grid = grid(["campaign.integrator=fixed"])
    tsit5, tsit5_grid = grid(["campaign.integrator=fixed", "campaign.method=tsit5"])
    etd, etd_grid = grid(["campaign.integrator=exponential", "campaign.dt_s=60"])
    cases = [
        (f"fixed Bosh3 ({bosh3_grid})", bosh3),
        (f"fixed Tsit5 ({tsit5_grid})", tsit5),
        (f"ETDRK4, L at rest ({etd_grid})", etd),
        ("adaptive Dopri8 rtol 1e-8", adaptive("Dopri8", 1e-8, 1e-10)),
        ("adaptive Dopri8 rtol 1e-9 (safe)", adaptive("Dopri8", 1e-9, 1e-11)),
        ("adaptive Dopri8 rtol 1e-10", adaptive("Dopri8", 1e-10, 1e-12)),
    ]
    print("| integrator | worst error / guarantee | θ, ψ (rad) | lengths, positions (m) | "
          "largest estimate / guarantee | compile + run (s) | warm (s) | run-days/s |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for label, one in cases:
        fn = jax.jit(jax.vmap(one))
        start = time.perf_counter()
        jax.block_until_ready(fn(inputs))
        first = time.perf_counter() - start
        start = time.perf_counter()
        ys, est = jax.block_until_ready(fn(inputs))
        warm = time.perf_counter() - start
        err, ang, length = actual(ys)
        est = np.asarray(est)
        est_text = "-" if np.all(np.isnan(est)) else f"{np.nanmax(est):.2g}"
        print(f"| {label} | {np.nanmax(err):.2g} | {ang * GUARANTEE[0]:.1e} | "
              f"{length * GUARANTEE[1]:.1e} | {est_text} | {first:.1f} | {warm:.2f} | "
              f"{days / warm:.1f} |", flush=True)  # fmt: skip

    # 3. local errors carried by the exact linearised step map
    tab = FIXED_METHODS["bosh3"]().tableau
    stages = len(tab.b_sol)
    a = np.zeros((stages, stages))
    for i, row in enumerate(tab.a_lower):
        a[i + 1, : len(row)] = row
    c = jnp.asarray(np.concatenate([[0.0], np.asarray(tab.c, float)]))
    a, b, be = jnp.asarray(a), jnp.asarray(tab.b_sol), jnp.asarray(tab.b_error)

    def carried(d):
        loop, y0 = build0(d)
        n = y0.size

        def f(t, v):
            return loop(t, v.reshape(y0.shape), None).ravel()

        def rk_step(t0, h, y):
            ks = jnp.zeros((stages, n)).at[0].set(f(t0, y))
            for i in range(1, stages):
                ks = ks.at[i].set(f(t0 + c[i] * h, y + h * (a[i] @ ks)))
            return y + h * (b @ ks), h * (be @ ks)

        carry = (y0.ravel(), jnp.zeros(n))
        out = [carry]
        for first, count, k in plan0_fixed.segments:

            def interval(cr, t01, k=k):
                t0, t1 = t01
                h = (t1 - t0) / k

                def steps(y):
                    def body(j, s):
                        y, acc = s
                        y, e = rk_step(t0 + j * h, h, y)
                        return y, acc + e

                    return jax.lax.fori_loop(0, k, body, (y, jnp.zeros(n)))

                (y1, local), (d_eps, _) = jax.jvp(steps, (cr[0],), (cr[1],))
                return (y1, d_eps + local), (y1, d_eps + local)

            window = (ts[first : first + count], ts[first + 1 : first + count + 1])
            carry, o = jax.lax.scan(interval, carry, window)
            out.append(o)
        ys = jnp.concatenate([out[0][0][None]] + [o[0] for o in out[1:]]).reshape(-1, *y0.shape)
        eps = jnp.concatenate([out[0][1][None]] + [o[1] for o in out[1:]]).reshape(ys.shape)
        return ys, error_measure(ys, eps, *GUARANTEE, cartesian=True)

    plan0_fixed, _ = cp.plan_for(load_scenario("keeping", [*base, "campaign.integrator=fixed"]),
                                 args.runs)  # fmt: skip
    ys, est = jax.jit(jax.vmap(carried))(inputs)
    err, _, _ = actual(ys)
    est = np.asarray(est)
    hours = np.asarray(ts) / 3600
    print("Bosh3's signed local errors carried by the exact linearised step map (largest over "
          "the runs, in units of the guarantee):")  # fmt: skip
    for h in (1, 24, 48, 72, 96):
        i = int(np.searchsorted(hours, h))
        if i < len(hours):
            worst = est[:, i].max(), err[:, i].max()
            print(f"  {hours[i]:4.0f} h: estimate {worst[0]:.2g}, actual {worst[1]:.2g}")
    late = hours >= 1
    print(f"  estimate / actual, smallest over every sample from 1 h: "
          f"{np.nanmin(est[:, late] / err[:, late]):.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
