"""One run of a scenario: model + controller + disturbance -> integrator -> xarray.Dataset.

The closed loop x' = F(t, x) = [x_dot; f(x) + g(x) u(t, x) + d(t)] (paper Eq. 15) is integrated by
diffrax in one jitted call; outputs are the states at the scenario's output times, and the
commanded products, forces and charges evaluated from them afterwards.

    >>> from coulomb_formation.scenario import load_scenario
    >>> from coulomb_formation.simulate import simulate
    >>> ds = simulate(load_scenario("paper"))
"""

from __future__ import annotations

import time
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

from coulomb_formation import __version__
from coulomb_formation.control import ControlContext, get_controller
from coulomb_formation.control.allocation import (
    charges_from_products,
    is_realizable,
    products_from_charges,
)
from coulomb_formation.models import cartesian, collinear
from coulomb_formation.models.conversions import (
    cartesian_to_reduced,
    length_accelerations_to_craft,
    middle_craft_offset,
    reduced_to_cartesian,
)
from coulomb_formation.models.disturbance import NoDisturbance, PaperDisturbance
from coulomb_formation.physics.coulomb import coulomb_force, sphere_charge
from coulomb_formation.scenario import Scenario

SOLVERS = {
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "dopri8": diffrax.Dopri8,
    "kvaerno5": diffrax.Kvaerno5,
}


class ClosedLoop(eqx.Module):
    """The reduced model closed by a control law: everything the vector field needs.

    All numeric fields are pytree leaves, so a batch of closed loops (dispersed parameters,
    gains, targets) vmaps through the same compiled solve.
    """

    params: collinear.CollinearParams
    context: ControlContext
    disturbance: Any
    law: Any = eqx.field(static=True)
    law_output: str = eqx.field(static=True, default="products")

    def control(self, t, x):
        """The charge products (Q12, Q13, Q23) in C^2 commanded at (t, x)."""
        out = self.law(t, x, self.context)
        return products_from_charges(out) if self.law_output == "charges" else out

    def charges(self, t, x):
        """The craft charges (C): the law's own, or those realizing its products (NaN if none)."""
        out = self.law(t, x, self.context)
        return out if self.law_output == "charges" else charges_from_products(out)

    def command(self, t, x):
        """What the vector field needs from the controller: the products (C^2)."""
        return self.control(t, x)

    def __call__(self, t, x, args=None):
        """dx/dt; ``args``, when given, is a held command (zero-order hold, `solve_sampled`)."""
        u = self.command(t, x) if args is None else args
        return collinear.state_derivative(x, u, self.params, self.disturbance(t))


def model_params(scenario: Scenario) -> collinear.CollinearParams:
    return collinear.CollinearParams(
        mean_motion=jnp.asarray(scenario.orbit.mean_motion),
        mass_kg=jnp.asarray(scenario.formation.mass_kg),
        coulomb_constant=jnp.asarray(scenario.physics.coulomb_constant),
        debye_length_m=jnp.asarray(scenario.physics.debye_length_m),
    )


def disturbance_model(scenario: Scenario):
    spec = scenario.disturbance
    if spec.kind == "paper":
        return PaperDisturbance(
            a1=jnp.asarray(spec.a1),
            w1=jnp.asarray(spec.w1),
            a2=jnp.asarray(spec.a2),
            w2=jnp.asarray(spec.w2),
        )
    return NoDisturbance()


def charge_limit(scenario: Scenario) -> float:
    """Largest |q| (C) of each craft: its sphere at formation.max_potential_V (inf: no limit)."""
    f = scenario.formation
    return float(sphere_charge(f.max_potential_V, f.radius_m, scenario.physics.debye_length_m))


def _settings_arrays(settings: dict[str, Any]) -> dict[str, Any]:
    return {
        k: jnp.asarray(v, dtype=bool if isinstance(v, bool) else float)
        for k, v in settings.items()
        if isinstance(v, bool | int | float | list)
    }


def _control_context(scenario: Scenario) -> ControlContext:
    settings = scenario.controller_settings().model_dump()
    return ControlContext(
        params=model_params(scenario),
        target=jnp.asarray(scenario.target.as_list()),
        settings=_settings_arrays(settings),
        disturbance=disturbance_model(scenario),
        charge_limit_C=jnp.full(scenario.n_craft, charge_limit(scenario)),
    )


def closed_loop(scenario: Scenario, law=None) -> ClosedLoop:
    """The closed loop of ``scenario``; ``law`` overrides the registered controller's law."""
    entry = get_controller(scenario.controller.name)
    ctx = _control_context(scenario)
    return ClosedLoop(
        params=ctx.params,
        context=ctx,
        disturbance=ctx.disturbance,
        law=law or entry.law,
        law_output=entry.output if law is None else "products",
    )


