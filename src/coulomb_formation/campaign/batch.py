"""One compiled batch of a campaign: B dispersed runs solved by one ``jit(vmap(...))``.

`plan_for` gives the `Plan` and its `BatchProgram` (cached per scenario and batch size); the
program takes the dispersed leaves of B runs and returns a `BatchSolution` on the host (model
states, the loops' `Outputs`, solver codes, end times and `FaultKind` codes, each with a leading
run axis). It is compiled once, by the first thread that calls it, and then run by any number of
threads at once, unless it calls jaxlib's LAPACK kernels (docs/errors.md#hung-campaign).
`compute_batch` is the unit of work sent to threads, processes or dask workers: a pure function
of (scenario, seed, batch size, batch index) that samples, solves and returns one `Batch` record
of numpy arrays.

On the fixed grid (``fixed``, ``exponential``) a run has no events: its faults are found at the
output samples (non-finite, or outside the fault limits). Each fixed-grid run carries a global
error estimate (`integrators.error_control`); a run whose estimate exceeds the scenario's
guarantee (``campaign.error_angle_rad``, ``error_length_m``) at a kept sample, or that became
non-finite, is re-solved by the safe integrator (`plan.SAFE_METHOD` at `plan.safe_solver`'s
rtol) in this same call, and the `Batch` records which integrator produced each run. ``adaptive``
and ``safe`` runs stop at their own faults (`simulation.solve`). Samples after a run's fault are
NaN.
"""

from __future__ import annotations

import functools
import re
import threading
import tomllib
import warnings
from collections.abc import Callable
from typing import Any, NamedTuple

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from coulomb_formation.campaign.plan import (
    FIXED_GRID,
    SAFE_LABEL,
    Plan,
    batch_size_for,
    flat_field,
    jacobian,
    rest_state,
    safe_solver,
)
from coulomb_formation.campaign.sampling import sample
from coulomb_formation.faults import FaultKind, fault_margins
from coulomb_formation.integrators.error_control import ACCEPT, error_measure
from coulomb_formation.integrators.etdrk4 import etdrk4_guarded_solve
from coulomb_formation.integrators.fixed import fixed_grid_solve, grid_steps
from coulomb_formation.models.conversions import reduced_to_cartesian
from coulomb_formation.scenario import Scenario, Solver, validate_scenario
from coulomb_formation.simulation import Outputs, integrate

STATUS_OK, STATUS_FAILED, STATUS_PENDING = "ok", "failed", "pending"

#: Runs re-solved per compiled call (a fixed size, so that one compilation serves a campaign).
RESOLVE_BATCH = 8


class BatchSolution(NamedTuple):
    """A solved batch, each array with a leading run axis (B).

    states: the model's states at the output times ((B, T, 8) reduced, (B, T, 3, 6) truth
    model), NaN after a run's fault; outputs: the loops' `Outputs` there (``realizable`` false
    after the fault); result: diffrax result code (0 on the fixed grid); steps: integrator
    steps; t_end: the run's end time, s; status: its `FaultKind` code (0 = completed); error:
    the largest global error estimate over the kept samples in units of the guarantee (NaN for
    an adaptive run); trusted: whether the run stands (else it is re-solved).
    """

    states: Any
    outputs: Outputs
    result: Any
    steps: Any
    t_end: Any
    status: Any
    error: Any
    trusted: Any


class Batch(NamedTuple):
    """Batch ``b`` of a campaign on the host: runs b*B ... b*B + B - 1 (padded past N).

    runs: (B,) run indices; values: {dispersed key: (B,) values}; solution: the
    `BatchSolution` (numpy); status: (B,) "ok" or "failed"; failure_reason: (B,) "" or
    ``KIND at t = T s`` (docs/errors.md); integrator: (B,) the integrator that produced each
    run (`Plan.label`, or `SAFE_LABEL` for a re-solved run); resolved: (B,) True where the
    fast integrator's run was replaced by the safe one.
    """

    runs: np.ndarray
    values: dict[str, np.ndarray]
    solution: BatchSolution
    status: np.ndarray
    failure_reason: np.ndarray
    integrator: np.ndarray
    resolved: np.ndarray


