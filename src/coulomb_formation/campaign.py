"""Monte Carlo campaigns: dispersions, batched solves, a resumable zarr store, dask.

A campaign runs ``N`` dispersed copies of a scenario. Each ``[dispersions]`` entry of the scenario
names a numeric key by its dotted path and a distribution::

    [dispersions]
    "initial.l12"   = { dist = "uniform", low = 40.5, high = 41.5 }
    "initial.theta" = { dist = "normal", mean = 0.1, std = 0.01 }

Sampling is a pure function of (seed, run index, key): the value of key ``k`` for run ``i`` is
drawn from ``fold_in(fold_in(PRNGKey(seed), crc32(k)), i)``, so it does not depend on the batch
size, the number of workers, an interruption, or which other keys are dispersed.

Runs are solved in batches of fixed size ``B`` (the last one padded): the dispersed values replace
leaves of the `ClosedLoop` pytree and of x0, and one ``jax.jit(jax.vmap(...))`` compiled once per
campaign solves the batch. Keys whose value changes the program (solver, controller.name, ...)
cannot be dispersed. Three integrators (scenario ``[campaign]``):

* ``fixed`` (default): an explicit Runge-Kutta method of diffrax stepped on one time grid shared
  by all runs: ``start_dt_s`` (1 s) steps for the first ``start_s`` seconds (the boundary-layer
  transient), then ``dt_s`` (default: 90 % of the method's real-axis stability limit divided by
  the largest closed-loop Jacobian eigenvalue magnitude at the nominal and extreme dispersed
  scenarios). Every lane does the same work, so vmap wastes nothing.
* ``exponential`` (the `paper` scenario's choice): ETDRK4 (`exponential.etdrk4_solve`) on the
  same kind of grid: the closed-loop Jacobian L at the target at rest (on the sliding surface,
  where the boundary layer makes the loop stiff) is integrated exactly, the rest by four explicit
  stages; ``start_dt_s`` (2 s) steps for the first ``start_s`` seconds (where the law saturates
  and L does not hold), then ``dt_s`` (300 s). Valid while dF/dx stays close to L: checked about
  once an hour along each run (fault ``stiff`` otherwise: `_exponential_solve`).
* ``adaptive``: the scenario's ``[solver]`` (diffrax PID step control, `simulate.solve`) under
  vmap; lanes step in lockstep until the slowest finishes.

The truth model (``formation.model = "cartesian"``) is batched the same way, its three craft
placed from the dispersed ``[initial]`` state inside the batch.

benchmarks/montecarlo.py measures all three (README, "Monte Carlo").

The store (zarr v3, written with xarray) has dimensions ``run`` and ``time``, the variables of a
single run's result.nc with a leading ``run`` axis, one ``(run,)`` variable per dispersed key
named by its dotted path, ``status`` ("ok", "failed", "pending"), ``failure_reason`` and
``solver_steps``. It is written batch by batch (region writes); ``batch_done[b] = 1`` is written
after batch ``b``'s data, so an interrupted campaign resumes (`run_campaign(..., resume=True)`)
with no duplicate or missing runs: batches whose flag is unset are recomputed, and recomputing a
batch gives the same values.
"""

from __future__ import annotations

import functools
import math
import os
import time
import tomllib
import zlib
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

from coulomb_formation import __version__
from coulomb_formation.exponential import etdrk4_solve, remainder_stiffness
from coulomb_formation.faults import FaultKind, fault_margins
from coulomb_formation.models.conversions import reduced_to_cartesian
from coulomb_formation.scenario import (
    NormalDispersion,
    Scenario,
    ScenarioError,
    UniformDispersion,
    split_key,
    validate_scenario,
)
from coulomb_formation.simulate import (
    cartesian_dataset,
    cartesian_loop,
    cartesian_outputs,
    closed_loop,
    integrate,
    output_times,
    outputs,
    to_dataset,
)

FIXED_METHODS = {
    "bosh3": diffrax.Bosh3,
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "ralston": diffrax.Ralston,
    "heun": diffrax.Heun,
}

#: Integrators stepping on the shared fixed grid (`fixed_grid`).
FIXED_GRID = ("fixed", "exponential")

#: Default steps (s) of the fixed-grid integrators during and after the start (chosen by
#: benchmarks/montecarlo.py --solvers: final-state errors ~1e-9 rad against the 1e-6 required).
EXPONENTIAL_START_DT_S, EXPONENTIAL_DT_S = 2.0, 300.0
FIXED_START_DT_S = 1.0

