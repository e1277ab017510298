"""Fourth-order exponential time differencing (ETDRK4) on a fixed grid, for batched campaigns.

The closed loop x' = F(t, x) is split as F = L x + N(t, x) with L a constant matrix, the
Jacobian dF/dx at a reference state (a campaign's: the target at rest, on the sliding surface;
`campaign.plan`).
The linear part is integrated exactly through the phi functions of hL, the remainder N by the
four-stage scheme of Cox & Matthews (2002, J. Comput. Phys. 176, 430-455, Eq. 26-29), written
with phi functions as in Kassam & Trefethen (2005, SIAM J. Sci. Comput. 26, 1214-1233):

    a  = phi0(hL/2) u + h/2 phi1(hL/2) N(u, t)
    b  = phi0(hL/2) u + h/2 phi1(hL/2) N(a, t + h/2)
    c  = phi0(hL/2) a + h/2 phi1(hL/2) (2 N(b, t + h/2) - N(u, t))
    u+ = phi0(hL) u + h [f1 N(u, t) + f2 (N(a, t + h/2) + N(b, t + h/2)) + f3 N(c, t + h)]

    f1 = phi1 - 3 phi2 + 4 phi3,  f2 = 2 phi2 - 4 phi3,  f3 = 4 phi3 - phi2   (at hL),

    phi0(z) = e^z,  phi_k(z) = (phi_{k-1}(z) - 1/(k-1)!) / z.

Why: with the paper's boundary layer, dF/dx has the eigenvalue -xi/delta (0.2 1/s) whatever the
state inside the layer; an explicit method's step is bounded by it (about 11 s for Bosh3), while
ETDRK4 treats it exactly and its step is set by the slow dynamics (libration at ~2W, the
sliding gain c). The phi functions come from one matrix exponential of an augmented matrix
(Al-Mohy & Higham 2011, Theorem 2.1) and need no inverse of L, which is singular here.
The scheme is exact when N is constant; it is fourth order for smooth N. Its stability needs
N's Jacobian dF/dx - L to be small against 1/h: true inside the boundary layer; outside it (the
initial transient, where the law saturates) the campaign takes small steps (`start_dt_s`).
Where dF/dx moves away from L (charges at their limits, a moving reference, the saturated
start) the step can be wrong without any sign of trouble (measured on `keeping`: 9 m errors at
300 s steps), so a campaign runs `etdrk4_guarded_solve`: every pair of steps is checked by step
doubling, and a global error estimate is carried along the run (docs/physics.md#error-estimates).
A bound of rho(dF/dx - L) is no such check: the first rows of both are "position rate =
velocity", so dF/dx - L is block lower triangular and a change of the position stiffness da/dq
alone leaves it nilpotent (spectral radius 0, tests/test_error_control.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from coulomb_formation.integrators.fixed import Segment

#: Taylor degree of `expm` on the scaled matrix (||A / 2^s||_1 <= 1/2): truncation 2^-17 / 16!
#: = 4e-19 relative.
TAYLOR_DEGREE = 16


def expm(a: jax.Array) -> jax.Array:
    """e^A by scaling and squaring with a Taylor polynomial (Moler & Van Loan 2003, method 3):
    e^A = (T_16(A / 2^s))^(2^s), s the smallest integer with ||A||_1 / 2^s <= 1/2.

    Written here instead of `jax.scipy.linalg.expm` (Pade of five degrees behind conditionals)
    because it compiles in a fraction of the time (measured: benchmarks/montecarlo.py --solvers)
    and this use needs no more: a few small matrices per campaign batch."""
    norm = jnp.max(jnp.sum(jnp.abs(a), axis=0))
    s = jnp.maximum(0.0, jnp.ceil(jnp.log2(jnp.maximum(norm, 1e-300) / 0.5))).astype(jnp.int32)
    scaled = a / 2.0**s
    eye = jnp.eye(a.shape[0], dtype=a.dtype)
    e = jax.lax.fori_loop(
        0, TAYLOR_DEGREE, lambda i, e: eye + scaled @ e / (TAYLOR_DEGREE - i), eye
    )  # Horner: I + A/1 (I + A/2 (... (I + A/16)))
    return jax.lax.fori_loop(0, s, lambda _, e: e @ e, e)


def phi_functions(a: jax.Array, order: int = 3) -> list[jax.Array]:
    """[phi0(A), ..., phi_order(A)] for a square matrix A, from the exponential of

        [[A, I, 0, ...], [0, 0, I, ...], ..., [0, ..., 0]]   (order + 1 blocks),

    whose first block row is [e^A, phi1(A), ..., phi_order(A)] (Al-Mohy & Higham 2011)."""
    n = a.shape[0]
    size = n * (order + 1)
    big = jnp.zeros((size, size), dtype=a.dtype).at[:n, :n].set(a)
    eye = jnp.eye(n, dtype=a.dtype)
    for k in range(order):
        big = big.at[k * n : (k + 1) * n, (k + 1) * n : (k + 2) * n].set(eye)
    top = expm(big)[:n]
    return [top[:, k * n : (k + 1) * n] for k in range(order + 1)]


def etdrk4_coefficients(lin: jax.Array, h) -> tuple[jax.Array, ...]:
    """(E, E2, Q, f1, f2, f3) of the Cox-Matthews step for the linear part ``lin`` and step ``h``:
    E = phi0(hL), E2 = phi0(hL/2), Q = h/2 phi1(hL/2), f_i = h * (the combinations above)."""
    e, p1, p2, p3 = phi_functions(h * lin)
    e2, q1 = phi_functions(0.5 * h * lin, order=1)
    return (
        e,
        e2,
        0.5 * h * q1,
        h * (p1 - 3 * p2 + 4 * p3),
        h * (2 * p2 - 4 * p3),
        h * (4 * p3 - p2),
    )


def etdrk4_step(field, lin, coeffs, t, u, h):
    """One ETDRK4 step of u' = field(t, u) = lin u + N(t, u) from t to t + h."""
    e, e2, q, f1, f2, f3 = coeffs

    def nonlinear(s, y):
        return field(s, y) - lin @ y

    nu = nonlinear(t, u)
    a = e2 @ u + q @ nu
    na = nonlinear(t + 0.5 * h, a)
    b = e2 @ u + q @ na
    nb = nonlinear(t + 0.5 * h, b)
    c = e2 @ a + q @ (2 * nb - nu)
    nc = nonlinear(t + h, c)
    return e @ u + f1 @ nu + f2 @ (na + nb) + f3 @ nc