class CartesianLoop(eqx.Module):
    """The Cartesian truth model (models/cartesian.py) closed by a control law.

    A products law (the registry's default) gets the reduced state computed from the three
    Cartesian states (models/conversions.py) and its products are turned into charges by
    `charges_from_products` (NaN where not realizable: a realizable allocation is the
    controller's job). A charges law (output="charges") gets the same reduced state when there are
    three craft, otherwise the (N, 6) Cartesian state. The reduced model's disturbance acts along
    the line (`length_accelerations_to_craft`).
    """

    params: cartesian.CartesianParams
    context: ControlContext
    disturbance: Any
    law: Any = eqx.field(static=True)
    law_output: str = eqx.field(static=True, default="products")

    def observe(self, y):
        """What the law sees: the reduced state of three craft, else the (N, 6) state."""
        return cartesian_to_reduced(y) if y.shape[0] == 3 else y

    def law_value(self, t, y):
        """What the law returns: charges (N,) in C or products (3,) in C^2."""
        return self.law(t, self.observe(y), self.context)

    def charges(self, t, y):
        """The craft charges (C) applied at (t, y)."""
        c = self.law_value(t, y)
        return c if self.law_output == "charges" else charges_from_products(c)

    def command(self, t, y):
        """What the vector field needs from the controller: the charges (`solve_sampled`)."""
        return self.charges(t, y)

    def __call__(self, t, y, args=None):
        """dy/dt; ``args``, when given, is a held command (zero-order hold)."""
        q = self.command(t, y) if args is None else args
        dy = cartesian.state_derivative(y, q, self.params)
        if y.shape[0] == 3:
            dy = dy.at[:, 3:].add(length_accelerations_to_craft(y, self.disturbance(t)))
        return dy


def cartesian_params(scenario: Scenario) -> cartesian.CartesianParams:
    """Truth-model parameters: per-craft masses and radii from [[craft]] or [formation]."""
    f = scenario.formation
    n = scenario.n_craft
    masses = [c.mass_kg or f.mass_kg for c in scenario.craft] or [f.mass_kg] * n
    radii = [c.radius_m or f.radius_m for c in scenario.craft] or [f.radius_m] * n
    return cartesian.make_params(
        jnp.asarray(masses),
        jnp.asarray(radii),
        mean_motion=scenario.orbit.mean_motion,
        coulomb_constant=scenario.physics.coulomb_constant,
        debye_length_m=scenario.physics.debye_length_m,
        gravity=f.gravity,
    )


def cartesian_initial_state(scenario: Scenario) -> jax.Array:
    """(N, 6) from the [[craft]] tables, or three craft on the line of [initial] (CoM at 0)."""
    if scenario.craft:
        return jnp.asarray([c.position_m + c.velocity_mps for c in scenario.craft], dtype=float)
    return reduced_to_cartesian(jnp.asarray(scenario.initial.as_list()))


def cartesian_loop(scenario: Scenario, law=None) -> CartesianLoop:
    """The truth model of ``scenario`` closed by its controller (or ``law``, a products law)."""
    entry = get_controller(scenario.controller.name)
    ctx = _control_context(scenario)
    return CartesianLoop(
        params=cartesian_params(scenario),
        context=ctx,
        disturbance=ctx.disturbance,
        law=law or entry.law,
        law_output=entry.output if law is None else "products",
    )


def output_times(duration_s: float, output_dt_s: float) -> np.ndarray:
    """0, dt, 2 dt, ... and the end time exactly (the last sample is at ``duration_s``)."""
    n = int(np.floor(duration_s / output_dt_s + 1e-9))
    ts = np.arange(n + 1) * output_dt_s
    if duration_s - ts[-1] > 1e-9 * duration_s:
        ts = np.append(ts, duration_s)
    ts[-1] = duration_s
    return ts


@eqx.filter_jit
def solve(loop: ClosedLoop | CartesianLoop, x0, ts, method: str, rtol, atol, max_steps: int):
    """Integrate the closed loop from x0 at ts[0]; states at ts, diffrax result code, steps."""
    solver = SOLVERS[method]()
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(loop),
        solver,
        t0=ts[0],
        t1=ts[-1],
        dt0=None,
        y0=x0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
        max_steps=max_steps,
        throw=False,
    )
    return sol.ys, sol.result._value, sol.stats["num_steps"]


