"""Explicit Runge-Kutta methods of diffrax stepped on a fixed time grid.

A grid shared by every run of a vmapped batch makes every lane do the same work (an adaptive
solver under vmap steps all lanes in lockstep until the slowest is done). The grid cuts each
output interval into equal steps: ``start_dt_s`` steps during the first ``start_s`` seconds (an
initial transient), ``dt_s`` steps after; consecutive intervals with the same cut form one
`Segment`, integrated by one traced loop (`fixed_grid_solve`; `etdrk4.etdrk4_solve` takes the same
segments). `stability_limit` gives the largest stable step of a method on a real negative
eigenvalue, from which a campaign chooses ``dt_s``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

#: Explicit methods that step on the fixed grid.
FIXED_METHODS = {
    "bosh3": diffrax.Bosh3,
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "ralston": diffrax.Ralston,
    "heun": diffrax.Heun,
}


class Segment(NamedTuple):
    """Output intervals first ... first + intervals - 1 (indices into the output times), each
    cut into ``substeps`` equal steps."""

    first: int
    intervals: int
    substeps: int


def stability_limit(tableau) -> float:
    """Largest x with |R(-y)| <= 1 for all y in [0, x]: R(z) = 1 + z b^T (I - z A)^-1 1, the
    stability function of the explicit Runge-Kutta ``tableau`` (diffrax's ButcherTableau)."""
    s = len(tableau.b_sol)
    a = np.zeros((s, s))
    for i, row in enumerate(tableau.a_lower):
        a[i + 1, : len(row)] = row
    b = np.asarray(tableau.b_sol)
    ys = np.linspace(0.0, 20.0, 20001)
    r = np.array([1 - y * b @ np.linalg.solve(np.eye(s) + y * a, np.ones(s)) for y in ys])
    bad = np.flatnonzero(np.abs(r) > 1 + 1e-12)
    return float(ys[bad[0] - 1]) if bad.size else float(ys[-1])


def fixed_grid(
    ts: np.ndarray, start_s: float, start_dt_s: float, dt_s: float, ramp: float | None = None
) -> tuple[Segment, ...]:
    """The `Segment`s of the fixed grid between the output times ``ts`` (s).

    Each output interval [t_i, t_i+1] is cut into k_i = ceil((t_i+1 - t_i) / h) equal steps,
    h = start_dt_s while t_i < start_s, else dt_s, or with ``ramp`` min(dt_s, max(start_dt_s,
    ramp t_i)) (a step growing with the time since the start, for a transient that dies out
    gradually); equal consecutive intervals form a segment.
    """
    segs: list[list[int]] = []
    for i in range(len(ts) - 1):
        width = ts[i + 1] - ts[i]
        if ts[i] < start_s:
            h = start_dt_s
        elif ramp is None:
            h = dt_s
        else:
            h = min(dt_s, max(start_dt_s, ramp * (ts[i] - ts[0])))
        k = max(1, math.ceil(width / h - 1e-9))
        if segs and segs[-1][2] == k and math.isclose(ts[segs[-1][0] + 1] - ts[segs[-1][0]], width):
            segs[-1][1] += 1
        else:
            segs.append([i, 1, k])
    return tuple(Segment(*s) for s in segs)


def grid_steps(segments: tuple[Segment, ...]) -> int:
    """The number of steps of the grid."""
    return sum(s.intervals * s.substeps for s in segments)


def fixed_grid_solve(field, x0, ts, segments: tuple[Segment, ...], method: str):
    """States at ``ts`` of x' = field(t, x, args) from x0, by explicit steps of diffrax's
    ``method`` (a `FIXED_METHODS` name) on the grid of ``segments``; and a global error estimate
    at ts (docs/physics.md#error-estimates): within each output interval the moduli of the steps'
    embedded error estimates are summed, s_i = sum_k |le_k|, and the estimate is carried across
    intervals by the linearised flow, eps_{i+1} = expm(dT (J_i + J_{i+1}) / 2) eps_i + s_i, J_i
    the field's Jacobian at the sample t_i (the first-order Magnus approximation of the
    variational equation's flow over the interval dT; one Jacobian per output sample)."""
    from coulomb_formation.integrators.etdrk4 import expm

    solver = FIXED_METHODS[method]()
    term = diffrax.ODETerm(field)
    ts = jnp.asarray(ts)
    shape = jnp.shape(x0)

    def jac(t, y):
        return jax.jacfwd(lambda v: field(t, v.reshape(shape), None).ravel())(y.ravel())

    state = solver.init(term, ts[0], ts[1], x0, None)
    eps0 = jnp.zeros(x0.size, dtype=jnp.result_type(float))
    carry = (x0, state, eps0, jac(ts[0], x0))
    out = [(x0[None], eps0[None])]
    for first, n, k in segments:
        starts = ts[first : first + n]
        ends = ts[first + 1 : first + n + 1]

        def interval(c, t01, k=k):
            t0, t1 = t01
            h = (t1 - t0) / k
            y, st, eps, jac_a = c

            def step(j, c):
                y, st, s = c
                ta = t0 + j * h
                tb = jnp.where(j == k - 1, t1, ta + h)
                y, y_err, _, st, _ = solver.step(term, ta, tb, y, None, st, False)
                return y, st, s + jnp.abs(y_err).ravel()

            y, st, s = jax.lax.fori_loop(0, k, step, (y, st, jnp.zeros_like(eps)))
            jac_b = jac(t1, y)
            eps = expm(0.5 * (t1 - t0) * (jac_a + jac_b)) @ eps + s
            return (y, st, eps, jac_b), (y, eps)

        carry, ys = jax.lax.scan(interval, carry, (starts, ends))
        out.append(ys)
    ys = jnp.concatenate([o[0] for o in out])
    eps = jnp.concatenate([o[1] for o in out])
    return ys, eps.reshape(ys.shape)
