"""What a campaign compiles, fixed for the whole campaign: the `Plan`.

The closed loop and the reduced x0 of the nominal scenario (`simulation.assemble`) are split into
array leaves and a static rest (equinox partition); each dispersed key is located in the leaves
by probing (`Plan._locate`: the scenario with two other values of the key, and the leaves that
change to exactly them), so a batch only writes the dispersed values into copies of the nominal
leaves. Keys whose value changes the program (the static rest or the tree) cannot be dispersed.
The fixed-grid integrators' grid and step are chosen here too: ``dt_s`` of ``fixed`` is 90 % of
the method's stability limit (`integrators.fixed.stability_limit`) over the largest closed-loop
Jacobian eigenvalue at the nominal and extreme dispersed values (`spectral_radius`).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from coulomb_formation.campaign.sampling import sample
from coulomb_formation.integrators.fixed import (
    FIXED_METHODS,
    Segment,
    fixed_grid,
    stability_limit,
)
from coulomb_formation.models.conversions import reduced_to_cartesian
from coulomb_formation.scenario import (
    Scenario,
    ScenarioError,
    Solver,
    UniformDispersion,
    set_key,
    validate_scenario,
)
from coulomb_formation.simulation import Assembly, assemble

#: Integrators stepping on the shared fixed grid (`integrators.fixed.fixed_grid`).
FIXED_GRID = ("fixed", "exponential")

#: Default steps (s) of the fixed-grid integrators during and after the start (chosen by
#: benchmarks/montecarlo.py --solvers: final-state errors ~1e-9 rad against the 1e-6 required;
#: ETDRK4's start step 0.5 s so that its step-doubling estimate of the first minutes' samples
#: stays within the paper's 1e-6 m: 4.5e-6 m with 1 s steps at 60 s, the actual error 3.2e-7 m).
#: ETDRK4's fine start lasts 300 s: the saturated transient (the products' first minutes); 300
#: dispersed paper runs (README dispersions, outputs every 60 s) have the same largest estimate
#: (0.62 of the guarantee, at the 60 s sample) with 300 s as with 1200 s, while 120 s re-solves
#: half of them (estimate 1.7); measured in docs/benchmarks.md#guard-cost.
EXPONENTIAL_START_DT_S, EXPONENTIAL_START_S, EXPONENTIAL_DT_S = 0.5, 300.0, 300.0
EXPONENTIAL_RAMP = 0.2  # after the start, steps of at most 0.2 t
FIXED_START_DT_S, FIXED_START_S = 1.0, 1200.0

#: Fraction of the explicit stability limit used by the default fixed step.
STABILITY_SAFETY = 0.9


def choose_integrator(scenario: Scenario) -> str:
    """The integrator of ``campaign.integrator = "auto"``, chosen by measurement
    (docs/monte-carlo.md, "Batch integrators, chosen by measurement"):

    - "adaptive" for a sampled controller (the fixed grid integrates the continuous law);
    - "safe" (`SAFE_METHOD` at `safe_solver`'s rtol) for the truth model: over 96 h its closed
      loop carries Bosh3's local errors to 270x the guarantee at 96 h, 0.54x at 24 h (carried by
      the exact linearised step map, benchmarks/truth_integrators.py), so that no fixed grid
      at its stability limit meets the default guarantee (Bosh3 2.6x, Tsit5 6.1x over it on 8
      runs of 96 h), ETDRK4 with the Jacobian at rest diverges (the stiff directions turn with
      the line), and every fixed-grid run was re-solved anyway, after a wasted fast pass;
    - "exponential" (ETDRK4) for the reduced model under a law returning charge products (the
      paper's: inside the boundary layer its closed-loop Jacobian stays that at the target,
      which ETDRK4 integrates exactly);
    - "fixed" (Bosh3 at its stability limit, its error estimate carried by the linearised flow)
      otherwise: reduced-model laws whose Jacobian moves (charge limits, moving references:
      formation-keeping, smc-realizable), where it kept the speed of the unguarded grid with no
      run re-solved (1 000 reduced `keeping` runs of 96 h, benchmarks/keeping_campaign.py).

    A wrong choice costs time, not accuracy: the runs a fast integrator cannot do to the
    guarantee are re-solved by the safe one (`batch`)."""
    from coulomb_formation.control import get_controller

    if scenario.controller.sample_s:
        return "adaptive"
    if scenario.formation.model == "cartesian":
        return "safe"
    if get_controller(scenario.controller.name).output == "products":
        return "exponential"
    return "fixed"


#: The safe integrator: the one that re-solves the runs a fast integrator cannot do to the
#: guarantee, and the truth model's (`choose_integrator`): diffrax Dopri8 with PID step control.
SAFE_METHOD = "dopri8"
#: The store's name for the runs of the safe integrator (all of `"safe"`'s, and the re-solved
#: runs of the fast ones): distinct from "adaptive-dopri8", the scenario's own [solver] run
#: unchecked with `"adaptive"`.
SAFE_LABEL = f"safe-{SAFE_METHOD}"
#: Its rtol for a guarantee of 1e-6 rad and 1e-6 m (the paper's), scaled with the guarantee
#: (`safe_solver`): measured on 8 dispersed truth-model `keeping` runs of 96 h against Dopri8 at
#: rtol 1e-12 (benchmarks/truth_integrators.py), rtol 1e-8 (the default guarantee's, 1e-5 rad)
#: is 1.6e-7 rad and 4.0e-5 m off, 0.04 x the guarantee, and 1e-9 0.0034 x. (Before the
#: boundary layer of formation-keeping's out-of-plane switch, docs/formation-keeping.md
#: #sliding-mode, the chattering magnified local errors: 1e-8 was 1.9e-5 rad off, 1e-9
#: 1.6e-6 rad, and this was 1e-10.)
SAFE_RTOL_PER_MICRO = 1e-9


def safe_solver(scenario: Scenario) -> Solver:
    """The scenario's [solver] as the safe integrator uses it: `SAFE_METHOD`, rtol the smallest
    of the scenario's and `SAFE_RTOL_PER_MICRO` times the guarantee in units of 1e-6 (rad for
    ``campaign.error_angle_rad``, m for ``error_length_m``), atol at most 1e-2 of that."""
    cfg, solver = scenario.campaign, scenario.solver
    guarantee = min(cfg.error_angle_rad, cfg.error_length_m) / 1e-6
    rtol = min(solver.rtol, SAFE_RTOL_PER_MICRO * max(guarantee, 1e-3))
    return solver.model_copy(
        update={"method": SAFE_METHOD, "rtol": rtol, "atol": min(solver.atol, 1e-2 * rtol)}
    )


def with_value(scenario: Scenario, key: str, value: float) -> Scenario:
    """``scenario`` without dispersions and with the dotted ``key`` set to ``value``."""
    data = tomllib.loads(scenario.to_toml())
    data.pop("dispersions", None)
    set_key(data, key, value)
    return validate_scenario(data)


def _partition(a: Assembly):
    """The (loop, reduced x0) pytree split into array leaves and the static rest; the truth
    model's craft are placed from x0 inside the batch (`reduced_to_cartesian`), so that
    ``initial.*`` keys can be dispersed on both models. The leaves the loop derives from others
    (the plasma's Debye length, the charge limits: `ControlledLoop.without_derived`) are NaN:
    the batch derives them from the dispersed values."""
    dyn, static = eqx.partition((a.loop.without_derived(), a.initial_reduced), eqx.is_array)
    leaves, treedef = jax.tree_util.tree_flatten(dyn)
    return [np.asarray(leaf) for leaf in leaves], treedef, static


def _probe_values(nominal: float) -> tuple[float, float]:
    if not math.isfinite(nominal):
        return 1234.5, 2345.25
    return 1.5 * nominal + 0.125 * (1 + abs(nominal)), 1.25 * nominal + 0.0625 * (1 + abs(nominal))


@dataclass(frozen=True)
class LeafTarget:
    """Where a dispersed key lands: flat positions in leaf ``leaf`` of the (loop, x0) pytree."""

    leaf: int
    positions: tuple[int, ...]


#: The batch sizes a campaign chooses from when none is given (`batch_size_for`), largest first.
AUTO_BATCH_SIZES = (500, 250, 100)
#: ... the largest that gives at least this many batches (progress, and work for two threads).
MIN_BATCHES = 4


def batch_size_for(
    scenario: Scenario, runs: int | None = None, batch_size: int | None = None
) -> int:
    """Runs per batch: ``batch_size``, else ``campaign.batch_size``, else the largest of
    `AUTO_BATCH_SIZES` that splits ``runs`` into at least `MIN_BATCHES` batches, else the
    smallest (or ``runs``, if fewer: no padded runs); 500 when ``runs`` is not known.

    Why (docs/monte-carlo.md#batch-size-and-progress, benchmarks/batch_size.py): a batch of 500
    costs 4.8-5.1 ms of CPU per run against 6.2-6.8 ms for 100 (paper scenario, 24 h, warm), and
    compiling takes 11-13 s of CPU whatever the size; but one batch of 500 runs is one progress
    step after the compilation and leaves the second compute thread idle. So 10 000 runs go in
    batches of 500, 1 000 in 250 and 500 in 100 (5 progress steps).
    """
    if batch_size:
        return int(batch_size)
    if scenario.campaign.batch_size is not None:
        return int(scenario.campaign.batch_size)
    if runs is None:
        return AUTO_BATCH_SIZES[0]
    for size in AUTO_BATCH_SIZES:
        if math.ceil(runs / size) >= MIN_BATCHES:
            return size
    return min(int(runs), AUTO_BATCH_SIZES[-1])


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
        self.batch_size = batch_size_for(scenario, batch_size=batch_size)
        self.keys = list(scenario.dispersions)
        nominal = assemble(scenario)
        self.ts = nominal.ts
        self.leaves, self.treedef, self.static = _partition(nominal)
        self.targets = [self._locate(key) for key in self.keys]
        cfg = scenario.campaign
        self.integrator = (
            choose_integrator(scenario) if cfg.integrator == "auto" else cfg.integrator
        )
        self.dt_s: float | None = None
        self.segments: tuple[Segment, ...] = ()
        if self.integrator in FIXED_GRID:
            if scenario.controller.sample_s:
                raise ScenarioError(
                    "controller.sample_s: a sampled controller needs campaign.integrator = "
                    '"adaptive" (the fixed grid integrates the continuous law)'
                )
            exponential = self.integrator == "exponential"

            if cfg.dt_s is not None:
                self.dt_s = cfg.dt_s
            elif exponential:
                self.dt_s = min(scenario.output_dt_s, EXPONENTIAL_DT_S)
            else:
                self.dt_s = self._stable_step()
            start_dt = cfg.start_dt_s or (
                EXPONENTIAL_START_DT_S if exponential else FIXED_START_DT_S
            )
            start_s = cfg.start_s
            if start_s is None:
                start_s = EXPONENTIAL_START_S if exponential else FIXED_START_S
            ramp = EXPONENTIAL_RAMP if exponential and cfg.start_s is None else None
            self.segments = fixed_grid(self.ts, start_s, start_dt, self.dt_s, ramp)

    def _locate(self, key: str) -> list[LeafTarget]:
        nominal = float(self.scenario.value(key))
        found: list[LeafTarget] | None = None
        for probe in _probe_values(nominal):
            try:
                probed = assemble(with_value(self.scenario, key, probe))
                leaves, treedef, static = _partition(probed)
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
                    targets.append(LeafTarget(i, tuple(int(c) for c in changed)))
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
        nominal = [float(self.scenario.value(k)) for k in self.keys]
        rows = [nominal]
        for i, dist in enumerate(self.scenario.dispersions.values()):
            if isinstance(dist, UniformDispersion):
                ends = (dist.low, dist.high)
            else:
                ends = (dist.mean - 4 * dist.std, dist.mean + 4 * dist.std)
            for value in ends:
                rows.append([value if j == i else v for j, v in enumerate(nominal)])
        return np.asarray(rows, dtype=float).reshape(len(rows), len(self.keys))

    def run_loop(self, dispersed, constants=None):
        """(loop, reduced x0) of one run: the nominal leaves with the dispersed ones (the
        `varying_leaves`, in order) put in. ``constants``: the nominal leaves as jax arrays,
        made once outside the traced function so that XLA folds them (measured 1.6x faster
        batches than passing them in)."""
        leaves = list(self.leaves if constants is None else constants)
        for i, value in zip(self.varying_leaves, dispersed, strict=True):
            leaves[i] = value
        return eqx.combine(jax.tree_util.tree_unflatten(self.treedef, leaves), self.static)

    @property
    def varying_leaves(self) -> list[int]:
        """Indices of the leaves that dispersed keys write into."""
        return sorted({t.leaf for targets in self.targets for t in targets})

    def value_table(self, values: dict[str, np.ndarray], n_runs: int) -> np.ndarray:
        """(n_runs, len(keys)): the sampled ``values`` ({key: (n_runs,)}) in the order of `keys`,
        the table that `batch_inputs` and `dispersed_inputs` take."""
        if not self.keys:
            return np.zeros((n_runs, 0))
        return np.stack([values[k] for k in self.keys], axis=1)

    def sampled_inputs(self, seed: int, runs: np.ndarray) -> list[np.ndarray]:
        """The varying leaves of runs ``runs`` of the campaign of ``seed`` (`sampling.sample`,
        `value_table`, `dispersed_inputs`): what a batch program takes."""
        return self.dispersed_inputs(self.value_table(sample(self.scenario, seed, runs), len(runs)))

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

    @property
    def label(self) -> str:
        """The name the store gives the runs of this plan's integrator: "etdrk4", the fixed
        grid's method ("bosh3", ...), `SAFE_LABEL` for the safe integrator, or "adaptive-" and
        the scenario's [solver] method (its tolerances, not checked against the guarantee)."""
        if self.integrator == "exponential":
            return "etdrk4"
        if self.integrator == "fixed":
            return self.scenario.campaign.method
        if self.integrator == "safe":
            return SAFE_LABEL
        return f"adaptive-{self.scenario.solver.method}"

    def fingerprint(self) -> dict[str, Any]:
        """What a resumed campaign must match."""
        return {
            "scenario_toml": self.scenario.to_toml(),
            "batch_size": self.batch_size,
            "integrator": self.integrator,
            "dt_s": float(self.dt_s) if self.dt_s is not None else "adaptive",
        }


def at_rest(loop) -> jax.Array:
    """The target at rest: on the sliding surface s = 0, where the boundary layer is stiffest."""
    return jnp.concatenate([loop.context.target, jnp.zeros(4)])


def rest_state(loop, *, cartesian: bool) -> jax.Array:
    """The target at rest, as the model's state (three craft on the target line if Cartesian)."""
    rest = at_rest(loop)
    return reduced_to_cartesian(rest) if cartesian else rest


def flat_field(loop, shape):
    """dx/dt of ``loop`` on the flattened state (ETDRK4 and the Jacobians work with vectors)."""
    return lambda t, v: loop(t, v.reshape(shape)).ravel()


def jacobian(field, t, y):
    """dF/dx of the flattened field at (t, y)."""
    return jax.jacfwd(lambda v: field(t, v))(y)


def spectral_radius(plan: Plan, values: np.ndarray) -> np.ndarray:
    """max |eig(dF/dx)| of the closed loop for each row of dispersed ``values``, at x0 and at
    the target at rest (on the sliding surface s = 0, where the boundary layer is stiffest)."""

    def one(leaves):
        loop, x0 = eqx.combine(jax.tree_util.tree_unflatten(plan.treedef, leaves), plan.static)
        y0 = reduced_to_cartesian(x0) if plan.cartesian else x0
        field = flat_field(loop, y0.shape)
        rest = rest_state(loop, cartesian=plan.cartesian)
        return jnp.stack([jacobian(field, 0.0, y0.ravel()), jacobian(field, 0.0, rest.ravel())])

    jacs = np.asarray(jax.jit(jax.vmap(one))(plan.batch_inputs(values)))
    jacs = jacs.reshape(-1, jacs.shape[-1], jacs.shape[-1])
    ok = np.all(np.isfinite(jacs), axis=(1, 2))
    return np.abs(np.linalg.eigvals(jacs[ok])).max(axis=1) if ok.any() else np.array([np.nan])
