"""Progress of a long single run (``coulomb run``) and of a campaign (``coulomb montecarlo``).

How the progress is known: the run is solved in equal segments from Python (`run_segments`
pieces of the output grid, each the same compiled program: ``simulate(sc, segments=N,
on_segment=...)``, `simulation.solve.integrate_on_host`), and the display is told the simulated
time reached after each one. No callback runs inside the compiled solve (diffrax's progress
meters call the host from inside it), and the cost was measured: benchmarks/progress.py,
docs/benchmarks.md "Progress of a single run".

On a terminal, from `DELAY_S` seconds after the start (a timer thread; nothing touches JAX), a
line with a bar, the simulated time of the total, the rate (simulated hours per second of wall
time, from the segments after the first, whose time is mostly compilation), the ETA and the
elapsed time; before the first segment ends it says it is compiling. When the run ends, one line
with the totals, if it took longer than `DELAY_S`: on a terminal and elsewhere (a log gets that
single line).

    >>> with RunProgress(sc.duration_h * 3600.0, label=sc.name) as progress:
    ...     ds = simulate(sc, segments=run_segments(sc), on_segment=progress.update)

A campaign (`CampaignProgress`) reports after each batch written (`campaign.run.Progress`). Its
first batch includes the compilation of the batch program (15-60 s, longer than a batch), so
until it ends the line says ``compiling the batch program...``, and the rate and ETA come from
the batches after it.
"""

from __future__ import annotations

import threading
import time
from types import TracebackType
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

if TYPE_CHECKING:
    from coulomb_formation.campaign.run import Progress as BatchProgress
    from coulomb_formation.scenario import Scenario

#: A run shorter than this shows no progress.
DELAY_S = 3.0
#: About this many segments for a long run (each restarts the solver: a few steps more).
TARGET_SEGMENTS = 48
#: Runs with fewer output intervals than this are solved in one piece.
MIN_INTERVALS = 480


