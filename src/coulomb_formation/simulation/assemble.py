"""From a scenario to what a run needs, built once: `assemble`.

    >>> from coulomb_formation.scenario import load_scenario
    >>> from coulomb_formation.simulation import assemble
    >>> a = assemble(load_scenario("paper"))
    >>> a.loop, a.x0, a.ts                      # the closed loop, its initial state, output times

The model (``formation.model``: the reduced `CollinearLoop` or the Cartesian `CartesianLoop`),
the control law and its context (the parameters the controller believes, the target, the
controller's settings, the disturbance, the charge limits), the fault limits and the output grid
come from the scenario here and nowhere else; `solve` integrates what this gives, `simulate`
runs it, campaigns batch it, analysis and reports read its parameters.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from coulomb_formation.control import ControlContext, get_controller
from coulomb_formation.faults import FaultLimits, craft_pairs
from coulomb_formation.models import cartesian, collinear
from coulomb_formation.models.actuation import make_actuation
from coulomb_formation.models.conversions import reduced_to_cartesian
from coulomb_formation.models.disturbance import NoDisturbance, PaperDisturbance
from coulomb_formation.physics.electrostatics import SphereLayout, sphere_layout
from coulomb_formation.physics.plasma import Environment
from coulomb_formation.scenario import Scenario, Solver, contact_distances_m
from coulomb_formation.scenario.schema import craft_spheres, sphere_radii_m
from coulomb_formation.simulation.loops import CartesianLoop, CollinearLoop


@dataclass(frozen=True)
class Assembly:
    """Everything a run of ``scenario`` needs (SI units).

    loop: the closed loop (`CollinearLoop` or `CartesianLoop`), with its fault limits; x0: the
    model's initial state ((8,) reduced, or (N, 6) Cartesian); initial_reduced: the ``[initial]``
    reduced state (8,) (on the truth model, the line the three craft are placed on); ts: output
    times, s; collinear_params: the reduced model's parameters (also what the controller
    believes); charge_limit_C: (N,) the largest |q| of each craft alone at
    formation.max_potential_V (inf: no limit; with potential actuation the law is told the
    formation's potential limit instead, `CartesianLoop.context_at`); solver, sample_s:
    the integrator settings and the controller's sampling period (0: continuous).
    """

    scenario: Scenario
    loop: CollinearLoop | CartesianLoop
    x0: jax.Array
    initial_reduced: jax.Array
    ts: np.ndarray
    collinear_params: collinear.CollinearParams
    charge_limit_C: np.ndarray
    solver: Solver
    sample_s: float

    @property
    def cartesian(self) -> bool:
        """True for the truth model (``formation.model = "cartesian"``)."""
        return isinstance(self.loop, CartesianLoop)

    @property
    def limits(self) -> FaultLimits:
        return self.loop.limits


def assemble(scenario: Scenario, law=None) -> Assembly:
    """The `Assembly` of ``scenario``; ``law`` (a products law ``law(t, x, ctx)``) replaces the
    registered controller's law."""
    entry = get_controller(scenario.controller.name)
    cartesian_model = scenario.formation.model == "cartesian"
    n = scenario.n_craft
    layout = scenario_layout(scenario)
    ctx = ControlContext(
        params=_collinear_params(scenario),
        target=jnp.asarray(scenario.target.as_list()),
        settings=_settings_arrays(scenario.controller_settings().model_dump()),
        disturbance=_disturbance(scenario),
        charge_limit_C=jnp.full(n, jnp.inf),  # derived by the loop (`ControlledLoop.context_at`)
    )
    initial = jnp.asarray(scenario.initial.as_list())
    common: dict[str, Any] = dict(
        context=ctx,
        disturbance=ctx.disturbance,
        law=law or entry.law,
        law_output=entry.output if law is None else "products",
        limits=fault_limits(scenario),
        environment=environment(scenario),
        max_potential_V=jnp.full(n, scenario.formation.max_potential_V),
        layout=layout,
    )
    loop: CollinearLoop | CartesianLoop
    if cartesian_model:
        params = _cartesian_params(scenario)
        if scenario.craft:
            x0 = jnp.asarray([c.position_m + c.velocity_mps for c in scenario.craft], dtype=float)
        else:  # three craft on the line of [initial], centre of mass at 0
            x0 = reduced_to_cartesian(initial)
        if n == 3:  # the law sees craft 2's offset from the line
            ctx = eqx.tree_at(
                lambda c: c.middle_offset, ctx, jnp.zeros(6), is_leaf=lambda v: v is None
            )
            common["context"] = ctx
        act = scenario.actuation
        realistic = (
            act.kind == "potential" or scenario.plasma is not None or not _centred_spheres(layout)
        )
        actuation = (
            make_actuation(
                act.kind,
                jnp.asarray(act.max_current(n)),
                jnp.full(n, scenario.formation.max_potential_V),
                act.loop_time_constant_s,
            )
            if realistic
            else None
        )
        point = act.kind == "charge" and _centred_spheres(layout)
        loop = CartesianLoop(params=params, actuation=actuation, point_charges=point, **common)
    else:
        loop, x0 = CollinearLoop(params=ctx.params, **common), initial
    return Assembly(
        scenario=scenario,
        loop=loop,
        x0=x0,
        initial_reduced=initial,
        ts=output_times(scenario.duration_h * 3600.0, scenario.output_dt_s),
        collinear_params=ctx.params,
        charge_limit_C=np.asarray(loop.charge_limits()),
        solver=scenario.solver,
        sample_s=scenario.controller.sample_s,
    )


def scenario_layout(scenario: Scenario) -> SphereLayout:
    """The spheres of every craft (`schema.craft_spheres`; one at each centre by default)."""
    return sphere_layout([spheres for _, spheres in craft_spheres(scenario)])


def _centred_spheres(layout: SphereLayout) -> bool:
    """One sphere per craft, at its centre: the point-charge truth model."""
    return layout.n_spheres == layout.n_craft and not np.any(np.asarray(layout.offsets_m))


def environment(scenario: Scenario) -> Environment | None:
    """The ``[plasma]`` table as the loops use it (None without one); its Debye length is the
    model's unless ``physics.debye_length_m`` is given (`Scenario.debye_from_plasma`)."""
    spec = scenario.plasma
    if spec is None:
        return None
    return Environment(
        plasma=spec.model(),
        sun_angle_rad=jnp.asarray(spec.sun_angle_rad),
        sunlight=spec.sunlight,
        debye=spec.debye if scenario.debye_from_plasma else None,
    )


def output_times(duration_s: float, output_dt_s: float) -> np.ndarray:
    """0, dt, 2 dt, ... and the end time exactly (the last sample is at ``duration_s``)."""
    n = int(np.floor(duration_s / output_dt_s + 1e-9))
    ts = np.arange(n + 1) * output_dt_s
    if duration_s - ts[-1] > 1e-9 * duration_s:
        ts = np.append(ts, duration_s)
    ts[-1] = duration_s
    return ts


def fault_limits(scenario: Scenario) -> FaultLimits:
    """The fault bounds of ``scenario``'s ``[limits]`` table and sphere radii, in SI (pairs in
    `faults.craft_pairs` order; no angle bound on the cartesian model, which has no tan theta)."""
    contact = contact_distances_m(scenario)
    theta = scenario.limits.max_abs_theta_deg if scenario.formation.model == "collinear" else 90
    return FaultLimits(
        contact_m=jnp.asarray([contact[p] for p in craft_pairs(scenario.n_craft)]),
        max_length_m=jnp.asarray(scenario.limits.max_length_m),
        max_abs_theta_rad=jnp.asarray(np.deg2rad(theta) if theta < 90 else np.inf),
    )


def _collinear_params(scenario: Scenario) -> collinear.CollinearParams:
    return collinear.CollinearParams(
        mean_motion=jnp.asarray(scenario.orbit.mean_motion),
        mass_kg=jnp.asarray(scenario.formation.mass_kg),
        coulomb_constant=jnp.asarray(scenario.physics.coulomb_constant),
        debye_length_m=jnp.asarray(scenario.physics.debye_length_m),
    )


def _cartesian_params(scenario: Scenario) -> cartesian.CartesianParams:
    """Truth-model parameters: per-craft masses and radii from [[craft]] or [formation] (the
    radius of a craft of several spheres: its largest, `schema.sphere_radii_m`)."""
    f = scenario.formation
    n = scenario.n_craft
    masses = [c.mass_kg or f.mass_kg for c in scenario.craft] or [f.mass_kg] * n
    radii = sphere_radii_m(scenario)
    return cartesian.make_params(
        jnp.asarray(masses),
        jnp.asarray(radii),
        mean_motion=scenario.orbit.mean_motion,
        coulomb_constant=scenario.physics.coulomb_constant,
        debye_length_m=scenario.physics.debye_length_m,
        gravity=f.gravity,
    )


def _disturbance(scenario: Scenario):
    spec = scenario.disturbance
    if spec.kind == "paper":
        return PaperDisturbance(
            a1=jnp.asarray(spec.a1),
            w1=jnp.asarray(spec.w1),
            a2=jnp.asarray(spec.a2),
            w2=jnp.asarray(spec.w2),
        )
    return NoDisturbance()


def _settings_arrays(settings: dict[str, Any]) -> dict[str, Any]:
    return {
        k: jnp.asarray(v, dtype=bool if isinstance(v, bool) else float)
        for k, v in settings.items()
        if isinstance(v, bool | int | float | list)
    }