def _finite(ys):
    """(T,) True where every element of the state sample ys[i] is finite."""
    return jnp.all(jnp.isfinite(ys.reshape(ys.shape[0], -1)), axis=-1)


def _exponential_solve(plan: Plan, loop, y0, ts):
    """ETDRK4 states at ts and their global error estimate (`etdrk4_guarded_solve`), L the
    closed-loop Jacobian at the target at rest."""
    field, rest = flat_field(loop, y0.shape), rest_state(loop, cartesian=plan.cartesian)
    lin = jacobian(field, 0.0, rest.ravel())
    ys, eps = etdrk4_guarded_solve(field, lin, y0.ravel(), ts, plan.segments)
    return ys.reshape(-1, *y0.shape), eps.reshape(-1, *y0.shape)


def _first_failure(loop, ts, ys):
    """Index of the first sample that is non-finite or outside the run's fault limits
    (collision, escape, singularity: `faults.fault_margins`), len(ts) if none, and its
    `FaultKind` code (0 if none). The fixed grid has no events: faults are found at samples."""
    bad_value = ~_finite(ys)
    margins = jax.vmap(lambda y: fault_margins(loop, y))(ys)
    outside = jnp.any(margins <= 0, axis=-1) & ~bad_value
    bad = bad_value | outside
    first = jnp.where(jnp.any(bad), jnp.argmax(bad), ys.shape[0])
    at = jnp.minimum(first, ys.shape[0] - 1)
    kind_at = jnp.where(
        bad_value[at], FaultKind.NONFINITE, FaultKind.COLLISION + jnp.argmin(margins[at])
    )
    return first, jnp.where(jnp.any(bad), kind_at, FaultKind.COMPLETED).astype(jnp.int32)


def _make_batch_fn(plan: Plan, solver: Solver | None = None) -> BatchProgram:
    """The batch program of ``plan``; with ``solver``, that of the adaptive integrator with
    these settings (the re-solve of flagged runs). The safe integrator is the adaptive one with
    `plan.safe_solver`."""
    ts = jnp.asarray(plan.ts)
    cfg = plan.scenario.campaign
    if solver is None and plan.integrator == "safe":
        solver = safe_solver(plan.scenario)
    integrator = "adaptive" if solver is not None else plan.integrator
    solver, sample_s = solver or plan.scenario.solver, plan.scenario.controller.sample_s

    # Only the dispersed leaves vary across a batch; the others are closed over as constants so
    # that XLA folds them (vacuum Debye factors, k_c / m, gains...): measured 1.6x faster batches.
    constants = [jnp.asarray(leaf) for leaf in plan.leaves]

    def one(dispersed) -> BatchSolution:
        loop, x0 = plan.run_loop(dispersed, constants)
        y0 = reduced_to_cartesian(x0) if plan.cartesian else x0
        if integrator in FIXED_GRID:
            if integrator == "exponential":
                ys, eps = _exponential_solve(plan, loop, y0, plan.ts)
            else:
                ys, eps = fixed_grid_solve(loop, y0, ts, plan.segments, cfg.method)
            code = jnp.asarray(0)
            steps = jnp.asarray(grid_steps(plan.segments))
            first, kind = _first_failure(loop, ts, ys)
            t_end = ts[jnp.minimum(first, ts.shape[0] - 1)]
            measure = error_measure(
                ys, eps, cfg.error_angle_rad, cfg.error_length_m, cartesian=plan.cartesian
            )
            kept = jnp.arange(ts.shape[0]) < jnp.maximum(first, 1)  # the samples stored
            error = jnp.max(jnp.where(kept, measure, 0.0))
            trusted = (error <= ACCEPT[integrator]) & (kind != FaultKind.NONFINITE)
        else:  # the events of `solve` stop each run at its own fault (docs/errors.md)
            out = integrate(loop, y0, ts, solver, sample_s)
            ys, code, steps, kind, t_end = out.ys, out.result, out.steps, out.status, out.t_end
            first = jnp.sum(_finite(ys))
            error, trusted = jnp.asarray(jnp.nan), jnp.asarray(True)
        valid = jnp.arange(ts.shape[0]) < first
        ys = jnp.where(valid.reshape(-1, *[1] * (ys.ndim - 1)), ys, jnp.nan)
        outputs = loop.outputs(ts, ys)
        outputs = outputs._replace(realizable=outputs.realizable & valid)
        return BatchSolution(ys, outputs, code, steps, t_end, kind, error, trusted)

    return BatchProgram(jax.jit(jax.vmap(one)))


