"""Multi-sphere electrostatics of craft made of conducting spheres (docs/physics.md#electrostatics).

The multi-sphere method (MSM; Stevenson & Schaub 2013, "Multi-Sphere Method for modeling
spacecraft electrostatic forces and torques", Adv. Space Res. 51(1), 10-20) replaces each
conducting craft by M_c spheres. With M spheres in all, at centres r_k with radii R_k, the sphere
potentials V_k and charges q_k are related by the elastance matrix S (M x M, 1/F):

    V = S q,   S_kk = k_c / (R_k (1 + R_k/lambda)),   S_kl = k_c exp(-r_kl/lambda) / r_kl,

r_kl = |r_k - r_l|. In vacuum (lambda = inf) this is the MSM matrix of Stevenson & Schaub and of
Basilisk's ``msmForceTorque`` (S_kk = k_c/R_k, S_kl = k_c/r_kl). With Debye shielding the self
term is the Debye-Hueckel isolated sphere, q = 4 pi eps0 R V (1 + R/lambda) (physics/coulomb.py
`sphere_charge`; Schaub, Parker & King 2004), and the mutual term is the shielded (Yukawa)
potential of a point charge, k_c q exp(-r/lambda)/r (seed paper Eq. 10), the potential whose
gradient gives the shielded force of physics/coulomb.py. Both are the linearised (Debye-Hueckel)
theory; the
exact linearised potential outside a shielded sphere is k_c q exp(-(r - R)/lambda) /
(r (1 + R/lambda)), which differs from the point-charge form by exp(R/lambda)/(1 + R/lambda) =
1 + O((R/lambda)^2): the mutual terms are accurate to second order in R/lambda and S stays
symmetric. No peer implements the shielded MSM (Basilisk's module is vacuum-only).

Every sphere of craft c is at that craft's potential: V_sphere = P V_craft with the membership
matrix P (M x N, P_kc = 1 if sphere k belongs to craft c). Then

    q = S^-1 P V,   Q = P^T q = C V,   C = P^T S^-1 P   (N x N craft capacitance matrix, F),

so V = C^-1 Q for given craft charges Q. The force on sphere k is the sum of the shielded
pairwise forces (physics/coulomb.py `coulomb_force`) from the spheres of the other craft,

    F_k = sum_{l not in craft(k)} k_c q_k q_l h(r_kl) / r_kl^2 (r_k - r_l) / r_kl,
    h(r) = (1 + r/lambda) exp(-r/lambda),

the force on craft c is F_c = sum_{k in c} F_k and the torque about its centre of mass (the
craft's position) is tau_c = sum_{k in c} d_k x F_k, d_k = r_k - rho_c the sphere's offset.
Forces between spheres of one craft are internal: they cancel in F_c and, being central, in
tau_c, and are left out (as in Basilisk). Attitude is not modelled: offsets are in the Hill
frame (docs/actuation.md).
"""

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from coulomb_formation.physics.coulomb import debye_factor


class SphereLayout(eqx.Module):
    """The spheres of N craft (a pytree; vmap over its arrays for dispersed layouts).

    offsets_m (M, 3): sphere centres relative to their craft's centre of mass, Hill-frame axes;
    radii_m (M,); membership (M, N): P_kc = 1 where sphere k belongs to craft c, else 0.
    """

    offsets_m: Array
    radii_m: Array
    membership: Array

    @property
    def n_craft(self) -> int:
        return self.membership.shape[-1]

    @property
    def n_spheres(self) -> int:
        return self.membership.shape[-2]