def etdrk4_solve(field, lin, x0, ts, segments: tuple[Segment, ...]):
    """States at ``ts`` from ETDRK4 steps of u' = field(t, u), u a vector, on the fixed grid of
    `fixed.fixed_grid` (segments of equal output intervals, each cut into equal steps). The phi
    matrices of every step size are computed once, before the time loop; one traced step serves
    all segments (a short compilation)."""
    ts = jnp.asarray(ts)
    firsts, counts, substeps = (np.asarray(v) for v in zip(*segments, strict=True))
    segment = np.repeat(np.arange(len(segments)), counts)  # segment of each output interval
    ks = jnp.asarray(substeps[segment])
    hs = (ts[firsts + 1] - ts[firsts]) / substeps
    coeffs = jax.vmap(etdrk4_coefficients, in_axes=(None, 0))(lin, hs)

    def interval(y, inputs):
        t0, k, s = inputs
        h = hs[s]
        c = tuple(m[s] for m in coeffs)
        y = jax.lax.fori_loop(0, k, lambda j, y: etdrk4_step(field, lin, c, t0 + j * h, y, h), y)
        return y, y

    _, ys = jax.lax.scan(interval, x0, (ts[:-1], ks, jnp.asarray(segment)))
    return jnp.concatenate([x0[None], ys])


def doubling_schedule(ts: np.ndarray, segments: tuple[Segment, ...]):
    """The grid of ``segments`` as pairs of equal steps for `etdrk4_guarded_solve`.

    Returns (t0 (P,) pair start times, s; h (P,) the step of each pair, s; at (len(ts),) the
    index into the flattened (P, 2) step ends of each output time, ts[0] -> -1). Consecutive
    steps of a segment are paired; a segment with an odd number of steps ends with its last
    step cut into a pair of half steps."""
    ts = np.asarray(ts, dtype=float)
    starts: list[float] = []
    steps: list[float] = []
    at = np.full(len(ts), -1)
    ends = 0  # step ends so far
    for first, n, k in segments:
        h = (ts[first + 1] - ts[first]) / k
        t = [ts[first + i] + j * h for i in range(n) for j in range(k)]  # step starts
        total = n * k
        for p in range(0, total - 1, 2):
            starts.append(t[p])
            steps.append(h)
        if total % 2:
            starts.append(t[-1])
            steps.append(h / 2)
        # output first + i + 1 ends step (i + 1) k - 1 of the segment, counted in halves
        for i in range(n):
            last = (i + 1) * k - 1
            at[first + i + 1] = ends + (last if last < total - 1 or total % 2 == 0 else last + 1)
        ends += total + (total % 2)
    return np.asarray(starts), np.asarray(steps), at


