"""Plasma charging currents, Debye length and eclipses (docs/physics.md#plasma).

Currents on a conducting sphere of radius R at potential V (V, relative to the plasma) in a
Maxwellian plasma, thick sheath, orbit-motion-limited (OML; Lai, *Fundamentals of Spacecraft
Charging*, Princeton 2011, Ch. 3-4), temperatures T in volts (kT/e), A = 4 pi R^2 the collecting
area; a current is positive when it brings positive charge onto the sphere:

    I_e  = -e n_e A sqrt(e T_e / (2 pi m_e)) * (exp(V/T_e)   if V < 0,  1 + V/T_e     if V >= 0)
    I_i  = +e n_i A sqrt(e T_i / (2 pi m_i)) * (1 - V/T_i    if V < 0,  exp(-V/T_i)   if V >= 0)
    I_ph = j_ph0 pi R^2 * (1 if V <= 0, exp(-V/T_ph) if V > 0)     while sunlit, else 0

e n sqrt(e T/(2 pi m)) = e n v_th / 4 (v_th = sqrt(8 e T/(pi m))) is the one-way thermal flux
through a surface. These are the currents of Basilisk's ``SpacecraftChargingDynamics`` (which
also has a ram-ion branch, irrelevant at GEO where the orbital speed is ~100x below the ion
thermal speed). Secondary and backscattered electrons are not modelled (they lower |V| in
eclipse; Lai 2011 Ch. 5): the floating potentials here are those of a surface with zero yield.

The net current I(V) = I_e + I_i + I_ph is strictly decreasing in V (with any plasma), so the
floating potential, the root of I(V) + I_offset = 0, is unique. It is also concave for V < 0
(I'' = -e n_e A sqrt(.) e^(V/T_e)/T_e^2 < 0) and convex for V > 0 (the ion and photo terms
decay exponentially, the electron term is linear): Newton's method started at V = 0 on the
root's side (the sign of I(0) + I_offset tells which) therefore converges monotonically, with
no overshoot past the root. `balance_potential` takes a fixed number of steps (jit/vmap
friendly), then one more from the stopped-gradient root so that derivatives follow the
implicit function theorem, dV/dp = -(dI/dp) / (dI/dV).

Debye length (Lai 2011, Ch. 2): the electron Debye length lambda_De = sqrt(eps0 k T_e /
(n_e e^2)) by default; ``kind="combined"`` gives 1/lambda^2 = 1/lambda_De^2 + 1/lambda_Di^2
(linearised Debye-Hueckel screening by both species).

Eclipses (sunlight="equinox"): a cylindrical Earth shadow of radius R_E with the Sun in the
orbit plane, fixed in inertial space (its ~1 deg/day motion is ignored). At t = 0 the Sun lies
in the Hill frame at angle sun_angle_rad from +x (radial) toward +y (along-track); the frame
rotates at W, so the Sun direction is s(t) = (cos(phi0 - W t), sin(phi0 - W t), 0). With
phi0 = 0 the reference point is at local noon at t = 0 and mid-eclipse falls at t = pi/W
(~11.97 h at GEO); an eclipse lasts 2 asin(R_E/r_c)/W (69.4 min at GEO).
"""

import math
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import Array

from coulomb_formation.constants import (
    ATOMIC_MASS_UNIT_KG,
    EARTH_RADIUS_M,
    ELECTRON_MASS_KG,
    ELEMENTARY_CHARGE_C,
    EPSILON_0,
)

Sunlight = Literal["always", "never", "equinox"]
DebyeKind = Literal["electron", "combined"]

# Newton iterations of `balance_potential` (5-8 reach float64 precision, tests/test_plasma.py)
_NEWTON_STEPS = 12
_START_ABOVE_ZERO_V = 1e-300


class Plasma(eqx.Module):
    """A Maxwellian electron-ion plasma and the photoemission of sunlit surfaces (SI, T in eV).

    A pytree of arrays: vmap over it for dispersed environments. Build it with `make_plasma`.
    """

    electron_density_m3: Array
    electron_temperature_eV: Array
    ion_density_m3: Array
    ion_temperature_eV: Array
    ion_mass_amu: Array
    photo_current_A_m2: Array
    photo_temperature_eV: Array


def make_plasma(
    electron_density_m3: float,
    electron_temperature_eV: float,
    ion_density_m3: float | None = None,
    ion_temperature_eV: float | None = None,
    ion_mass_amu: float = 1.0,
    photo_current_A_m2: float = 2e-5,
    photo_temperature_eV: float = 2.0,
) -> Plasma:
    """Plasma from its parameters; the ions default to the electrons' density and temperature.

    Raises ValueError naming the parameter for a negative or non-finite density or current,
    or a non-positive temperature or ion mass.
    """
    n_i = electron_density_m3 if ion_density_m3 is None else ion_density_m3
    t_i = electron_temperature_eV if ion_temperature_eV is None else ion_temperature_eV
    values = {
        "electron_density_m3": electron_density_m3,
        "electron_temperature_eV": electron_temperature_eV,
        "ion_density_m3": n_i,
        "ion_temperature_eV": t_i,
        "ion_mass_amu": ion_mass_amu,
        "photo_current_A_m2": photo_current_A_m2,
        "photo_temperature_eV": photo_temperature_eV,
    }
    for name, v in values.items():
        positive = "temperature" in name or name == "ion_mass_amu"
        if not math.isfinite(v) or v < 0 or (positive and v == 0):
            raise ValueError(f"{name} must be {'> 0' if positive else '>= 0'} and finite, got {v}")
    return Plasma(**{k: jnp.asarray(v, dtype=float) for k, v in values.items()})