def layout_problems(
    spheres: Sequence[Sequence[tuple[Sequence[float], float]]],
) -> list[tuple[int, int | None, str]]:
    """What is wrong with a layout (a list per craft of (offset_m (3,), radius_m) pairs):
    (craft index, sphere index or None for the craft as a whole, message), 0-based; [] if
    nothing.

    The rules: every craft has a sphere; radii are > 0 and finite; offsets are three finite
    numbers; no sphere's centre lies inside another sphere of the same craft
    (|d_k - d_l| < max(R_k, R_l)); each craft's own (vacuum) elastance block is positive
    definite. Spheres may touch or partly overlap, as MSM models often do.
    """
    problems: list[tuple[int, int | None, str]] = []
    for c, craft in enumerate(spheres):
        if len(craft) == 0:
            problems.append((c, None, "needs at least one sphere"))
            continue
        good = True
        for k, (offset, radius) in enumerate(craft):
            d = np.asarray(offset, dtype=float)
            if d.shape != (3,) or not np.all(np.isfinite(d)):
                problems.append((c, k, "offset_m must be 3 finite numbers"))
                good = False
            if not (np.isfinite(radius) and radius > 0):
                problems.append((c, k, "radius_m must be > 0 and finite"))
                good = False
        if not good:
            continue
        off = np.array([np.asarray(o, dtype=float) for o, _ in craft])
        rad = np.array([float(r) for _, r in craft])
        for k in range(len(rad)):
            for m in range(k + 1, len(rad)):
                dist = float(np.linalg.norm(off[k] - off[m]))
                if dist < max(rad[k], rad[m]):
                    problems.append(
                        (
                            c,
                            m,
                            f"{dist:g} m from sphere {k + 1}, a centre inside the other sphere "
                            f"(radii {rad[k]:g}, {rad[m]:g} m)",
                        )
                    )
        if len(problems) and problems[-1][0] == c:
            continue
        d = np.linalg.norm(off[:, None, :] - off[None, :, :], axis=-1)
        block = np.where(np.eye(len(rad), dtype=bool), 1.0 / rad, 1.0 / np.where(d > 0, d, 1))
        if np.linalg.eigvalsh(block)[0] <= 0:
            problems.append((c, None, "its spheres' elastance is not positive definite"))
    return problems


def sphere_layout(
    spheres: Sequence[Sequence[tuple[Sequence[float], float]]],
) -> SphereLayout:
    """Layout from a list per craft of (offset_m (3,), radius_m) pairs; each craft needs one.

    ValueError naming the craft and sphere (1-based) for what `layout_problems` finds.
    """
    problems = layout_problems(spheres)
    if problems:
        c, k, msg = problems[0]
        where = f"craft {c + 1}" + ("" if k is None else f", sphere {k + 1}")
        raise ValueError(f"{where}: {msg}")
    offsets = [np.asarray(o, dtype=float) for craft in spheres for o, _ in craft]
    radii = [float(r) for craft in spheres for _, r in craft]
    owner = np.array([c for c, craft in enumerate(spheres) for _ in craft])
    membership = (owner[:, None] == np.arange(len(spheres))[None, :]).astype(float)
    return SphereLayout(
        offsets_m=jnp.asarray(np.array(offsets)),
        radii_m=jnp.asarray(np.array(radii)),
        membership=jnp.asarray(membership),
    )


def craft_extents_m(layout_spheres: Sequence[Sequence[tuple[Sequence[float], float]]]) -> list:
    """max_k (|d_k| + R_k) of each craft, m: the radius of the ball about its centre of mass
    that holds all its spheres (the contact distance of two craft is the sum of theirs)."""
    return [
        max(float(np.linalg.norm(np.asarray(d, dtype=float))) + float(r) for d, r in craft)
        for craft in layout_spheres
    ]


def single_sphere_layout(radii_m: ArrayLike) -> SphereLayout:
    """One sphere per craft at its centre of mass (today's point-charge craft)."""
    r = jnp.atleast_1d(jnp.asarray(radii_m, dtype=float))
    n = r.shape[0]
    return SphereLayout(offsets_m=jnp.zeros((n, 3)), radii_m=r, membership=jnp.eye(n))


def sphere_positions(rho: Array, layout: SphereLayout) -> Array:
    """Sphere centres r_k = rho_craft(k) + d_k (M, 3), m, from craft positions rho (N, 3)."""
    return layout.membership @ rho + layout.offsets_m


def pair_geometry(positions: Array):
    """Differences r_k - r_l (M, M, 3), distances (M, M) with 1 on the diagonal (so that they
    and their derivatives stay finite there), and the diagonal mask."""
    m = positions.shape[0]
    d = positions[:, None, :] - positions[None, :, :]
    eye = jnp.eye(m, dtype=bool)
    r = jnp.sqrt(jnp.where(eye, 1.0, jnp.sum(d**2, axis=-1)))  # safe for autodiff
    return d, r, eye