def etdrk4_guarded_solve(field, lin, x0, ts, segments: tuple[Segment, ...]):
    """ETDRK4 on the grid of `etdrk4_solve`, each pair of steps checked by step doubling, with a
    global error estimate carried along the run (docs/physics.md#error-estimates).

    Steps go in pairs of equal steps h (`doubling_schedule`); each pair is compared with one
    step of 2h from the same state, err = x_hh - x_2h. That bounds the pair's own error e_hh
    whenever halving the step at least halves the error (e_hh <= e_2h / 2 gives
    |x_hh - x_2h| >= e_2h - e_hh >= e_hh), whatever the order: ETDRK4's falls from 4 towards 2
    where the remainder N is stiff (Hochbruck & Ostermann 2005, SIAM J. Numer. Anal. 43,
    1069-1090), so the Richardson factor 1 / (2^p - 1) is not used. The estimate sees any part of
    dF/dx - L that makes a step wrong, the position stiffness da/dq included, at every pair.
    The local estimates are propagated to a global one by the exponential Euler step of the
    variational equation, eps+ = e^{2hL} eps + 2h phi1(2hL) (dN/dx eps) + err, eps_0 = 0 (one
    Jacobian-vector product per pair; Hairer, Norsett & Wanner I, Sec. II.3, Eq. 3.4: the
    global error is the sum of the local errors carried by the flow's linearisation).

    Every pair's local error enters eps, so an excursion between two outputs shows at the next.
    Returns (ys (len(ts), n) at ts, eps (len(ts), n): the estimate at each output, that of the
    pair ending at or after it)."""
    ts_np = np.asarray(ts, dtype=float)
    t0s, hs, at = doubling_schedule(ts_np, segments)
    unique, cls = np.unique(hs, return_inverse=True)
    fine = jax.vmap(etdrk4_coefficients, in_axes=(None, 0))(lin, jnp.asarray(unique))
    coarse = jax.vmap(etdrk4_coefficients, in_axes=(None, 0))(lin, jnp.asarray(2 * unique))
    h_phi1 = jax.vmap(lambda h: h * phi_functions(h * lin, order=1)[1])(jnp.asarray(2 * unique))

    def nonlinear(s, y):
        return field(s, y) - lin @ y

    def stages(c, t, h, u, nu):
        e, e2, q, f1, f2, f3 = c
        a = e2 @ u + q @ nu
        na = nonlinear(t + 0.5 * h, a)
        b = e2 @ u + q @ na
        nb = nonlinear(t + 0.5 * h, b)
        cc = e2 @ a + q @ (2 * nb - nu)
        return e @ u + f1 @ nu + f2 @ (na + nb) + f3 @ nonlinear(t + h, cc)

    def pair(carry, inputs):
        u, nu, eps = carry
        t, c = inputs
        h = jnp.asarray(unique)[c]
        cf = tuple(m[c] for m in fine)
        u1 = stages(cf, t, h, u, nu)
        u2 = stages(cf, t + h, h, u1, nonlinear(t + h, u1))
        err = u2 - stages(tuple(m[c] for m in coarse), t, 2 * h, u, nu)
        _, d_eps = jax.jvp(lambda y: nonlinear(t, y), (u,), (eps,))
        eps = coarse[0][c] @ eps + h_phi1[c] @ d_eps + err
        return (u2, nonlinear(t + 2 * h, u2), eps), (jnp.stack([u1, u2]), eps)

    x0 = jnp.asarray(x0)
    init = (x0, nonlinear(ts_np[0], x0), jnp.zeros_like(x0))
    _, (ends, eps) = jax.lax.scan(pair, init, (jnp.asarray(t0s), jnp.asarray(cls)))
    flat = ends.reshape(-1, x0.shape[0])
    idx = jnp.asarray(np.maximum(at, 0))
    ys = jnp.where(jnp.asarray(at)[:, None] >= 0, flat[idx], x0[None])
    eps_out = jnp.where(jnp.asarray(at)[:, None] >= 0, eps[idx // 2], 0.0)
    return ys, eps_out
