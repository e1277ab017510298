"""The global stage of `coulomb tune`: a cross-entropy search over the gains, vmapped batches.

Why a derivative-free stage before L-BFGS (docs/tuning.md, "Two stages"): the time from which
the keeping targets hold moves in steps of about 6 h (psi and the lengths oscillate at 4 W, and
the settle time is the last peak above a tolerance), and the cost that measures it has a basin
per step. A gradient method stays in the basin it starts in; the default `keeping` gains sit in
the 64 h one. The search samples whole populations of gain sets, all run at once
(`TuningProblem.batch_costs`: one `jax.vmap` over the sets, compiled once), and moves toward the
best.

The method is the cross-entropy method with weighted recombination (Rubinstein & Kroese, "The
Cross-Entropy Method", 2004; the weights of CMA-ES, Hansen 2016, arXiv:1604.00772, Eq. 49) on a
diagonal Gaussian in the optimiser's variables z of `optimise._Objective` (a unit of z is 5 % in
log gain): per generation, ``population`` samples z ~ N(m, diag(s^2)); the best mu = population / 4
by the cost J (sum over the problems) give the new mean m = sum_i w_i z_i, w_i proportional to
ln(mu + 1/2) - ln i, and the new spread s = (1 - a) s + a sqrt(sum_i w_i (z_i - m)^2)
(a = SMOOTHING), bounded below by ``min_sigma``. The first generation holds the start point itself.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from coulomb_formation.tuning.cost import TuningError, TuningProblem
from coulomb_formation.tuning.optimise import STEP_SCALE, _Objective

#: Weight of the elite's spread in the new spread (module docstring).
SMOOTHING = 0.3


@dataclasses.dataclass
class Generation:
    """One generation: its best and median cost, the best so far and its gains, the spread."""

    generation: int
    best_cost: float
    median_cost: float
    best_so_far: float
    gains: dict[str, float]
    sigma_log_gain: float
    elapsed_s: float


@dataclasses.dataclass
class SearchResult:
    z: np.ndarray
    cost: float
    gains: dict[str, float]
    start_cost: float
    history: list[Generation]
    stopped: str
    elapsed_s: float


def search_line(g: Generation) -> str:
    """``search  3  best 0.0121  median 0.45  best so far 0.0088  spread 0.180  elapsed 96 s``."""
    return (
        f"search {g.generation:2d}  best {g.best_cost:.4g}  median {g.median_cost:.3g}  "
        f"best so far {g.best_so_far:.4g}  spread {g.sigma_log_gain:.3f}  "
        f"elapsed {g.elapsed_s:.0f} s"
    )


def search(
    problems: Sequence[TuningProblem],
    generations: int = 32,
    population: int = 64,
    sigma_log_gain: float = 0.3,
    min_sigma_log_gain: float = 0.01,
    seed: int = 0,
    progress: Callable[[Generation], None] | None = None,
    time_limit_s: float | None = None,
) -> SearchResult:
    """The cross-entropy search of the module docstring from the problems' initial gains.

    ``sigma_log_gain`` is the first spread (0.3: a factor e^0.3 = 1.35 per standard deviation),
    ``min_sigma_log_gain`` its floor. Stops after ``generations``, or before a generation that
    would end after ``time_limit_s`` (the duration of the last one as the estimate). Returns
    the best set seen (in z and in gains) and its cost."""
    if population < 4:
        raise TuningError(f"population: at least 4, not {population}")
    objective = _Objective(problems)
    n = len(objective.keys)
    rng = np.random.default_rng(seed)
    mu = population // 4
    w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    mean = np.zeros(n)
    sigma = np.full(n, sigma_log_gain / STEP_SCALE)
    floor = min_sigma_log_gain / STEP_SCALE
    start = time.perf_counter()
    best_z, best_cost = mean.copy(), math.inf
    history: list[Generation] = []
    stopped, last_s, start_cost = "generations", 0.0, math.nan
    for k in range(generations):
        if time_limit_s is not None and time.perf_counter() - start + last_s > time_limit_s:
            stopped = "time limit"
            break
        t0 = time.perf_counter()
        z = mean + sigma * rng.standard_normal((population, n))
        if k == 0:
            z[0] = mean
        gains = np.stack([objective.gains(row) for row in z])
        costs = np.sum([pb.batch_costs(gains) for pb in problems], axis=0)
        order = np.argsort(costs)
        if k == 0:
            start_cost = float(costs[0])
        if costs[order[0]] < best_cost:
            best_z, best_cost = z[order[0]].copy(), float(costs[order[0]])
        elite = z[order[:mu]]
        mean = w @ elite
        spread = np.sqrt(w @ (elite - mean) ** 2)
        sigma = np.maximum((1 - SMOOTHING) * sigma + SMOOTHING * spread, floor)
        last_s = time.perf_counter() - t0
        history.append(
            Generation(
                generation=k,
                best_cost=float(costs[order[0]]),
                median_cost=float(np.median(costs)),
                best_so_far=best_cost,
                gains=dict(zip(objective.keys, objective.gains(best_z).tolist(), strict=True)),
                sigma_log_gain=float(STEP_SCALE * np.sqrt(np.mean(sigma**2))),
                elapsed_s=time.perf_counter() - start,
            )
        )
        if progress:
            progress(history[-1])
    return SearchResult(
        z=best_z,
        cost=best_cost,
        gains=dict(zip(objective.keys, objective.gains(best_z).tolist(), strict=True)),
        start_cost=start_cost,
        history=history,
        stopped=stopped,
        elapsed_s=time.perf_counter() - start,
    )