def elastance_matrix(
    positions: Array, radii_m: Array, coulomb_constant: ArrayLike, debye_length_m: ArrayLike
) -> Array:
    """S (M, M) in 1/F: S_kk = k_c/(R_k (1 + R_k/lambda)), S_kl = k_c e^(-r_kl/lambda)/r_kl.

    docs/physics.md#electrostatics; lambda = inf is vacuum (Stevenson & Schaub 2013).
    """
    _, r, eye = pair_geometry(positions)
    mutual = coulomb_constant * jnp.exp(-r / debye_length_m) / r
    self_term = coulomb_constant / (radii_m * (1.0 + radii_m / debye_length_m))
    return jnp.where(eye, jnp.diag(self_term), mutual)


# up to this size the Cholesky factorisation is written out element by element: under vmap that
# is a few hundred elementwise operations on the batch, far cheaper on CPU than batched LAPACK
_UNROLLED_MAX = 16


def spd_solve(a: Array, b: Array) -> Array:
    """x = A^-1 b for a symmetric positive definite A (n, n), b (n,) or (n, k).

    Cholesky, A = L L^T, then two triangular solves. NaN where A is not positive definite
    (e.g. overlapping spheres of different craft), never a silently wrong solution.
    """
    n = a.shape[-1]
    if n > _UNROLLED_MAX:
        chol = jnp.linalg.cholesky(a)
        z = jax.scipy.linalg.solve_triangular(chol, b, lower=True)
        return jax.scipy.linalg.solve_triangular(chol.T, z, lower=False)
    low: list[list[Array]] = [[] for _ in range(n)]
    for j in range(n):
        d = a[j, j] - sum((low[j][k] ** 2 for k in range(j)), start=jnp.zeros_like(a[j, j]))
        low[j].append(jnp.sqrt(jnp.where(d > 0, d, jnp.nan)))
        for i in range(j + 1, n):
            off = a[i, j] - sum(
                (low[i][k] * low[j][k] for k in range(j)), start=jnp.zeros_like(a[i, j])
            )
            low[i].append(off / low[j][j])
    y: list[Array] = []
    for i in range(n):  # L y = b
        acc = b[i] - sum((low[i][k] * y[k] for k in range(i)), start=jnp.zeros_like(b[i]))
        y.append(acc / low[i][i])
    x: list[Array] = [jnp.zeros_like(b[0])] * n
    for i in reversed(range(n)):  # L^T x = y
        acc = y[i] - sum((low[k][i] * x[k] for k in range(i + 1, n)), start=jnp.zeros_like(y[i]))
        x[i] = acc / low[i][i]
    return jnp.stack(x)


def charge_distribution(elastance: Array, membership: Array) -> Array:
    """X = S^-1 P (M, N), F: sphere charges per volt of each craft, q = X V and C = P^T X."""
    return spd_solve(elastance, membership)


def capacitance_matrix(elastance: Array, membership: Array) -> Array:
    """Craft capacitance matrix C = P^T S^-1 P (N, N), F: craft charges Q = C V."""
    return membership.T @ spd_solve(elastance, membership)


def sphere_charges(elastance: Array, membership: Array, potentials_V: Array) -> Array:
    """Sphere charges q = S^-1 P V (M,), C, with every sphere at its craft's potential V (N,)."""
    return spd_solve(elastance, membership @ potentials_V)


def craft_potentials(capacitance: Array, charges_C: Array) -> Array:
    """Craft potentials V = C^-1 Q (N,), V, that carry the craft charges Q (N,)."""
    return spd_solve(capacitance, charges_C)


def sphere_forces(
    positions: Array,
    charges_C: Array,
    membership: Array,
    coulomb_constant: ArrayLike,
    debye_length_m: ArrayLike,
) -> Array:
    """Force on each sphere from the spheres of the other craft (M, 3), N (module docstring).

    Magnitude k_c q_k q_l h(r)/r^2 as physics/coulomb.py `coulomb_force`, positive = repulsive.
    """
    d, r, _ = pair_geometry(positions)
    other = (membership @ membership.T) < 0.5  # also excludes the diagonal
    return pair_forces(d, r, other, charges_C, coulomb_constant, debye_length_m)


