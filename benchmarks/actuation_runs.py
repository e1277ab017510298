"""What realistic actuation costs a whole run and a campaign (docs/actuation.md, "Cost").

    PYTHONPATH=src python benchmarks/actuation_runs.py [--runs N] [--hours H]

Side by side in one process, for the truth model with ideal charges (`keeping`,
formation.model = cartesian), with potential actuation (`keeping-storm`) and with body + 2 boom
craft (`keeping-storm-booms`):

- one 96 h run through `simulate`: the first call (compilation included) and a second, warm
  call of the same scenario;
- a campaign of N runs of H hours (initial l12 and theta dispersed as in benchmarks/montecarlo.py,
  one batch, outputs every 600 s): a warm-up campaign, then the timed one (compiled once).

Prints the wall times, their ratios to the ideal truth model, and the load average before and
after (the machine is shared: compare the ratios, not the absolute times).
"""

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from coulomb_formation.campaign import run_campaign
from coulomb_formation.scenario import load_scenario
from coulomb_formation.simulation import simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from montecarlo import DISPERSIONS  # noqa: E402

CASES = [
    ("truth model, ideal charges", "keeping", ["formation.model=cartesian"]),
    ("storm, potential actuation", "keeping-storm", []),
    ("storm, body + 2 booms", "keeping-storm-booms", []),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--hours", type=float, default=3.0)
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} CPU cores, load average {os.getloadavg()}")
    single, campaign = {}, {}
    for name, scenario, extra in CASES:
        sc = load_scenario(scenario, extra)
        walls = []
        for _ in range(2):
            start = time.perf_counter()
            simulate(sc)
            walls.append(time.perf_counter() - start)
        single[name] = walls
        print(f"{name:28s} 96 h run: first {walls[0]:.1f} s, warm {walls[1]:.1f} s", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for case, (name, scenario, extra) in enumerate(CASES):
            overrides = [*extra, f"duration_h={args.hours}", "output_dt_s=600", *DISPERSIONS]
            sc = load_scenario(scenario, overrides)
            b = args.runs
            run_campaign(sc, b, Path(tmp) / f"{case}-warm.zarr", batch_size=b, threads=1)
            start = time.perf_counter()
            run_campaign(sc, b, Path(tmp) / f"{case}.zarr", batch_size=b, threads=1, seed=1)
            campaign[name] = time.perf_counter() - start
            print(f"{name:28s} campaign {b} x {args.hours:g} h: {campaign[name]:.2f} s "
                  f"({b / campaign[name]:.1f} runs/s)", flush=True)  # fmt: skip
    base = CASES[0][0]
    print("\nratios to the ideal truth model (warm single run, campaign):")
    for name, _, _ in CASES:
        print(f"  {name:28s} {single[name][1] / single[base][1]:5.2f}x "
              f"{campaign[name] / campaign[base]:5.2f}x")  # fmt: skip
    print(f"load average now {os.getloadavg()}")


if __name__ == "__main__":
    main()
