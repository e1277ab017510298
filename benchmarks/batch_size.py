"""The default batch size of a campaign (campaign.plan.batch_size_for): cost per run and
compilation against the batch size, and a 500-run campaign in batches of 100 against one of 500.

    python benchmarks/batch_size.py                 # both parts
    python benchmarks/batch_size.py --sizes 100,250,500 --reps 3 --no-cli

1. In one process, the paper scenario (24 h, outputs every 60 s, its built-in dispersions): for
   each size the first batch (compilation + solve) and a warm one, then warm batches of the
   sizes alternating, in wall and CPU time (`time.process_time`: all threads of the process).
2. `coulomb montecarlo paper --runs 500 --seed 1` as whole processes (cold, no compilation
   cache), the default batch size against `--batch-size 500`, alternating; wall time and the
   CPU time of the process (os.wait4).

On a machine shared with other work the wall times follow the load (printed with each line);
the CPU times are the steadier measure (docs/monte-carlo.md#batch-size-and-progress).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
os.environ.setdefault("COULOMB_FORMATION_CACHE", "off")


def load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


def in_process(sizes: list[int], reps: int) -> None:
    from coulomb_formation.campaign.batch import compute_batch
    from coulomb_formation.scenario import load_scenario

    toml = load_scenario("paper").to_toml()

    def timed(size: int, batch: int) -> tuple[float, float]:
        wall, cpu = time.perf_counter(), time.process_time()
        compute_batch(toml, 1, size, batch)
        return time.perf_counter() - wall, time.process_time() - cpu

    for size in sizes:
        (w1, c1), (w2, c2) = timed(size, 0), timed(size, 1)
        print(f"B={size}: first batch {w1:.1f} s wall / {c1:.1f} s CPU; compilation about "
              f"{w1 - w2:.1f} s wall, {c1 - c2:.1f} s CPU; {load()}", flush=True)  # fmt: skip
    for rep in range(reps):
        for size in sizes:
            w, c = timed(size, 2 + rep)
            print(f"rep {rep} B={size}: {w:.2f} s wall, {size / w:.0f} runs/s; "
                  f"{1e3 * c / size:.2f} ms CPU per run; {load()}", flush=True)  # fmt: skip


def whole_campaigns(reps: int) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    for rep in range(reps):
        for extra in ([], ["--batch-size", "500"]):
            with tempfile.TemporaryDirectory() as tmp:
                cmd = [sys.executable, "-m", "coulomb_formation", "montecarlo", "paper",
                       "--runs", "500", "--seed", "1", "--out", str(Path(tmp) / "mc.zarr"),
                       *extra]  # fmt: skip
                start = time.perf_counter()
                proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE)
                _, status, usage = os.wait4(proc.pid, 0)
                wall = time.perf_counter() - start
                if status:
                    raise RuntimeError(f"{cmd} failed")
                label = "default" if not extra else "--batch-size 500"
                cpu = usage.ru_utime + usage.ru_stime
                print(
                    f"rep {rep} {label}: {wall:.1f} s wall, {cpu:.1f} s CPU; {load()}", flush=True
                )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100,500")
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--no-cli", action="store_true", help="skip the whole-process campaigns")
    args = parser.parse_args()
    in_process([int(s) for s in args.sizes.split(",")], args.reps)
    if not args.no_cli:
        whole_campaigns(2)


if __name__ == "__main__":
    main()
