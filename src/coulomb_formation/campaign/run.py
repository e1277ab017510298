"""`run_campaign`: plan, create (or check) the store, compute the batches, write them in order.

>>> from coulomb_formation import load_scenario, run_campaign
>>> run_campaign(load_scenario("my.toml"), 10_000, "runs/mc.zarr", seed=1)
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coulomb_formation.campaign.batch import Batch, compute_batch, plan_for
from coulomb_formation.campaign.executors import (
    Watchdog,
    run_distributed,
    run_here,
    run_local_processes,
)
from coulomb_formation.campaign.store import check_store, create_store, write_batch
from coulomb_formation.errors import CampaignError, CampaignStalled
from coulomb_formation.scenario import Scenario


@dataclass
class Progress:
    """What `run_campaign` reports after each batch."""

    batch: int
    runs_done: int
    runs_total: int
    elapsed_s: float


def run_campaign(
    scenario: Scenario,
    runs: int,
    store: str | Path,
    *,
    seed: int = 0,
    batch_size: int | None = None,
    resume: bool = False,
    scheduler: str | None = None,
    on_batch: Callable[[Progress], None] | None = None,
    workers: int | None = None,
    threads: int | None = None,
    stall_timeout_s: float | None = None,
) -> Path:
    """Run (or resume) a campaign of ``runs`` dispersed runs into the zarr ``store``, in
    batches of ``batch_size`` runs (default: campaign.batch_size, else `plan.batch_size_for`:
    500, 250 or 100 runs, at least 4 batches when it can).

    ``scheduler``: None runs the batches on this machine: in this process with ``threads``
    compute threads (default: one per CPU core; written in order), or with ``workers`` > 1 in
    that many spawned processes; a dask.distributed address
    (``tcp://host:port``) or a `distributed.Client` sends them to that cluster, and this process
    writes each batch as it comes back. ``on_batch`` is called after each batch is written
    (progress bars; an exception raised there stops the campaign, resumable).

    A watchdog stops a campaign whose batches stop finishing (`executors.Watchdog`: none finished
    for 10 x the time a batch takes, at least 5 min; 30 min for the first; or
    ``stall_timeout_s``): `CampaignStalled` is raised once the batches already computed are
    written, and ``resume=True`` completes the store (docs/errors.md#hung-campaign).
    """
    if runs < 1:
        raise CampaignError("--runs must be at least 1")
    if stall_timeout_s is not None and not stall_timeout_s > 0:
        raise CampaignError(f"--stall-timeout must be a positive time in s (got {stall_timeout_s})")
    path = Path(store)
    plan, _ = plan_for(scenario, batch_size, runs)
    created: Future | None = None
    n_batches = math.ceil(runs / plan.batch_size)
    if path.exists():
        if not resume:
            raise CampaignError(f"{path} exists: pass --resume to continue it, or remove it")
        done = check_store(path, plan, seed, runs)
    else:
        # The store's metadata is written while the first batch compiles (joined before the
        # first write): about 1 s of the start-up of a campaign.
        creating = ThreadPoolExecutor(max_workers=1)
        created = creating.submit(create_store, path, plan, seed, runs)
        creating.shutdown(wait=False)
        done = np.zeros(n_batches, dtype="i1")
    todo = [b for b in range(n_batches) if not done[b]]
    runs_done = int(
        sum(min(plan.batch_size, runs - b * plan.batch_size) for b in range(n_batches) if done[b])
    )
    written = n_batches - len(todo)
    toml = plan.scenario.to_toml()
    start = time.perf_counter()
    watchdog = Watchdog(plan.batch_size, runs, stall_timeout_s)

    def finished(batch: int, res: Batch) -> None:
        nonlocal runs_done, written
        if created is not None:
            created.result()
        write_batch(path, plan, res, runs, batch)
        written += 1
        runs_done += int(np.sum(res.runs < runs))
        if on_batch is not None:
            on_batch(Progress(batch, runs_done, runs, time.perf_counter() - start))

    try:
        if scheduler is None and (workers or 1) > 1 and len(todo) > 1:
            run_local_processes(workers or 1, toml, seed, plan.batch_size, todo, finished,
                                watchdog)  # fmt: skip
        elif scheduler is None:
            run_here(todo, lambda b: compute_batch(toml, seed, plan.batch_size, b), finished,
                     threads or os.cpu_count() or 1, watchdog)  # fmt: skip
        else:
            run_distributed(scheduler, toml, seed, plan.batch_size, todo, finished, watchdog)
    except CampaignStalled as exc:
        if created is not None:
            created.result()  # a store that --resume can continue, even with no batch in it
        raise CampaignStalled(
            f"{exc}; {written} of {n_batches} batches are in {path}: run the same campaign with "
            "--resume to complete it (docs/errors.md#hung-campaign)",
            batch=exc.batch,
            waited_s=exc.waited_s,
            limit_s=exc.limit_s,
        ) from None
    return path