#: Largest dt_s rho(dF/dx - L) accepted along an exponential run (measured: 0.005 for the paper
#: scenario, 40 for `keeping`, whose charge limits and moving reference change the Jacobian).
STIFF_REMAINDER_LIMIT = 0.5

#: Fraction of the explicit stability limit used by the default fixed step.
STABILITY_SAFETY = 0.9

STATUS_OK, STATUS_FAILED, STATUS_PENDING = "ok", "failed", "pending"


class CampaignError(ValueError):
    """A campaign that cannot run as asked (store mismatch, bad dispersion, ...)."""


# --- sampling ----------------------------------------------------------------------------------


def _key_id(key: str) -> int:
    return zlib.crc32(key.encode()) & 0x7FFFFFFF


def sample(scenario: Scenario, seed: int, runs) -> dict[str, np.ndarray]:
    """Dispersed values for the run indices ``runs``: {dotted key: float64 array}.

    Value of key k for run i: fold_in(fold_in(PRNGKey(seed), crc32(k)), i), then
    low + (high - low) U[0, 1) (uniform) or mean + std N(0, 1) (normal).
    """
    runs = jnp.asarray(np.asarray(runs, dtype=np.uint32))
    base = jax.random.PRNGKey(seed)
    out = {}
    for key, dist in scenario.dispersions.items():
        stream = jax.random.fold_in(base, _key_id(key))
        keys = jax.vmap(lambda i, s=stream: jax.random.fold_in(s, i))(runs)
        if isinstance(dist, UniformDispersion):
            u = jax.vmap(lambda k: jax.random.uniform(k, dtype=jnp.float64))(keys)
            values = dist.low + (dist.high - dist.low) * u
        else:
            assert isinstance(dist, NormalDispersion)
            z = jax.vmap(lambda k: jax.random.normal(k, dtype=jnp.float64))(keys)
            values = dist.mean + dist.std * z
        out[key] = np.asarray(values)
    return out


# --- the batch plan -----------------------------------------------------------------------------


def _with_value(scenario: Scenario, key: str, value: float) -> Scenario:
    data = tomllib.loads(scenario.to_toml())
    data.pop("dispersions", None)
    node = data
    parts = split_key(key)
    for part in parts[:-1]:
        node = node[part]
    node[parts[-1]] = value
    return validate_scenario(data)


def _partition(scenario: Scenario):
    """The (loop, reduced x0) pytree split into array leaves and the static rest; the truth
    model's craft are placed from x0 inside the batch (`reduced_to_cartesian`), so that
    ``initial.*`` keys can be dispersed on both models."""
    cartesian = scenario.formation.model == "cartesian"
    loop = cartesian_loop(scenario) if cartesian else closed_loop(scenario)
    x0 = jnp.asarray(scenario.initial.as_list())
    dyn, static = eqx.partition((loop, x0), eqx.is_array)
    leaves, treedef = jax.tree_util.tree_flatten(dyn)
    return [np.asarray(leaf) for leaf in leaves], treedef, static


def _probe_values(nominal: float) -> tuple[float, float]:
    if not math.isfinite(nominal):
        return 1234.5, 2345.25
    return 1.5 * nominal + 0.125 * (1 + abs(nominal)), 1.25 * nominal + 0.0625 * (1 + abs(nominal))


def _nominal_value(scenario: Scenario, key: str) -> float:
    node: Any = tomllib.loads(scenario.to_toml())
    for part in split_key(key):
        node = node[part]
    return float(node)


@dataclass(frozen=True)
class Target:
    """Where a dispersed key lands: flat positions in leaf ``leaf`` of the (loop, x0) pytree."""

    leaf: int
    positions: tuple[int, ...]


