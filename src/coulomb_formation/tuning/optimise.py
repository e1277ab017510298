"""Gain tuning: L-BFGS (optax, zoom line search) on the log of the tuning cost, in log gains.

The variables are z_k = ln((g_k - g_lo,k) / (g0_k - g_lo,k)) / STEP_SCALE, with g0 the scenario's
gains and g_lo the lower bound of the setting (its pydantic gt / ge, 0 if none): every gain stays
above its bound (positive for the usual ones), and a unit step in z is a change of STEP_SCALE
(5 %) in log gain, the size of optax's first L-BFGS step. A setting with an upper bound g_hi too
(lt / le: ``modulation_floor`` in [0, 1]) takes the logistic g = g_lo + (g_hi - g_lo) /
(1 + r e^(-STEP_SCALE z)), r = (g_hi - g0) / (g0 - g_lo), which stays inside both.
The objective is ln(sum_m J_m) over the problems m (one per model: the reduced model and the
truth model share one set of gains): the cost spans many decades between a formation that
escapes and one that holds its targets, and the log keeps the line search's quadratic and cubic
models meaningful across them.

The cost and its gradient are compiled once per problem (`cost.TuningProblem`); the optimiser
(`optax.lbfgs`) is jitted once, and reaches them through `jax.pure_callback` under a
`jax.custom_vjp`, so the line search's `jax.value_and_grad` uses the problems' own
(forward- or reverse-mode) gradient and nothing is compiled twice.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from coulomb_formation import provenance
from coulomb_formation.results import atomic_write
from coulomb_formation.scenario import Scenario, validate_scenario
from coulomb_formation.tuning.cost import TuningError, TuningProblem

#: Size of a unit step of the optimiser's variables, in log gain (module docstring).
STEP_SCALE = 0.05


@dataclasses.dataclass
class Iteration:
    """One accepted L-BFGS step: the cost J (sum over the problems), |grad ln J| in the
    optimiser's variables, the wall time since the start, the cost evaluations so far."""

    iteration: int
    cost: float
    grad_norm: float
    elapsed_s: float
    evaluations: int
    gains: dict[str, float]
    costs: list[float]


@dataclasses.dataclass
class TuneResult:
    keys: list[str]
    initial_gains: dict[str, float]
    final_gains: dict[str, float]
    initial_cost: float
    final_cost: float
    history: list[Iteration]
    stopped: str
    elapsed_s: float

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class _Objective:
    """ln(sum_m J_m) and its gradient in the optimiser's variables z (module docstring)."""

    def __init__(self, problems: Sequence[TuningProblem]):
        self.problems = list(problems)
        first = self.problems[0]
        for pb in self.problems[1:]:
            if pb.keys != first.keys or not np.allclose(pb.initial_gains, first.initial_gains):
                raise TuningError("problems: the models must share the tuned keys and gains")
        self.keys = first.keys
        self.g0 = first.initial_gains
        self.lower = first.lower
        self.upper = first.upper
        self.bounded = np.isfinite(self.upper)
        # logistic variables of the gains with an upper bound: g = lo + (hi - lo) / (1 + r e^-sz)
        span = np.where(self.bounded, self.upper - self.lower, 1.0)
        self._span = span
        self._r0 = np.where(
            self.bounded, (span - (self.g0 - self.lower)) / (self.g0 - self.lower), 1.0
        )
        self.evaluations = 0
        self.last_costs: list[float] = []
        self.deadline = math.inf
        self.timed_out = False
        self.evaluated: list[tuple[np.ndarray, list[float]]] = []

    def costs_at(self, z) -> list[float]:
        """The per-problem costs of the evaluation at ``z`` (the nearest one evaluated)."""
        z = np.asarray(z, dtype=float)
        best = min(self.evaluated, key=lambda e: float(np.sum((e[0] - z) ** 2)))
        return list(best[1])

    def gains(self, z) -> np.ndarray:
        """g(z) (module docstring): lo + (g0 - lo) e^(s z), or the logistic between two bounds."""
        sz = STEP_SCALE * np.asarray(z, dtype=float)
        log_gain = self.lower + (self.g0 - self.lower) * np.exp(sz)
        logistic = self.lower + self._span / (1.0 + self._r0 * np.exp(-sz))
        return np.where(self.bounded, logistic, log_gain)

    def dgains_dz(self, g) -> np.ndarray:
        """dg/dz at the gains g = gains(z)."""
        lo = self.lower
        logistic = (g - lo) * (self.upper - g) / self._span
        return STEP_SCALE * np.where(self.bounded, logistic, g - lo)

    def __call__(self, z) -> tuple[float, np.ndarray]:
        g = self.gains(z)
        if time.perf_counter() > self.deadline:  # the line search then ends at once
            self.timed_out = True
            return math.inf, np.zeros_like(g)
        values, grads = zip(*(pb.cost_and_grad(g) for pb in self.problems), strict=True)
        self.evaluations += 1
        self.last_costs = [float(v) for v in values]
        self.evaluated.append((np.asarray(z, dtype=float).copy(), self.last_costs))
        total = float(sum(values))
        if not (math.isfinite(total) and total > 0):
            return math.inf, np.zeros_like(g)
        dj_dg = np.sum(grads, axis=0)
        dz = dj_dg * self.dgains_dz(g) / total
        if not np.all(np.isfinite(dz)):
            return math.inf, np.zeros_like(g)
        return math.log(total), dz


