"""Monte Carlo throughput: `coulomb montecarlo` against a scipy solve_ivp loop at equal accuracy.

    python benchmarks/montecarlo.py                    # 1 000 and 10 000 runs, scipy, accuracy
    python benchmarks/montecarlo.py --sizes 1000       # quicker
    python benchmarks/montecarlo.py --solvers          # integrators under vmap (compile, runs/s)
    python benchmarks/montecarlo.py --threads          # 2 compute threads against 1 (warm)

Campaign: the `paper` scenario (24 h per run) with the dispersions of issue 5,
initial.l12 ~ U(40.5, 41.5) m and initial.theta ~ N(0.1, 0.01) rad, outputs every 600 s.
Each size runs as its own process (`python -m coulomb_formation montecarlo ...`): the wall time
counts the whole process (imports, compilation, sampling, solving, writing the zarr store) and
the peak memory is that process's ru_maxrss (os.wait4). Each starts with an empty compilation
cache (compilation_cache.py); the largest size then runs once more with the cache it filled.

Accuracy: on a subsample of the 1 000-run store, the final theta, psi (rad) and l12, l23 (m) are
compared with an independent tight solution (tests/reference/scipy_collinear.py, DOP853 at
rtol 1e-12, atol 1e-14). The scipy reference for the speed ratio is the same solve_ivp model at
the loosest tolerance (and fastest method) that still meets 1e-6 rad / 1e-6 m on that subsample;
its time per run is measured on the subsample and extrapolated to N runs (said in the output).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "src"))

DISPERSIONS = [
    'dispersions."initial.l12"={dist="uniform",low=40.5,high=41.5}',
    'dispersions."initial.theta"={dist="normal",mean=0.1,std=0.01}',
]
OVERRIDES = ["output_dt_s=600", *DISPERSIONS]
ANGLE_TOL, LENGTH_TOL = 1e-6, 1e-6  # rad, m
SCIPY_CANDIDATES = [("RK45", 1e-5, 1e-7), ("DOP853", 1e-5, 1e-7), ("RK45", 1e-7, 1e-9),
                    ("DOP853", 1e-7, 1e-9), ("DOP853", 1e-9, 1e-11)]  # fmt: skip


def run_campaign_process(runs: int, store: Path, cache: Path, seed: int = 0) -> tuple[float, float]:
    """Whole-process wall time (s) and peak resident memory (MiB) of one CLI campaign, with the
    command's compilation cache in ``cache`` (empty: a cold start that fills it)."""
    cmd = [sys.executable, "-m", "coulomb_formation", "montecarlo", "paper", "--runs", str(runs),
           "--seed", str(seed), "--out", str(store)]  # fmt: skip
    for o in OVERRIDES:
        cmd += ["--set", o]
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), COULOMB_FORMATION_CACHE=str(cache))
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    out = proc.stdout.read().decode() if proc.stdout else ""
    if status != 0:
        raise RuntimeError(f"campaign failed:\n{out}")
    print("   ", out.strip())
    return wall, usage.ru_maxrss / 1024.0  # Linux: KiB


def final_states(store: Path, runs) -> tuple[np.ndarray, np.ndarray]:
    from coulomb_formation.campaign import open_campaign

    ds = open_campaign(store).isel(run=runs, time=-1)
    x = np.stack([ds[k].values for k in ("theta", "psi", "l12", "l23")], axis=1)
    x0 = np.stack([ds["initial.l12"].values, ds["initial.theta"].values], axis=1)
    return x, x0


def scipy_x0(l12: float, theta: float) -> list[float]:
    return [theta, 0.1, l12, 31.0, 0.0, 0.0, 0.0, 0.0]  # the paper's x0, dispersed keys replaced