class Plan:
    """Everything that defines a campaign's compiled batch: fixed for the whole campaign."""

    def __init__(self, scenario: Scenario, batch_size: int | None = None):
        self.cartesian = scenario.formation.model == "cartesian"
        if self.cartesian and scenario.craft:
            raise ScenarioError(
                "craft: campaigns batch the truth model of three craft placed from [initial], "
                "not [[craft]] tables"
            )
        self.scenario = scenario
        self.batch_size = int(batch_size or scenario.campaign.batch_size)
        self.keys = list(scenario.dispersions)
        self.ts = output_times(scenario.duration_h * 3600.0, scenario.output_dt_s)
        self.leaves, self.treedef, self.static = _partition(scenario)
        self.targets = [self._locate(key) for key in self.keys]
        cfg = scenario.campaign
        self.integrator = cfg.integrator
        self.dt_s: float | None = None
        self.segments: tuple[tuple[int, ...], ...] = ()
        if cfg.integrator in FIXED_GRID:
            if scenario.controller.sample_s:
                raise ScenarioError(
                    "controller.sample_s: a sampled controller needs campaign.integrator = "
                    '"adaptive" (the fixed grid integrates the continuous law)'
                )
            exponential = cfg.integrator == "exponential"
            if cfg.dt_s is not None:
                self.dt_s = cfg.dt_s
            elif exponential:
                self.dt_s = min(scenario.output_dt_s, EXPONENTIAL_DT_S)
            else:
                self.dt_s = self._stable_step()
            start_dt = cfg.start_dt_s or (
                EXPONENTIAL_START_DT_S if exponential else FIXED_START_DT_S
            )
            self.segments = fixed_grid(self.ts, cfg.start_s, start_dt, self.dt_s)
        #: Output samples where the exponential integrator's assumption is checked: about one
        #: per hour after the start (`_exponential_solve`).
        self.stiffness_checks: tuple[int, ...] = ()
        if cfg.integrator == "exponential":
            after = np.flatnonzero(self.ts >= cfg.start_s)
            every = max(1, round(3600.0 / scenario.output_dt_s))
            self.stiffness_checks = tuple(int(i) for i in after[::every])

    def _locate(self, key: str) -> list[Target]:
        nominal = _nominal_value(self.scenario, key)
        found: list[Target] | None = None
        for probe in _probe_values(nominal):
            try:
                leaves, treedef, static = _partition(_with_value(self.scenario, key, probe))
            except ScenarioError as exc:
                raise ScenarioError(f"dispersions.{key}: cannot probe the key ({exc})") from None
            same_static = str(jax.tree_util.tree_structure(static)) == str(
                jax.tree_util.tree_structure(self.static)
            ) and all(
                a is b or a == b
                for a, b in zip(
                    jax.tree_util.tree_leaves(static),
                    jax.tree_util.tree_leaves(self.static),
                    strict=True,
                )
            )
            if treedef != self.treedef or not same_static:
                raise ScenarioError(
                    f"dispersions.{key}: cannot be dispersed (it changes the compiled program)"
                )
            targets = []
            for i, (new, old) in enumerate(zip(leaves, self.leaves, strict=True)):
                changed = np.flatnonzero(
                    ~(
                        (new.ravel() == old.ravel())
                        | (np.isnan(new.ravel()) & np.isnan(old.ravel()))
                    )
                )
                if changed.size:
                    if not np.all(new.ravel()[changed] == probe):
                        raise ScenarioError(
                            f"dispersions.{key}: cannot be dispersed (the model does not use its "
                            "value directly)"
                        )
                    targets.append(Target(i, tuple(int(c) for c in changed)))
            if found is not None and found != targets:
                raise ScenarioError(f"dispersions.{key}: cannot be dispersed (inconsistent use)")
            found = targets
        if not found:
            raise ScenarioError(f"dispersions.{key}: the model does not use this key")
        return found

    def _stable_step(self) -> float:
        """90 % of the method's stability limit over the largest |eigenvalue| found."""
        method = FIXED_METHODS[self.scenario.campaign.method]()
        limit = stability_limit(method.tableau)
        rho = float(np.nanmax(spectral_radius(self, self._extreme_values())))
        if not rho > 0:
            rho = 1.0 / self.scenario.output_dt_s
        return min(self.scenario.output_dt_s, STABILITY_SAFETY * limit / rho)

    def _extreme_values(self) -> np.ndarray:
        """Rows of dispersed values: the nominal, then each key at its low and high end."""
        nominal = [_nominal_value(self.scenario, k) for k in self.keys]
        rows = [nominal]
        for i, dist in enumerate(self.scenario.dispersions.values()):
            if isinstance(dist, UniformDispersion):
                ends = (dist.low, dist.high)
            else:
                ends = (dist.mean - 4 * dist.std, dist.mean + 4 * dist.std)
            for value in ends:
                rows.append([value if j == i else v for j, v in enumerate(nominal)])
        return np.asarray(rows, dtype=float).reshape(len(rows), len(self.keys))

    @property
    def varying_leaves(self) -> list[int]:
        """Indices of the leaves that dispersed keys write into."""
        return sorted({t.leaf for targets in self.targets for t in targets})

    def dispersed_inputs(self, values: np.ndarray) -> list[np.ndarray]:
        """The varying leaves for a batch, (B, ...) each (see `batch_inputs`)."""
        full = self.batch_inputs(values)
        return [full[i] for i in self.varying_leaves]

    def batch_inputs(self, values: np.ndarray) -> list[np.ndarray]:
        """The dynamic leaves for a batch, (B, ...) each, with the dispersed values put in."""
        b = values.shape[0]
        out = [np.broadcast_to(leaf, (b, *leaf.shape)).copy() for leaf in self.leaves]
        for k, targets in enumerate(self.targets):
            for t in targets:
                flat = out[t.leaf].reshape(b, -1)
                flat[:, list(t.positions)] = values[:, k : k + 1]
        return out

    def fingerprint(self) -> dict[str, Any]:
        """What a resumed campaign must match."""
        return {
            "scenario_toml": self.scenario.to_toml(),
            "batch_size": self.batch_size,
            "integrator": self.integrator,
            "dt_s": float(self.dt_s) if self.dt_s is not None else "adaptive",
        }