#: Custom-call targets of jaxlib's LAPACK kernels in compiled HLO (``lapack_dgesdd_ffi``, ...).
LAPACK_CALL = re.compile(r'custom_call_target="(lapack_[A-Za-z0-9_]+)"')


class BatchProgram:
    """A campaign's batch program: compiled once, on first use, by one thread (the others wait
    for it), then run by any number of threads; a call returns its results on the host.

    Batches are solved by several threads of one process at once (`executors.run_here`). That
    deadlocks a program calling jaxlib's batched LAPACK kernels (an SVD from ``jnp.linalg.pinv``,
    an LU from ``jnp.linalg.solve``, ... in a user's controller): with jaxlib 0.10 such a kernel
    splits its batch into pieces queued on XLA's intra-op thread pool and blocks the pool thread
    running it until they are done, so two executions reaching it at once on a pool of two
    threads wait for each other forever (docs/errors.md#hung-campaign). The compiled program is
    searched for those calls (`LAPACK_CALL`); if it has any, its executions run one at a time,
    with a warning, which leaves the pool free for the pieces.
    """

    def __init__(self, jitted: Any):
        self._jitted = jitted  # a jax.jit-wrapped function of one argument (a list of arrays)
        self._compiled: Callable | None = None
        self._compiling = threading.Lock()
        self._one_at_a_time: threading.Lock | None = None
        #: The jaxlib LAPACK kernels the compiled program calls (known after the first call).
        self.lapack_calls: tuple[str, ...] = ()

    def __call__(self, inputs: list[np.ndarray]) -> Any:
        compiled = self._compiled or self._compile(inputs)
        if self._one_at_a_time is None:
            return jax.device_get(compiled(inputs))
        with self._one_at_a_time:
            return jax.device_get(compiled(inputs))

    def _compile(self, inputs: list[np.ndarray]) -> Callable:
        with self._compiling:
            if self._compiled is None:
                compiled = self._jitted.lower(inputs).compile()
                self.lapack_calls = tuple(sorted(set(LAPACK_CALL.findall(compiled.as_text()))))
                if self.lapack_calls:
                    warnings.warn(
                        f"the campaign's batch program calls LAPACK ({', '.join(self.lapack_calls)}"
                        ": jnp.linalg in the controller?): its batches run one at a time, since "
                        "jaxlib's batched LAPACK kernels deadlock when two run at once "
                        "(docs/errors.md#hung-campaign)",
                        RuntimeWarning,
                        stacklevel=3,
                    )
                    self._one_at_a_time = threading.Lock()
                self._compiled = compiled
        return self._compiled


_PLANS = threading.Lock()


def _cached(scenario_toml: str, batch_size: int) -> tuple[Plan, BatchProgram]:
    # One plan and one program per (scenario, batch size), however many threads ask at once.
    with _PLANS:
        return _cached_plan(scenario_toml, batch_size)


@functools.lru_cache(maxsize=4)
def _cached_plan(scenario_toml: str, batch_size: int) -> tuple[Plan, BatchProgram]:
    plan = Plan(validate_scenario(tomllib.loads(scenario_toml)), batch_size)
    return plan, _make_batch_fn(plan)