@eqx.filter_jit
def solve_sampled(loop, x0, t0, sample_s, n_samples: int, method: str, rtol, atol, max_steps: int):
    """Integrate with the controller sampled every ``sample_s`` and held (zero-order hold).

    At t_k = t0 + k T the command u_k = loop.command(t_k, x_k) is computed and held constant
    over [t_k, t_k+1]; returns the states at t_0 ... t_n (n = n_samples), the worst diffrax
    result code and the total number of steps.
    """
    solver = SOLVERS[method]()
    controller = diffrax.PIDController(rtol=rtol, atol=atol)

    def segment(carry, k):
        x, worst, steps = carry
        t_k = t0 + k * sample_s
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(loop),
            solver,
            t0=t_k,
            t1=t_k + sample_s,
            dt0=None,
            y0=x,
            args=loop.command(t_k, x),
            saveat=diffrax.SaveAt(t1=True),
            stepsize_controller=controller,
            max_steps=max_steps,
            throw=False,
        )
        x_next = sol.ys[-1]
        worst = jnp.maximum(worst, sol.result._value)
        return (x_next, worst, steps + sol.stats["num_steps"]), x_next

    init = (x0, jnp.asarray(0, dtype=jnp.int32), jnp.asarray(0))
    (_, worst, steps), xs = jax.lax.scan(segment, init, jnp.arange(n_samples))
    return jnp.concatenate([x0[None], xs]), worst, steps


def integrate(loop, x0, ts, scenario: Scenario):
    """States at ts by the scenario's solver, continuous or sampled (controller.sample_s)."""
    cfg = scenario.solver
    sample_s = scenario.controller.sample_s
    if not sample_s:
        return solve(loop, x0, ts, cfg.method, cfg.rtol, cfg.atol, cfg.max_steps)
    n = int(round(float(ts[-1] - ts[0]) / sample_s))
    ys, result, steps = solve_sampled(
        loop, x0, ts[0], sample_s, n, cfg.method, cfg.rtol, cfg.atol, cfg.max_steps
    )
    index = np.rint((np.asarray(ts) - float(ts[0])) / sample_s).astype(int)
    return ys[index], result, steps


@eqx.filter_jit
def outputs(loop: ClosedLoop, ts, ys):
    """Commanded products, forces, realizability and charges at the saved samples."""
    u = jax.vmap(loop.control)(ts, ys)
    forces = jax.vmap(collinear.pair_forces, in_axes=(0, 0, None))(ys, u, loop.params)
    return u, forces, is_realizable(u), jax.vmap(loop.charges)(ts, ys)


@eqx.filter_jit
def cartesian_outputs(loop: CartesianLoop, ts, ys):
    """Charges (T, N); for three craft also the reduced states, products (commanded by a
    products law, else q_i q_j), forces from the actual distances, realizability, the middle
    craft's distance from the line."""
    q = jax.vmap(loop.charges)(ts, ys)
    if ys.shape[1] != 3:
        return q, None
    xs = jax.vmap(cartesian_to_reduced)(ys)
    if loop.law_output == "products":
        u = jax.vmap(loop.law_value)(ts, ys)
    else:
        u = products_from_charges(q)
    r = ys[:, :, :3]
    dist = jnp.stack(
        [jnp.linalg.norm(r[:, i] - r[:, j], axis=-1) for i, j in ((0, 1), (0, 2), (1, 2))], -1
    )
    p = loop.params
    forces = coulomb_force(products_from_charges(q), dist, p.coulomb_constant, p.debye_length_m)
    offset = jax.vmap(middle_craft_offset)(ys)
    return q, (xs, u, forces, is_realizable(u), offset)


def simulate_cartesian(scenario: Scenario, law=None) -> xr.Dataset:
    """Run a ``formation.model = "cartesian"`` scenario (see `cartesian_dataset`)."""
    loop = cartesian_loop(scenario, law)
    ts = jnp.asarray(output_times(scenario.duration_h * 3600.0, scenario.output_dt_s))
    y0 = cartesian_initial_state(scenario)
    start = time.perf_counter()
    ys, result, steps = integrate(loop, y0, ts, scenario)
    q, reduced = cartesian_outputs(loop, ts, ys)
    ys = np.asarray(ys)
    wall = time.perf_counter() - start
    ds = cartesian_dataset(scenario, np.asarray(ts), ys, np.asarray(q), reduced)
    ds.attrs["solver_steps"] = int(steps)
    ds.attrs["solver_result"] = int(result)
    ds.attrs["wall_time_s"] = wall
    return ds