# --- integrators --------------------------------------------------------------------------------


def stability_limit(tableau) -> float:
    """Largest x with |R(-y)| <= 1 for all y in [0, x]: R(z) = 1 + z b^T (I - z A)^-1 1."""
    s = len(tableau.b_sol)
    a = np.zeros((s, s))
    for i, row in enumerate(tableau.a_lower):
        a[i + 1, : len(row)] = row
    b = np.asarray(tableau.b_sol)
    ys = np.linspace(0.0, 20.0, 20001)
    r = np.array([1 - y * b @ np.linalg.solve(np.eye(s) + y * a, np.ones(s)) for y in ys])
    bad = np.flatnonzero(np.abs(r) > 1 + 1e-12)
    return float(ys[bad[0] - 1]) if bad.size else float(ys[-1])


def at_rest(loop) -> jax.Array:
    """The target at rest: on the sliding surface s = 0, where the boundary layer is stiffest."""
    return jnp.concatenate([loop.context.target, jnp.zeros(4)])


def spectral_radius(plan: Plan, values: np.ndarray) -> np.ndarray:
    """max |eig(dF/dx)| of the closed loop for each row of dispersed ``values``, at x0 and at
    the target at rest (on the sliding surface s = 0, where the boundary layer is stiffest)."""

    def one(leaves):
        loop, x0 = eqx.combine(jax.tree_util.tree_unflatten(plan.treedef, leaves), plan.static)
        y0 = reduced_to_cartesian(x0) if plan.cartesian else x0
        field = _flat_field(loop, y0.shape)
        rest = _rest_state(loop, plan.cartesian)
        return jnp.stack([_jacobian(field, 0.0, y0.ravel()), _jacobian(field, 0.0, rest.ravel())])

    jacs = np.asarray(jax.jit(jax.vmap(one))(plan.batch_inputs(values)))
    jacs = jacs.reshape(-1, jacs.shape[-1], jacs.shape[-1])
    ok = np.all(np.isfinite(jacs), axis=(1, 2))
    return np.abs(np.linalg.eigvals(jacs[ok])).max(axis=1) if ok.any() else np.array([np.nan])


def fixed_grid(ts: np.ndarray, start_s: float, start_dt_s: float, dt_s: float):
    """Segments (first interval, intervals, substeps) of the fixed grid between output times.

    Each output interval [t_i, t_i+1] is cut into k_i = ceil((t_i+1 - t_i) / h) equal steps,
    h = start_dt_s while t_i < start_s, else dt_s; equal consecutive intervals form a segment.
    """
    segs: list[list[int]] = []
    for i in range(len(ts) - 1):
        width = ts[i + 1] - ts[i]
        h = start_dt_s if ts[i] < start_s else dt_s
        k = max(1, math.ceil(width / h - 1e-9))
        if segs and segs[-1][2] == k and math.isclose(ts[segs[-1][0] + 1] - ts[segs[-1][0]], width):
            segs[-1][1] += 1
        else:
            segs.append([i, 1, k])
    return tuple(tuple(s) for s in segs)


def fixed_grid_solve(loop, x0, ts, segments, method: str):
    """States at ``ts`` from explicit RK steps of diffrax's ``method`` on the fixed grid."""
    solver = FIXED_METHODS[method]()
    term = diffrax.ODETerm(loop)
    ts = jnp.asarray(ts)
    state = solver.init(term, ts[0], ts[1], x0, None)
    carry = (x0, state)
    out = [x0[None]]
    for first, n, k in segments:
        starts = ts[first : first + n]
        ends = ts[first + 1 : first + n + 1]

        def interval(c, t01, k=k):
            t0, t1 = t01
            h = (t1 - t0) / k

            def step(j, c):
                y, st = c
                ta = t0 + j * h
                tb = jnp.where(j == k - 1, t1, ta + h)
                y, _, _, st, _ = solver.step(term, ta, tb, y, None, st, False)
                return y, st

            c = jax.lax.fori_loop(0, k, step, c)
            return c, c[0]

        carry, ys = jax.lax.scan(interval, carry, (starts, ends))
        out.append(ys)
    return jnp.concatenate(out)


