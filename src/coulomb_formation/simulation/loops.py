"""The closed loops: a model of the formation closed by a control law, as one JAX vector field.

`CollinearLoop` closes the paper's reduced model (models/collinear.py), x' = F(t, x) =
[x_dot; f(x) + g(x) u(t, x) + d(t)] (paper Eq. 15); `CartesianLoop` the Cartesian truth model
(models/cartesian.py) of N free craft. Both are equinox modules built by `assemble.assemble`:
every numeric field is a pytree leaf, so a batch of loops (dispersed parameters, gains, targets,
fault limits) vmaps through one compiled solve. Both give the same things to the solvers
(``__call__``, ``command``), to the fault events (``pair_distances``, ``singular_angle``,
``limits``; `coulomb_formation.faults`) and to the results (`outputs`: one `Outputs` record).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from coulomb_formation.control import ControlContext
from coulomb_formation.control.allocation import (
    PotentialLimit,
    charges_from_products,
    is_realizable,
    products_from_charges,
)
from coulomb_formation.errors import ControllerError
from coulomb_formation.faults import FaultLimits, craft_pairs
from coulomb_formation.models import actuation as act
from coulomb_formation.models import cartesian, collinear
from coulomb_formation.models.conversions import (
    cartesian_to_reduced,
    length_accelerations_to_craft,
    middle_craft_offset,
    middle_craft_offset_state,
)
from coulomb_formation.physics import electrostatics as es
from coulomb_formation.physics.coulomb import coulomb_force, sphere_charge
from coulomb_formation.physics.plasma import Environment


class Outputs(NamedTuple):
    """What a run gives besides its states, at the output samples (leading axis time; a batch
    adds a run axis in front). None where the model has no such quantity.

    charges: (T, N) craft charges, C (NaN where a products law's products are not realizable);
    reduced: (T, 8) reduced states (on the truth model: computed from the three craft);
    products: (T, 3) charge products Q12, Q13, Q23, C^2 (commanded by a products law, else
    q_i q_j); forces: (T, 3) Coulomb forces F12, F13, F23, N, positive = repulsive;
    realizable: (T,) products realizable by real charges; middle_offset: (T,) distance of craft 2
    from the line through craft 1 and 3, m (truth model, three craft); actuation: the truth
    model's actuation outputs by result name (`CartesianLoop.actuation_outputs`: potential,
    emitter_current, power, ...), None without ``[actuation]``, ``[plasma]`` or spheres.
    """

    charges: Any
    reduced: Any = None
    products: Any = None
    forces: Any = None
    realizable: Any = None
    middle_offset: Any = None
    actuation: Any = None


def _exception_line(law, exc: BaseException) -> str:
    """``controller 'name' raised TypeError: first line of the message``."""
    name = getattr(law, "__name__", type(law).__name__)
    first = (str(exc).strip().splitlines() or [""])[0]
    return f"controller {name!r} raised {type(exc).__name__}: {first}"


class ControlledLoop(eqx.Module):
    """What both closed loops share: the plant parameters, the control law and its context,
    the disturbance, and the fault limits that the solvers watch (`coulomb_formation.faults`;
    none by default).

    Quantities that follow from others are derived here, in traced code, so that a campaign can
    disperse what they follow from (`without_derived`): with an ``environment`` whose ``debye``
    is set, the Debye length of the plant and of the law's parameters is the plasma's
    (docs/physics.md#plasma); with ``max_potential_V`` (N,) and the ``layout`` of the craft's
    spheres, the law's charge limits are the charges each craft holds alone at that potential,
    C_c V_max (`electrostatics.isolated_capacitance`; R V_max (1 + R/lambda) / k_c for one
    sphere, docs/physics.md#realizability).
    """

    params: Any
    context: ControlContext
    disturbance: Any
    law: Any = eqx.field(static=True)
    law_output: str = eqx.field(static=True, default="products")
    limits: FaultLimits = eqx.field(default_factory=FaultLimits.unbounded)
    environment: Environment | None = None
    max_potential_V: Any = None
    layout: es.SphereLayout | None = None

    @property
    def debye_from_plasma(self) -> bool:
        return self.environment is not None and self.environment.debye is not None

    @property
    def converts_products(self) -> bool:
        """True where the vector field turns the law's products into charges
        (`charges_from_products`, NaN where not realizable): the truth model's products law."""
        return False

    def debye_length_m(self):
        """The model's Debye length, m: the plasma's (`debye_from_plasma`) or the parameters'."""
        if self.debye_from_plasma:
            assert self.environment is not None
            return self.environment.debye_length_m()
        return self.params.debye_length_m

    def plant_params(self):
        """The plant parameters, with the Debye length of `debye_length_m`."""
        if not self.debye_from_plasma:
            return self.params
        return eqx.tree_at(lambda p: p.debye_length_m, self.params, self.debye_length_m())

    def charge_limits(self):
        """The charge each craft holds alone at ``max_potential_V`` (N,), C (class docstring)."""
        assert self.layout is not None
        lam, kc = self.debye_length_m(), self.params.coulomb_constant
        if self.layout.n_spheres == self.layout.n_craft:  # one sphere each: the closed form
            return sphere_charge(self.max_potential_V, self.layout.radii_m, lam, kc)
        return self.max_potential_V * es.isolated_capacitance(self.layout, kc, lam)

    def observe(self, state):
        """What the law sees of the state (the reduced state as it is)."""
        return state

    def context_at(self, state):
        """The law's context at ``state``: the fixed one, with the derived Debye length and
        charge limits (class docstring)."""
        ctx = self.context
        if self.debye_from_plasma:
            ctx = eqx.tree_at(lambda c: c.params.debye_length_m, ctx, self.debye_length_m())
        if self.max_potential_V is not None:
            ctx = eqx.tree_at(lambda c: c.charge_limit_C, ctx, self.charge_limits())
        return ctx

    def without_derived(self):
        """This loop with the leaves it derives (class docstring) set to NaN: what a campaign
        batches (`campaign.plan`), since a dispersed key must land in the leaves it is."""
        loop = self
        if self.debye_from_plasma:
            nan = jnp.full_like(jnp.asarray(self.params.debye_length_m, dtype=float), jnp.nan)
            params = eqx.tree_at(lambda p: p.debye_length_m, self.params, nan)
            ctx = eqx.tree_at(lambda c: c.params.debye_length_m, self.context, nan)
            loop = eqx.tree_at(lambda lp: lp.params, loop, params)
            loop = eqx.tree_at(lambda lp: lp.context, loop, ctx)
        if self.max_potential_V is not None:
            nan_q = jnp.full_like(jnp.asarray(self.context.charge_limit_C, dtype=float), jnp.nan)
            loop = eqx.tree_at(lambda lp: lp.context.charge_limit_C, loop, nan_q)
        return loop

    def law_value(self, t, state):
        """What the law returns: charges in C or products (3,) in C^2; a Python exception in
        the law becomes `ControllerError`."""
        try:
            return self.law(t, self.observe(state), self.context_at(state))
        except Exception as exc:  # the user's code, while JAX traces it
            raise ControllerError(_exception_line(self.law, exc)) from exc

    def charges(self, t, state):
        """The craft charges (C): the law's own, or those realizing its products (NaN if none)."""
        out = self.law_value(t, state)
        return out if self.law_output == "charges" else charges_from_products(out)


class CollinearLoop(ControlledLoop):
    """The reduced model (`collinear.CollinearParams`) closed by a control law."""

    def control(self, t, x):
        """The charge products (Q12, Q13, Q23) in C^2 commanded at (t, x)."""
        out = self.law_value(t, x)
        return products_from_charges(out) if self.law_output == "charges" else out

    def command(self, t, x):
        """What the vector field needs from the controller: the products (C^2)."""
        return self.control(t, x)

    def pair_distances(self, x):
        """Centre distances (r12, r13, r23) of the collinear state, m (faults.craft_pairs)."""
        return jnp.stack([x[2], x[2] + x[3], x[3]])

    def singular_angle(self, x):
        """theta: the reduced model's equations hold tan(theta) (paper Eq. 13-14)."""
        return x[0]

    def __call__(self, t, x, args=None):
        """dx/dt; ``args``, when given, is a held command (zero-order hold, `solve_sampled`)."""
        u = self.command(t, x) if args is None else args
        return collinear.state_derivative(x, u, self.plant_params(), self.disturbance(t))

    @eqx.filter_jit
    def outputs(self, ts, xs) -> Outputs:
        """Commanded products, forces (collinear.pair_forces), realizability and charges at the
        samples (ts, xs)."""
        u = jax.vmap(self.control)(ts, xs)
        forces = jax.vmap(collinear.pair_forces, in_axes=(0, 0, None))(xs, u, self.plant_params())
        return Outputs(
            charges=jax.vmap(self.charges)(ts, xs),
            reduced=xs,
            products=u,
            forces=forces,
            realizable=is_realizable(u),
        )

    def nan_outputs(self, ts, xs) -> Outputs:
        """`outputs` where the controller cannot be evaluated: NaN, not realizable."""
        nan = jnp.full((len(ts), 3), jnp.nan)
        realizable = jnp.zeros(len(ts), dtype=bool)
        return Outputs(charges=nan, reduced=xs, products=nan, forces=nan, realizable=realizable)


#: Step of the forward difference that gives the quasi-static potentials' rate at the output
#: samples, s (`CartesianLoop.actuation_outputs`): far below the closed loop's fastest time
#: constant (the boundary layer's delta/xi = 7.5 s in `keeping`), far above round-off.
RATE_STEP_S = 1e-3

#: The names of `CartesianLoop.actuation_outputs`, in order (result.nc variables).
ACTUATION_OUTPUTS = (
    "charge",
    "law_charge",
    "potential",
    "commanded_potential",
    "emitter_current",
    "environment_current",
    "power",
    "saturated",
    "sunlit",
    "sphere_charge",
    "torque",
    "quasi_static_lag",
    "emitter_headroom",
)


class CartesianLoop(ControlledLoop):
    """The Cartesian truth model (`cartesian.CartesianParams`) closed by a control law.

    A products law (the registry's default) gets the reduced state computed from the three
    Cartesian states (models/conversions.py) and its products are turned into charges by
    `charges_from_products` (NaN where not realizable: a realizable allocation is the
    controller's job). A charges law (output="charges") gets the same reduced state when there are
    three craft, otherwise the (N, 6) Cartesian state. The reduced model's disturbance acts along
    the line (`length_accelerations_to_craft`).

    With ``actuation`` (`models.actuation.Actuation`) the law's charges are realised by it
    (docs/actuation.md): ``kind = "charge"`` puts them on the craft's spheres as on conductors,
    ``"potential"`` commands the potentials C^-1 Q_law and holds them with the emitters against
    the ``environment``'s plasma currents (quasi-static, docs/physics.md#actuation); the forces
    are then the multi-sphere forces of the achieved charges (docs/physics.md#electrostatics).
    ``point_charges`` (static): the forces are those of the law's charges at the craft centres
    (`cartesian.coulomb_forces`, exactly the model without actuation), which they are for
    ``kind = "charge"`` with one sphere at each centre.
    """

    actuation: act.Actuation | None = None
    point_charges: bool = eqx.field(static=True, default=True)

    @property
    def converts_products(self) -> bool:
        return self.law_output == "products"

    def observe(self, y):
        """What the law sees: the reduced state of three craft, else the (N, 6) state."""
        return cartesian_to_reduced(y) if y.shape[0] == 3 else y

    def context_at(self, y):
        """The context with craft 2's offset from the line 1-3 and its rate (three craft); with
        potential actuation, the potential limit on the formation's potentials E q at these
        positions (`allocation.PotentialLimit`, docs/actuation.md "What the law is told")."""
        ctx = super().context_at(y)
        if self.context.middle_offset is not None:
            ctx = eqx.tree_at(lambda c: c.middle_offset, ctx, middle_craft_offset_state(y))
        if self.actuation is not None and self.actuation.kind == "potential":
            elastance = self.elastance(y)
            v_max = jnp.broadcast_to(self.max_potential_V, (y.shape[0],))
            limit = PotentialLimit(elastance=elastance, max_potential_V=v_max)
            ctx = eqx.tree_at(lambda c: c.charge_limit_C, ctx, v_max / jnp.diagonal(elastance))
            ctx = eqx.tree_at(lambda c: c.potential_limit, ctx, limit, is_leaf=lambda v: v is None)
        return ctx

    def elastance(self, y):
        """E = C^-1 (N, N), V/C: the craft potentials per craft charge of the whole formation at
        the positions of y (docs/physics.md#electrostatics)."""
        assert self.layout is not None
        p = self.plant_params()
        c = es.craft_capacitance(y[:, :3], self.layout, p.coulomb_constant, p.debye_length_m)
        return es.spd_solve(c, jnp.eye(y.shape[0]))

    def pair_distances(self, y):
        """Centre distances |rho_i - rho_j| of every pair (faults.craft_pairs order), m."""
        r = y[:, :3]
        return jnp.stack([jnp.linalg.norm(r[i - 1] - r[j - 1]) for i, j in craft_pairs(y.shape[0])])

    def singular_angle(self, y):
        """No Euler angles in the Cartesian model: never singular."""
        return jnp.zeros_like(y[0, 0])

    def command(self, t, y):
        """What the vector field needs from the controller: the charges (`solve_sampled`)."""
        return self.charges(t, y)

    def sunlit(self, t, y):
        """1 where a craft is sunlit, else 0 (N,) (the environment's sunlight; 1 without one)."""
        if self.environment is None:
            return jnp.ones(y.shape[0])
        p = self.params
        return self.environment.sunlit(t, y[:, :3], p.mean_motion, p.orbit_radius_m)

    def actuated(self, t, y, law_charges) -> act.Actuated:
        """The actuation's state at (t, y) for the law's charges (`models.actuation.actuate`)."""
        assert self.actuation is not None and self.layout is not None
        p = self.plant_params()
        plasma = None if self.environment is None else self.environment.plasma
        return act.actuate(
            y[:, :3],
            law_charges,
            self.layout,
            p.coulomb_constant,
            p.debye_length_m,
            self.actuation,
            plasma,
            self.sunlit(t, y),
        )

    def __call__(self, t, y, args=None):
        """dy/dt; ``args``, when given, is a held command (zero-order hold)."""
        q = self.command(t, y) if args is None else args
        p = self.plant_params()
        if self.point_charges:
            dy = cartesian.state_derivative(y, q, p)
        else:
            forces = self.actuated(t, y, q).forces_N
            dy = jnp.concatenate([y[:, 3:], cartesian.accelerations_from_forces(y, forces, p)], 1)
        return self._disturbed(t, y, dy)

    def _disturbed(self, t, y, dy):
        if y.shape[0] == 3:
            dy = dy.at[:, 3:].add(length_accelerations_to_craft(y, self.disturbance(t)))
        return dy

    @eqx.filter_jit
    def outputs(self, ts, ys) -> Outputs:
        """Charges (T, N) (with actuation: those achieved); for three craft also the reduced
        states, products (commanded by a products law, else q_i q_j), forces from the actual
        distances (multi-sphere: the craft pair's force along the line between the centres),
        realizability, the middle craft's distance from the line; `actuation_outputs`."""
        extra, pair_forces = None, None
        if self.actuation is not None:
            extra, pair_forces = self.actuation_outputs(ts, ys)
            q = extra["charge"]
        else:
            q = jax.vmap(self.charges)(ts, ys)
        if ys.shape[1] != 3:
            return Outputs(charges=q, actuation=extra)
        if self.law_output == "products":
            u = jax.vmap(self.law_value)(ts, ys)
        else:
            u = products_from_charges(q)
        r = ys[:, :, :3]
        dist = jnp.stack(
            [jnp.linalg.norm(r[:, i] - r[:, j], axis=-1) for i, j in ((0, 1), (0, 2), (1, 2))], -1
        )
        p = self.plant_params()
        forces = (
            coulomb_force(products_from_charges(q), dist, p.coulomb_constant, p.debye_length_m)
            if pair_forces is None
            else pair_forces
        )
        return Outputs(
            charges=q,
            reduced=jax.vmap(cartesian_to_reduced)(ys),
            products=u,
            forces=forces,
            realizable=is_realizable(u),
            middle_offset=jax.vmap(middle_craft_offset)(ys),
            actuation=extra,
        )

    def actuation_outputs(self, ts, ys):
        """The actuation at the samples: {result name: (T, ...)} and, for three craft, the pair
        forces (T, 3) F12, F13, F23 along the lines between the centres, N (+ = repulsive).

        charge (achieved craft charges, C), law_charge (C), potential, commanded_potential (V),
        emitter_current, environment_current (A), power (W), saturated, sunlit (1 / 0); for
        craft of several spheres sphere_charge (T, M) and torque (T, N, 3) about the centres of
        mass (N m); with ``kind = "potential"`` the quasi-static validity
        (docs/physics.md#actuation): quasi_static_lag tau_eff |(C dV/dt)_c| / C_cc (V) and
        emitter_headroom I_max - |I_env| - |(C dV/dt)_c| (A), with dV/dt the rate of the
        quasi-static potentials along the trajectory from two forward differences over half
        of `RATE_STEP_S` each, along dy/dt: the smaller of the two, so that a step of the
        law's command just after the sample (a switch of its allocation, e.g. at t = 0) is not
        read as a rate (a step is followed at the emitter's slew rate, docs/actuation.md). The
        law and the emitters are evaluated in a three-step scan, traced once: it compiles in
        less than half the time of a forward-mode derivative through the law.
        """
        assert self.actuation is not None and self.layout is not None
        layout, potential = self.layout, self.actuation.kind == "potential"
        p = self.plant_params()

        def evaluate(carry, _):
            t, y = carry
            q = self.charges(t, y)
            acted = self.actuated(t, y, q)
            dy = jnp.concatenate(
                [y[:, 3:], cartesian.accelerations_from_forces(y, acted.forces_N, p)], 1
            )
            dy = self._disturbed(t, y, dy)
            half = RATE_STEP_S / 2
            return (t + half, y + half * dy), (q, acted)

        def sample(t, y):
            t = jnp.asarray(t, dtype=float)
            _, (q, acted) = jax.lax.scan(evaluate, (t, y), None, length=3 if potential else 1)
            now = jax.tree.map(lambda v: v[0], acted)
            rate = None
            if potential:
                d1, d2 = jnp.diff(acted.potential_V, axis=0)
                rate = jnp.where(jnp.abs(d1) <= jnp.abs(d2), d1, d2) / (RATE_STEP_S / 2)
            return q[0], now, rate, self.sunlit(t, y)

        law_charges, acted, rate, sunlit = jax.vmap(sample)(ts, ys)
        out = {
            "charge": acted.craft_charges_C,
            "law_charge": law_charges,
            "potential": acted.potential_V,
            "commanded_potential": acted.commanded_V,
            "emitter_current": acted.emitter_current_A,
            "environment_current": acted.environment_current_A,
            "power": acted.power_W,
            "saturated": acted.saturated,
            "sunlit": sunlit,
        }
        if layout.n_spheres != layout.n_craft:
            out["sphere_charge"] = acted.sphere_charges_C
            out["torque"] = acted.torques_Nm
        if potential and self.environment is not None:
            env, a = self.environment, self.actuation
            v = jax.vmap(
                lambda state, r, sun: act.quasi_static_validity(
                    state,
                    r,
                    layout.radii_m,
                    layout.membership,
                    env.plasma,
                    sun,
                    a.max_current_A,
                    a.loop_time_constant_s,
                    state.capacitance_F,
                )
            )(acted, rate, sunlit)
            out["quasi_static_lag"] = v.lag_V
            out["emitter_headroom"] = v.headroom_A
        pair = None
        if ys.shape[1] == 3:

            def along_lines(y, q):
                f = es.craft_pair_forces(y[:, :3], q, layout, p.coulomb_constant, p.debye_length_m)
                r = y[:, None, :3] - y[None, :, :3]
                safe = jnp.where(jnp.eye(3, dtype=bool)[..., None], 1.0, r)
                along = jnp.sum(f * safe / jnp.linalg.norm(safe, axis=-1, keepdims=True), -1)
                return jnp.stack([along[0, 1], along[0, 2], along[1, 2]])

            pair = jax.vmap(along_lines)(ys, acted.sphere_charges_C)
        return out, pair

    def nan_outputs(self, ts, ys) -> Outputs:
        """`outputs` where the controller cannot be evaluated (a run stopped by its exception):
        the charges, products and forces are NaN, the geometry is computed."""
        q = jnp.full(ys.shape[:2], jnp.nan)
        extra = None
        if self.actuation is not None and self.layout is not None:
            names = [*ACTUATION_OUTPUTS]
            if self.layout.n_spheres == self.layout.n_craft:
                names = [k for k in names if k not in ("sphere_charge", "torque")]
            if self.actuation.kind != "potential":
                names = [k for k in names if k not in ("quasi_static_lag", "emitter_headroom")]
            shape = {"sphere_charge": (len(ts), self.layout.n_spheres), "torque": (*q.shape, 3)}
            extra = {
                k: jnp.zeros(q.shape, bool)
                if k == "saturated"
                else jnp.full(shape.get(k, q.shape), jnp.nan)
                for k in names
            }
        if ys.shape[1] != 3:
            return Outputs(charges=q, actuation=extra)
        nan = jnp.full((len(ts), 3), jnp.nan)
        return Outputs(
            charges=q,
            reduced=jax.vmap(cartesian_to_reduced)(ys),
            products=nan,
            forces=nan,
            realizable=jnp.zeros(len(ts), dtype=bool),
            middle_offset=jax.vmap(middle_craft_offset)(ys),
            actuation=extra,
        )
