"""Explicit Runge-Kutta on a fixed time grid, differentiable in forward and reverse mode.

The campaign's fixed grid (`integrators.fixed.fixed_grid`: steps of ``start_dt_s`` during the
start, then ``dt_s``, each output interval cut into equal steps) flattened into one array of
steps, and one `jax.lax.scan` over them whose body is one step of a diffrax Butcher tableau
(`integrators.fixed.FIXED_METHODS`). The stages are a scan too, so the vector field (the whole
closed loop, controller and allocation included) is traced once: the compiled program, and so
the compilation time, does not grow with the number of stages or grid segments. Unlike diffrax's
own step (whose stage loop is a checkpointed while loop with a custom VJP) this is plain JAX:
`jax.jvp` (forward mode, one tangent per gain) and `jax.grad` (reverse mode) both apply. In
reverse mode each step is under `jax.checkpoint`, so the tape holds the state and the first
stage at each step (2 x state size x steps) and the step is recomputed on the way back.

The same explicit Runge-Kutta step as diffrax's on the same grid: y1 = y0 + h sum_i b_i k_i,
k_i = f(t0 + c_i h, y0 + h sum_j a_ij k_j) (the tableau's a_lower, b_sol, c); the states agree
with `integrators.fixed.fixed_grid_solve` to rounding (tests/test_tuning.py).
"""

from __future__ import annotations

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from coulomb_formation.integrators.fixed import FIXED_METHODS


def step_times(ts, segments) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(starts, ends, index): the steps of the fixed grid ``segments`` (`integrators.fixed.
    fixed_grid`) over the output times ``ts``, and for each output time the number of steps
    before it."""
    ts = np.asarray(ts, dtype=float)
    starts, ends, counts = [], [], np.zeros(len(ts), dtype=int)
    for first, n, k in segments:
        for i in range(first, first + n):
            t0, t1 = ts[i], ts[i + 1]
            h = (t1 - t0) / k
            a = t0 + h * np.arange(k)
            b = np.append(a[1:], t1)
            starts.append(a)
            ends.append(b)
            counts[i + 1] = k
    return np.concatenate(starts), np.concatenate(ends), np.cumsum(counts)


def _tableau(method: str):
    tab = FIXED_METHODS[method]().tableau
    if not isinstance(tab, diffrax.ButcherTableau):
        raise ValueError(f"method {method!r}: not a single explicit Butcher tableau")
    s = len(tab.b_sol)
    a = np.zeros((s, s))
    for i, row in enumerate(tab.a_lower):
        a[i + 1, : len(row)] = row
    c = np.concatenate([[0.0], np.asarray(tab.c, dtype=float)])
    return a, np.asarray(tab.b_sol, dtype=float), c, bool(tab.fsal)


def rk_solve(field, y0, starts, ends, index, method: str = "bosh3", checkpoint: bool = True):
    """States at the output times (len(index), *y0.shape) of y' = field(t, y) from y0 at
    starts[0], stepped from starts[k] to ends[k] by the explicit method ``method``."""
    a, b, c, fsal = _tableau(method)
    s = len(b)
    a, b, c = jnp.asarray(a), jnp.asarray(b), jnp.asarray(c)

    def combine(w, ks):
        return jnp.tensordot(w, ks, axes=1)

    def step(carry, t01):
        y, f0 = carry
        t0, t1 = t01[0], t01[1]
        h = t1 - t0
        ks = jnp.zeros((s, *y.shape), y.dtype).at[0].set(f0)

        def stage(ks, i):
            k = field(t0 + c[i] * h, y + h * combine(a[i], ks))
            return ks.at[i].set(k), None

        ks, _ = jax.lax.scan(stage, ks, jnp.arange(1, s))
        y1 = y + h * combine(b, ks)
        f1 = ks[s - 1] if fsal else field(t1, y1)
        return (y1, f1), y1

    body = jax.checkpoint(step) if checkpoint else step
    y0 = jnp.asarray(y0)
    times = jnp.stack([jnp.asarray(starts), jnp.asarray(ends)], axis=1)
    _, ys = jax.lax.scan(body, (y0, field(times[0, 0], y0)), times)
    ys = jnp.concatenate([y0[None], ys])
    return ys[jnp.asarray(index)]