def _finite(ys):
    """(T,) True where every element of the state sample ys[i] is finite."""
    return jnp.all(jnp.isfinite(ys.reshape(ys.shape[0], -1)), axis=-1)


def _flat_field(loop, shape):
    """dx/dt of ``loop`` on the flattened state (ETDRK4 works with vectors)."""
    return lambda t, v: loop(t, v.reshape(shape)).ravel()


def _rest_state(loop, cartesian: bool) -> jax.Array:
    """The target at rest, as the model's state (three craft on the target line if Cartesian)."""
    rest = at_rest(loop)
    return reduced_to_cartesian(rest) if cartesian else rest


def _exponential_solve(plan: Plan, loop, y0, ts):
    """ETDRK4 states at ts, and the first sample after the last good check if an hourly check
    (after ``start_s``) finds dt_s rho(dF/dx - L) > `STIFF_REMAINDER_LIMIT` (len(ts) if none):
    the explicit part is stiff there and the states from then on are not trusted
    (`exponential.remainder_stiffness`)."""
    field, rest = _flat_field(loop, y0.shape), _rest_state(loop, plan.cartesian)
    lin = _jacobian(field, 0.0, rest.ravel())
    ys = etdrk4_solve(field, lin, y0.ravel(), ts, plan.segments).reshape(-1, *y0.shape)
    if not plan.stiffness_checks:
        return ys, jnp.asarray(ts.shape[0])
    checks = jnp.asarray(plan.stiffness_checks)
    rho = jax.vmap(lambda t, y: remainder_stiffness(_jacobian(field, t, y), lin))(
        ts[checks], ys[checks].reshape(len(plan.stiffness_checks), -1)
    )
    bad = ~(float(plan.dt_s or 0.0) * rho <= STIFF_REMAINDER_LIMIT)  # NaN counts as bad
    j = jnp.argmax(bad)
    since = jnp.where(j > 0, checks[jnp.maximum(j - 1, 0)] + 1, checks[0])  # last good check
    return ys, jnp.where(jnp.any(bad), since, ts.shape[0])


def _jacobian(field, t, y):
    """dF/dx of the flattened field at (t, y)."""
    return jax.jacfwd(lambda v: field(t, v))(y)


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


def _make_batch_fn(plan: Plan):
    ts = jnp.asarray(plan.ts)
    method = plan.scenario.campaign.method
    static, treedef = plan.static, plan.treedef

    # Only the dispersed leaves vary across a batch; the others are closed over as constants so
    # that XLA folds them (vacuum Debye factors, k_c / m, gains...): measured 1.6x faster batches.
    varying = plan.varying_leaves
    constants = [jnp.asarray(leaf) for leaf in plan.leaves]

    def one(dispersed):
        leaves = list(constants)
        for i, value in zip(varying, dispersed, strict=True):
            leaves[i] = value
        loop, x0 = eqx.combine(jax.tree_util.tree_unflatten(treedef, leaves), static)
        y0 = reduced_to_cartesian(x0) if plan.cartesian else x0
        if plan.integrator in FIXED_GRID:
            if plan.integrator == "exponential":
                ys, stiff_at = _exponential_solve(plan, loop, y0, ts)
            else:
                ys = fixed_grid_solve(loop, y0, ts, plan.segments, method)
            code = jnp.asarray(0)
            steps = jnp.asarray(sum(n * k for _, n, k in plan.segments))
            first, kind = _first_failure(loop, ts, ys)
            if plan.integrator == "exponential":
                stiff = stiff_at < first
                first = jnp.minimum(first, stiff_at)
                kind = jnp.where(stiff, FaultKind.STIFF, kind).astype(jnp.int32)
            t_end = ts[jnp.minimum(first, ts.shape[0] - 1)]
        else:  # the events of `solve` stop each run at its own fault (docs/errors.md)
            out = integrate(loop, y0, ts, plan.scenario)
            ys, code, steps, kind, t_end = out.ys, out.result, out.steps, out.status, out.t_end
            first = jnp.sum(_finite(ys))
        valid = jnp.arange(ts.shape[0]) < first
        ys = jnp.where(valid.reshape(-1, *[1] * (ys.ndim - 1)), ys, jnp.nan)
        if plan.cartesian:
            q, (xs, u, forces, ok, offset) = cartesian_outputs(loop, ts, ys)
            truth = (ys, offset)
        else:
            xs, (u, forces, ok, q), truth = ys, outputs(loop, ts, ys), ()
        return xs, u, forces, ok & valid, q, code, steps, t_end, kind, truth

    return jax.jit(jax.vmap(one))


