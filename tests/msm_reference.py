"""Plain numpy/scipy references for the electrostatics, plasma and actuation tests.

Written from the equations (docs/physics.md#electrostatics, #plasma, #actuation) with loops and
scipy.constants, without calling the code under test.
"""

import numpy as np
from scipy import constants as sc
from scipy.optimize import brentq

KC = 1.0 / (4.0 * np.pi * sc.epsilon_0)


def mrp_to_dcm(sigma):
    """[BN] from modified Rodrigues parameters (Schaub & Junkins, Analytical Mechanics of Space
    Systems, Sec. 3.7): I + (8 [s~]^2 - 4 (1 - s^2) [s~]) / (1 + s^2)^2."""
    s = np.asarray(sigma, dtype=float)
    s2 = s @ s
    tilde = np.array([[0, -s[2], s[1]], [s[2], 0, -s[0]], [-s[1], s[0], 0]])
    return np.eye(3) + (8 * tilde @ tilde - 4 * (1 - s2) * tilde) / (1 + s2) ** 2


def msm(craft_positions, craft_spheres, potentials, kc=KC, lam=np.inf):
    """Sphere charges (list per craft), craft forces (N, 3), torques (N, 3), capacitance (N, N).

    craft_spheres: per craft a list of (offset (3,), radius). Loops over every pair.
    """
    centres, radii, owner, offsets = [], [], [], []
    for c, spheres in enumerate(craft_spheres):
        for d, r in spheres:
            offsets.append(np.asarray(d, dtype=float))
            centres.append(np.asarray(craft_positions[c], dtype=float) + offsets[-1])
            radii.append(r)
            owner.append(c)
    m, n = len(radii), len(craft_spheres)
    s = np.zeros((m, m))
    for k in range(m):
        for j in range(m):
            if k == j:
                s[k, k] = kc / (radii[k] * (1 + radii[k] / lam))
            else:
                r = np.linalg.norm(centres[k] - centres[j])
                s[k, j] = kc * np.exp(-r / lam) / r
    v_sph = np.array([potentials[owner[k]] for k in range(m)])
    q = np.linalg.solve(s, v_sph)
    forces, torques = np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(m):
        f = np.zeros(3)
        for j in range(m):
            if owner[j] == owner[k]:
                continue
            d = centres[k] - centres[j]
            r = np.linalg.norm(d)
            h = (1 + r / lam) * np.exp(-r / lam)
            f += kc * q[k] * q[j] * h / r**2 * d / r
        forces[owner[k]] += f
        torques[owner[k]] += np.cross(offsets[k], f)
    sinv = np.linalg.inv(s)
    cap = np.zeros((n, n))
    for a in range(m):
        for b in range(m):
            cap[owner[a], owner[b]] += sinv[a, b]
    per_craft = [q[[k for k in range(m) if owner[k] == c]] for c in range(n)]
    return per_craft, forces, torques, cap


def oml_current(v, radius, n_e, t_e, n_i, t_i, m_i_amu=1.0, j_ph=2e-5, t_ph=2.0, sunlit=0.0):
    """Net OML current (A) on a sphere at potential v (V): electrons + ions + photoelectrons."""
    e = sc.e
    area = 4 * np.pi * radius**2
    je = e * n_e * np.sqrt(e * t_e / (2 * np.pi * sc.m_e))
    ji = e * n_i * np.sqrt(e * t_i / (2 * np.pi * m_i_amu * sc.atomic_mass))
    i_e = -je * area * (np.exp(v / t_e) if v < 0 else 1 + v / t_e)
    i_i = ji * area * (1 - v / t_i if v < 0 else np.exp(-v / t_i))
    i_ph = sunlit * j_ph * np.pi * radius**2 * (1.0 if v <= 0 else np.exp(-v / t_ph))
    return i_e + i_i + i_ph


def root(f, lo=-1e6, hi=1e6):
    """brentq root of f on [lo, hi] at full precision."""
    return brentq(f, lo, hi, xtol=1e-12, rtol=4 * np.finfo(float).eps, maxiter=500)


def msm_arrays(craft_positions, craft_spheres, kc=KC, lam=np.inf):
    """The same solve as `msm`, vectorised with numpy broadcasting (for references that call it
    thousands of times): returns a function of the craft potentials V (N,) giving (sphere
    charges (M,), craft forces (N, 3)), and the capacitance matrix (N, N)."""
    owner = np.array([c for c, spheres in enumerate(craft_spheres) for _ in spheres])
    offsets = np.array([d for spheres in craft_spheres for d, _ in spheres], dtype=float)
    radii = np.array([r for spheres in craft_spheres for _, r in spheres], dtype=float)
    centres = np.asarray(craft_positions, dtype=float)[owner] + offsets
    diff = centres[:, None, :] - centres[None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    np.fill_diagonal(dist, 1.0)
    s = kc * np.exp(-dist / lam) / dist
    np.fill_diagonal(s, kc / (radii * (1 + radii / lam)))
    p = (owner[:, None] == np.arange(len(craft_spheres))[None, :]).astype(float)
    sinv_p = np.linalg.solve(s, p)
    other = owner[:, None] != owner[None, :]

    def solve(potentials):
        q = sinv_p @ np.asarray(potentials, dtype=float)
        mag = kc * np.outer(q, q) * (1 + dist / lam) * np.exp(-dist / lam) / dist**3
        f_k = np.sum(np.where(other, mag, 0.0)[..., None] * diff, axis=1)
        return q, p.T @ f_k

    return solve, p.T @ sinv_p