def cartesian_dataset(scenario, ts, ys, q, reduced) -> xr.Dataset:
    """position, velocity (time, craft, axis), charge (time, craft); for three craft also the
    reduced states and products/forces/charges of `to_dataset`, and middle_offset."""
    if reduced is not None:
        xs, u, forces, ok, offset = (np.asarray(v) for v in reduced)
        ds = to_dataset(scenario, ts, xs, u, forces, ok, q)
        ds["middle_offset"] = (
            "time",
            offset,
            {"units": "m", "long_name": "distance of craft 2 from the line through craft 1 and 3"},
        )
    else:
        ds = xr.Dataset(coords={"time": ("time", ts, {"units": "s"})})
        ds.attrs.update(run_attributes(scenario))
    ds = ds.assign_coords(craft=np.arange(1, ys.shape[1] + 1), axis=list(cartesian.AXIS_NAMES))
    frame = "Hill frame (x radial, y along-track, z orbit normal)"
    ds["position"] = (
        ("time", "craft", "axis"),
        ys[:, :, :3],
        {"units": "m", "long_name": f"craft position, {frame}"},
    )
    ds["velocity"] = (
        ("time", "craft", "axis"),
        ys[:, :, 3:],
        {"units": "m/s", "long_name": f"craft velocity relative to the rotating {frame}"},
    )
    ds["charge"] = (("time", "craft"), q, {"units": "C", "long_name": "craft charge"})
    ds.attrs["gravity"] = scenario.formation.gravity
    return ds


def simulate(scenario: Scenario, law=None) -> xr.Dataset:
    """Run ``scenario`` and return its results as an xarray Dataset (see `to_dataset`)."""
    if scenario.formation.model == "cartesian":
        return simulate_cartesian(scenario, law)
    loop = closed_loop(scenario, law)
    ts = jnp.asarray(output_times(scenario.duration_h * 3600.0, scenario.output_dt_s))
    x0 = jnp.asarray(scenario.initial.as_list())
    start = time.perf_counter()
    ys, result, steps = integrate(loop, x0, ts, scenario)
    u, forces, ok, q = outputs(loop, ts, ys)
    ys = np.asarray(ys)
    wall = time.perf_counter() - start
    ds = to_dataset(
        scenario,
        np.asarray(ts),
        ys,
        np.asarray(u),
        np.asarray(forces),
        np.asarray(ok),
        np.asarray(q),
    )
    ds.attrs["solver_steps"] = int(steps)
    ds.attrs["solver_result"] = int(result)
    ds.attrs["wall_time_s"] = wall
    return ds


_UNITS = {
    "theta": "rad",
    "psi": "rad",
    "l12": "m",
    "l23": "m",
    "theta_dot": "rad/s",
    "psi_dot": "rad/s",
    "l12_dot": "m/s",
    "l23_dot": "m/s",
}
_LONG = {
    "theta": "out-of-plane angle of the line",
    "psi": "in-plane angle of the line from radial",
    "l12": "distance craft 1-2",
    "l23": "distance craft 2-3",
}


def to_dataset(scenario, ts, ys, u, forces, realizable, q) -> xr.Dataset:
    """Results with units in attributes and the complete scenario TOML as an attribute.

    Arrays have a leading time axis (one run) or (run, time) axes (a batch of runs, campaign.py).
    """
    data = {}
    dims: tuple[str, ...] = ("time",) if np.ndim(realizable) == 1 else ("run", "time")
    for i, name in enumerate(collinear.STATE_NAMES):
        attrs = {"units": _UNITS[name]}
        if name in _LONG:
            attrs["long_name"] = _LONG[name]
        data[name] = (dims, ys[..., i], attrs)
    for i, name in enumerate(collinear.CONTROL_NAMES):
        data[name] = (dims, u[..., i], {"units": "C^2", "long_name": f"charge product {name}"})
    for i, pair in enumerate(("12", "13", "23")):
        data[f"F{pair}"] = (
            dims,
            forces[..., i],
            {"units": "N", "long_name": f"Coulomb force {pair}, positive = repulsive"},
        )
    data["realizable"] = (
        dims,
        realizable,
        {"long_name": "products realizable by real charges (Q12 Q13 Q23 >= 0)"},
    )
    for i in range(3):
        data[f"q{i + 1}"] = (
            dims,
            q[..., i],
            {"units": "C", "long_name": f"charge of craft {i + 1}, NaN if not realizable"},
        )
    ds = xr.Dataset(data, coords={"time": ("time", ts, {"units": "s"})})
    ds.attrs.update(run_attributes(scenario))
    return ds


def run_attributes(scenario: Scenario) -> dict[str, str]:
    """Dataset attributes of every run: scenario name and complete TOML, version, model."""
    return dict(
        scenario=scenario.name,
        scenario_toml=scenario.to_toml(),
        coulomb_formation_version=__version__,
        model=scenario.formation.model,
        controller=scenario.controller.name,
    )