@functools.lru_cache(maxsize=4)
def _cached(scenario_toml: str, batch_size: int) -> tuple[Plan, Callable]:
    plan = Plan(validate_scenario(tomllib.loads(scenario_toml)), batch_size)
    return plan, _make_batch_fn(plan)


def plan_for(scenario: Scenario, batch_size: int | None = None) -> tuple[Plan, Callable]:
    """The campaign plan and its compiled batch function (cached per scenario and batch size)."""
    return _cached(scenario.to_toml(), int(batch_size or scenario.campaign.batch_size))


def _reason(kind: int, t_end: float, code: int) -> str:
    """``KIND at t = T s`` (a `FaultKind` label, docs/errors.md), with diffrax's message for a
    solver failure; "" for a run that completed."""
    if kind == FaultKind.COMPLETED:
        return ""
    text = f"{FaultKind(kind).label} at t = {t_end:g} s"
    if kind == FaultKind.STIFF:
        text += (
            ' (the exponential integrator does not fit this loop: campaign.integrator = "fixed")'
        )
    if kind in (FaultKind.MAX_STEPS, FaultKind.DT_MIN, FaultKind.SOLVER_ERROR):
        text += f" (solver: {diffrax.RESULTS._index_to_message[code].splitlines()[0]})"  # type: ignore[attr-defined]
    return text


def compute_batch(scenario_toml: str, seed: int, batch_size: int, batch: int) -> dict[str, Any]:
    """Solve batch ``batch`` (runs batch*B ... batch*B + B - 1, padded past N): numpy arrays.

    A pure function of its arguments (the unit of work sent to dask workers).
    """
    plan, fn = _cached(scenario_toml, batch_size)
    runs = np.arange(batch * batch_size, (batch + 1) * batch_size)
    values = sample(plan.scenario, seed, runs)
    table = (
        np.stack([values[k] for k in plan.keys], axis=1) if plan.keys else np.zeros((len(runs), 0))
    )
    result = jax.device_get(fn(plan.dispersed_inputs(table)))
    ys, u, forces, ok, q, code, steps, t_end, kind, truth = result
    failed = np.asarray(kind) != FaultKind.COMPLETED
    reasons = [
        _reason(int(kd), float(t), int(c)) for kd, t, c in zip(kind, t_end, code, strict=True)
    ]
    return {
        "runs": runs,
        "values": values,
        "ys": ys,
        "u": u,
        "forces": forces,
        "realizable": ok,
        "q": q,
        "truth": truth,
        "steps": np.asarray(steps, dtype=np.int64),
        "status": np.where(failed, STATUS_FAILED, STATUS_OK).astype(object),
        "failure_reason": np.asarray(reasons, dtype=object),
    }


# --- the store ----------------------------------------------------------------------------------

_RUN_VARS_EXTRA = ("status", "failure_reason", "solver_steps")


def _batch_dataset(plan: Plan, res: dict[str, Any], n_runs: int) -> xr.Dataset:
    keep = res["runs"] < n_runs
    reduced = [res[k][keep] for k in ("ys", "u", "forces", "realizable", "q")]
    if plan.cartesian:
        states, offset = (v[keep] for v in res["truth"])
        ds = cartesian_dataset(plan.scenario, plan.ts, states, reduced[-1],
                               (reduced[0], *reduced[1:4], offset))  # fmt: skip
    else:
        ds = to_dataset(plan.scenario, plan.ts, *reduced)
    ds.attrs = {}
    for key, values in res["values"].items():
        ds[key] = ("run", values[keep], {"long_name": f"dispersed value of {key}"})
    ds["status"] = (
        "run",
        res["status"][keep].astype(object),
        {"long_name": "ok, failed or pending"},
    )
    ds["failure_reason"] = ("run", res["failure_reason"][keep].astype(object))
    ds["solver_steps"] = ("run", res["steps"][keep])
    return ds.assign_coords(run=("run", res["runs"][keep]))