def _traceable(objective: _Objective) -> Callable:
    """objective as a JAX function with the problems' own gradient (pure_callback)."""

    def host(z):
        value, grad = objective(np.asarray(z))
        return np.asarray(value, dtype=np.float64), np.asarray(grad, dtype=np.float64)

    def both(z):
        shapes = (jax.ShapeDtypeStruct((), jnp.float64), jax.ShapeDtypeStruct(z.shape, jnp.float64))
        return jax.pure_callback(host, shapes, z)

    @jax.custom_vjp
    def f(z):
        return both(z)[0]

    def fwd(z):
        value, grad = both(z)
        return value, grad

    def bwd(grad, cotangent):
        return (cotangent * grad,)

    f.defvjp(fwd, bwd)
    return f


def tune(
    problems: Sequence[TuningProblem],
    iterations: int = 30,
    progress: Callable[[Iteration], None] | None = None,
    time_limit_s: float | None = None,
    grad_tol: float = 1e-4,
    memory_size: int = 10,
    max_linesearch_steps: int = 6,
    curv_rtol: float = math.inf,
    z0: np.ndarray | None = None,
) -> TuneResult:
    """Minimise ln(sum J) over the problems' gains by optax L-BFGS with a zoom line search.

    Stops after ``iterations`` accepted steps, when |grad| < ``grad_tol`` (in the optimiser's
    variables), when a line search finds no decrease from fresh L-BFGS memory (after a failed
    line search the memory is dropped once and the search repeated: where the cost is rough the
    curvature pairs mislead), or once ``time_limit_s`` is spent: from
    then on every cost evaluation returns +inf at once, so the current line search ends without
    a step and the last accepted gains are the result. ``progress`` is called after each
    iteration. ``curv_rtol`` is the zoom line search's curvature tolerance: inf (default) makes
    it a backtracking search from the L-BFGS step (sufficient decrease only), which never
    extrapolates beyond that step; measured on `keeping`, a search that also asks for the
    curvature condition (0.9) doubled the step into the region where the formation escapes
    (J ~ 1e39) and spent 7 to 13 evaluations per iteration. ``z0``: the optimiser's
    variables to start from (`search.search`'s best; default 0, the problems' initial gains).
    """
    objective = _Objective(problems)
    f = _traceable(objective)
    opt = optax.lbfgs(
        memory_size=memory_size,
        linesearch=optax.scale_by_zoom_linesearch(
            max_linesearch_steps=max_linesearch_steps,
            initial_guess_strategy="one",
            curv_rtol=curv_rtol,
        ),
    )
    update = jax.jit(functools.partial(opt.update, value_fn=f))
    start = time.perf_counter()
    z = jnp.zeros(len(objective.keys)) if z0 is None else jnp.asarray(z0, dtype=float)
    state = opt.init(z)
    value, grad = objective(np.asarray(z))  # always evaluated: the result's initial cost
    if time_limit_s is not None:
        objective.deadline = start + time_limit_s
    if not math.isfinite(value):
        raise TuningError(
            "the cost is not finite at the scenario's gains: the run fails there, or (with a "
            "charge effort weight) the law's products are not realizable"
        )
    initial_cost = math.exp(value)
    history = [_iteration(objective, 0, value, grad, z, start)]
    if progress:
        progress(history[-1])
    stopped = "iterations"
    k, fresh = 1, True
    while k <= iterations:
        updates, state = update(
            jnp.asarray(grad), state, z, value=jnp.asarray(value), grad=jnp.asarray(grad)
        )
        z_new = optax.apply_updates(z, updates)
        new_value = float(optax.tree.get(state, "value"))
        new_grad = np.asarray(optax.tree.get(state, "grad"))
        if not new_value < value:
            if objective.timed_out:
                stopped = "time limit"
                break
            if fresh:  # not even a steepest-descent step from fresh memory decreases the cost
                stopped = "no decrease along the line"
                break
            # the curvature pairs may be misleading where the cost is rough: forget them once
            state, fresh = opt.init(z), True
            continue
        fresh = False
        z, value, grad = z_new, new_value, new_grad
        history.append(_iteration(objective, k, value, grad, z, start))
        if progress:
            progress(history[-1])
        if np.linalg.norm(grad) < grad_tol:
            stopped = "gradient below tolerance"
            break
        if objective.timed_out or time.perf_counter() > objective.deadline:
            stopped = "time limit"
            break
        k += 1
    best = history[-1]
    return TuneResult(
        keys=list(objective.keys),
        initial_gains=history[0].gains,
        final_gains=best.gains,
        initial_cost=initial_cost,
        final_cost=best.cost,
        history=history,
        stopped=stopped,
        elapsed_s=time.perf_counter() - start,
    )