def pair_force_vectors(d, r, mask, charges_C, coulomb_constant, debye_length_m) -> Array:
    """Force on sphere k from sphere l, k_c q_k q_l h(r_kl)/r_kl^2 (r_k - r_l)/r_kl, where
    ``mask`` (M, M) is true, else 0 (M, M, 3), N: the shielded law of physics/coulomb.py
    `coulomb_force`, from the differences d and distances r of `pair_geometry`."""
    qq = charges_C[:, None] * charges_C[None, :]
    mag = coulomb_constant * qq * debye_factor(r, debye_length_m) / r**2
    mag = jnp.where(mask, mag, 0.0)
    return (mag / r)[..., None] * d


def pair_forces(d, r, mask, charges_C, coulomb_constant, debye_length_m) -> Array:
    """The force on each sphere from the others where ``mask`` (`pair_force_vectors` summed
    over l), (M, 3), N."""
    return jnp.sum(pair_force_vectors(d, r, mask, charges_C, coulomb_constant, debye_length_m), 1)


class Electrostatics(eqx.Module):
    """The multi-sphere solution for given craft potentials (SI, Hill-frame axes).

    sphere_charges_C (M,), craft_charges_C (N,) = P^T q, forces_N (N, 3), torques_Nm (N, 3)
    about each craft's centre of mass, capacitance_F (N, N) = C.
    """

    sphere_charges_C: Array
    craft_charges_C: Array
    forces_N: Array
    torques_Nm: Array
    capacitance_F: Array


def solve_electrostatics(
    rho: Array,
    potentials_V: Array,
    layout: SphereLayout,
    coulomb_constant: ArrayLike,
    debye_length_m: ArrayLike,
) -> Electrostatics:
    """Charges, forces and torques of craft at positions rho (N, 3) held at potentials V (N,).

    q = S^-1 P V, F_c = sum_{k in c} F_k, tau_c = sum_{k in c} d_k x F_k (module docstring).
    """
    pos = sphere_positions(rho, layout)
    s = elastance_matrix(pos, layout.radii_m, coulomb_constant, debye_length_m)
    p = layout.membership
    x = charge_distribution(s, p)
    q = x @ potentials_V
    f_k = sphere_forces(pos, q, p, coulomb_constant, debye_length_m)
    return Electrostatics(
        sphere_charges_C=q,
        craft_charges_C=p.T @ q,
        forces_N=p.T @ f_k,
        torques_Nm=p.T @ jnp.cross(layout.offsets_m, f_k),
        capacitance_F=p.T @ x,
    )


def craft_capacitance(
    rho: Array, layout: SphereLayout, coulomb_constant: ArrayLike, debye_length_m: ArrayLike
) -> Array:
    """C = P^T S^-1 P (N, N), F, at craft positions rho (N, 3)."""
    pos = sphere_positions(rho, layout)
    s = elastance_matrix(pos, layout.radii_m, coulomb_constant, debye_length_m)
    return capacitance_matrix(s, layout.membership)


def isolated_capacitance(
    layout: SphereLayout, coulomb_constant: ArrayLike, debye_length_m: ArrayLike
) -> Array:
    """Capacitance of each craft alone (N,), F: C_c = 1_c^T S_c^-1 1_c with S_c its own spheres'
    block of S (the mutual terms between craft dropped). One sphere: R (1 + R/lambda) / k_c,
    the isolated sphere of physics/coulomb.py `sphere_charge`."""
    s = elastance_matrix(layout.offsets_m, layout.radii_m, coulomb_constant, debye_length_m)
    p = layout.membership
    own = (p @ p.T) > 0.5
    return jnp.sum(p * spd_solve(jnp.where(own, s, 0.0), p), axis=0)


def craft_pair_forces(
    rho: Array,
    charges_C: Array,
    layout: SphereLayout,
    coulomb_constant: ArrayLike,
    debye_length_m: ArrayLike,
) -> Array:
    """Force on craft i from craft j (N, N, 3), N: the sum of the pairwise sphere forces between
    their spheres (module docstring), zero on the diagonal; ``charges_C`` are the sphere
    charges (M,). Summed over j it is the force on craft i of `solve_electrostatics`."""
    pos = sphere_positions(rho, layout)
    d, r, _ = pair_geometry(pos)
    p = layout.membership
    f_kl = pair_force_vectors(d, r, (p @ p.T) < 0.5, charges_C, coulomb_constant, debye_length_m)
    return jnp.einsum("ki,kla,lj->ija", p, f_kl, p)