def _create_store(path: Path, plan: Plan, seed: int, n_runs: int) -> None:
    import dask.array as da

    b, n_t = plan.batch_size, len(plan.ts)
    n_batches = math.ceil(n_runs / b)
    # One batch computed symbolically gives names, dtypes and attributes without a solve.
    proto = {
        "runs": np.arange(1),
        "values": {k: np.zeros(1) for k in plan.keys},
        "ys": np.zeros((1, n_t, 8)),
        "u": np.zeros((1, n_t, 3)),
        "forces": np.zeros((1, n_t, 3)),
        "realizable": np.zeros((1, n_t), dtype=bool),
        "q": np.zeros((1, n_t, 3)),
        "truth": (np.zeros((1, n_t, 3, 6)), np.zeros((1, n_t))) if plan.cartesian else (),
        "steps": np.zeros(1, dtype=np.int64),
        "status": np.array([STATUS_PENDING], dtype=object),
        "failure_reason": np.array([""], dtype=object),
    }
    ds1 = _batch_dataset(plan, proto, 1)
    variables: dict[Any, Any] = {}
    encoding: dict[Any, Any] = {}
    for name, var in ds1.data_vars.items():
        shape = (n_runs, *var.shape[1:])
        chunks = (b, *var.shape[1:])
        if var.dtype == object:
            fill = STATUS_PENDING if name == "status" else ""
            data: Any = np.full(shape, fill, dtype=object)
        else:
            fill_value = False if var.dtype == bool else (-1 if var.dtype.kind == "i" else np.nan)
            data = da.full(shape, fill_value, dtype=var.dtype, chunks=chunks)
        variables[name] = (var.dims, data, var.attrs)
        encoding[name] = {"chunks": chunks}
    variables["batch_done"] = (
        "batch",
        da.zeros(n_batches, dtype="i1", chunks=1),
        {"long_name": "1 once the batch's runs are written (written after them)"},
    )
    encoding["batch_done"] = {"chunks": (1,)}
    ds = xr.Dataset(
        variables,
        coords={"run": ("run", np.arange(n_runs)), "time": ("time", plan.ts, {"units": "s"})},
    )
    ds.attrs.update(
        scenario=plan.scenario.name,
        model=plan.scenario.formation.model,
        controller=plan.scenario.controller.name,
        coulomb_formation_version=__version__,
        seed=int(seed),
        runs=int(n_runs),
        dispersed_keys=list(plan.keys),
        **plan.fingerprint(),
    )
    ds.to_zarr(path, mode="w-", compute=False, consolidated=False, encoding=encoding)


def _check_store(path: Path, plan: Plan, seed: int, n_runs: int) -> np.ndarray:
    ds = xr.open_zarr(path, consolidated=False)
    want = {"seed": int(seed), "runs": int(n_runs), **plan.fingerprint()}
    for key, value in want.items():
        have = ds.attrs.get(key)
        if have != value:
            what = "scenario" if key == "scenario_toml" else key
            raise CampaignError(
                f"{path}: cannot resume: the store was made with a different {what}"
                + ("" if key == "scenario_toml" else f" ({have} != {value})")
            )
    return np.asarray(ds["batch_done"].values)


def _write_batch(path: Path, plan: Plan, res: dict[str, Any], n_runs: int, batch: int) -> None:
    ds = _batch_dataset(plan, res, n_runs)
    start = batch * plan.batch_size
    region = {"run": slice(start, start + ds.sizes["run"])}
    fixed = [c for c in ("time", "craft", "axis") if c in ds.coords]  # written at creation
    ds.drop_vars(fixed).to_zarr(path, region=region, consolidated=False)
    flag = xr.Dataset({"batch_done": ("batch", np.ones(1, dtype="i1"))})
    flag.to_zarr(path, region={"batch": slice(batch, batch + 1)}, consolidated=False)