def errors(x: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    d = np.abs(x - ref)
    return float(d[:, :2].max()), float(d[:, 2:].max())


def accuracy_and_scipy(store: Path, n_sub: int):
    from reference.scipy_collinear import simulate_paper

    sub = np.arange(n_sub)
    x_jax, x0 = final_states(store, sub)
    day = 86400.0
    ref = np.array(
        [simulate_paper(day, t_eval=[day], x0=scipy_x0(*v))[1][-1, :4] for v in x0]  # tight
    )
    ang, length = errors(x_jax, ref)
    ok = ang <= ANGLE_TOL and length <= LENGTH_TOL
    verdict = "meets" if ok else "MISSES"
    print(f"  jax campaign vs tight scipy (DOP853 1e-12), {n_sub} runs: "
          f"angles {ang:.1e} rad, lengths {length:.1e} m -> {verdict} 1e-6")  # fmt: skip
    best = None
    for method, rtol, atol in SCIPY_CANDIDATES:
        start = time.perf_counter()
        xs = np.array(
            [
                simulate_paper(
                    day, t_eval=[day], x0=scipy_x0(*v), rtol=rtol, atol=atol, method=method
                )[1][-1, :4]  # fmt: skip
                for v in x0
            ]
        )
        per_run = (time.perf_counter() - start) / n_sub
        a, ln = errors(xs, ref)
        meets = a <= ANGLE_TOL and ln <= LENGTH_TOL
        print(f"  scipy {method:6s} rtol {rtol:.0e}: {per_run:.3f} s/run, angles {a:.1e} rad, "
              f"lengths {ln:.1e} m{'' if meets else '  (misses 1e-6)'}")  # fmt: skip
        if meets and (best is None or per_run < best[0]):
            best = (per_run, method, rtol)
    return (ang, length), best


def solver_table(batch_sizes=(64, 256)) -> None:
    """Integrators under vmap: compile (s), run time per batch, runs/s, final-state error."""
    import jax

    from coulomb_formation.campaign import compute_batch, plan_for
    from coulomb_formation.scenario import load_scenario

    cases = [
        ("exponential etdrk4 (paper's)", ["campaign.integrator=exponential"]),
        ("exponential, start steps 4 s", ["campaign.integrator=exponential",
                                          "campaign.start_dt_s=4"]),
        ("exponential, steps 60 s", ["campaign.integrator=exponential", "campaign.dt_s=60"]),
        ("exponential, no fine start", ["campaign.integrator=exponential", "campaign.start_s=0"]),
        ("fixed bosh3 (default)", ["campaign.integrator=fixed", "campaign.method=bosh3"]),
        ("fixed tsit5", ["campaign.integrator=fixed", "campaign.method=tsit5"]),
        ("fixed bosh3, no fine start", ["campaign.integrator=fixed", "campaign.start_s=0"]),
        ("adaptive tsit5 1e-9", ["campaign.integrator=adaptive"]),
        ("adaptive dopri5 1e-9", ["campaign.integrator=adaptive", "solver.method=dopri5"]),
        ("adaptive kvaerno5 1e-8", ["campaign.integrator=adaptive", "solver.method=kvaerno5",
                                    "solver.rtol=1e-8", "solver.atol=1e-10"]),
    ]  # fmt: skip
    ref = None
    print(f"{'integrator':34s} {'B':>4s} {'compile s':>9s} {'batch s':>8s} {'runs/s':>7s} "
          f"{'steps':>6s} {'angle err':>9s} {'length err':>10s}")  # fmt: skip
    for b in batch_sizes:
        for name, extra in cases:
            sc = load_scenario("paper", OVERRIDES + extra)
            toml = sc.to_toml()
            start = time.perf_counter()
            plan_for(sc, b)
            compute_batch(toml, 0, b, 0)
            compile_s = time.perf_counter() - start
            start = time.perf_counter()
            res = compute_batch(toml, 0, b, 1)
            run_s = time.perf_counter() - start
            x = np.asarray(res.solution.states[:, -1, :4])
            if ref is None or ref.shape != x.shape:
                ref_sc = load_scenario("paper", OVERRIDES + ["campaign.integrator=adaptive",
                    "solver.method=dopri8", "solver.rtol=1e-12", "solver.atol=1e-14"])  # fmt: skip
                ref = compute_batch(ref_sc.to_toml(), 0, b, 1).solution.states[:, -1, :4]
            a, ln = errors(x, ref)
            print(f"{name:34s} {b:4d} {compile_s:9.1f} {run_s:8.2f} {b / run_s:7.1f} "
                  f"{int(res.solution.steps.max()):6d} {a:9.1e} {ln:10.1e}")  # fmt: skip
            jax.clear_caches()


#: --threads: (name, scenario, overrides, runs, batch size) of the campaigns timed.
THREAD_CASES = [
    ("paper, ETDRK4, 24 h", "paper", [], 10000, 1000),
    ("keeping, reduced model, 3 h", "keeping", ["duration_h=3"], 1000, 250),
    ("keeping, truth model, 3 h", "keeping", ["duration_h=3", "formation.model=cartesian"],
     400, 100),
]  # fmt: skip


def thread_speedup(reps: int = 2) -> None:
    """Campaigns run with 1 and with 2 compute threads, alternately in this process after one
    warm-up (compiled once): wall time of each campaign (solve and write), the speed-up as the
    ratio of the medians, and the load average before and after."""
    from coulomb_formation.campaign import run_campaign
    from coulomb_formation.scenario import load_scenario

    print(f"machine: {os.cpu_count()} CPU cores, load average {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        for case, (name, scenario, extra, runs, batch) in enumerate(THREAD_CASES):
            sc = load_scenario(scenario, OVERRIDES + extra)
            run_campaign(sc, batch, Path(tmp) / f"{case}-warm.zarr", batch_size=batch, threads=1)
            walls: dict[int, list[float]] = {1: [], 2: []}
            for i in range(reps):
                for threads in (1, 2) if i % 2 == 0 else (2, 1):
                    store = Path(tmp) / f"{case}-{i}-{threads}.zarr"
                    start = time.perf_counter()
                    run_campaign(sc, runs, store, batch_size=batch, threads=threads)
                    walls[threads].append(time.perf_counter() - start)
            one, two = (float(np.median(walls[t])) for t in (1, 2))
            print(f"{name} ({runs} runs, batches of {batch}): 1 thread "
                  f"{', '.join(f'{w:.1f}' for w in walls[1])} s, 2 threads "
                  f"{', '.join(f'{w:.1f}' for w in walls[2])} s: {one / two:.2f}x; "
                  f"load average now {os.getloadavg()[0]:.1f}")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--scipy-sample", type=int, default=10)
    ap.add_argument("--solvers", action="store_true", help="only the integrator table")
    ap.add_argument("--threads", action="store_true", help="only 2 threads against 1")
    args = ap.parse_args()
    if args.solvers:
        solver_table()
        return
    if args.threads:
        thread_speedup()
        return
    print(f"machine: {os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            store, cache = Path(tmp) / f"mc{n}.zarr", Path(tmp) / f"cache{n}"
            print(f"coulomb montecarlo paper --runs {n} ({' '.join(OVERRIDES)})")
            wall, rss = run_campaign_process(n, store, cache)
            results[n] = (wall, rss)
            print(f"  {n} runs: {wall:.1f} s whole process = {n / wall:.0f} runs/s, "
                  f"peak memory {rss:.0f} MiB (cold: empty compilation cache)")  # fmt: skip
        n = args.sizes[-1]
        print(f"again, with the compilation cache the first run filled (--runs {n})")
        warm, _ = run_campaign_process(n, Path(tmp) / "warm.zarr", Path(tmp) / f"cache{n}")
        print(f"  {n} runs: {warm:.1f} s whole process = {n / warm:.0f} runs/s (warm cache)")
        first = Path(tmp) / f"mc{args.sizes[0]}.zarr"
        (ang, length), best = accuracy_and_scipy(first, args.scipy_sample)
    print("\nsummary")
    for n, (wall, rss) in results.items():
        line = f"  {n:6d} runs: {n / wall:7.1f} runs/s whole process, peak {rss:.0f} MiB"
        if best is not None:
            scipy_s = best[0] * n
            line += (f"; scipy {best[1]} rtol {best[2]:.0e}: {scipy_s:.0f} s (extrapolated from "
                     f"{args.scipy_sample} runs) -> {scipy_s / wall:.0f}x")  # fmt: skip
        print(line)
    if len(results) > 1:
        sizes = sorted(results)
        ratio = results[sizes[-1]][1] / results[sizes[0]][1]
        print(f"  peak memory {sizes[-1]} / {sizes[0]} runs: {ratio:.2f}x")
    print(f"  {n:6d} runs, warm compilation cache: {n / warm:7.1f} runs/s whole process")
    print(f"  accuracy (jax vs tight scipy): {ang:.1e} rad, {length:.1e} m")


if __name__ == "__main__":
    main()
