"""The truth model: N free point-mass craft in the Hill frame of a circular reference orbit.

Frame and state
---------------
Hill frame H of a circular reference orbit of radius r_c and mean motion W (W^2 r_c^3 = mu):
x radial outward, y along-track, z orbit normal; H rotates at W about z. The state of N craft is
an array ``y`` of shape (N, 6), one row per craft,

    y[i] = (x_i, y_i, z_i, vx_i, vy_i, vz_i)     (m, m/s; velocity relative to the rotating frame)

so ``y[:, :3]`` are the positions rho_i and ``y[:, 3:]`` the velocities. Linear analysis flattens
it row-major (``y.reshape(-1)``, length 6N).

Equations of motion (Vallado, *Fundamentals of Astrodynamics*, 4th ed., Sec. 6.8; Schaub &
Junkins, *Analytical Mechanics of Space Systems*, Sec. 14.6)
------------------------------------------------------------------------------------------------
    rho_i'' = g(rho_i) - 2 W z x rho_i' - W z x (W z x rho_i) + (1/m_i) sum_j F_ij

with the relative two-body gravity of a craft at R + rho (R = r_c x_hat, the reference orbit)

    g(rho) = -mu (R + rho)/|R + rho|^3 + mu/r_c^2 x_hat                         (gravity="exact")
    g(rho) = W^2 (2 x, -y, -z)                                                   (gravity="linear")

The linear option gives the Clohessy-Wiltshire (Hill) equations
x'' = 3W^2 x + 2W y', y'' = -2W x', z'' = -W^2 z. The Coulomb force of craft j on craft i is the
Debye-shielded force along the line between them (positive = repulsive, physics/coulomb.py)

    F_ij = k_c q_i q_j h(r_ij)/r_ij^2 (rho_i - rho_j)/r_ij,   h(r) = (1 + r/lambda) e^(-r/lambda).

Round-off in the exact gravity
------------------------------
r_c ~ 4.2e7 m and rho ~ 40 m: the naive difference of the two gravity terms loses about
log10(r_c/rho) ~ 6 of the 16 digits. With a = x/r_c, b = |rho|^2/r_c^2, q = 2a + b (so that
|R + rho|^2 = r_c^2 (1 + q), computed without cancellation) the acceleration is rewritten as

    g(rho) = -W^2 (1 + q)^(-3/2) rho - W^2 r_c expm1(-3/2 log1p(q)) x_hat

and the potential (g = -grad U, U(0) = 0) as

    U(rho) = -mu/|R + rho| + mu/r_c - mu x/r_c^2
           = W^2 r_c^2 [b - a q (s + 2)/(s + 1)] / [s (s + 1)],   s = sqrt(1 + q),

an exact algebraic identity in which no first-order term cancels: both are accurate to a few
ulps of their own size.

Jacobi integral
---------------
With constant charges the rotating-frame system is conservative and time-invariant, so

    C = sum_i m_i [ |rho_i'|^2/2 - W^2 (x_i^2 + y_i^2)/2 + U(rho_i) ]
        + sum_{i<j} k_c q_i q_j e^(-r_ij/lambda)/r_ij

is constant (kinetic + centrifugal + gravitational + Coulomb potential; Coriolis does no work).
For gravity="linear", U(rho) = W^2 (-x^2 + (y^2 + z^2)/2).

The centre of mass feels no Coulomb force (F_ij = -F_ji). With linear gravity it therefore obeys
the Clohessy-Wiltshire equations exactly; with exact gravity the mean of g(rho_i) differs from
g(mean rho) at second order, by the tidal self-term of size W^2 |rho_i - rho_cm|^2 / r_c: with
d_i = rho_i - rho_cm, (3 W^2 / (2 r_c)) mean_i (-2 dx^2 + dy^2 + dz^2, 2 dx dy, 2 dx dz), which is
-3.1e-13 m/s^2 (radial) for the paper's 40 m / 30 m radial line (docs/physics.md#truth-model).
"""

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from coulomb_formation.constants import COULOMB_CONSTANT_CODATA, GEO_MEAN_MOTION, MU_EARTH
from coulomb_formation.physics.coulomb import shielded_potential_factor
from coulomb_formation.physics.electrostatics import pair_forces, pair_geometry

Gravity = Literal["exact", "linear"]
AXIS_NAMES = ("x", "y", "z")


