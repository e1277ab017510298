"""Electrostatic actuation: potential commands, charge emitters, plasma currents, power.

docs/actuation.md and docs/physics.md#actuation. A control law asks for craft charges Q_law
(N,). How they are realised:

``kind = "charge"`` (ideal, the default): the craft carry exactly Q_law. With multi-sphere craft
the charge distributes over each craft's spheres as on a conductor, V = C^-1 Q_law, q = S^-1 P V
(physics/electrostatics.py); with one sphere per craft q = Q_law (the point-charge truth model).

``kind = "potential"``: each craft commands its potential,

    V_cmd = clip(C^-1 Q_law, -V_max, V_max)                        (C = P^T S^-1 P, the craft
                                                                     capacitance matrix)

and an emitter of current |I_emit| <= I_max (0: no emitter, the craft floats) drives it there
against the plasma current I_env(V) (physics/plasma.py): the craft charges obey

    dQ/dt = I_emit + I_env(V),    Q = C V.

The local loop: I_emit = clip(C_cc (V_cmd - V)/tau_loop - I_env(V), -I_max, I_max) (potential
feedback with the plasma current fed forward, i.e. zero steady-state error), so an unsaturated
craft follows its command as a first-order lag of time constant tau_loop (1 ms by default),
and a saturated one relaxes with the plasma's own time constant tau_env = C_cc / |dI_env/dV|.
Both are milliseconds to a fraction of a second next to the formation's hours, so the truth model
uses the QUASI-STATIC limit (tau -> 0), exact for any stable loop with zero steady-state error:

    |I_env(V_cmd)| <= I_max :  V = V_cmd,  I_emit = -I_env(V_cmd)     (the emitter holds it)
    otherwise               :  I_emit = -sign(I_env(V_cmd)) I_max,
                               V = the root of I_env(V) + I_emit = 0  (saturated; between the
                                                                       floating potential and
                                                                       V_cmd)

Validity (`quasi_static_validity`): following the quasi-static potentials needs the charging
current (C dV/dt)_c on top of I_env (within I_max), and the real loop lags behind them by about
tau_eff |(C dV/dt)_c| / C_cc (tau_eff = tau_loop, or tau_env when saturated or floating).
Power per craft P = |V I_emit| (W): the beam energy of the emitted charge.
"""

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from coulomb_formation.physics.electrostatics import (
    SphereLayout,
    charge_distribution,
    craft_potentials,
    elastance_matrix,
    sphere_forces,
    sphere_positions,
)
from coulomb_formation.physics.plasma import (
    Plasma,
    balance_potential,
    craft_conductance,
    craft_current,
)

ActuationKind = Literal["charge", "potential"]

#: Default time constant of the emitter's local potential loop, s (docs/actuation.md).
DEFAULT_LOOP_TIME_CONSTANT_S = 1e-3


class Actuation(eqx.Module):
    """How the law's charges are realised (module docstring). A pytree; ``kind`` is static.

    max_current_A: scalar or (N,), 0 = no emitter; max_potential_V: scalar or (N,), inf = no
    limit; loop_time_constant_s: the local loop's tau (used by the stiff reference model and the
    validity check, not by the quasi-static model).
    """

    max_current_A: Array
    max_potential_V: Array
    loop_time_constant_s: Array
    kind: ActuationKind = eqx.field(static=True, default="charge")


def make_actuation(
    kind: ActuationKind = "charge",
    max_current_A: ArrayLike = jnp.inf,
    max_potential_V: ArrayLike = jnp.inf,
    loop_time_constant_s: ArrayLike = DEFAULT_LOOP_TIME_CONSTANT_S,
) -> Actuation:
    """Actuation settings; ValueError naming the parameter if one is out of range."""
    if kind not in ("charge", "potential"):
        raise ValueError(f"kind must be 'charge' or 'potential', got {kind!r}")
    checks = {
        "max_current_A": (max_current_A, "must be >= 0"),
        "max_potential_V": (max_potential_V, "must be > 0"),
        "loop_time_constant_s": (loop_time_constant_s, "must be > 0 and finite"),
    }
    for name, (value, rule) in checks.items():
        v = np.asarray(value, dtype=float)
        bad = np.isnan(v) | (v < 0)
        if name != "max_current_A":
            bad = bad | (v == 0)
        if name == "loop_time_constant_s":
            bad = bad | ~np.isfinite(v)
        if np.any(bad):
            raise ValueError(f"{name} {rule}, got {value}")
    return Actuation(
        max_current_A=jnp.asarray(max_current_A, dtype=float),
        max_potential_V=jnp.asarray(max_potential_V, dtype=float),
        loop_time_constant_s=jnp.asarray(loop_time_constant_s, dtype=float),
        kind=kind,
    )