def thermal_current_density(density_m3, temperature_eV, mass_kg):
    """One-way thermal current density e n sqrt(e T / (2 pi m)), A/m^2 (Lai 2011)."""
    e = ELEMENTARY_CHARGE_C
    return e * density_m3 * jnp.sqrt(e * temperature_eV / (2.0 * jnp.pi * mass_kg))


def electron_current(potential_V, radius_m, plasma: Plasma):
    """OML electron collection I_e (A, negative) on a sphere (module docstring)."""
    t = plasma.electron_temperature_eV
    j = thermal_current_density(plasma.electron_density_m3, t, ELECTRON_MASS_KG)
    v = potential_V
    shape = jnp.where(v < 0, jnp.exp(jnp.minimum(v, 0.0) / t), 1.0 + jnp.maximum(v, 0.0) / t)
    return -j * 4.0 * jnp.pi * radius_m**2 * shape


def ion_current(potential_V, radius_m, plasma: Plasma):
    """OML ion collection I_i (A, positive) on a sphere (module docstring)."""
    t = plasma.ion_temperature_eV
    m_i = plasma.ion_mass_amu * ATOMIC_MASS_UNIT_KG
    j = thermal_current_density(plasma.ion_density_m3, t, m_i)
    v = potential_V
    shape = jnp.where(v < 0, 1.0 - jnp.minimum(v, 0.0) / t, jnp.exp(-jnp.maximum(v, 0.0) / t))
    return j * 4.0 * jnp.pi * radius_m**2 * shape


def photo_current(potential_V, radius_m, plasma: Plasma, sunlit):
    """Photoelectron current I_ph (A, positive) from the lit cross-section pi R^2 (module doc)."""
    v = potential_V
    shape = jnp.where(v <= 0, 1.0, jnp.exp(-jnp.maximum(v, 0.0) / plasma.photo_temperature_eV))
    return sunlit * plasma.photo_current_A_m2 * jnp.pi * radius_m**2 * shape


def sphere_current(potential_V, radius_m, plasma: Plasma, sunlit):
    """Net environment current I_e + I_i + I_ph on a sphere at potential V, A."""
    return (
        electron_current(potential_V, radius_m, plasma)
        + ion_current(potential_V, radius_m, plasma)
        + photo_current(potential_V, radius_m, plasma, sunlit)
    )


def craft_current(potentials_V: Array, radii_m: Array, membership: Array, plasma: Plasma, sunlit):
    """Environment current into each craft (N,), A: the sum over its spheres at its potential.

    I_c(V_c) = sum_k P_kc I(V_c; R_k) with the membership matrix P (M, N) of
    physics/electrostatics.py; ``sunlit`` (N,) or scalar, 0..1 (the craft's spheres share it).
    """
    sun = jnp.broadcast_to(jnp.asarray(sunlit, dtype=float), potentials_V.shape)
    i_k = sphere_current(membership @ potentials_V, radii_m, plasma, membership @ sun)
    return membership.T @ i_k


def craft_conductance(
    potentials_V: Array, radii_m: Array, membership: Array, plasma: Plasma, sunlit
) -> Array:
    """-dI_c/dV_c (N,), A/V: how fast the environment current falls as the craft's V rises.

    I_c depends on V_c only, so one forward-mode derivative with unit tangent gives the diagonal.
    """
    _, di = jax.jvp(
        lambda v: craft_current(v, radii_m, membership, plasma, sunlit),
        (potentials_V,),
        (jnp.ones_like(potentials_V),),
    )
    return -di