def equal_segments(
    n_intervals: int,
    target: int = TARGET_SEGMENTS,
    sample_intervals: int | None = None,
    minimum: int = MIN_INTERVALS,
) -> int:
    """How many equal pieces to solve ``n_intervals`` output intervals in: the divisor of
    n_intervals nearest ``target`` within [target/2, 2 target], so every piece has the same
    number of samples and the solve compiles once; 1 (one piece) when there is none, when the
    run has fewer than ``minimum`` intervals, or when a piece would not hold a whole number of
    ``sample_intervals`` (a sampled controller's period, in output intervals).
    """
    if n_intervals < minimum or target < 2:
        return 1
    candidates = [
        d
        for d in range(max(2, target // 2), 2 * target + 1)
        if n_intervals % d == 0
        and (sample_intervals is None or (n_intervals // d) % sample_intervals == 0)
    ]
    return min(candidates, key=lambda d: (abs(d - target), d)) if candidates else 1


def run_segments(scenario: Scenario) -> int:
    """`equal_segments` of the output grid of ``scenario`` (a `Scenario`): how many pieces
    ``coulomb run`` solves it in. A sampled controller needs nothing more: its output interval
    is a whole number of sampling periods (the scenario's validation), so every piece is."""
    from coulomb_formation.simulation.assemble import output_times

    return equal_segments(len(output_times(scenario.duration_h * 3600.0, scenario.output_dt_s)) - 1)


class RunProgress:
    """Simulated time, rate and ETA of one run; `update` after each solved segment. Shown from
    ``delay_s`` (default `DELAY_S`) after the start."""

    def __init__(
        self,
        duration_s: float,
        label: str = "run",
        console: Console | None = None,
        delay_s: float | None = None,
        clock=time.perf_counter,
    ):
        self.duration_s = float(duration_s)
        self.label = label
        self.console = console or Console(stderr=True)
        self.delay_s = DELAY_S if delay_s is None else delay_s
        self.clock = clock
        self.start = clock()
        self.first: tuple[float, float] | None = None  # (wall, simulated) after segment 1
        self.simulated_s = 0.0
        self._progress: Progress | None = None
        self._task: TaskID | None = None
        self._timer: threading.Timer | None = None
        self._lock = threading.Lock()
        self._closed = False

    def __enter__(self) -> RunProgress:
        self.start = self.clock()
        if self.console.is_terminal:
            self._timer = threading.Timer(self.delay_s, self._show)
            self._timer.daemon = True
            self._timer.start()
        return self

    def rate_h_per_s(self) -> float | None:
        """Simulated hours per wall-clock second since the first segment; None before."""
        if self.first is None:
            return None
        wall, sim = self.clock() - self.first[0], self.simulated_s - self.first[1]
        return sim / 3600.0 / wall if wall > 0 and sim > 0 else None

    def eta_s(self) -> float | None:
        rate = self.rate_h_per_s()
        if rate is None:
            return None
        return (self.duration_s - self.simulated_s) / 3600.0 / rate

    def describe(self) -> str:
        """``simulated 12.0 / 96.0 h, 3.6 h/s, ETA 23 s`` (or ``compiling...`` before)."""
        done = f"simulated {self.simulated_s / 3600:.1f} / {self.duration_s / 3600:.1f} h"
        rate, eta = self.rate_h_per_s(), self.eta_s()
        if rate is None or eta is None:
            return f"{done}, compiling and solving the first segment..."
        return f"{done}, {rate:.3g} h/s, ETA {eta:.0f} s"

    def update(self, simulated_s: float) -> None:
        """The run has reached ``simulated_s`` seconds of simulated time."""
        with self._lock:
            self.simulated_s = float(simulated_s)
            if self.first is None:
                self.first = (self.clock(), self.simulated_s)
            self._refresh()

    def _show(self) -> None:
        """Start the terminal display (the timer's thread, after ``delay_s``)."""
        with self._lock:
            if self._closed:
                return
            self._progress = Progress(
                TextColumn(f"[bold]{self.label}[/bold]"),
                BarColumn(),
                TextColumn("{task.fields[text]}"),
                TimeElapsedColumn(),
                console=self.console,
                transient=True,
            )
            self._task = self._progress.add_task(self.label, total=self.duration_s, text="")
            self._progress.start()
            self._refresh()

    def _refresh(self) -> None:
        if self._progress is not None and self._task is not None:
            self._progress.update(self._task, completed=self.simulated_s, text=self.describe())

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        with self._lock:
            self._closed = True
            if self._timer is not None:
                self._timer.cancel()
            if self._progress is not None:
                self._progress.stop()
        wall = self.clock() - self.start
        if wall < self.delay_s or kind is not None:
            return
        rate = self.simulated_s / 3600.0 / wall if wall > 0 else float("nan")
        first = f"; first segment {self.first[0] - self.start:.1f} s" if self.first else ""
        self.console.print(
            f"{self.label}: simulated {self.simulated_s / 3600:.1f} h in {wall:.1f} s "
            f"({rate:.3g} h/s overall{first}, compilation included)",
            highlight=False,
            soft_wrap=True,  # one line in a log, however long
        )


class CampaignProgress:
    """Runs done of a campaign, the rate and the ETA; `update` after each batch written (the
    ``on_batch`` of `campaign.run_campaign`). A bar on a terminal, nothing elsewhere.

    Before the first batch is written the line says ``compiling the batch program...`` (the
    first batch's time is mostly compilation); the rate (runs/s) and the ETA come from the
    batches written after the first one, so that the compilation does not enter them.
    """

    def __init__(self, total: int, console: Console | None = None, clock=time.perf_counter):
        self.total = int(total)
        self.console = console or Console(stderr=True)
        self.clock = clock
        self.start = clock()
        self.runs_done = 0
        self.first: tuple[float, int] | None = None  # (wall, runs done) when batch 1 was written
        self._progress: Progress | None = None
        self._task: TaskID | None = None

    def __enter__(self) -> CampaignProgress:
        self.start = self.clock()
        if self.console.is_terminal:
            self._progress = Progress(
                TextColumn("runs"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TextColumn("{task.fields[text]}"),
                TimeElapsedColumn(),
                console=self.console,
            )
            self._task = self._progress.add_task("runs", total=self.total, text=self.describe())
            self._progress.start()
        return self

    def rate_runs_per_s(self) -> float | None:
        """Runs per wall-clock second since the first batch was written; None before."""
        if self.first is None:
            return None
        wall, runs = self.clock() - self.first[0], self.runs_done - self.first[1]
        return runs / wall if wall > 0 and runs > 0 else None

    def describe(self) -> str:
        """``compiling the batch program...``, then ``12.3 runs/s, ETA 40 s`` (or
        ``first batch after 21 s (compilation)`` until a second batch gives a rate)."""
        if self.first is None:
            return "compiling the batch program..."
        rate = self.rate_runs_per_s()
        if rate is None:
            return f"first batch after {self.first[0] - self.start:.0f} s (compilation)"
        return f"{rate:.3g} runs/s, ETA {(self.total - self.runs_done) / rate:.0f} s"

    def update(self, progress: BatchProgress) -> None:
        """A batch was written: ``progress.runs_done`` runs of the campaign are in the store."""
        self.runs_done = int(progress.runs_done)
        if self.first is None:
            self.first = (self.clock(), self.runs_done)
        if self._progress is not None and self._task is not None:
            self._progress.update(self._task, completed=self.runs_done, text=self.describe())

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._progress is not None:
            self._progress.stop()
