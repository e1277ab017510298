"""What the progress display of ``coulomb run`` costs a single run: the run solved in equal
segments from Python (what the command does) against one solve (the Python API's default), and
against a diffrax progress meter (a host callback inside the compiled solve).

    python benchmarks/progress.py                       # keeping (reduced model), 96 h
    python benchmarks/progress.py --set formation.model=cartesian
    python benchmarks/progress.py --in-process 5        # one process, alternating warm runs

Default mode: each variant in its own process (compilation included, the compilation cache off),
then ``--warm`` more times warm in that process; states are compared with the one-solve run at
every output time. ``--in-process R``: one process, every variant compiled first, then R rounds
of warm runs alternating between them (the ratios survive a loaded machine), then the errors of
each against a tight-tolerance solve (rtol 1e-11, atol 1e-13); wall and CPU time (all threads;
less sensitive than wall time to other processes on the machine). Variants: ``segments=1`` (one
solve, `simulate`'s default), ``segments=N`` (`integrate_on_host` in N equal pieces, one
compilation, the solver restarting at each boundary, with the display's `RunProgress.update`
called after each piece, as ``coulomb run`` does; N = `run_segments` unless ``--segments``) and
``meter`` (diffrax's progress-meter hook with a `jax.debug.callback` about every 1 % of the
simulated time).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import time

import numpy as np

REFERENCE = "/tmp/coulomb-progress-reference.npy"


def host_progress(calls: list):
    """A diffrax progress meter that hands the progress in [0, 1] to the host (``calls``) each
    time it grew by >= 1 %: a `jax.debug.callback` inside the compiled solve."""
    import diffrax
    import jax
    import jax.numpy as jnp

    class HostProgress(diffrax.AbstractProgressMeter):
        def init(self):
            return jnp.asarray(0.0)

        def step(self, state, progress):
            due = (progress - state >= 0.01) | (progress == 1)
            jax.lax.cond(
                due, lambda p: jax.debug.callback(calls.append, p), lambda p: None, progress
            )
            return jnp.where(due, progress, state)

        def close(self, state):
            return None

    return HostProgress()


def metered(calls: list, enabled: list[bool]) -> None:
    """Give every diffeqsolve traced while ``enabled[0]`` the host progress meter."""
    import diffrax

    solve_with = diffrax.diffeqsolve

    def diffeqsolve(*args, **kwargs):  # read at trace time
        if enabled[0]:
            kwargs["progress_meter"] = host_progress(calls)
        return solve_with(*args, **kwargs)

    diffrax.diffeqsolve = diffeqsolve  # solve.py calls it as diffrax.diffeqsolve


def shape_of(assembly, ys) -> np.ndarray:
    """theta, psi (rad), l12, l23 (m) at every output time, whatever the model."""
    import jax
    import jax.numpy as jnp

    if assembly.cartesian:
        from coulomb_formation.models.conversions import cartesian_to_reduced

        return np.asarray(jax.vmap(cartesian_to_reduced)(jnp.asarray(ys)))[:, :4]
    return np.asarray(ys)[:, :4]


def display(duration_s: float):
    """A `RunProgress` writing to a buffer as a log would get it (not a terminal)."""
    from rich.console import Console

    from coulomb_formation.reporting.progress import RunProgress

    return RunProgress(duration_s, "bench", Console(file=io.StringIO(), force_terminal=False))


def timed(assembly, segments: int, cpu: list[float] | None = None):
    """One `integrate_on_host` call (with the display's update when in pieces): (run, wall
    s); its CPU time (all threads of the process, s) appended to ``cpu``."""
    from coulomb_formation.simulation import integrate_on_host

    start, start_cpu = time.perf_counter(), time.process_time()
    if segments == 1:
        run = integrate_on_host(assembly)
    else:
        with display(float(assembly.ts[-1])) as progress:
            run = integrate_on_host(assembly, segments=segments, on_segment=progress.update)
    if cpu is not None:
        cpu.append(time.process_time() - start_cpu)
    return run, time.perf_counter() - start


def variant(mode: str, segments: int, overrides: list[str], warm: int) -> dict:
    os.environ["COULOMB_FORMATION_CACHE"] = "off"
    from coulomb_formation.scenario import load_scenario
    from coulomb_formation.simulation import assemble

    calls: list[float] = []
    metered(calls, [mode == "meter"])
    assembly = assemble(load_scenario("keeping", overrides))
    times = []
    for _ in range(1 + warm):
        calls.clear()
        run, elapsed = timed(assembly, segments)
        times.append(elapsed)
    shape = shape_of(assembly, run.ys)
    out = {"mode": mode, "segments": segments, "cold_s": times[0],
           "warm_min_s": min(times[1:]), "warm_median_s": float(np.median(times[1:])),
           "steps": run.steps, "status": run.status.label, "callbacks": len(calls)}  # fmt: skip
    if mode == "segments" and segments == 1:
        np.save(REFERENCE, shape)
    else:
        diff = np.abs(shape - np.load(REFERENCE))
        out["max_diff_angles_rad"] = float(np.nanmax(diff[:, :2]))
        out["max_diff_lengths_m"] = float(np.nanmax(diff[:, 2:]))
    return out


def in_process(overrides: list[str], rounds: int, segments: int) -> None:
    """One process, every variant compiled first, then warm runs alternating between them; then
    the errors of each against a tight-tolerance solve."""
    os.environ["COULOMB_FORMATION_CACHE"] = "off"
    from coulomb_formation.scenario import load_scenario
    from coulomb_formation.simulation import assemble

    calls: list[float] = []
    meter_on = [False]
    metered(calls, meter_on)
    sc = load_scenario("keeping", overrides)
    # one more max_steps: another compilation for the metered solve (the meter is read at trace)
    sc_meter = load_scenario("keeping", [*overrides, f"solver.max_steps={sc.solver.max_steps + 1}"])
    tight = load_scenario("keeping", [*overrides, "solver.rtol=1e-11", "solver.atol=1e-13"])
    plain, meter = assemble(sc), assemble(sc_meter)
    variants = {"one solve (simulate's default)": (plain, 1, False),
                f"{segments} segments + display (coulomb run)": (plain, segments, False),
                "progress meter (host callback)": (meter, 1, True)}  # fmt: skip
    times: dict[str, list[float]] = {k: [] for k in variants}
    cpu: dict[str, list[float]] = {k: [] for k in variants}
    results = {}
    for r in range(rounds + 1):  # round 0 compiles
        for name, (assembly, n, with_meter) in variants.items():
            meter_on[0] = with_meter
            calls.clear()
            run, elapsed = timed(assembly, n, cpu[name] if r else None)
            if r:
                times[name].append(elapsed)
            else:
                results[name] = (shape_of(assembly, run.ys), run.steps, len(calls), elapsed)
    meter_on[0] = False
    tight_assembly = assemble(tight)
    reference = shape_of(tight_assembly, timed(tight_assembly, 1)[0].ys)
    one = "one solve (simulate's default)"
    base, base_cpu = min(times[one]), min(cpu[one])
    print(f"load {os.getloadavg()[0]:.1f} (1 min); keeping {' '.join(overrides)}; "
          f"{rounds} warm rounds")  # fmt: skip
    print("| variant | first call (compile + run) s | warm min s | warm median s | vs one solve "
          "| warm CPU min s | CPU vs one solve | steps | host calls | max error angles (rad) "
          "| max error lengths (m) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in variants:
        y, n_steps, n_calls, cold = results[name]
        err = np.abs(y - reference)
        print(f"| {name} | {cold:.2f} | {min(times[name]):.3f} | {np.median(times[name]):.3f} | "
              f"{min(times[name]) / base:.2f}x | {min(cpu[name]):.3f} | "
              f"{min(cpu[name]) / base_cpu:.2f}x | {n_steps} | {n_calls} | "
              f"{np.nanmax(err[:, :2]):.2e} | {np.nanmax(err[:, 2:]):.2e} |")  # fmt: skip


def main() -> None:
    from coulomb_formation.reporting.progress import run_segments
    from coulomb_formation.scenario import load_scenario

    parser = argparse.ArgumentParser()
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--variant", help=argparse.SUPPRESS)
    parser.add_argument("--repeat", type=int, default=1, help="rounds of all variants")
    parser.add_argument("--warm", type=int, default=3, help="warm runs per process (min, median)")
    parser.add_argument("--in-process", type=int, metavar="ROUNDS", help="alternate warm runs")
    parser.add_argument("--segments", type=int, help="pieces (default: what coulomb run uses)")
    args = parser.parse_args()
    segments = args.segments or run_segments(load_scenario("keeping", args.overrides))
    if args.in_process:
        in_process(args.overrides, args.in_process, segments)
        return
    if args.variant:
        mode, n = args.variant.split(":")
        print(json.dumps(variant(mode, int(n), args.overrides, args.warm)))
        return
    variants = ["segments:1", f"segments:{segments}", "meter:1"]
    sets = [a for o in args.overrides for a in ("--set", o)]
    print(f"load {os.getloadavg()[0]:.1f}; keeping {' '.join(args.overrides)}")
    for _ in range(args.repeat):
        for v in variants:
            cmd = [sys.executable, __file__, "--variant", v, "--warm", str(args.warm), *sets]
            line = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
            print(line.strip().splitlines()[-1], flush=True)


if __name__ == "__main__":
    main()
