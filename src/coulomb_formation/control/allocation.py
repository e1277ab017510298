"""From charge products to individual charges.

Three craft charges q1, q2, q3 give the products Q12 = q1 q2, Q13 = q1 q3, Q23 = q2 q3. Conversely a
product triple of non-zero members is realizable by real charges iff Q12 Q13 Q23 > 0
(docs/physics.md#realizability), and then

    q1^2 = Q12 Q13 / Q23,  q2^2 = Q12 Q23 / Q13,  q3^2 = Q13 Q23 / Q12,

up to one overall sign (we take q1 >= 0, then sign(q2) = sign(Q12), sign(q3) = sign(Q13)).
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from coulomb_formation.constants import COULOMB_CONSTANT_CODATA


@jax.jit
def is_realizable(u):
    """True where the products u = (Q12, Q13, Q23) (..., 3) in C^2 come from real charges.

    Q12 Q13 Q23 >= 0 (docs/physics.md#realizability), made exact at the boundary: all three
    non-zero with a positive product, or at least two of them zero (all zero: no charge).
    Exactly one zero product is not realizable: q_i q_j = 0 forces a zero charge, which zeroes
    a second product.
    """
    u = jnp.asarray(u, dtype=float)
    q12, q13, q23 = _components(u)
    zeros = (q12 == 0.0).astype(int) + (q13 == 0.0) + (q23 == 0.0)
    return (q12 * q13 * q23 > 0.0) | (zeros >= 2)


def _components(u):
    """(Q12, Q13, Q23) of products u (..., 3) as three arrays (...). The allocation evaluates its
    candidate members component by component, with one division each and no matrix product over
    an axis of 3: measured inside the vmapped safe solve of the truth model, 0.887 x the time of
    the former array form (docs/benchmarks.md#truth-field-cost)."""
    return u[..., 0], u[..., 1], u[..., 2]


@jax.jit
def charges_from_products(u):
    """Charges (q1, q2, q3) in C from products u (..., 3) in C^2; NaN where not realizable.

    The first non-zero charge is returned positive. With two products zero the third, Q_ij, is
    split balanced: |q_i| = |q_j| = sqrt|Q_ij|, the remaining charge zero.
    """
    u = jnp.asarray(u, dtype=float)
    q12, q13, q23 = u[..., 0], u[..., 1], u[..., 2]
    generic = q12 * q13 * q23 > 0.0
    safe = jnp.where(generic[..., None], u, 1.0)
    q1 = jnp.sqrt(safe[..., 0] * safe[..., 1] / safe[..., 2])
    q_generic = jnp.stack([q1, safe[..., 0] / q1, safe[..., 1] / q1], axis=-1)
    # two (or three) zeros: the non-zero product Q_ij (if any) split as sqrt|Q|, sign(Q) sqrt|Q|
    r12, r13, r23 = (jnp.sqrt(jnp.abs(v)) for v in (q12, q13, q23))
    s12, s13, s23 = (jnp.sign(v) for v in (q12, q13, q23))
    q_sparse = jnp.stack([r12 + r13, s12 * r12 + r23, s13 * r13 + s23 * r23], axis=-1)
    out = jnp.where(generic[..., None], q_generic, q_sparse)
    return jnp.where(is_realizable(u)[..., None], out, jnp.nan)


def products_from_charges(q):
    """(Q12, Q13, Q23) = (q1 q2, q1 q3, q2 q3) from charges (..., 3)."""
    return jnp.stack([q[..., 0] * q[..., 1], q[..., 0] * q[..., 2], q[..., 1] * q[..., 2]], -1)


def sphere_charge_limit(
    radius_m, max_potential_V, debye_length_m=jnp.inf, coulomb_constant=COULOMB_CONSTANT_CODATA
):
    """Largest |q| (C) of a sphere of radius R held at |V| <= V_max: R V_max (1 + R/lam) / k_c.

    Isolated-sphere capacitance with Debye shielding, 4 pi eps0 = 1/k_c
    (docs/physics.md#realizability).
    """
    from coulomb_formation.physics.coulomb import sphere_charge

    return sphere_charge(max_potential_V, radius_m, debye_length_m, coulomb_constant)


def product_family(g_lengths, b):
    """All products u with g_l u = b: u(alpha) = u_p + alpha n (g_l is 2x3 of rank 2).

    u_p = g_l^+ b is the minimum-norm member (the paper's choice, `min_norm_solution`),
    n = r1 x r2 / |r1 x r2| spans the null space of g_l (r1, r2 its rows).
    """
    n = jnp.cross(g_lengths[0], g_lengths[1])
    n = n / jnp.linalg.norm(n)
    return min_norm_solution(g_lengths, b), n


def min_norm_solution(rows, rhs):
    """The minimum-norm u with B u = rhs for a 2 x 3 matrix B (``rows``) of rank 2:
    u = B^+ rhs = B^T (B B^T)^-1 rhs, the Moore-Penrose pseudo-inverse of a full-row-rank matrix
    (docs/physics.md#e8).

    The 2 x 2 inverse is written out. Unlike jnp.linalg.pinv (an SVD) it costs a few flops and
    vectorizes under vmap (benchmarks/montecarlo.py: 7-9x faster batches), and it keeps LAPACK
    out of compiled campaign batches: jaxlib 0.10's batched LAPACK kernels (lapack_dgesdd_ffi)
    split their batch over XLA's intra-op thread pool and block the pool thread running them
    until the pieces finish, so two batches solved at once on a 2-thread pool deadlock
    (docs/errors.md#hung-campaign).
    """
    r0, r1 = rows[0], rows[1]
    m00, m01, m11 = jnp.sum(r0 * r0), jnp.sum(r0 * r1), jnp.sum(r1 * r1)  # B B^T
    det = m00 * m11 - m01 * m01
    y0 = (m11 * rhs[0] - m01 * rhs[1]) / det
    y1 = (m00 * rhs[1] - m01 * rhs[0]) / det
    return r0 * y0 + r1 * y1


class PotentialLimit(eqx.Module):
    """The potential limit as the law is told it on the truth model with potential actuation
    (docs/actuation.md, "What the law is told"): the craft potentials of charges q are
    V = E q, E = C^-1 the inverse of the formation's capacitance matrix at the current positions
    (docs/physics.md#electrostatics), and |V_i| <= max_potential_V_i.

    elastance: E (N, N), V/C; max_potential_V: (N,), V.
    """

    elastance: jax.Array
    max_potential_V: jax.Array


def _member(p, n, alpha):
    """The products (Q12, Q13, Q23) of the family members p + alpha n, by component."""
    return p[0] + alpha * n[0], p[1] + alpha * n[1], p[2] + alpha * n[2]


def _normalised_charge_sq(q12, q13, q23, q_max, potential: PotentialLimit | None = None):
    """max_i q_i^2 / q_max_i^2 of the charges realizing the products (Q12, Q13, Q23), given by
    component; with a ``potential`` limit instead max_i V_i^2 / V_max_i^2, V = E q; inf where
    they are not realizable (for the charges also where one is zero). Both are invariant under
    q -> -q, the sign that the products leave open.

    q_i^2 = u_a u_b / u_c = P / u_c^2 with P = Q12 Q13 Q23 > 0 (`_CHARGE_SQ`), so the charge
    cost is P / min_i (u_c^2 q_max_i^2): one division, none where P <= 0 (NaN-free, so that a
    reverse-mode gradient through an unused candidate is 0; docs/tuning.md).
    """
    if potential is None:
        prod = q12 * q13 * q23
        least = jnp.minimum(
            jnp.minimum((q23 * q_max[0]) ** 2, (q13 * q_max[1]) ** 2), (q12 * q_max[2]) ** 2
        )
        return jnp.where(prod > 0, prod / jnp.where(prod > 0, least, 1.0), jnp.inf)
    u = jnp.stack([q12, q13, q23], -1)
    v = charges_from_products(u) @ potential.elastance.T
    cost = jnp.max(v**2 / potential.max_potential_V**2, axis=-1)
    return jnp.where(is_realizable(u) & jnp.isfinite(cost), cost, jnp.inf)


# charge pairs (q_i, q_j) and the products whose ratio is theirs: q_i^2 / q_j^2 = u_a^2 / u_b^2
_CROSSINGS = (((0, 1), (1, 2)), ((0, 2), (0, 2)), ((1, 2), (0, 1)))
# q_i^2 = u_a u_b / u_c
_CHARGE_SQ = ((0, 1, 2), (0, 2, 1), (1, 2, 0))


def _quadratic_roots(a, b, c):
    """Real roots of a x^2 + b x + c (NaN where none; the linear root when a = 0)."""
    disc = b**2 - 4 * a * c
    real = disc >= 0
    # NaN-free arithmetic (the NaN of "no real root" is put in by the last where), so that a
    # reverse-mode gradient through an unused candidate is 0, not 0 * NaN (docs/tuning.md)
    sq = jnp.sqrt(jnp.where(real, disc, 0.0))
    # the numerically stable pair: q = -(b + sign(b) sq) / 2, roots q / a and c / q
    q = -0.5 * (b + jnp.where(b >= 0, 1.0, -1.0) * sq)
    safe_a = jnp.where(a == 0, 1.0, a)
    safe_q = jnp.where(q == 0, 1.0, q)
    safe_b = jnp.where(b == 0, 1.0, b)
    r1 = jnp.where(a == 0, jnp.where(b == 0, jnp.nan, -c / safe_b), q / safe_a)
    r2 = jnp.where(q == 0, jnp.nan, c / safe_q)
    r1 = jnp.where(real | (a == 0), r1, jnp.nan)
    r2 = jnp.where(real, r2, jnp.nan)
    return jnp.stack([r1, r2])


def is_tension(u):
    """True where the middle craft is pulled toward both ends: Q12 < 0, Q23 < 0 (so Q13 > 0).

    Only then is the collinear line transversally stable on the truth model: a middle charge
    repelled by both ends is pushed off the line (Earnshaw), pulled by both it is held like a bead
    on a string (docs/formation-keeping.md, "Middle craft").
    """
    return _tension(*_components(u))


def _tension(q12, q13, q23):
    """`is_tension` of the products given by component."""
    return (q12 < 0) & (q23 < 0) & (q13 > 0)


#: Newton steps that move a charge candidate to the potentials' (`_potential_candidates`).
_POTENTIAL_NEWTON_STEPS = 6


def _potential_candidates(alpha0, u_p, n, potential: PotentialLimit, i, j):
    """alpha0 (k,) moved by Newton's method to a root of r(alpha) = (V_i/V_max_i)^2 - 1 (``j``
    None: the budget edge of craft i) or (V_i/V_max_i)^2 - (V_j/V_max_j)^2 (a crossing), with
    V = E q(alpha) the potentials of the member u_p + alpha n; where it does not converge (or
    leaves the realizable interval) alpha0 is kept.

    q_k^2 = u_a u_b / u_c gives dq_k/dalpha = (q_k / 2)(n_a/u_a + n_b/u_b - n_c/u_c) in closed
    form (`_CHARGE_SQ`), so r' = 2 sum over the two terms of V V' / V_max^2, V' = E q'.
    """
    e, v_max = potential.elastance, potential.max_potential_V

    def residual(alpha):
        u = u_p + alpha * n
        q = charges_from_products(u)
        dq = jnp.stack(
            [q[k] / 2 * (n[a] / u[a] + n[b] / u[b] - n[c] / u[c]) for k, (a, b, c) in
             enumerate(_CHARGE_SQ)]
        )  # fmt: skip
        v, dv = e @ q, e @ dq
        r = (v[i] / v_max[i]) ** 2 - (1.0 if j is None else (v[j] / v_max[j]) ** 2)
        dr = 2 * v[i] * dv[i] / v_max[i] ** 2 - (
            0.0 if j is None else 2 * v[j] * dv[j] / v_max[j] ** 2
        )
        return r, dr

    def step(_, a):
        r, dr = residual(a)
        return a - r / jnp.where(dr == 0, jnp.nan, dr)

    def refine(a0):
        a = jax.lax.fori_loop(0, _POTENTIAL_NEWTON_STEPS, step, a0)
        r, _ = residual(a)
        ok = jnp.isfinite(a) & (jnp.abs(r) <= 1e-9)
        return jnp.where(ok, a, a0)

    return jax.vmap(refine)(alpha0)


def min_max_charge_member(
    u_p,
    n,
    q_max,
    *,
    prefer_tension=True,
    stiffness_row=None,
    min_stiffness=0.0,
    stiffen=False,
    potential: PotentialLimit | None = None,
):
    """alpha of the realizable member of u_p + alpha n whose largest |q_i| / q_max_i is smallest.

    J(alpha) = max_i q_i(alpha)^2 / q_max_i^2 tends to infinity at both ends of every realizable
    interval (a charge diverges where a denominator product vanishes, and as |alpha| -> inf), so
    the minimum is interior and is one of: a crossing q_i / q_max_i = +-q_j / q_max_j, which is
    |u_a| / q_max_i = |u_b| / q_max_j for the products of `_CROSSINGS` (linear in alpha), or a
    stationary point of one q_i^2 = u_a u_b / u_c, the roots of
    (n_a n_b n_c) alpha^2 + (2 n_a n_b p_c) alpha + p_c (p_a n_b + n_a p_b) - n_c p_a p_b = 0.
    All twelve candidates are evaluated in closed form; the best realizable one is returned.
    With ``prefer_tension`` the best among the members with the middle craft in tension
    (`is_tension`) and, if ``stiffness_row`` c is given, a transverse stiffness c . u of at least
    ``min_stiffness`` (1/s^2; the boundary c . u = min_stiffness is one more candidate), when
    that member is within the limits (J <= 1) or no worse than the best of all; else the best
    of all. Where ``stiffen`` is true (and c is given), instead the member of largest stiffness
    c . u within the limits, if there is one: c . u is linear in alpha, so it lies on an edge of
    the budget, a root of u_a u_b = q_max_i^2 u_c (q_i^2 = q_max_i^2), six more candidates.
    ``stiffen`` may be a weight w in [0, 1] (the out-of-plane switch's boundary layer,
    `formation_keeping.stiffening_weight`): then the member alpha_w = (1 - w) alpha_0 + w alpha_1
    between the usual (alpha_0) and the stiffest (alpha_1), of stiffness
    (1 - w) K_0 + w K_1, where it is within the limits; where it is not (the two lie in
    different islands of the family within the limits, whose ends are budget edges), the
    candidate within the limits nearest to it (docs/formation-keeping.md#sliding-mode).
    With a ``potential`` limit (q_max then the charges that reach V_max alone, V_max_i / E_ii)
    the cost and "within the limits" are those of the potentials V = E q
    (`_normalised_charge_sq`), and the crossings and the budget edges are moved from the charges'
    to the potentials' (|V_i| / V_max_i = |V_j| / V_max_j, |V_i| = V_max_i) by Newton's method
    from the charge candidates (`_potential_candidates`): the mutual terms of E are a few per
    cent at the formation's spacing, so a few steps converge; a candidate that does not keeps
    its charge value. The stationary points stay those of the charges.
    """
    p = u_p
    cands = []
    for (i, j), (a, b) in _CROSSINGS:
        for sign in (1.0, -1.0):
            den = n[a] * q_max[j] - sign * n[b] * q_max[i]
            num = p[a] * q_max[j] - sign * p[b] * q_max[i]
            cands.append(jnp.where(den == 0, jnp.nan, -num / jnp.where(den == 0, 1.0, den))[None])
    if potential is not None:
        pairs = [(i, j) for (i, j), _ in _CROSSINGS for _sign in (1.0, -1.0)]
        cands = [
            _potential_candidates(c, p, n, potential, i, j)
            for c, (i, j) in zip(cands, pairs, strict=True)
        ]
    for a, b, c in _CHARGE_SQ:
        cands.append(
            _quadratic_roots(
                n[a] * n[b] * n[c],
                2 * n[a] * n[b] * p[c],
                p[c] * (p[a] * n[b] + n[a] * p[b]) - n[c] * p[a] * p[b],
            )
        )
    if stiffness_row is not None:
        slope = stiffness_row @ n
        cands.append(
            jnp.where(slope == 0, jnp.nan, (min_stiffness - stiffness_row @ p) / slope)[None]
        )
        # the edges of the budget, q_i^2 = q_max_i^2: u_a u_b = q_max_i^2 u_c
        for i, (a, b, c) in enumerate(_CHARGE_SQ):
            qm2 = q_max[i] ** 2
            edge = _quadratic_roots(
                n[a] * n[b], p[a] * n[b] + n[a] * p[b] - qm2 * n[c], p[a] * p[b] - qm2 * p[c]
            )
            if potential is not None:
                edge = _potential_candidates(edge, p, n, potential, i, None)
            cands.append(edge)
    alpha = jnp.concatenate(cands)
    u = _member(p, n, alpha)  # the candidates' products, by component
    cost = _normalised_charge_sq(u[0], u[1], u[2], q_max, potential)  # inf where alpha is NaN
    best = jnp.argmin(cost)
    if stiffness_row is not None:
        stiffness = stiffness_row[0] * u[0] + stiffness_row[1] * u[1] + stiffness_row[2] * u[2]
    if prefer_tension:
        held = _tension(*u)
        if stiffness_row is not None:
            held = held & (stiffness >= min_stiffness * (1 - 1e-9))
        tension_cost = jnp.where(held, cost, jnp.inf)
        affordable = jnp.min(tension_cost) <= jnp.maximum(1.0, jnp.min(cost))
        best = jnp.where(affordable, jnp.argmin(tension_cost), best)
    if stiffness_row is None or (isinstance(stiffen, bool | int | float) and not stiffen):
        return alpha[best]
    within = cost <= 1.0 + 1e-9
    usual, stiffest = alpha[best], alpha[jnp.argmax(jnp.where(within, stiffness, -jnp.inf))]
    # the member of stiffness (1 - w) K(usual) + w K(stiffest) (K is linear in alpha), if it is
    # within the limits; else the nearest candidate that is (an edge of the budget)
    w = jnp.asarray(stiffen, dtype=float)
    target = (1.0 - w) * usual + w * stiffest
    t12, t13, t23 = _member(p, n, target)
    target_within = _normalised_charge_sq(t12, t13, t23, q_max, potential) <= 1.0 + 1e-9
    nearest = alpha[jnp.argmin(jnp.where(within, jnp.abs(alpha - target), jnp.inf))]
    blended = jnp.where(target_within, target, nearest)
    return jnp.where((w > 0) & jnp.any(within), blended, usual)


class Allocation(eqx.Module):
    """Charges chosen for a demanded length acceleration, and what was achieved.

    charges (3,) C; products (3,) C^2; fraction in [0, 1]: achieved = fraction x demanded
    (1 when the demand is within the charge limits); saturated = fraction < 1.
    """

    charges: jax.Array
    products: jax.Array
    fraction: jax.Array

    @property
    def saturated(self):
        return self.fraction < 1.0


def middle_stiffness_row(l12, l23, coulomb_constant, mass_kg, debye_length_m):
    """c with c . (Q12, Q13, Q23) = the middle craft's transverse stiffness (1/s^2), ends held.

    A middle craft offset by y from the line feels -(T12 / l12 + T23 / l23) y / m, with the
    tensions T = -k_c Q h(l) / l^2 (attraction positive): c = -(k_c/m) (h12/l12^3, 0, h23/l23^3).
    """
    from coulomb_formation.physics.coulomb import debye_factor

    k = coulomb_constant / mass_kg
    h12 = debye_factor(l12, debye_length_m)
    h23 = debye_factor(l23, debye_length_m)
    return -k * jnp.stack([h12 / l12**3, jnp.zeros_like(h12), h23 / l23**3])


def allocate_charges(
    g_lengths,
    b,
    q_max,
    *,
    prefer_tension=True,
    stiffness_row=None,
    min_stiffness=0.0,
    stiffen=False,
    potential: PotentialLimit | None = None,
):
    """Realizable charges within |q_i| <= q_max_i that give g_l u = b, or the best achievable.

    Among all products that give the demanded length accelerations b (the one-parameter family
    of `product_family`), take the realizable member whose largest |q_i| / q_max_i is smallest
    (`min_max_charge_member`; with ``prefer_tension``, one that keeps the middle craft pulled
    toward both ends when that is affordable; with ``stiffen``, the one holding the middle craft
    on the line most stiffly within the limits, or with a weight in [0, 1] one in between). If
    even that member exceeds a limit, scale all charges by 1/sqrt(J): the products, hence the
    achieved accelerations, are then the demanded ones times fraction = 1/J < 1, in the demanded
    direction, with the most-loaded craft at its limit. With a ``potential`` limit
    (`PotentialLimit`) the limits are |V_i| <= V_max_i on the potentials V = E q instead (the
    scaling keeps the charges' ratios, so V scales with them).
    """
    q_max = jnp.broadcast_to(jnp.asarray(q_max, dtype=float), (3,))
    u_p, n = product_family(g_lengths, b)
    alpha = min_max_charge_member(
        u_p,
        n,
        q_max,
        prefer_tension=prefer_tension,
        stiffness_row=stiffness_row,
        min_stiffness=min_stiffness,
        stiffen=stiffen,
        potential=potential,
    )
    u = u_p + alpha * n
    j = _normalised_charge_sq(u[0], u[1], u[2], q_max, potential)
    q = charges_from_products(u)
    q = jnp.where(jnp.linalg.norm(b) > 0, q, 0.0)
    fraction = jnp.where(j > 1.0, 1.0 / j, 1.0)
    q = q * jnp.sqrt(fraction)
    return Allocation(charges=q, products=products_from_charges(q), fraction=fraction)


def min_norm_products(g, v):
    """pinv(g) @ v for a control matrix g (4, 3) whose two angle rows are zero (collinear model).

    With B = g[2:] (2 x 3, rank 2) the Moore-Penrose pseudo-inverse is g^+ = [0 | B^+]
    (docs/physics.md#e8), so u = B^+ v[2:] (`min_norm_solution`): the minimum-norm products that
    give the length accelerations v[2:].
    """
    return min_norm_solution(g[2:], v[2:])