class CartesianParams(eqx.Module):
    """Parameters of the N-craft truth model (SI). A pytree: batches can vmap over its arrays.

    ``gravity`` is static (a compile-time switch). debye_length_m = inf means vacuum.
    """

    mean_motion: Array  # W, rad/s
    orbit_radius_m: Array  # r_c, m (W^2 r_c^3 is the gravitational parameter used)
    masses_kg: Array  # (N,)
    radii_m: Array  # (N,), sphere radii (potentials, collisions)
    coulomb_constant: Array  # N m^2 / C^2
    debye_length_m: Array
    gravity: Gravity = eqx.field(static=True, default="exact")

    @property
    def n_craft(self) -> int:
        return self.masses_kg.shape[-1]


def orbit_radius_from_mean_motion(mean_motion: ArrayLike, mu: float = MU_EARTH) -> Array:
    """Circular-orbit radius r = (mu / W^2)^(1/3), m."""
    return (mu / jnp.asarray(mean_motion) ** 2) ** (1.0 / 3.0)


def mean_motion_from_orbit_radius(radius_m: ArrayLike, mu: float = MU_EARTH) -> Array:
    """Circular-orbit mean motion W = sqrt(mu / r^3), rad/s."""
    return jnp.sqrt(mu / jnp.asarray(radius_m) ** 3)


def make_params(
    masses_kg: ArrayLike,
    radii_m: ArrayLike | None = None,
    *,
    mean_motion: ArrayLike | None = None,
    orbit_radius_m: ArrayLike | None = None,
    coulomb_constant: ArrayLike = COULOMB_CONSTANT_CODATA,
    debye_length_m: ArrayLike = jnp.inf,
    gravity: Gravity = "exact",
) -> CartesianParams:
    """Build CartesianParams; give the mean motion or the orbit radius (default: GEO).

    The other one follows from mu = MU_EARTH (W^2 r_c^3 = mu).
    """
    if gravity not in ("exact", "linear"):
        raise ValueError(f"gravity must be 'exact' or 'linear', got {gravity!r}")
    if mean_motion is not None and orbit_radius_m is not None:
        raise ValueError("give mean_motion or orbit_radius_m, not both")
    if orbit_radius_m is not None:
        w = mean_motion_from_orbit_radius(orbit_radius_m)
        r = jnp.asarray(orbit_radius_m, dtype=float)
    else:
        w = jnp.asarray(GEO_MEAN_MOTION if mean_motion is None else mean_motion, dtype=float)
        r = orbit_radius_from_mean_motion(w)
    m = jnp.atleast_1d(jnp.asarray(masses_kg, dtype=float))
    rad = jnp.ones_like(m) if radii_m is None else jnp.broadcast_to(jnp.asarray(radii_m), m.shape)
    return CartesianParams(
        mean_motion=w,
        orbit_radius_m=r,
        masses_kg=m,
        radii_m=jnp.asarray(rad, dtype=float),
        coulomb_constant=jnp.asarray(coulomb_constant, dtype=float),
        debye_length_m=jnp.asarray(debye_length_m, dtype=float),
        gravity=gravity,
    )


def _gravity_ratios(rho: Array, r_c: Array):
    """a = x/r_c, b = |rho|^2/r_c^2, q = 2a + b  (|R + rho|^2 = r_c^2 (1 + q))."""
    a = rho[..., 0] / r_c
    b = jnp.sum(rho**2, axis=-1) / r_c**2
    return a, b, 2.0 * a + b


def gravity_acceleration(rho: Array, params: CartesianParams) -> Array:
    """Relative gravity g(rho) in the Hill frame (without frame terms), shape like rho, m/s^2."""
    w2 = params.mean_motion**2
    if params.gravity == "linear":
        return w2 * jnp.stack([2.0 * rho[..., 0], -rho[..., 1], -rho[..., 2]], axis=-1)
    r_c = params.orbit_radius_m
    _, _, q = _gravity_ratios(rho, r_c)
    l1p = jnp.log1p(q)
    radial = -w2 * r_c * jnp.expm1(-1.5 * l1p)  # W^2 r_c (1 - (1+q)^(-3/2))
    out = -(w2 * jnp.exp(-1.5 * l1p))[..., None] * rho
    return out.at[..., 0].add(radial)