def potential_commands(law_charges_C: Array, capacitance_F: Array, max_potential_V) -> Array:
    """V_cmd = clip(C^-1 Q_law, -V_max, V_max) (N,), V."""
    v = craft_potentials(capacitance_F, law_charges_C)
    return jnp.clip(v, -max_potential_V, max_potential_V)


class QuasiStatic(eqx.Module):
    """Quasi-static emitter state per craft (N,): potential, currents (A, + = charge gained)."""

    potential_V: Array
    emitter_current_A: Array
    environment_current_A: Array
    saturated: Array

    @property
    def power_W(self) -> Array:
        """P = |V I_emit|, W."""
        return jnp.abs(self.potential_V * self.emitter_current_A)


def quasi_static_potentials(
    commanded_V: Array,
    radii_m: Array,
    membership: Array,
    plasma: Plasma,
    sunlit,
    max_current_A,
) -> QuasiStatic:
    """The quasi-static limit of the emitter loop (module docstring), per craft.

    Holds V_cmd where |I_env(V_cmd)| <= I_max, else the saturated emitter's balance potential.
    """
    i_cmd = craft_current(commanded_V, radii_m, membership, plasma, sunlit)
    i_max = jnp.broadcast_to(jnp.asarray(max_current_A, dtype=float), commanded_V.shape)
    holds = jnp.abs(i_cmd) <= i_max
    i_emit = jnp.clip(-i_cmd, -i_max, i_max)
    # where the emitter holds, V_cmd itself is this root: the solve always has one (no NaN in
    # the branch that `where` drops, which would poison gradients)
    v_sat = balance_potential(i_emit, radii_m, membership, plasma, sunlit)
    v = jnp.where(holds, commanded_V, v_sat)
    i_env = jnp.where(holds, i_cmd, craft_current(v, radii_m, membership, plasma, sunlit))
    return QuasiStatic(
        potential_V=v, emitter_current_A=i_emit, environment_current_A=i_env, saturated=~holds
    )


class Actuated(QuasiStatic):
    """What the actuation gives the truth model at one instant (SI, Hill axes): the emitter
    state of `QuasiStatic` (potential_V, emitter_current_A, environment_current_A, saturated,
    power_W; per craft) and commanded_V (N,), craft_charges_C (N,), sphere_charges_C (M,),
    forces_N (N, 3), torques_Nm (N, 3) about each craft's centre of mass, capacitance_F (N, N).
    """

    commanded_V: Array
    craft_charges_C: Array
    sphere_charges_C: Array
    forces_N: Array
    torques_Nm: Array
    capacitance_F: Array


def actuate(
    rho: Array,
    law_charges_C: Array,
    layout: SphereLayout,
    coulomb_constant,
    debye_length_m,
    actuation: Actuation,
    plasma: Plasma | None = None,
    sunlit=1.0,
) -> Actuated:
    """Realise the law's craft charges Q_law (N,) at craft positions rho (N, 3) (module doc).

    ``charge``: V = C^-1 Q_law (no limit), and with a plasma the emitter current that holds it,
    -I_env(V), unbounded. ``potential``: the quasi-static emitter; needs ``plasma`` (without one
    an emitter-less craft would keep whatever charge it had, which this model cannot know).
    """
    pos = sphere_positions(rho, layout)
    s = elastance_matrix(pos, layout.radii_m, coulomb_constant, debye_length_m)
    p = layout.membership
    x = charge_distribution(s, p)  # q = X V
    c = p.T @ x
    n = p.shape[-1]
    if actuation.kind == "charge":
        v_cmd = craft_potentials(c, law_charges_C)
        if plasma is None:
            i_env = jnp.zeros(n)
        else:
            i_env = craft_current(v_cmd, layout.radii_m, p, plasma, sunlit)
        emitter = QuasiStatic(
            potential_V=v_cmd,
            emitter_current_A=-i_env,
            environment_current_A=i_env,
            saturated=jnp.zeros(n, dtype=bool),
        )
    elif actuation.kind == "potential":
        if plasma is None:
            raise ValueError("potential actuation needs a plasma (the environment currents)")
        v_cmd = potential_commands(law_charges_C, c, actuation.max_potential_V)
        emitter = quasi_static_potentials(
            v_cmd, layout.radii_m, p, plasma, sunlit, actuation.max_current_A
        )
    else:
        raise ValueError(f"actuation kind must be 'charge' or 'potential', got {actuation.kind!r}")
    q = x @ emitter.potential_V
    f_k = sphere_forces(pos, q, p, coulomb_constant, debye_length_m)
    return Actuated(
        potential_V=emitter.potential_V,
        emitter_current_A=emitter.emitter_current_A,
        environment_current_A=emitter.environment_current_A,
        saturated=emitter.saturated,
        commanded_V=v_cmd,
        craft_charges_C=p.T @ q,
        sphere_charges_C=q,
        forces_N=p.T @ f_k,
        torques_Nm=p.T @ jnp.cross(layout.offsets_m, f_k),
        capacitance_F=c,
    )


