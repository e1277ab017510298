"""Why the truth model's keeping campaign costs what it does: the spread of its runs' solver
steps, and what the slowest runs spend theirs on.

    python benchmarks/truth_steps.py                  # 200 runs of 96 h, batches of 100
    python benchmarks/truth_steps.py --runs 100 --threads 1

1. The campaign of benchmarks/keeping_campaign.py's truth row (`keeping`, formation.model =
   cartesian, 96 h, outputs every 600 s, the README's dispersions, seed 0) is run and timed; its
   store's ``solver_steps`` give the distribution of steps per run.
2. A vmapped adaptive solve costs its batch's slowest run: every run of the batch steps until the
   last one ends. For batch sizes B the "lane efficiency" mean(steps) / mean over batches of
   max(steps) is what fraction of that work is the runs' own.
3. The slowest run and the median run are solved alone (diffrax Dopri8 at the safe integrator's
   tolerances, `plan.safe_solver`), with every accepted step saved: accepted and rejected steps
   per 4 h, side by side. In the 4 h where the slowest run's steps crowd, it prints craft 2's
   out-of-plane offset z and rate z' at its accepted steps and how often the out-of-plane
   stiffness switch of `formation_keeping.length_loop_charges` (stiffest member while z z' > 0)
   flips: docs/formation-keeping.md, "The out-of-plane switch's sliding mode".
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from keeping_campaign import README  # noqa: E402 (the README's dispersions)

WINDOW_H = 4.0


def lane_efficiency(steps: np.ndarray, batch: int) -> float:
    """mean(steps) / mean over whole batches of max(steps)."""
    n = steps.size // batch * batch
    return float(steps[:n].mean() / steps[:n].reshape(-1, batch).max(axis=1).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--hours", type=float, default=96.0)
    ap.add_argument("--batch-size", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    os.environ.setdefault("COULOMB_FORMATION_CACHE", "off")

    import diffrax
    import jax
    import jax.numpy as jnp

    from coulomb_formation import campaign as cp
    from coulomb_formation.campaign.plan import safe_solver
    from coulomb_formation.control.formation_keeping import middle_offset_components
    from coulomb_formation.models.conversions import reduced_to_cartesian
    from coulomb_formation.scenario import load_scenario

    over = ["output_dt_s=600", f"duration_h={args.hours:g}", "formation.model=cartesian"]
    sc = load_scenario("keeping", [*over, *README])
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        cp.run_campaign(sc, args.runs, Path(tmp) / "s.zarr", seed=0,
                        batch_size=args.batch_size, threads=args.threads)  # fmt: skip
        wall = time.perf_counter() - start
        steps = cp.open_campaign(Path(tmp) / "s.zarr")["solver_steps"].values.astype(float)
    print(f"campaign: {args.runs} runs of {args.hours:g} h, batches of {args.batch_size}, "
          f"{args.threads} threads: {wall:.1f} s (load {load:.1f})")  # fmt: skip
    q = np.percentile(steps, [0, 50, 90, 100])
    print(f"solver steps per run: min {q[0]:.0f}, median {q[1]:.0f}, 90 % {q[2]:.0f}, "
          f"max {q[3]:.0f} (max / median {q[3] / q[1]:.2f})")  # fmt: skip
    slow = np.argsort(steps)[::-1][:6]
    print("slowest runs:", ", ".join(f"{i} ({steps[i]:.0f})" for i in slow))
    for b in (10, 25, 50, 100, 200):
        if b <= steps.size:
            print(f"  lane efficiency at batches of {b:3d}: {lane_efficiency(steps, b):.2f}")

    plan, _ = cp.plan_for(sc, 1)
    consts = [jnp.asarray(v) for v in plan.leaves]
    solver = safe_solver(sc)
    t1 = float(plan.ts[-1])

    @jax.jit
    def single(inputs):
        loop, x0 = plan.run_loop(inputs, consts)
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(loop), diffrax.Dopri8(), 0.0, t1, None, reduced_to_cartesian(x0),
            saveat=diffrax.SaveAt(steps=True), max_steps=60_000, throw=False,
            stepsize_controller=diffrax.PIDController(rtol=solver.rtol, atol=solver.atol),
        )  # fmt: skip

        def offsets(t, y):  # craft 2's (z, z') out of plane, and its charge q2
            _, z, _, z_dot = middle_offset_components(loop.observe(y),
                                                      loop.context_at(y).middle_offset)  # fmt: skip
            return jnp.stack([z, z_dot, loop.charges(t, y)[1]])

        zs = jax.vmap(offsets)(sol.ts, sol.ys)
        return sol.ts, zs, sol.stats["num_steps"], sol.stats["num_rejected_steps"]

    edges = np.arange(0.0, args.hours + WINDOW_H, WINDOW_H) * 3600.0
    median_run = int(np.argsort(steps)[steps.size // 2])
    rows = {}
    for label, run in (("slowest", int(slow[0])), ("median", median_run)):
        inputs = [a[0] for a in plan.sampled_inputs(0, np.array([run]))]
        ts, zs, n, rej = jax.device_get(single(inputs))
        ok = np.isfinite(ts)
        rows[label] = (run, ts[ok], zs[ok], int(n), int(rej))
        print(f"{label} run {run}: {int(n)} steps, {int(rej)} rejected")
    (srun, sts, szs, _, _), (mrun, mts, _, _, _) = rows["slowest"], rows["median"]
    hs, _ = np.histogram(sts, edges)
    hm, _ = np.histogram(mts, edges)
    print(f"accepted steps per {WINDOW_H:g} h, slowest run {srun} / median run {mrun}:")
    print("  " + "  ".join(f"{a}/{b}" for a, b in zip(hs, hm, strict=True)))
    k = int(np.argmax(hs - hm))
    inside = (sts >= edges[k]) & (sts < edges[k + 1])
    z, z_dot, q2 = szs[inside, 0], szs[inside, 1], szs[inside, 2]
    flips = int(np.count_nonzero(np.diff(np.sign(z * z_dot)) != 0))
    grows = z * z_dot > 0
    print(f"{edges[k] / 3600:g}-{edges[k + 1] / 3600:g} h, slowest run: {hs[k]} accepted steps "
          f"against {hm[k]} (ratio {hs[k] / max(hm[k], 1):.1f}); z from {z.min():.3e} to "
          f"{z.max():.3e} m, median |z'| {np.median(np.abs(z_dot)):.1e} m/s; the switch "
          f"(z z' > 0) flips {flips} times, {flips / WINDOW_H:.0f} per hour")  # fmt: skip
    members = (("z z' > 0 (the stiffest member)", grows), ("z z' <= 0 (the usual)", ~grows))
    for label, where in members:
        if where.any():
            print(f"  at the accepted steps with {label}: {where.sum()}, craft 2's charge "
                  f"q2 < 0 at {np.mean(q2[where] < 0):.0%} of them")  # fmt: skip


if __name__ == "__main__":
    main()
