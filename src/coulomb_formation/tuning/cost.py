"""The tuning cost of a closed loop and its exact gradient with respect to controller gains.

Discretise, then differentiate: the closed loop (reduced model or truth model, the scenario's
controller or a user's own registered one, its allocation and saturation included) is stepped on
the campaign's fixed grid (`campaign.Plan`: 1 s steps for the first start_s, then the explicit
method's stable step, Bosh3 by default) by `tuning.grid.rk_solve`, the cost is a quadrature of
the sampled states and charges, and JAX differentiates that whole program: forward mode by
default (`jax.jvp`, one tangent per gain, pushed with the primal: no tape), or reverse mode
(`jax.grad` with each step under `jax.checkpoint`). Measured in docs/tuning.md: forward mode is
the cheaper of the two for up to about a dozen gains.

The gradient is that of the discrete map on the fixed grid, exact to rounding: the grid does
not move with the gains (no adaptive step control whose decisions would not be differentiated).
Where the closed loop is continuous but not smooth (|s| in the boundary layer, the min-max
allocation changing its active candidate, the scaling to the charge limit) it is the gradient
almost everywhere of a piecewise-smooth cost. On the reduced model every member of the product
family gives the same length accelerations, so the allocation's switches between members do not
change the vector field at all; on the truth model they (and the stiffness modulation on
z z' > 0) change craft 2's transverse acceleration only, by jumps the derivative does not see.
docs/tuning.md measures the gradient against central differences on both models.

The cost (docs/tuning.md, "The cost"), with r = (theta/tol_theta, psi/tol_psi,
(l12 - l12_d)/tol_l, (l23 - l23_d)/tol_l) (errors from the scenario's target). By default
(``kind = "hinge"``) it asks for every error inside ``margin`` x its tolerance from t_s on and
for the libration amplitude A under A_late over the last t_late, with s(x) = softplus(beta x) /
beta a smooth hinge:

    J = int w(t) sum_k s(|r_k| / margin - 1)^2 dt / int w dt             (inside from t_s)
      + late int_{T - t_late}^{T} s(A / A_late - 1)^2 dt / t_late          (small theta at the end)
      + the effort and stiffness terms below

(continuous in the gains where the settle time itself jumps: a peak that crosses its tolerance
adds to J from zero). ``kind = "squared"`` is the earlier cost, with phi(r) = r^2 + worst r^p
(p even: the square for the mean error, the high power for the worst),

    J = int w(t) sum_k phi(r_k) dt / int w dt                              (hold the targets)
      + late int_{T - t_late}^{T} (A / A_late)^p dt / t_late               (end with a small theta)
      + rho int mean_i (q_i / q_max)^2 dt / T                              (charge effort)
      + stiffness max(0, dt rho(dF/dx) / (0.9 h_max) - 1)^2                (the grid stays stable)

with w(t) a smooth step from 0 at t_s - ramp to 1 at t_s (the targets are asked to hold from t_s
on, nothing before), A^2 = theta^2 + (theta' / 2W)^2 the out-of-plane libration amplitude, and
rho(dF/dx) the closed loop's largest |eigenvalue| at the target at rest (`stiffness_ratio`).
The sphere limits hold by construction (the allocation scales the charges to the limit); the
effort term is a small penalty that prefers lower potentials. The run terms are averaged over
the batch (``runs`` dispersed initial states, vmap).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pydantic

from coulomb_formation.campaign.plan import (
    STABILITY_SAFETY,
    Plan,
    flat_field,
    jacobian,
    rest_state,
)
from coulomb_formation.campaign.sampling import sample
from coulomb_formation.control import get_controller
from coulomb_formation.errors import UserError
from coulomb_formation.integrators.fixed import FIXED_METHODS, stability_limit
from coulomb_formation.models.conversions import reduced_to_cartesian
from coulomb_formation.scenario import ReducedState, Scenario
from coulomb_formation.simulation.assemble import assemble
from coulomb_formation.tuning.grid import rk_solve, step_times


class TuningError(UserError, ValueError):
    """A tuning problem that cannot be set up as asked (unknown key, bad dispersion, ...)."""


@dataclasses.dataclass(frozen=True)
class KeepingCost:
    """Weights and tolerances of the tuning cost (module docstring; docs/tuning.md).

    Tolerances are the keeping targets (0.02 rad, 0.01 rad, 0.5 m); ``settle_h`` the time from
    which they must hold (None: half the run, 48 h of `keeping`'s 96 = 0.75 x the default gains'
    64 h), reached by a smooth step over ``ramp_h`` (None: 1/16 of the run, 6 h);
    ``late_theta_rad`` the largest libration amplitude wanted over the last ``late_h`` hours
    (None: 1/16 of the run, 6 h; 2 % under the default gains' max |theta| there, 9.8e-3 rad);
    ``power`` the
    even exponent p of the worst-sample term, ``worst`` its weight (0: a plain quadratic cost);
    ``late`` the weight of the end-of-run theta term; ``effort`` the weight rho of the charge
    effort; ``stiffness`` the weight of the grid-stability penalty.
    """

    theta_tol_rad: float = 0.02
    psi_tol_rad: float = 0.01
    length_tol_m: float = 0.5
    settle_h: float | None = None
    ramp_h: float | None = None
    late_h: float | None = None
    late_theta_rad: float = 9.6e-3
    kind: str = "hinge"
    margin: float = 0.9
    sharpness: float = 50.0
    power: int = 8
    worst: float = 1.0
    late: float | None = None
    effort: float = 1e-2
    stiffness: float = 1e4

    def __post_init__(self):
        if self.kind not in COST_KINDS:
            raise TuningError(f"cost.kind: one of {', '.join(COST_KINDS)}, not {self.kind!r}")
        if self.power < 2 or self.power % 2:
            raise TuningError(f"cost.power: an even integer >= 2, not {self.power}")
        if not 0 < self.margin <= 1:
            raise TuningError(f"cost.margin: in (0, 1], not {self.margin}")
        if not self.sharpness > 0:
            raise TuningError(f"cost.sharpness: positive, not {self.sharpness}")

    def ramp_fraction(self) -> float:
        """The default ramp as a fraction of the run: 1/48 (2 h of 96) for the hinge, 1/16 (6 h)
        for the squared errors."""
        return 1 / 48 if self.kind == "hinge" else 1 / 16

    def late_weight(self) -> float:
        """``late``, by default 1 for the hinge and 10 for the squared errors."""
        if self.late is not None:
            return self.late
        return 1.0 if self.kind == "hinge" else 10.0


#: The cost's kinds (KeepingCost.kind; module docstring).
COST_KINDS = ("hinge", "squared")


def _forward_value_and_grad(f):
    """(f(x), grad f(x)) by forward mode: one tangent per gain, pushed with the primal."""

    def value_and_grad(x):
        basis = jnp.eye(x.shape[0], dtype=x.dtype)
        value, tangents = jax.vmap(lambda v: jax.jvp(f, (x,), (v,)), out_axes=(None, 0))(basis)
        return value, tangents

    return value_and_grad


#: |r| is sqrt(r^2 + HINGE_SMOOTHING^2) in the hinge (smooth at r = 0), and A is
#: sqrt(A^2 + (HINGE_SMOOTHING A_late)^2).
HINGE_SMOOTHING = 1e-3


def _hinge(x, sharpness):
    """softplus(beta x) / beta: x above 0, 0 below, ln 2 / beta at 0, smooth."""
    return jax.nn.softplus(sharpness * x) / sharpness


def _smoothstep(u):
    u = jnp.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def tunable_keys(scenario: Scenario) -> list[str]:
    """The controller's continuous settings (float fields of its settings model), less those
    marked ``json_schema_extra={"tunable": False}`` (formation-keeping's middle_switch_band)."""
    model = get_controller(scenario.controller.name).settings_model
    return [
        k
        for k, f in model.model_fields.items()
        if f.annotation is float and (f.json_schema_extra or {}).get("tunable", True)  # type: ignore[union-attr]
    ]


def _bound(model: type[pydantic.BaseModel], key: str, attrs: tuple[str, str], none: float):
    """The first of the pydantic constraints ``attrs`` set on a settings field, else ``none``."""
    for meta in model.model_fields[key].metadata:
        for attr in attrs:
            value = getattr(meta, attr, None)
            if value is not None:
                return float(value)
    return none


def lower_bound(model: type[pydantic.BaseModel], key: str) -> float:
    """The pydantic lower bound (gt or ge) of a settings field, 0 if it has none."""
    return _bound(model, key, ("gt", "ge"), 0.0)


def upper_bound(model: type[pydantic.BaseModel], key: str) -> float:
    """The pydantic upper bound (lt or le) of a settings field, inf if it has none."""
    return _bound(model, key, ("lt", "le"), float("inf"))


#: A setting of a two-sided range (``modulation_floor`` in [0, 1]) that sits on a bound starts
#: this fraction of its range inside when the default params take it (`TuningProblem`).
BOUND_OFFSET = 0.01


class TuningProblem:
    """The cost of ``scenario`` as a function of the controller gains ``params``, compiled once.

    ``runs`` initial states: the nominal one (runs = 1) or ``runs`` dispersed ones drawn from the
    scenario's ``[dispersions]`` of ``initial.*`` keys with ``seed`` (`campaign.sample`, the
    campaign's values for run indices 0 ... runs - 1). ``law`` overrides the registered law as
    in `simulation.assemble`. The grid is the campaign's fixed grid at the scenario's gains
    (`campaign.Plan`: ``[campaign]`` method, start_s, start_dt_s, dt_s) and does not change with
    the gains. The default ``params`` are the controller's continuous settings inside their
    range, and those of a two-sided range that sit on a bound (``modulation_floor = 0``),
    started `BOUND_OFFSET` of the range inside it (named in ``params``, such a setting is
    refused: start it inside with ``--set``).
    """

    def __init__(
        self,
        scenario: Scenario,
        params: Sequence[str] | None = None,
        runs: int = 1,
        seed: int = 0,
        law=None,
        cost: KeepingCost | None = None,
        output_dt_s: float | None = None,
        mode: str = "forward",
    ):
        self.cost_spec = cost or KeepingCost()
        if output_dt_s is not None:
            scenario = scenario.model_copy(update={"output_dt_s": float(output_dt_s)})
        self.scenario = scenario
        entry = get_controller(scenario.controller.name)
        self.settings_model = entry.settings_model
        known = tunable_keys(scenario)
        settings = scenario.controller_settings().model_dump()
        if params:
            self.keys = list(params)
        else:  # those inside their range, and those of a two-sided range started inside it
            self.keys = []
            for k in known:
                lo, hi = lower_bound(self.settings_model, k), upper_bound(self.settings_model, k)
                if np.isfinite(hi) and float(settings[k]) in (lo, hi):
                    # e.g. modulation_floor = 0 in [0, 1]: 1 % of the range inside
                    inward = BOUND_OFFSET * (hi - lo)
                    settings[k] = lo + inward if float(settings[k]) == lo else hi - inward
                if lo < float(settings[k]) < hi:
                    self.keys.append(k)
        for key in self.keys:
            if key not in known:
                raise TuningError(
                    f"params: {key!r} is not a continuous setting of controller "
                    f"{scenario.controller.name!r} (those are: {', '.join(known) or 'none'})"
                )
        self.lower = np.array([lower_bound(self.settings_model, k) for k in self.keys])
        self.upper = np.array([upper_bound(self.settings_model, k) for k in self.keys])
        self.initial_gains = np.array([float(settings[k]) for k in self.keys])
        for key, g, lo, hi in zip(
            self.keys, self.initial_gains, self.lower, self.upper, strict=True
        ):
            if not lo < g < hi:
                raise TuningError(
                    f"params: {key!r} starts at {g:g}, on a bound of its range ({lo:g}, {hi:g}), "
                    f"where the tuner's variables cannot move it: start inside, e.g. --set "
                    f"controller.{key}=..."
                )
        self.cartesian = scenario.formation.model == "cartesian"
        self.x0 = self._initial_states(runs, seed)
        plan = Plan(scenario.model_copy(update={"dispersions": {}}), batch_size=1)
        self.ts, self.segments, self.dt_s = plan.ts, plan.segments, plan.dt_s
        self.method = scenario.campaign.method
        self._steps = step_times(self.ts, self.segments)
        self.mode = mode
        self.loop = assemble(scenario, law).loop
        self.q_max = np.asarray(self.loop.context.charge_limit_C)
        self.stable_h_rho = STABILITY_SAFETY * stability_limit(FIXED_METHODS[self.method]().tableau)
        self._weights()
        self._cost = jax.jit(self._batch_cost)
        self._batch: Callable | None = None
        if mode == "reverse":
            self._value_and_grad = jax.jit(jax.value_and_grad(self._batch_cost))
        elif mode == "forward":
            self._value_and_grad = jax.jit(_forward_value_and_grad(self._batch_cost))
        else:
            raise TuningError(f"mode: 'reverse' or 'forward', not {mode!r}")

    # --- setup ----------------------------------------------------------------------------

    def _initial_states(self, runs: int, seed: int) -> np.ndarray:
        sc = self.scenario
        x0 = np.asarray(sc.initial.as_list(), dtype=float)
        if runs < 1:
            raise TuningError(f"runs: at least 1, not {runs}")
        if runs == 1:
            return x0[None]
        if not sc.dispersions:
            raise TuningError(
                f"runs: {runs} dispersed runs need a [dispersions] table (scenario {sc.name!r} "
                "has none)"
            )
        fields = list(ReducedState.model_fields)
        values = sample(sc, seed, np.arange(runs))
        out = np.repeat(x0[None], runs, axis=0)
        for key, v in values.items():
            section, _, name = key.partition(".")
            if section != "initial" or name not in fields:
                raise TuningError(
                    f"dispersions.{key}: tuning disperses the initial state only (initial.*)"
                )
            out[:, fields.index(name)] = v
        return out

    def _weights(self):
        c = self.cost_spec
        ts = np.asarray(self.ts, dtype=float)
        t_end = ts[-1]
        # trapezoid weights of the samples
        dt = np.diff(ts)
        trap = np.zeros_like(ts)
        trap[:-1] += dt / 2
        trap[1:] += dt / 2
        settle_s = 0.5 * t_end if c.settle_h is None else c.settle_h * 3600.0
        ramp_s = t_end * c.ramp_fraction() if c.ramp_h is None else c.ramp_h * 3600.0
        late_s = t_end / 16 if c.late_h is None else c.late_h * 3600.0
        w = np.asarray(_smoothstep((ts - (settle_s - ramp_s)) / ramp_s))
        if not (w * trap).sum() > 0:
            raise TuningError(
                f"cost.settle_h = {settle_s / 3600:g} h is not within the run ({t_end / 3600:g} h)"
            )
        self._w_track = w * trap / (w * trap).sum()
        late = ts >= t_end - late_s - 1e-6
        self._w_late = np.where(late, trap, 0.0)
        self._w_late = self._w_late / self._w_late.sum()
        self._w_effort = trap / t_end
        tol = np.array([c.theta_tol_rad, c.psi_tol_rad, c.length_tol_m, c.length_tol_m])
        self._tol = tol
        self._target = np.asarray(self.scenario.target.as_list(), dtype=float)
        self._mean_motion = float(self.scenario.orbit.mean_motion)

    # --- the compiled cost ----------------------------------------------------------------

    def gains_dict(self, gains) -> dict[str, float]:
        return {k: float(v) for k, v in zip(self.keys, np.asarray(gains), strict=True)}

    def with_gains(self, loop, gains):
        """``loop`` with the tuned settings replaced by ``gains`` (traced values welcome)."""
        settings = dict(loop.context.settings)
        for i, key in enumerate(self.keys):
            settings[key] = gains[i]
        return eqx.tree_at(lambda lp: lp.context.settings, loop, settings)

    def trajectory(self, gains, x0):
        """Samples at self.ts: reduced states (T, 8) and charges (T, 3) of one run."""
        loop = self.with_gains(self.loop, gains)
        y0 = reduced_to_cartesian(x0) if self.cartesian else x0
        ys = rk_solve(loop, y0, *self._steps, self.method, checkpoint=self.mode == "reverse")
        ts = jnp.asarray(self.ts)
        xs = jax.vmap(loop.observe)(ys)
        q = jax.vmap(loop.charges)(ts, ys)
        return xs, q

    def _run_cost(self, gains, x0):
        c = self.cost_spec
        xs, q = self.trajectory(gains, x0)
        r = (xs[:, :4] - self._target) / self._tol
        # the libration amplitude A^2 = theta^2 + (theta' / 2W)^2 (docs/formation-keeping.md):
        # as large as the worst |theta| of the cycle, theta's own samples are not
        amp_sq = xs[:, 0] ** 2 + (xs[:, 4] / (2 * self._mean_motion)) ** 2
        if c.kind == "hinge":
            excess = _hinge(jnp.sqrt(r**2 + HINGE_SMOOTHING**2) / c.margin - 1.0, c.sharpness)
            track = jnp.sum(self._w_track[:, None] * excess**2)
            # sqrt(A^2 + (1e-3 A_late)^2): smooth where A = 0 (theta held at 0: d sqrt = inf)
            amp = jnp.sqrt(amp_sq + (HINGE_SMOOTHING * c.late_theta_rad) ** 2)
            over = _hinge(amp / c.late_theta_rad - 1.0, c.sharpness)
            late = c.late_weight() * jnp.sum(self._w_late * over**2)
        else:
            phi = r**2 + c.worst * r**c.power
            track = jnp.sum(self._w_track[:, None] * phi)
            late = c.late_weight() * jnp.sum(
                self._w_late * (amp_sq / c.late_theta_rad**2) ** (c.power // 2)
            )
        if c.effort:  # charges are NaN where a products law is not realizable
            effort = c.effort * jnp.sum(self._w_effort * jnp.mean((q / self.q_max) ** 2, axis=1))
        else:
            effort = jnp.zeros(())
        return jnp.stack([track, late, effort])

    def stiffness_ratio(self, gains):
        """dt_s rho / (0.9 x the method's stability limit): rho the largest |eigenvalue| of the
        closed loop's Jacobian at the target at rest (the boundary layer's -xi/delta for the
        length loops); above 1 the fixed grid is no longer stable for these gains (the
        campaign's own choice of dt_s, `campaign.Plan`, uses the same bound)."""
        loop = self.with_gains(self.loop, gains)
        y = rest_state(loop, cartesian=self.cartesian)
        jac = jacobian(flat_field(loop, y.shape), 0.0, y.ravel())
        rho = jnp.max(jnp.abs(jnp.linalg.eigvals(jac)))
        return self.dt_s * rho / self.stable_h_rho

    def _batch_terms(self, gains):
        runs = jnp.mean(jax.vmap(self._run_cost, in_axes=(None, 0))(gains, self.x0), axis=0)
        excess = jnp.maximum(self.stiffness_ratio(gains) - 1.0, 0.0)
        return jnp.concatenate([runs, (self.cost_spec.stiffness * excess**2)[None]])

    def _batch_cost(self, gains):
        return jnp.sum(self._batch_terms(gains))

    def cost(self, gains) -> float:
        return float(self._cost(jnp.asarray(gains, dtype=float)))

    def batch_costs(self, gains) -> np.ndarray:
        """J at each row of ``gains`` (S, len(keys)), one vmapped program (compiled once per S);
        +inf where J is not finite (a run that fails)."""
        if self._batch is None:
            self._batch = jax.jit(jax.vmap(self._batch_cost))
        values = np.asarray(self._batch(jnp.asarray(gains, dtype=float)))
        return np.where(np.isfinite(values), values, np.inf)

    def terms(self, gains) -> np.ndarray:
        """(track, late, effort, stiffness) of the cost at ``gains``."""
        return np.asarray(jax.jit(self._batch_terms)(jnp.asarray(gains, dtype=float)))

    def cost_and_grad(self, gains) -> tuple[float, np.ndarray]:
        """J and dJ/dgains at ``gains`` (physical units, in the order of ``keys``)."""
        value, grad = self._value_and_grad(jnp.asarray(gains, dtype=float))
        return float(value), np.asarray(grad)


def cost_and_grad(
    scenario: Scenario,
    params: Sequence[str] | None = None,
    runs: int = 1,
    seed: int = 0,
    law=None,
    gains: dict[str, float] | None = None,
    cost: KeepingCost | None = None,
    mode: str = "forward",
) -> tuple[float, dict[str, float]]:
    """J and dJ/dg_k (per unit of each gain) at the scenario's gains (or ``gains``), for its
    registered controller (a user's own through `register_controller`) or ``law``.

    Builds and compiles a `TuningProblem`; keep one to evaluate many gains."""
    pb = TuningProblem(scenario, params, runs, seed, law=law, cost=cost, mode=mode)
    g = pb.initial_gains.copy()
    for key, value in (gains or {}).items():
        if key not in pb.keys:
            raise TuningError(f"gains: {key!r} is not one of the tuned params {pb.keys}")
        g[pb.keys.index(key)] = float(value)
    value, grad = pb.cost_and_grad(g)
    return value, dict(zip(pb.keys, grad.tolist(), strict=True))
