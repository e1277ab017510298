"""Where a campaign's batches are computed: threads of this process, spawned processes, or a
dask.distributed cluster. Each batch is `batch.compute_batch`, a pure function of (scenario,
seed, batch size, index), so the store is the same whichever runs it; ``finished(b, batch)``
(the caller's: write the batch, report progress) runs in this process.

Every executor reports its batches to a `Watchdog` and raises `CampaignStalled` when none has
finished within its limit (docs/errors.md#hung-campaign): a campaign never waits forever.
"""

from __future__ import annotations

import statistics
import threading
import time
import zlib
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

from coulomb_formation.campaign.batch import compute_batch
from coulomb_formation.errors import CampaignStalled

#: The watchdog's rule (docs/errors.md#hung-campaign): a campaign stops when no batch has finished
#: for STALL_MULTIPLE times the time a batch takes (the median of the batches finished so far,
#: the first ones with their compilation), at least STALL_FLOOR_S; before any batch has finished,
#: after STALL_FIRST_S (the compilation and the first batch, which nothing measured bounds yet).
STALL_MULTIPLE = 10.0
STALL_FLOOR_S = 300.0
STALL_FIRST_S = 1800.0

#: Longest wait (s) between two looks at the watchdog.
_POLL_S = 5.0


class Watchdog:
    """Whether a campaign still makes progress: a batch finished within `limit_s` of the previous
    one (or of the start). Executors report each batch when it starts (or is submitted) and when
    it finishes; `check` raises `CampaignStalled` naming the batch waiting longest.

    ``timeout_s`` fixes the limit (``--stall-timeout``); ``clock`` is the time source (s).
    """

    def __init__(
        self,
        batch_size: int,
        runs: int,
        timeout_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.batch_size, self.runs, self.timeout_s = batch_size, runs, timeout_s
        self._clock = clock
        self._lock = threading.Lock()
        self._started: dict[int, float] = {}
        self._durations: list[float] = []
        self._last = clock()

    def started(self, batch: int) -> None:
        with self._lock:
            self._started[batch] = self._clock()

    def finished(self, batch: int) -> None:
        with self._lock:
            now = self._clock()
            self._durations.append(now - self._started.pop(batch, self._last))
            self._last = now

    def limit_s(self) -> tuple[float, str]:
        """The limit (s) and how it was set (for the message)."""
        if self.timeout_s is not None:
            return self.timeout_s, "--stall-timeout"
        with self._lock:
            if not self._durations:
                return STALL_FIRST_S, "the limit for the first batch, compilation included"
            typical = statistics.median(self._durations)
        why = f"{STALL_MULTIPLE:g} x the {typical:.3g} s a batch took, >= {STALL_FLOOR_S:g} s"
        return max(STALL_FLOOR_S, STALL_MULTIPLE * typical), why

    def remaining_s(self) -> float:
        """Seconds before the limit is reached (<= 0: expired)."""
        limit, _ = self.limit_s()
        with self._lock:
            return self._last + limit - self._clock()

    def poll_s(self) -> float:
        """How long to wait for a batch before the next `check`."""
        return min(max(self.remaining_s(), 0.05), _POLL_S)

    def check(self) -> None:
        """Raise `CampaignStalled` if no batch finished within the limit."""
        if self.remaining_s() > 0:
            return
        limit, why = self.limit_s()
        with self._lock:
            now = self._clock()
            since = now - self._last
            batch, t0 = min(self._started.items(), key=lambda kv: kv[1], default=(-1, self._last))
        first, last = batch * self.batch_size, min(self.runs, (batch + 1) * self.batch_size) - 1
        raise CampaignStalled(
            f"campaign stalled: no batch finished for {since:.0f} s (limit {limit:.0f} s: {why}); "
            f"batch {batch} (runs {first}-{last}) has been running for {now - t0:.0f} s",
            batch=batch,
            waited_s=now - t0,
            limit_s=limit,
        )


def run_here(todo, compute, finished, threads: int, watchdog: Watchdog) -> None:
    """Batches computed by ``threads`` threads of this process and written by one writer thread
    in the order of ``todo``, so that batch b is written while later ones compute (at most
    ``threads`` batches computed ahead of the writer). XLA runs a batch on the thread that calls
    it and one program serves all threads (`batch.BatchProgram`): two threads solve 1.8x as many
    batches per second on this 2-core machine (measured before the fix of the deadlock). A failed
    write (or an exception from ``on_batch``) stops the campaign before any later batch is written.

    The compute threads are daemon threads: a batch stuck in compiled code cannot be interrupted,
    so when the ``watchdog`` expires the batches computed so far are written, the stuck threads
    are left behind (they do not hold up the interpreter's exit) and `CampaignStalled` is raised.
    """
    results: dict[int, Future] = {b: Future() for b in todo}
    pending = deque(todo)
    ahead = threading.Semaphore(threads)  # batches computing or computed, not yet written
    stop = threading.Event()

    def work() -> None:
        while True:
            ahead.acquire()
            if stop.is_set():
                return
            try:
                b = pending.popleft()
            except IndexError:
                return
            watchdog.started(b)
            try:
                res = compute(b)
            except BaseException as exc:  # handed to the writer's loop by results[b]
                results[b].set_exception(exc)
            else:
                watchdog.finished(b)
                results[b].set_result(res)

    workers = [threading.Thread(target=work, daemon=True, name=f"coulomb-batch-{i}")
               for i in range(min(threads, len(todo)))]  # fmt: skip
    for w in workers:
        w.start()
    written: set[int] = set()
    writer = ThreadPoolExecutor(1)
    writing: Future | None = None
    try:
        for b in todo:
            while True:
                try:
                    res = results[b].result(timeout=watchdog.poll_s())
                    break
                except TimeoutError:
                    watchdog.check()
            ahead.release()
            if writing is not None:
                writing.result()
            writing = writer.submit(finished, b, res)
            written.add(b)
        if writing is not None:
            writing.result()
        for w in workers:  # every batch is done: the threads are ending
            w.join()
    except CampaignStalled:
        if writing is not None:
            writing.result()
        # batches computed after the one that stalled are written too (each with its flag)
        for b in todo:
            future = results[b]
            if b not in written and future.done() and future.exception() is None:
                finished(b, future.result())
        raise
    finally:
        stop.set()
        for _ in workers:
            ahead.release()
        writer.shutdown(wait=True)


def worker_pool(workers: int):
    """A pool of ``workers`` spawned processes, each of which imports the plugin files of this
    process first (``--plugin``, `control.plugins.loaded_plugin_files`), so that their
    controllers are known there; installed ones are found through their entry points."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from coulomb_formation.control.plugins import load_plugin_files, loaded_plugin_files

    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=load_plugin_files,
        initargs=(loaded_plugin_files(),),
    )


def run_local_processes(
    workers: int, toml: str, seed: int, batch_size: int, todo, finished, watchdog: Watchdog
) -> None:
    """Batches in ``workers`` spawned processes (one XLA CPU program each uses one core).

    Each batch is a pure function of (scenario, seed, batch size, index), so the store is the
    same as with one process; this process writes each batch as it comes back. Each worker
    imports the plugin files this process imported (`control.plugins.loaded_plugin_files`).
    The ``watchdog`` times each batch from its submission (at most 2 x ``workers`` are queued);
    when it expires, or on any other error, the worker processes are terminated.
    """
    from concurrent.futures import FIRST_COMPLETED, wait

    pool = worker_pool(workers)
    try:
        queue = deque(todo)
        running: dict[Any, int] = {}
        while queue or running:
            while queue and len(running) < 2 * workers:
                b = queue.popleft()
                watchdog.started(b)
                running[pool.submit(compute_batch, toml, seed, batch_size, b)] = b
            ready, _ = wait(running, timeout=watchdog.poll_s(), return_when=FIRST_COMPLETED)
            if not ready:
                watchdog.check()
            for future in ready:
                b = running.pop(future)
                res = future.result()
                watchdog.finished(b)
                finished(b, res)
    except BaseException:
        # a stuck worker would hold up the pool's shutdown (and the interpreter's exit) forever
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def run_distributed(
    scheduler, toml: str, seed: int, batch_size: int, todo, finished, watchdog: Watchdog
) -> None:
    """Batches sent to a dask.distributed cluster, written as they come back. The ``watchdog``
    times each batch from its submission (all are submitted at once, so its estimate of a batch's
    time only grows: it errs on the generous side); the cluster's heartbeats and ``retries=3``
    handle lost workers."""
    from distributed import Client
    from distributed import wait as wait_any

    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        tag = f"{zlib.crc32(toml.encode()):08x}-{seed}-{batch_size}"
        remaining = {}
        for b in todo:
            watchdog.started(b)
            key = f"coulomb-batch-{tag}-{b}"
            future = client.submit(compute_batch, toml, seed, batch_size, b, key=key, retries=3)
            remaining[future] = b
        while remaining:
            try:
                done = wait_any(list(remaining), timeout=watchdog.poll_s(),
                                return_when="FIRST_COMPLETED")  # fmt: skip
            except TimeoutError:
                watchdog.check()
                continue
            for future in done.done:
                b = remaining.pop(future)
                res = future.result()
                watchdog.finished(b)
                finished(b, res)
                future.release()
    finally:
        if client is not scheduler:
            client.close()