@functools.lru_cache(maxsize=4)
def _resolve_program(scenario_toml: str, batch_size: int) -> BatchProgram:
    plan, _ = _cached_plan(scenario_toml, batch_size)
    return _make_batch_fn(plan, safe_solver(plan.scenario))


def _resolve(
    scenario_toml: str, plan: Plan, table: np.ndarray, flagged: np.ndarray, sol: BatchSolution
):
    """``sol`` with the rows ``flagged`` replaced by the safe adaptive integrator's runs of the
    same dispersed values (rows of ``table``), `RESOLVE_BATCH` at a time (the last chunk padded
    with copies of its last row). ``plan`` is that of ``scenario_toml`` (`_cached`)."""
    with _PLANS:
        program = _resolve_program(scenario_toml, plan.batch_size)
    out = jax.tree_util.tree_map(np.array, sol)  # writable copies
    for start in range(0, flagged.size, RESOLVE_BATCH):
        rows = flagged[start : start + RESOLVE_BATCH]
        padded = np.concatenate([rows, np.repeat(rows[-1:], RESOLVE_BATCH - rows.size)])
        again = program(plan.dispersed_inputs(table[padded]))

        def put(dst, src, rows=rows):
            dst[rows] = np.asarray(src)[: rows.size]

        jax.tree_util.tree_map(put, out, again)
    return out


def plan_for(
    scenario: Scenario, batch_size: int | None = None, runs: int | None = None
) -> tuple[Plan, BatchProgram]:
    """The campaign plan and its batch program (cached per scenario and batch size); the batch
    size is `plan.batch_size_for` of ``runs`` where neither it nor campaign.batch_size is given."""
    return _cached(scenario.to_toml(), batch_size_for(scenario, runs, batch_size))


def failure_reason(kind: int, t_end: float, code: int) -> str:
    """``KIND at t = T s`` (a `FaultKind` label, docs/errors.md), with diffrax's message for a
    solver failure; "" for a run that completed."""
    if kind == FaultKind.COMPLETED:
        return ""
    text = f"{FaultKind(kind).label} at t = {t_end:g} s"
    if kind in (FaultKind.MAX_STEPS, FaultKind.DT_MIN, FaultKind.SOLVER_ERROR):
        text += f" (solver: {diffrax.RESULTS._index_to_message[code].splitlines()[0]})"  # type: ignore[attr-defined]
    return text


def compute_batch(scenario_toml: str, seed: int, batch_size: int, batch: int) -> Batch:
    """Solve batch ``batch`` (runs batch*B ... batch*B + B - 1, padded past N): numpy arrays.

    A pure function of its arguments (the unit of work sent to dask workers).
    """
    plan, program = _cached(scenario_toml, batch_size)
    runs = np.arange(batch * batch_size, (batch + 1) * batch_size)
    values = sample(plan.scenario, seed, runs)
    table = plan.value_table(values, len(runs))
    solution: BatchSolution = program(plan.dispersed_inputs(table))
    labels = np.full(len(runs), plan.label, dtype=object)
    flagged = np.flatnonzero(~np.asarray(solution.trusted))
    if flagged.size:
        error = np.asarray(solution.error)  # the fast integrator's, kept for the store
        solution = _resolve(scenario_toml, plan, table, flagged, solution)._replace(error=error)
        labels[flagged] = SAFE_LABEL
    solution = solution._replace(steps=np.asarray(solution.steps, dtype=np.int64))
    failed = np.asarray(solution.status) != FaultKind.COMPLETED
    reasons = [
        failure_reason(int(kd), float(t), int(c))
        for kd, t, c in zip(solution.status, solution.t_end, solution.result, strict=True)
    ]
    resolved = np.zeros(len(runs), dtype=bool)
    resolved[flagged] = True
    return Batch(
        runs=runs,
        values=values,
        solution=solution,
        status=np.where(failed, STATUS_FAILED, STATUS_OK).astype(object),
        failure_reason=np.asarray(reasons, dtype=object),
        integrator=labels,
        resolved=resolved,
    )