def environment_time_constant(
    capacitance_F: Array, potentials_V: Array, radii_m, membership, plasma: Plasma, sunlit
) -> Array:
    """tau_env = C_cc / |dI_env,c/dV_c| (N,), s: the plasma's own charging time constant."""
    g = craft_conductance(potentials_V, radii_m, membership, plasma, sunlit)
    return jnp.diagonal(capacitance_F) / g


def emitter_current(
    potentials_V: Array,
    commanded_V: Array,
    capacitance_F: Array,
    environment_current_A: Array,
    max_current_A,
    loop_time_constant_s,
) -> Array:
    """The local loop: clip(C_cc (V_cmd - V)/tau_loop - I_env(V), -I_max, I_max) (N,), A."""
    demand = (
        jnp.diagonal(capacitance_F) * (commanded_V - potentials_V) / loop_time_constant_s
        - environment_current_A
    )
    return jnp.clip(demand, -max_current_A, max_current_A)


def charge_derivative(
    charges_C: Array,
    commanded_V: Array,
    capacitance_F: Array,
    radii_m,
    membership,
    plasma: Plasma,
    sunlit,
    max_current_A,
    loop_time_constant_s,
) -> Array:
    """dQ/dt = I_emit + I_env(V), V = C^-1 Q (N,), A: the full (stiff) charge dynamics."""
    v = craft_potentials(capacitance_F, charges_C)
    i_env = craft_current(v, radii_m, membership, plasma, sunlit)
    i_emit = emitter_current(
        v, commanded_V, capacitance_F, i_env, max_current_A, loop_time_constant_s
    )
    return i_emit + i_env


class Validity(eqx.Module):
    """Quasi-static validity per craft (N,) at one instant (`quasi_static_validity`).

    time_constant_s: tau_eff (tau_loop, or tau_env when saturated); lag_V = tau_eff |(C dV/dt)_c|
    / C_cc, the quasi-static model's error estimate (V); charging_current_A = (C dV/dt)_c, the
    current that following the potentials takes on top of -I_env (the quasi-static emitter
    current leaves it out; add it for the real loop's current); tracking_current_A = its size;
    headroom_A = I_max - |I_env(V)| - tracking_current_A (< 0: the emitter cannot follow, it
    saturates transiently; meaningless where already saturated).
    """

    time_constant_s: Array
    lag_V: Array
    charging_current_A: Array
    tracking_current_A: Array
    headroom_A: Array


def quasi_static_validity(
    state: QuasiStatic | Actuated,
    potential_rate_V_s: Array,
    radii_m,
    membership,
    plasma: Plasma,
    sunlit,
    max_current_A,
    loop_time_constant_s,
    capacitance_F: Array,
) -> Validity:
    """How far the quasi-static model is from the real loop, given dV/dt of the quasi-static V.

    Each craft's charge responds to its potential error e = V - V_qs as dQ_c/dt = -K_c e_c,
    K_c = C_cc / tau_eff (the loop, or the plasma's conductance when saturated), while following
    the quasi-static potentials takes dQ/dt = C dV_qs/dt; for slowly varying rates the lag is
    e_c = (C dV_qs/dt)_c / K_c = tau_eff |(C dV/dt)_c| / C_cc. The mutual terms of C make a
    craft lag when its neighbours' potentials move, even where its own V_qs is constant (a
    floating craft). The model is valid where lag_V is small against the potentials that
    matter (e.g. < 1e-3 |V|) and headroom_A >= 0 (docs/actuation.md).
    """
    tau_env = environment_time_constant(
        capacitance_F, state.potential_V, radii_m, membership, plasma, sunlit
    )
    tau = jnp.where(state.saturated, tau_env, loop_time_constant_s)
    charging = capacitance_F @ potential_rate_V_s
    tracking = jnp.abs(charging)
    return Validity(
        time_constant_s=tau,
        lag_V=tau * tracking / jnp.diagonal(capacitance_F),
        charging_current_A=charging,
        tracking_current_A=tracking,
        headroom_A=max_current_A - jnp.abs(state.environment_current_A) - tracking,
    )
