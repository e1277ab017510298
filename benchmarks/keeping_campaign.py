"""Campaigns of the laws that keep the formation against a compiled explicit reference of the
paper's law, side by side in one invocation (issue 10's targets).

    python benchmarks/keeping_campaign.py                  # 1 000 reduced, 200 truth-model runs
    python benchmarks/keeping_campaign.py --quick          # 100 / 40 runs of 24 h: a smoke test
    python benchmarks/keeping_campaign.py --today-src /path/to/old/src   # "today" = that checkout

1. The reference's tolerance: 64 dispersed paper runs (24 h, the README's dispersions, outputs
   every 600 s) on diffrax Dopri5 (PID, atol 1e-12) at rtol 1e-2 ... 1e-10, final states against
   diffrax Dopri8 at rtol 1e-12 (atol 1e-14); the loosest rtol whose worst final-state error is
   within the paper campaign's guarantee (1e-6 rad, 1e-6 m) is the reference's.
2. The reference: the paper campaign at that rtol (campaign.integrator = "adaptive",
   solver.method = "dopri5"), timed as a whole process, and the same solve as a bare vmapped
   diffeqsolve timed warm in this process (500 runs); the larger runs/s is the denominator.
3. Campaigns, each its own process (a cold start: imports, compilation, sampling, solving,
   writing the zarr store with run_campaign, one compute thread), timed from start to exit, peak
   memory its ru_maxrss: `keeping` (96 h runs, outputs every 600 s, the README's dispersions)
   on the reduced model (1 000 runs) and on the truth model (200 runs), with this checkout
   (campaign.integrator = "auto": guarded fixed Bosh3, re-solving flagged runs, on the reduced
   model; the safe adaptive Dopri8 on the truth model) and with ``--today-src`` (a checkout of
   main before the guard, f8c4e8b^: the fixed Bosh3 without a check); the paper campaign
   (ETDRK4, 2 000 runs of 24 h) with both. ``--threads`` compute threads (default 1).
4. Ratio = simulated run-days per second / the reference's runs per second (24 h each).
5. Accuracy: every sample of the first runs of each store against `simulate` of the same initial
   state on Dopri8 at rtol 1e-11 (keeping) / 1e-12 (paper); memory: the reduced keeping campaign
   again at a quarter of the runs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

README = [
    'dispersions."initial.l12"={dist="uniform",low=40.5,high=41.5}',
    'dispersions."initial.theta"={dist="normal",mean=0.1,std=0.01}',
]
STATE = ("theta", "psi", "l12", "l23")
GUARANTEE = (1e-6, 1e-6)  # rad, m: the paper campaign's (paper.toml)
RTOLS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)

CHILD = r"""
import json, resource, sys, time
start = time.perf_counter()
sys.path.insert(0, {src!r})
from coulomb_formation.campaign import open_campaign, run_campaign
from coulomb_formation.scenario import load_scenario
sc = load_scenario({name!r}, {overrides!r})
run_campaign(sc, {runs}, {store!r}, seed={seed}, batch_size={batch}, threads={threads})
wall = time.perf_counter() - start
out = dict(wall=wall, rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
ds = open_campaign({store!r})
if "integrator" in ds:
    labels, counts = __import__("numpy").unique(ds["integrator"].values, return_counts=True)
    out["integrators"] = dict(zip(map(str, labels), map(int, counts)))
    out["resolved"] = int(ds["resolved"].values.sum())
out["failed"] = int((ds["status"].values == "failed").sum())
print("RESULT" + json.dumps(out))
"""


def run_child(src, name, overrides, runs, batch, store, seed=0, threads=1):
    """Whole-process wall time (s), peak memory (MiB) and the store's integrator counts."""
    code = CHILD.format(src=str(src), name=name, overrides=overrides, runs=runs,
                        store=str(store), seed=seed, batch=batch, threads=threads)  # fmt: skip
    env = dict(os.environ, COULOMB_FORMATION_CACHE="off", PYTHONPATH=str(src))
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    outer = time.perf_counter() - start
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT")]
    if proc.returncode or not lines:
        raise RuntimeError(f"campaign failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    res = json.loads(lines[-1][6:])
    res["wall"] = outer  # the whole process, interpreter start and exit included
    return res


def _paper_program(runs: int, method: str, rtol: float, atol: float):
    """(jit(vmap) of a bare diffeqsolve of the paper's law, its inputs): 24 h, outputs every
    600 s, the README's dispersions, seed 0."""
    import diffrax
    import jax
    import jax.numpy as jnp

    from coulomb_formation import campaign as cp
    from coulomb_formation.scenario import load_scenario

    sc = load_scenario("paper", ["output_dt_s=600", *README])
    plan, _ = cp.plan_for(sc, runs)
    inputs = plan.sampled_inputs(0, np.arange(runs))
    consts = [jnp.asarray(v) for v in plan.leaves]
    ts = jnp.asarray(plan.ts)
    solver = {"dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8}[method]()

    def one(dispersed):
        loop, x0 = plan.run_loop(dispersed, consts)
        return diffrax.diffeqsolve(
            diffrax.ODETerm(loop), solver, ts[0], ts[-1], None, x0,
            saveat=diffrax.SaveAt(ts=ts), max_steps=200_000, throw=False,
            stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
        ).ys  # fmt: skip

    return jax.jit(jax.vmap(one)), inputs


def reference_rtol(runs: int) -> tuple[float, dict[float, tuple[float, ...]]]:
    """The loosest `RTOLS` whose Dopri5 final states are within `GUARANTEE` of Dopri8 at rtol
    1e-12, and the worst (rad, m) errors of each rtol tried: final state, then every sample."""
    import jax

    fine, inputs = _paper_program(runs, "dopri8", 1e-12, 1e-14)
    ref = np.asarray(jax.block_until_ready(fine(inputs)))
    errors = {}
    chosen = None
    for rtol in RTOLS:
        fn, _ = _paper_program(runs, "dopri5", rtol, 1e-12)
        d = np.abs(np.asarray(fn(inputs)) - ref)
        errors[rtol] = (float(d[:, -1, :2].max()), float(d[:, -1, 2:4].max()),
                        float(d[..., :2].max()), float(d[..., 2:4].max()))  # fmt: skip
        if chosen is None and errors[rtol][0] <= GUARANTEE[0] and errors[rtol][1] <= GUARANTEE[1]:
            chosen = rtol
            break
    return chosen or RTOLS[-1], errors


def _rtol_line(rtol, e):
    return (
        f"  Dopri5 rtol {rtol:g}: worst final state {e[0]:.1e} rad, {e[1]:.1e} m (every "
        f"sample {e[2]:.1e} rad, {e[3]:.1e} m) vs Dopri8 rtol 1e-12, 64 paper runs"
    )


def reference_warm(runs: int, rtol: float) -> float:
    """runs/s of the bare vmapped Dopri5 (atol 1e-12) at ``rtol``, timed on its second call."""
    import jax

    fn, inputs = _paper_program(runs, "dopri5", rtol, 1e-12)
    jax.block_until_ready(fn(inputs))
    start = time.perf_counter()
    jax.block_until_ready(fn(inputs))
    return runs / (time.perf_counter() - start)


def accuracy(name, base, store, n, rtol):
    """Largest differences (rad, m) over every sample of the first n runs of ``store`` from
    `simulate` of their initial states on Dopri8 at ``rtol`` (atol 1e-13)."""
    from coulomb_formation.campaign import open_campaign
    from coulomb_formation.scenario import load_scenario
    from coulomb_formation.simulation import simulate

    ds = open_campaign(store).isel(run=slice(0, n)).load()
    keys = [k for k in ds.data_vars if k.startswith("initial.")]
    solver = ["solver.method=dopri8", f"solver.rtol={rtol:g}", "solver.atol=1e-13"]
    worst = np.zeros(2)
    for i in range(n):
        initial = [f"{k}={float(ds[k][i])!r}" for k in keys]
        single = simulate(load_scenario(name, base + initial + solver))
        for j, var in enumerate(STATE):
            d = np.nanmax(np.abs(ds[var].values[i] - single[var].values))
            worst[j // 2] = max(worst[j // 2], d)
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="100 / 40 runs of 24 h")
    ap.add_argument("--keeping-runs", type=int, default=1000)
    ap.add_argument("--truth-runs", type=int, default=200)
    ap.add_argument("--reference-runs", type=int, default=1000)
    ap.add_argument("--paper-runs", type=int, default=2000)
    ap.add_argument("--hours", type=float, default=96.0)
    ap.add_argument("--accuracy-runs", type=int, default=4)
    ap.add_argument("--today-src", default="/work/wt-today/src",
                    help="the checkout of 'today' (main before the guard: f8c4e8b^)")
    ap.add_argument("--skip-today", action="store_true")
    ap.add_argument("--reference-rtol", type=float, help="skip step 1, use this rtol")
    ap.add_argument("--only", choices=("reduced", "truth", "paper"), action="append",
                    help="only these campaigns (repeatable; default all)")
    ap.add_argument("--threads", type=int, default=1, help="compute threads of the campaigns")
    args = ap.parse_args()
    if not args.skip_today and not (Path(args.today_src) / "coulomb_formation").is_dir():
        ap.error(f"--today-src {args.today_src}: no checkout's src there (make one with "
                 "`git worktree add --detach DIR f8c4e8b^` and pass DIR/src), or --skip-today")
    if args.quick:
        args.keeping_runs, args.truth_runs, args.reference_runs = 100, 40, 500
        args.paper_runs, args.hours = 500, 24.0
    load = lambda: f"load {os.getloadavg()[0]:.1f}"  # noqa: E731
    print(f"machine: {os.cpu_count()} CPU cores, {load()}", flush=True)
    if args.reference_rtol:
        rtol = args.reference_rtol
        print(f"  reference rtol {rtol:g} as given (--reference-rtol)", flush=True)
    else:
        rtol, errors = reference_rtol(64)
        for r, e in errors.items():
            print(_rtol_line(r, e), flush=True)
    days = args.hours / 24.0
    keep = ["output_dt_s=600", f"duration_h={args.hours:g}", *README]
    paper = ["output_dt_s=600", *README]
    here = ROOT / "src"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ref_over = [*paper, "campaign.integrator=adaptive", "solver.method=dopri5",
                    f"solver.rtol={rtol:g}"]  # fmt: skip
        r = run_child(here, "paper", ref_over, args.reference_runs, 500, tmp / "ref.zarr")
        ref_cold = args.reference_runs / r["wall"]
        ref_warm = reference_warm(500, rtol)
        ref = max(ref_cold, ref_warm)
        print(
            f"reference, paper on Dopri5 rtol {rtol:g} (the loosest within 1e-6 rad / m): "
            f"{ref_cold:.0f} runs/s whole process ({args.reference_runs} runs, "
            f"{r['wall']:.1f} s, {r['rss_mib']:.0f} MiB); {ref_warm:.0f} runs/s warm vmapped "
            f"diffeqsolve (500 runs) -> denominator {ref:.0f} runs/s, {load()}",
            flush=True,
        )
        cases = []
        only = set(args.only or ("reduced", "truth", "paper"))
        for model, n, batch in (("collinear", args.keeping_runs, 500),
                                ("cartesian", args.truth_runs, 100)):  # fmt: skip
            if {"collinear": "reduced", "cartesian": "truth"}[model] not in only:
                continue
            over = [*keep, f"formation.model={model}"]
            if not args.skip_today:
                cases.append((f"keeping {model}, fixed Bosh3 (today)", args.today_src,
                               "keeping", over, n, batch))  # fmt: skip
            cases.append((f"keeping {model}, auto", here, "keeping", over, n, batch))
        if "paper" in only:
            if not args.skip_today:
                cases.append(("paper, ETDRK4 (today)", args.today_src, "paper", paper,
                              args.paper_runs, 500))  # fmt: skip
            cases.append(("paper, ETDRK4 guarded", here, "paper", paper, args.paper_runs, 500))
        for label, src, name, over, n, batch in cases:
            store = tmp / f"{len(rows)}.zarr"
            r = run_child(src, name, over, n, batch, store, threads=args.threads)
            rate = n * (days if name == "keeping" else 1.0) / r["wall"]
            extra = f", {r['integrators']}, {r['resolved']} re-solved" if "resolved" in r else ""
            print(f"{label}: {n} runs, {r['wall']:.1f} s whole process, {rate:.1f} "
                  f"run-days/s, ratio {rate / ref:.3f}, peak {r['rss_mib']:.0f} MiB, "
                  f"{r['failed']} failed{extra}, {load()}", flush=True)  # fmt: skip
            rows.append((label, name, over, n, batch, store, r))
        print("accuracy (every sample of the first runs against Dopri8 single runs)")
        for label, name, over, _n, _b, store, _r in rows:
            base = [o for o in over if not o.startswith("disp")]
            ang, length = accuracy(name, base, store, args.accuracy_runs,
                                   1e-11 if name == "keeping" else 1e-12)  # fmt: skip
            print(f"  {label}: {ang:.1e} rad, {length:.1e} m", flush=True)
        label, name, over, n, batch, _s, r = next(x for x in rows if x[0].endswith("auto")
                                                   or "guarded" in x[0])  # fmt: skip
        small = run_child(here, name, over, max(n // 4, 1), batch, tmp / "small.zarr",
                          threads=args.threads)  # fmt: skip
        print(f"peak memory, {label}: {r['rss_mib']:.0f} MiB at {n} runs, "
              f"{small['rss_mib']:.0f} MiB at {max(n // 4, 1)} runs", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