def balance_potential(
    offset_current_A: Array, radii_m: Array, membership: Array, plasma: Plasma, sunlit
) -> Array:
    """Potential V_c (N,) of each craft where I_c(V_c) + I_offset,c = 0, V.

    I_offset is a current held fixed (a saturated emitter; 0: the floating potential). The root
    is unique (I_c strictly decreasing) and found by Newton's method started at V = 0 on the
    side of the root (module docstring): monotone convergence, quadratic near the root, 5-8
    iterations for any plasma; NaN where it has not converged after `_NEWTON_STEPS` (no root:
    e.g. no plasma, or sunlight without electrons and no offset).
    """
    off = jnp.asarray(offset_current_A, dtype=float)

    def f(v):
        return craft_current(v, radii_m, membership, plasma, sunlit) + off

    def newton_step(v):
        fv, dfv = jax.jvp(f, (v,), (jnp.ones_like(v),))
        return v - fv / jnp.where(dfv < 0, dfv, jnp.nan)

    n = membership.shape[-1]
    # f(0) > 0: the root is positive, where f is convex; start just above 0 (the right
    # derivative of the photocurrent). f(0) < 0: it is negative, where f is concave; start at 0.
    v = jnp.where(f(jnp.zeros(n)) > 0, _START_ABOVE_ZERO_V, 0.0)
    v = jax.lax.fori_loop(0, _NEWTON_STEPS, lambda _, v: newton_step(v), v)
    v = jax.lax.stop_gradient(v)
    # one more Newton step: it checks convergence, and its derivative (v is stopped) is the
    # implicit-function one, dV/dp = -(dI/dp) / (dI/dV)
    v_next = newton_step(v)
    converged = jnp.abs(v_next - v) <= 1e-9 * (jnp.abs(v) + 1.0)
    return jnp.where(converged, v_next, jnp.nan)


def floating_potential(radii_m: Array, membership: Array, plasma: Plasma, sunlit) -> Array:
    """Floating potential of each craft (N,), V: the root of its net environment current."""
    return balance_potential(jnp.zeros(membership.shape[-1]), radii_m, membership, plasma, sunlit)


def debye_length(plasma: Plasma, kind: DebyeKind = "electron") -> Array:
    """Debye length, m: sqrt(eps0 k T_e / (n_e e^2)) (``electron``), or combined with the ions.

    ``combined``: 1/lambda^2 = 1/lambda_De^2 + 1/lambda_Di^2 (module docstring). kT/e = T in V,
    so eps0 k T / (n e^2) = eps0 T / (n e).
    """
    e = ELEMENTARY_CHARGE_C
    inv_e = plasma.electron_density_m3 * e / (EPSILON_0 * plasma.electron_temperature_eV)
    if kind == "electron":
        return 1.0 / jnp.sqrt(inv_e)
    if kind == "combined":
        inv_i = plasma.ion_density_m3 * e / (EPSILON_0 * plasma.ion_temperature_eV)
        return 1.0 / jnp.sqrt(inv_e + inv_i)
    raise ValueError(f"kind must be 'electron' or 'combined', got {kind!r}")


def sun_direction(t_s, mean_motion, sun_angle_rad=0.0) -> Array:
    """Unit vector to the Sun in the Hill frame at time t: (cos a, sin a, 0), a = phi0 - W t."""
    a = sun_angle_rad - mean_motion * t_s
    return jnp.stack([jnp.cos(a), jnp.sin(a), jnp.zeros_like(a)], axis=-1)


def sunlit_fraction(
    t_s,
    rho: Array,
    mean_motion,
    orbit_radius_m,
    sunlight: Sunlight,
    sun_angle_rad=0.0,
    earth_radius_m=EARTH_RADIUS_M,
) -> Array:
    """1 where a craft at Hill position rho (N, 3) is sunlit at time t, else 0 (N,).

    ``sunlight`` is static: "always", "never", or "equinox" (cylindrical shadow, module
    docstring): in shadow where p . s < 0 and |p - (p . s) s| < R_E, p = (r_c + x, y, z).
    """
    n = rho.shape[0]
    if sunlight == "always":
        return jnp.ones((n,))
    if sunlight == "never":
        return jnp.zeros((n,))
    if sunlight != "equinox":
        raise ValueError(f"sunlight must be 'always', 'never' or 'equinox', got {sunlight!r}")
    s = sun_direction(t_s, mean_motion, sun_angle_rad)
    p = rho.at[:, 0].add(orbit_radius_m)
    along = p @ s
    perp = jnp.linalg.norm(p - along[:, None] * s[None, :], axis=-1)
    return jnp.where((along < 0) & (perp < earth_radius_m), 0.0, 1.0)


class Environment(eqx.Module):
    """The plasma around a formation and its sunlight, as the truth model uses them (a pytree).

    plasma: `Plasma`; sun_angle_rad: phi0 of `sun_direction`; sunlight (static): "always",
    "never" or "equinox"; debye (static): the kind of `debye_length` that gives the model's
    Debye length, or None where the scenario gives its own (``physics.debye_length_m``).
    """

    plasma: Plasma
    sun_angle_rad: Array
    sunlight: Sunlight = eqx.field(static=True, default="always")
    debye: DebyeKind | None = eqx.field(static=True, default=None)

    def sunlit(self, t_s, rho: Array, mean_motion, orbit_radius_m) -> Array:
        """`sunlit_fraction` of craft at Hill positions rho (N, 3) at time t (N,)."""
        return sunlit_fraction(
            t_s, rho, mean_motion, orbit_radius_m, self.sunlight, self.sun_angle_rad
        )

    def debye_length_m(self) -> Array:
        """The plasma's Debye length (`debye_length` of kind ``debye``; electron if None), m."""
        return debye_length(self.plasma, self.debye or "electron")
