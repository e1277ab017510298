"""`coulomb tune keeping`, then the default and the tuned gains side by side on both models.

    python benchmarks/tune.py [--out DIR] [--params K,...] [--iterations N] [--runs N] [--seed S]
                              [--tuned DIR/tuned.toml] [--set KEY=VALUE ...]

Tunes the `keeping` scenario's formation-keeping gains on the reduced and the truth model at once
(`tuning.run_tune`: the cross-entropy search over vmapped gain sets, then the fixed-grid cost's
gradient and optax L-BFGS; a progress line per generation and per iteration), or takes the gains
of an earlier ``--tuned`` file. Then runs 96 h with the scenario's adaptive solver (`simulate`,
as `coulomb run DIR/tuned.toml` does) for the default and the tuned gains on both models and
prints benchmarks/keeping.py's metrics: last-6-h maxima of |theta|,
|psi|, |l12 - 40|, |l23 - 30|, peak potential, realizable and within limits at every sample,
the time from which all four targets hold to the end, wall time. ``--set`` applies to the
scenario before tuning (e.g. dispersions for ``--runs``).
"""

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from keeping import HEADER, metrics, row  # noqa: E402

from coulomb_formation.scenario import load_scenario  # noqa: E402
from coulomb_formation.simulation import simulate  # noqa: E402
from coulomb_formation.tuning.optimise import progress_line  # noqa: E402
from coulomb_formation.tuning.run import run_tune  # noqa: E402
from coulomb_formation.tuning.search import search_line  # noqa: E402

DISPERSIONS = [
    'dispersions."initial.l12"={dist="uniform",low=40.5,high=41.5}',
    'dispersions."initial.theta"={dist="normal",mean=0.1,std=0.01}',
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("runs/tune-keeping"))
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--params", default=None, help="comma-separated keys (default: all gains)")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tuned", type=Path, default=None, help="skip the tune: use this tuned.toml")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    print(f"load average at start: {os.getloadavg()}, cores: {os.cpu_count()}")
    base = load_scenario("keeping", args.overrides + (DISPERSIONS if args.runs > 1 else []))
    if args.tuned is None:
        t0 = time.perf_counter()
        result = run_tune(
            base,
            args.out,
            params=args.params.split(",") if args.params else None,
            iterations=args.iterations,
            runs=args.runs,
            seed=args.seed,
            progress=lambda it: print(progress_line(it), flush=True),
            search_progress=lambda g: print(search_line(g), flush=True),
        )
        print(
            f"tune: {time.perf_counter() - t0:.0f} s wall ({result.stopped}), load average "
            f"{os.getloadavg()}; cost {result.initial_cost:.6g} -> {result.final_cost:.6g}"
        )
        for key in result.keys:
            print(f"  {key:22s} {result.initial_gains[key]:.6g} -> {result.final_gains[key]:.6g}")
        tuned_path = args.out / "tuned.toml"
    else:
        tuned_path = args.tuned
    print(HEADER)
    for label, source in (("default", "keeping"), ("tuned", str(tuned_path))):
        for model in ("collinear", "cartesian"):
            t0 = time.perf_counter()
            extra = args.overrides if label == "default" else []
            sc = load_scenario(source, [*extra, f"formation.model={model}"])
            ds = simulate(sc)
            name = f"{label}, {'reduced' if model == 'collinear' else 'truth'}"
            m = metrics(sc, ds)
            print(row(name, m, time.perf_counter() - t0), flush=True)
            print(
                f"    max |theta| last 6 h {m['theta']:.4e} rad, targets hold from "
                f"{m['settled_h']:.3f} h (output grid {sc.output_dt_s:g} s)",
                flush=True,
            )
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