def _iteration(objective: _Objective, k, value, grad, z, start) -> Iteration:
    g = objective.gains(np.asarray(z))
    return Iteration(
        iteration=k,
        cost=math.exp(value),
        grad_norm=float(np.linalg.norm(grad)),
        elapsed_s=time.perf_counter() - start,
        evaluations=objective.evaluations,
        gains={key: float(v) for key, v in zip(objective.keys, g, strict=True)},
        costs=objective.costs_at(z),
    )


def progress_line(it: Iteration) -> str:
    """``iter   3  cost 1.234e+05  |grad| 2.1e+00  evals 5  elapsed 84 s``."""
    return (
        f"iter {it.iteration:3d}  cost {it.cost:.6g}  |grad| {it.grad_norm:.3g}  "
        f"evals {it.evaluations}  elapsed {it.elapsed_s:.0f} s"
    )


# --- outputs ------------------------------------------------------------------------------------


def tuned_scenario(scenario: Scenario, gains: dict[str, float]) -> Scenario:
    """``scenario`` with ``gains`` in its [controller] table, validated."""
    data = tomllib.loads(scenario.to_toml())
    data["controller"].update({k: float(v) for k, v in gains.items()})
    return validate_scenario(data)


def write_outputs(folder: Path, scenario: Scenario, result: TuneResult, info: dict) -> None:
    """DIR/tuned.toml (the complete scenario with the tuned gains, for `coulomb run`),
    DIR/tuning.json (per-iteration cost and gradient norm, initial and final gains and cost,
    ``info``, `provenance.record`) and DIR/tuning.png (convergence), each written atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    tuned = tuned_scenario(scenario, result.final_gains)
    text = tuned.to_toml()
    atomic_write(folder / "tuned.toml", lambda p: p.write_text(text))
    payload = {**info, **result.as_dict(), "provenance": provenance.record()}
    atomic_write(folder / "tuning.json", lambda p: p.write_text(json.dumps(payload, indent=2)))
    atomic_write(folder / "tuning.png", lambda p: _convergence_figure(result, p))


def _convergence_figure(result: TuneResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    its = [h.iteration for h in result.history]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
    axes[0].semilogy(its, [h.cost for h in result.history], "o-")
    axes[0].set(xlabel="iteration", ylabel="cost J", title="cost")
    axes[1].semilogy(its, [h.grad_norm for h in result.history], "o-")
    axes[1].set(xlabel="iteration", ylabel="|grad ln J|", title="gradient norm")
    for key in result.keys:
        g0 = result.initial_gains[key]
        axes[2].plot(its, [h.gains[key] / g0 for h in result.history], "o-", label=key)
    axes[2].set(xlabel="iteration", ylabel="gain / initial", title="gains")
    axes[2].legend(fontsize=7)
    fig.savefig(path, format="png", dpi=110)
    plt.close(fig)