# --- running -------------------------------------------------------------------------------------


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
    seed: int = 0,
    batch_size: int | None = None,
    resume: bool = False,
    scheduler: str | None = None,
    on_batch: Callable[[Progress], None] | None = None,
    workers: int | None = None,
    threads: int | None = None,
) -> Path:
    """Run (or resume) a campaign of ``runs`` dispersed runs into the zarr ``store``.

    ``scheduler``: None runs the batches on this machine: in this process with ``threads``
    compute threads (default: one per CPU core; written in order), or with ``workers`` > 1 in
    that many spawned processes; a dask.distributed address
    (``tcp://host:port``) or a `distributed.Client` sends them to that cluster, and this process
    writes each batch as it comes back. ``on_batch`` is called after each batch is written
    (progress bars; an exception raised there stops the campaign, resumable).
    """
    if runs < 1:
        raise CampaignError("--runs must be at least 1")
    path = Path(store)
    plan, _ = plan_for(scenario, batch_size)
    created: Future | None = None
    n_batches = math.ceil(runs / plan.batch_size)
    if path.exists():
        if not resume:
            raise CampaignError(f"{path} exists: pass --resume to continue it, or remove it")
        done = _check_store(path, plan, seed, runs)
    else:
        # The store's metadata is written while the first batch compiles (joined before the
        # first write): about 1 s of the start-up of a campaign.
        creating = ThreadPoolExecutor(max_workers=1)
        created = creating.submit(_create_store, path, plan, seed, runs)
        creating.shutdown(wait=False)
        done = np.zeros(n_batches, dtype="i1")
    todo = [b for b in range(n_batches) if not done[b]]
    runs_done = int(
        sum(min(plan.batch_size, runs - b * plan.batch_size) for b in range(n_batches) if done[b])
    )
    toml = plan.scenario.to_toml()
    start = time.perf_counter()

    def finished(batch: int, res: dict[str, Any]) -> None:
        nonlocal runs_done
        if created is not None:
            created.result()
        _write_batch(path, plan, res, runs, batch)
        runs_done += int(np.sum(res["runs"] < runs))
        if on_batch is not None:
            on_batch(Progress(batch, runs_done, runs, time.perf_counter() - start))

    if scheduler is None and (workers or 1) > 1 and len(todo) > 1:
        _run_local_processes(workers or 1, toml, seed, plan.batch_size, todo,
                             finished)  # fmt: skip
    elif scheduler is None:
        _run_here(todo, lambda b: compute_batch(toml, seed, plan.batch_size, b), finished,
                  threads or os.cpu_count() or 1)  # fmt: skip
    else:
        _run_distributed(scheduler, toml, seed, plan.batch_size, todo, finished)
    return path


def _run_here(todo, compute, finished, threads: int = 1) -> None:
    """Batches computed by ``threads`` threads of this process and written by one writer thread
    in the order of ``todo``, so that batch b is written while later ones compute. XLA runs a
    batch on the thread that calls it and one program serves all threads: two threads solve 1.8x
    as many batches per second on this 2-core machine (measured). A failed write (or an
    exception from ``on_batch``) stops the campaign before any later batch is written."""
    with ThreadPoolExecutor(max_workers=threads) as pool, ThreadPoolExecutor(1) as writer:
        computing = deque(pool.submit(compute, b) for b in todo[:threads])
        queued = len(computing)
        writing = None
        for b in todo:
            res = computing.popleft().result()
            if queued < len(todo):
                computing.append(pool.submit(compute, todo[queued]))
                queued += 1
            if writing is not None:
                writing.result()
            writing = writer.submit(finished, b, res)
        if writing is not None:
            writing.result()


def _run_local_processes(workers: int, toml: str, seed: int, batch_size: int, todo, finished):
    """Batches in ``workers`` spawned processes (one XLA CPU program each uses one core).

    Each batch is a pure function of (scenario, seed, batch size, index), so the store is the
    same as with one process; this process writes each batch as it comes back.
    """
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        queue = list(todo)
        running: dict[Any, int] = {}
        try:
            while queue or running:
                while queue and len(running) < 2 * workers:
                    b = queue.pop(0)
                    running[pool.submit(compute_batch, toml, seed, batch_size, b)] = b
                ready, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in ready:
                    finished(running.pop(future), future.result())
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _run_distributed(scheduler, toml: str, seed: int, batch_size: int, todo, finished) -> None:
    from distributed import Client, as_completed

    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        tag = f"{zlib.crc32(toml.encode()):08x}-{seed}-{batch_size}"
        futures = {
            client.submit(
                compute_batch, toml, seed, batch_size, b, key=f"coulomb-batch-{tag}-{b}", retries=3
            ): b
            for b in todo
        }
        for future in as_completed(futures):
            finished(futures[future], future.result())
            future.release()
    finally:
        if client is not scheduler:
            client.close()


def open_campaign(store: str | Path) -> xr.Dataset:
    """The campaign store as a lazy xarray Dataset."""
    path = Path(store)
    if not path.exists():
        raise CampaignError(f"campaign store not found: {path}")
    return xr.open_zarr(path, consolidated=False)


def run_statuses(store: str | Path) -> np.ndarray:
    """Per-run status ("ok", "failed", "pending") of a store, read without dask (0.1 s instead
    of 0.9 s: the command's summary line)."""
    return xr.open_zarr(Path(store), consolidated=False, chunks=None)["status"].values


__all__ = [
    "CampaignError",
    "Plan",
    "Progress",
    "compute_batch",
    "open_campaign",
    "plan_for",
    "run_campaign",
    "run_statuses",
    "sample",
]