def gravity_potential(rho: Array, params: CartesianParams) -> Array:
    """U(rho) per unit mass with g = -grad U and U(0) = 0 (m^2/s^2), see the module docstring."""
    w2 = params.mean_motion**2
    x, y, z = rho[..., 0], rho[..., 1], rho[..., 2]
    if params.gravity == "linear":
        return w2 * (-(x**2) + 0.5 * (y**2 + z**2))
    r_c = params.orbit_radius_m
    a, b, q = _gravity_ratios(rho, r_c)
    s = jnp.sqrt(1.0 + q)
    return w2 * r_c**2 * (b - a * q * (s + 2.0) / (s + 1.0)) / (s * (s + 1.0))


def frame_acceleration(rho: Array, vel: Array, mean_motion: Array) -> Array:
    """Coriolis + centrifugal: -2 W z x v - W z x (W z x rho).

    = (2 W vy + W^2 x, -2 W vx + W^2 y, 0).
    """
    w = mean_motion
    return jnp.stack(
        [
            2.0 * w * vel[..., 1] + w**2 * rho[..., 0],
            -2.0 * w * vel[..., 0] + w**2 * rho[..., 1],
            jnp.zeros_like(rho[..., 2]),
        ],
        axis=-1,
    )


def pair_distances(rho: Array) -> Array:
    """Distances r_ij (N, N) in m, zero on the diagonal."""
    _, r, eye = pair_geometry(rho)
    return jnp.where(eye, 0.0, r)


def coulomb_forces(rho: Array, charges_C: Array, params: CartesianParams) -> Array:
    """Net Coulomb force on each craft, (N, 3) in N.

    F_i = sum_j k_c q_i q_j h(r_ij)/r_ij^2 (rho_i - rho_j)/r_ij.
    """
    d, r, eye = pair_geometry(rho)
    return pair_forces(d, r, ~eye, charges_C, params.coulomb_constant, params.debye_length_m)


def coulomb_energy(rho: Array, charges_C: Array, params: CartesianParams) -> Array:
    """Total Coulomb energy sum_{i<j} k_c q_i q_j e^(-r/lambda)/r, J (seed paper Eq. 10)."""
    _, r, eye = pair_geometry(rho)
    qq = charges_C[:, None] * charges_C[None, :]
    e = params.coulomb_constant * qq * shielded_potential_factor(r, params.debye_length_m) / r
    return 0.5 * jnp.sum(jnp.where(eye, 0.0, e))


def accelerations(y: Array, charges_C: Array, params: CartesianParams) -> Array:
    """rho_i'' for every craft, (N, 3) in m/s^2."""
    return accelerations_from_forces(y, coulomb_forces(y[:, :3], charges_C, params), params)


def accelerations_from_forces(y: Array, forces_N: Array, params: CartesianParams) -> Array:
    """rho_i'' (N, 3), m/s^2, under gravity, the frame terms and the forces (N, 3) in N (e.g.
    the multi-sphere forces of models/actuation.py)."""
    rho, vel = y[:, :3], y[:, 3:]
    f_c = forces_N / params.masses_kg[:, None]
    return (
        gravity_acceleration(rho, params) + frame_acceleration(rho, vel, params.mean_motion) + f_c
    )


def state_derivative(y: Array, charges_C: Array, params: CartesianParams) -> Array:
    """dy/dt for the (N, 6) state: (velocities, accelerations)."""
    return jnp.concatenate([y[:, 3:], accelerations(y, charges_C, params)], axis=1)


def vector_field(t, y, args):
    """diffrax ODETerm signature with args = (charges_C, params): constant charges."""
    charges_C, params = args
    return state_derivative(y, charges_C, params)


def jacobi_integral(y: Array, charges_C: Array, params: CartesianParams) -> Array:
    """The rotating-frame energy C (J), constant for constant charges (module docstring)."""
    rho, vel = y[:, :3], y[:, 3:]
    m = params.masses_kg
    w2 = params.mean_motion**2
    per_craft = (
        0.5 * jnp.sum(vel**2, axis=-1)
        - 0.5 * w2 * (rho[:, 0] ** 2 + rho[:, 1] ** 2)
        + gravity_potential(rho, params)
    )
    return jnp.sum(m * per_craft) + coulomb_energy(rho, charges_C, params)


def centre_of_mass(y: Array, masses_kg: Array) -> Array:
    """Mass-weighted mean of the craft states y (..., N, 6): CoM position (m), velocity (m/s)."""
    return jnp.sum(masses_kg[:, None] * y, axis=-2) / jnp.sum(masses_kg)
