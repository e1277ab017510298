"""Charge allocation: exact length accelerations, realizable, within limits, min-max optimal.

The optimality reference is an independent brute-force scan of the product family in NumPy.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from coulomb_formation.constants import COULOMB_CONSTANT_CODATA, EPSILON_0, GEO_MEAN_MOTION
from coulomb_formation.control.allocation import allocate_charges, sphere_charge_limit
from coulomb_formation.models import collinear

PARAMS = collinear.CollinearParams(GEO_MEAN_MOTION, 100.0, COULOMB_CONSTANT_CODATA, jnp.inf)
Q_MAX = 4 * np.pi * EPSILON_0 * 2.0 * 40e3  # 2 m sphere at 40 kV


def g_lengths(l12, l23):
    """Length rows of g (docs/physics.md#reduced-model), written out independently of the
    implementation."""
    k = COULOMB_CONSTANT_CODATA / 100.0
    l13 = l12 + l23
    return k * np.array(
        [[2 / l12**2, 1 / l13**2, -1 / l23**2], [-1 / l12**2, 1 / l13**2, 2 / l23**2]]
    )


def brute_force_min_max(g, b, n_grid=200_001):
    """Smallest max|q_i| over realizable products with g u = b: dense scan of the family, then
    SciPy's bounded Brent search between the scan's neighbours of its best point."""
    u_p = np.linalg.lstsq(g, b, rcond=None)[0]
    n = np.cross(g[0], g[1])
    n /= np.linalg.norm(n)
    s = np.linalg.norm(u_p)

    def cost(alpha):
        u = u_p[None, :] + np.atleast_1d(alpha)[:, None] * n[None, :]
        ok = u[:, 0] * u[:, 1] * u[:, 2] >= 0
        with np.errstate(divide="ignore", invalid="ignore"):
            q_sq = np.stack(
                [u[:, 0] * u[:, 1] / u[:, 2], u[:, 0] * u[:, 2] / u[:, 1],
                 u[:, 1] * u[:, 2] / u[:, 0]]
            )  # fmt: skip
        return np.where(ok, np.abs(q_sq).max(0), np.inf)

    alpha = s * np.tan(np.pi * (np.linspace(0, 1, n_grid)[1:-1] - 0.5))
    c = cost(alpha)
    k = int(np.argmin(c))
    res = minimize_scalar(
        lambda a: float(cost(a)[0]), bounds=(alpha[k - 1], alpha[k + 1]), method="bounded",
        options={"xatol": 1e-16 * s},
    )  # fmt: skip
    return np.sqrt(min(res.fun, c[k]))


@pytest.fixture(scope="module")
def allocate():
    """The unconstrained min-max allocation (no tension preference), as the scan computes."""
    return jax.jit(lambda g, b, q_max: allocate_charges(g, b, q_max, prefer_tension=False))


@pytest.mark.slow
def test_static_equilibrium_charges(allocate):
    """Holding the radial 40 m / 30 m line: l'' = 0 needs g u = -3 W^2 l (theta = psi = 0)."""
    b = -3 * GEO_MEAN_MOTION**2 * np.array([40.0, 30.0])
    g = g_lengths(40.0, 30.0)
    a = allocate(jnp.asarray(g), jnp.asarray(b), Q_MAX)
    q = np.asarray(a.charges)
    u = np.array([q[0] * q[1], q[0] * q[2], q[1] * q[2]])
    np.testing.assert_allclose(g @ u, b, rtol=1e-9)
    assert float(a.fraction) == 1.0
    best = brute_force_min_max(g, b)
    assert np.abs(q).max() == pytest.approx(best, rel=1e-6)
    assert np.abs(q).max() <= best * (1 + 1e-9)  # never worse than the scan


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
def test_random_demands_realized_exactly_or_scaled(allocate, seed):
    rng = np.random.default_rng(seed)
    l12, l23 = rng.uniform(10, 80, 2)
    b = rng.normal(size=2) * 10 ** rng.uniform(-7.5, -4.5)
    g = g_lengths(l12, l23)
    a = allocate(jnp.asarray(g), jnp.asarray(b), Q_MAX)
    q = np.asarray(a.charges)
    u = np.array([q[0] * q[1], q[0] * q[2], q[1] * q[2]])
    frac = float(a.fraction)
    assert 0 < frac <= 1
    np.testing.assert_allclose(g @ u, frac * b, rtol=1e-8)
    assert np.abs(q).max() <= Q_MAX * (1 + 1e-9)
    best = brute_force_min_max(g, b)
    if best <= Q_MAX:
        assert frac == 1.0
        assert np.abs(q).max() == pytest.approx(best, rel=1e-6)
    else:  # out of reach: the most-loaded craft sits at its limit, demand scaled by (q_max/best)^2
        assert not frac == 1.0
        assert np.abs(q).max() == pytest.approx(Q_MAX, rel=1e-9)
        assert frac == pytest.approx((Q_MAX / best) ** 2, rel=1e-6)


def test_no_demand_no_charge(allocate):
    a = allocate(jnp.asarray(g_lengths(40.0, 30.0)), jnp.zeros(2), Q_MAX)
    np.testing.assert_array_equal(np.asarray(a.charges), 0.0)


def test_sphere_charge_limit():
    assert float(sphere_charge_limit(2.0, 40e3)) == pytest.approx(Q_MAX, rel=1e-11)
    shielded = float(sphere_charge_limit(2.0, 40e3, 200.0))
    assert shielded == pytest.approx(Q_MAX * (1 + 2.0 / 200.0), rel=1e-11)
    # the Coulomb constant in use sets the permittivity: 4 pi eps0 = 1/k_c
    paper = float(sphere_charge_limit(2.0, 40e3, np.inf, 8.99e9))
    assert paper == pytest.approx(2.0 * 40e3 / 8.99e9, rel=1e-15)
    assert paper / Q_MAX == pytest.approx(COULOMB_CONSTANT_CODATA / 8.99e9, rel=1e-11)


@pytest.mark.slow
def test_tension_preferred_and_stiffness_floor_held():
    """An inward demand (holding against the gravity gradient) is met with the middle craft
    pulled by both ends and at least the requested transverse stiffness, when affordable."""
    from coulomb_formation.control.allocation import is_tension, middle_stiffness_row

    g = g_lengths(40.0, 30.0)
    b = -3 * GEO_MEAN_MOTION**2 * np.array([40.0, 30.0]) - 1e-6
    row = middle_stiffness_row(40.0, 30.0, COULOMB_CONSTANT_CODATA, 100.0, jnp.inf)
    # independent: c . u = -(k/m) (Q12 / l12^3 + Q23 / l23^3)
    u_test = jnp.array([-1e-11, 2e-11, -3e-11])
    k = COULOMB_CONSTANT_CODATA / 100.0
    assert float(row @ u_test) == pytest.approx(k * (1e-11 / 40**3 + 3e-11 / 30**3), rel=1e-12)
    least = (3.0 * GEO_MEAN_MOTION) ** 2
    a = allocate_charges(
        jnp.asarray(g),
        jnp.asarray(b),
        Q_MAX,
        prefer_tension=True,
        stiffness_row=row,
        min_stiffness=least,
    )
    u = np.asarray(a.products)
    assert bool(is_tension(jnp.asarray(u)))
    assert float(row @ u) >= least * (1 - 1e-9)
    np.testing.assert_allclose(g @ u, b, rtol=1e-8)


@pytest.mark.slow
def test_outward_demand_in_tension_costs_more_than_the_limit():
    """Pushing both lengths out by 1e-6 m/s^2 at 40/30 m: the cheapest members repel the middle
    craft; keeping it in tension needs more than a 2 m / 40 kV sphere holds (J > 1)."""
    from coulomb_formation.control.allocation import is_tension

    g = g_lengths(40.0, 30.0)
    b = np.array([1e-6, 1e-6])
    free = allocate_charges(jnp.asarray(g), jnp.asarray(b), Q_MAX, prefer_tension=False)
    assert not bool(is_tension(free.products))
    assert float(free.fraction) == 1.0
    held = allocate_charges(jnp.asarray(g), jnp.asarray(b), 10 * Q_MAX, prefer_tension=True)
    assert bool(is_tension(held.products))
    assert np.abs(np.asarray(held.charges)).max() > Q_MAX


@pytest.mark.slow
@pytest.mark.parametrize(
    "b, holds",
    [
        # inward (the gravity-gradient hold): the stiffest member within the limits is in tension
        (-3 * GEO_MEAN_MOTION**2 * np.array([40.0, 30.0]) - 1e-6, True),
        # outward on both (the compressive stretches of `keeping`): no member within the limits
        # holds the middle craft, the stiffest one is still pushed off (c . u < 0)
        (np.array([1e-6, 1e-6]), False),
        (np.array([1.1e-6, 1.8e-6]), False),
    ],
)
def test_stiffen_takes_the_stiffest_member_within_the_limits(b, holds):
    """``stiffen``: the member of largest transverse stiffness c . u with every |q_i| <= q_max,
    against a dense scan of the family (independent g, c and realizability)."""
    from coulomb_formation.control.allocation import middle_stiffness_row

    g = g_lengths(40.0, 30.0)
    row = middle_stiffness_row(40.0, 30.0, COULOMB_CONSTANT_CODATA, 100.0, jnp.inf)
    k = COULOMB_CONSTANT_CODATA / 100.0
    c = -k * np.array([1 / 40.0**3, 0.0, 1 / 30.0**3])
    u_p = np.linalg.lstsq(g, b, rcond=None)[0]
    n = np.cross(g[0], g[1])
    n /= np.linalg.norm(n)
    s = np.linalg.norm(u_p)
    alpha = s * np.tan(np.pi * (np.linspace(0, 1, 400_001)[1:-1] - 0.5))
    u = u_p[None, :] + alpha[:, None] * n[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        q_sq = np.stack([u[:, 0] * u[:, 1] / u[:, 2], u[:, 0] * u[:, 2] / u[:, 1],
                         u[:, 1] * u[:, 2] / u[:, 0]])  # fmt: skip
    within = (u.prod(axis=1) > 0) & (np.abs(q_sq).max(0) <= Q_MAX**2)
    best = float((u[within] @ c).max())

    a = allocate_charges(
        jnp.asarray(g), jnp.asarray(b), Q_MAX, stiffness_row=row, min_stiffness=0.0, stiffen=True
    )
    got = np.asarray(a.products)
    assert float(a.fraction) >= 1 - 1e-9  # on the budget edge: J = 1 to rounding
    assert np.abs(np.asarray(a.charges)).max() <= Q_MAX * (1 + 1e-9)
    np.testing.assert_allclose(g @ got, b, rtol=1e-8)
    assert float(c @ got) >= best - 1e-6 * abs(best)
    assert (float(c @ got) > 0) == holds
    plain = allocate_charges(
        jnp.asarray(g), jnp.asarray(b), Q_MAX, stiffness_row=row, min_stiffness=0.0
    )
    assert float(c @ got) > float(c @ np.asarray(plain.products))


@pytest.mark.parametrize(
    "b",
    [
        -3 * GEO_MEAN_MOTION**2 * np.array([40.0, 30.0]) - 1e-6,
        np.array([1e-6, 1e-6]),
        np.array([1.1e-6, 1.8e-6]),
    ],
)
def test_a_weight_between_0_and_1_takes_a_member_of_intermediate_stiffness(b):
    """``stiffen`` = w in (0, 1) (the out-of-plane switch's boundary layer,
    `formation_keeping.stiffening_weight`): the member u_w = (1 - w) u_0 + w u_1 of the usual
    (w = 0) and the stiffest (w = 1) members where that is realizable within the limits (checked
    here with numpy), else a member within the limits; the demand is met either way and the
    stiffness c . u does not fall as w grows."""
    from coulomb_formation.control.allocation import middle_stiffness_row

    g = g_lengths(40.0, 30.0)
    row = middle_stiffness_row(40.0, 30.0, COULOMB_CONSTANT_CODATA, 100.0, jnp.inf)
    c = np.asarray(row)

    def products(w):
        a = allocate_charges(
            jnp.asarray(g), jnp.asarray(b), Q_MAX, stiffness_row=row, min_stiffness=0.0, stiffen=w
        )
        return np.asarray(a.products), np.asarray(a.charges), float(a.fraction)

    u0, u1 = products(0.0)[0], products(1.0)[0]
    np.testing.assert_array_equal(u0, products(False)[0])
    np.testing.assert_array_equal(u1, products(True)[0])
    stiffness = [float(c @ u0)]
    for w in (0.25, 0.5, 0.75):
        u, q, fraction = products(w)
        assert fraction == 1.0 and np.abs(q).max() <= Q_MAX * (1 + 1e-9)
        np.testing.assert_allclose(g @ u, b, rtol=1e-8)
        blend = (1 - w) * u0 + w * u1
        q_sq = np.array([blend[0] * blend[1] / blend[2], blend[0] * blend[2] / blend[1],
                         blend[1] * blend[2] / blend[0]])  # fmt: skip
        if blend.prod() > 0 and q_sq.max() <= Q_MAX**2:
            np.testing.assert_allclose(u, blend, rtol=1e-9, atol=1e-12 * np.abs(u1).max())
        stiffness.append(float(c @ u))
    stiffness.append(float(c @ u1))
    assert np.all(np.diff(stiffness) >= -1e-9 * np.abs(stiffness).max())


def test_a_weight_whose_blend_is_outside_the_limits_takes_the_nearest_member_within():
    """Where the usual and the stiffest members lie in different islands of the family within
    the limits (craft 2 of `keeping` on the truth model at 80.45 h of run 179 of
    benchmarks/truth_steps.py: these are its g, b, q_max and c), a weight whose blend falls in
    the gap takes the member within the limits nearest to the blend (a dense numpy scan of the
    family), and the demand is still met."""
    g = np.array([[113668.56390915992, 18556.037021970544, -101012.10128232786],
                  [-56834.28195457996, 18556.037021970544, 202024.20256465572]])  # fmt: skip
    b = np.array([7.403739214229799e-07, 6.849489609926377e-07])
    q_max = 8.901200443544509e-06
    row = jnp.asarray([-1429.2061066649005, 0.0, -3386.4089652722923])
    least = 2.1269981719613128e-08

    def member(w):
        a = allocate_charges(jnp.asarray(g), jnp.asarray(b), q_max, stiffness_row=row,
                             min_stiffness=least, stiffen=w)  # fmt: skip
        return np.asarray(a.products), np.asarray(a.charges), float(a.fraction)

    u_p = np.linalg.lstsq(g, b, rcond=None)[0]
    n = np.cross(g[0], g[1])
    alpha_of = lambda u: float((u - u_p) @ n / (n @ n))  # noqa: E731
    a0, a1 = alpha_of(member(0.0)[0]), alpha_of(member(1.0)[0])
    alpha = np.linspace(min(a0, a1) - 0.2 * abs(a1 - a0), max(a0, a1) + 0.2 * abs(a1 - a0), 400_001)
    u = u_p[None, :] + alpha[:, None] * n[None, :]
    q_sq = np.stack([u[:, 0] * u[:, 1] / u[:, 2], u[:, 0] * u[:, 2] / u[:, 1],
                     u[:, 1] * u[:, 2] / u[:, 0]])  # fmt: skip
    within = (u.prod(axis=1) > 0) & (q_sq.max(0) <= q_max**2)
    gaps = 0
    for w in np.linspace(0.05, 0.95, 19):
        target = (1 - w) * a0 + w * a1
        got, q, fraction = member(float(w))
        assert fraction >= 1 - 1e-9 and np.abs(q).max() <= q_max * (1 + 1e-9)
        np.testing.assert_allclose(g @ got, b, rtol=1e-8)
        nearest = alpha[within][np.argmin(np.abs(alpha[within] - target))]
        step = alpha[1] - alpha[0]
        assert abs(alpha_of(got) - nearest) <= 2 * step
        gaps += not within[np.argmin(np.abs(alpha - target))]
    assert gaps >= 2  # the case has a gap between the two members' islands


# --- the potential limit (docs/actuation.md, "What the law is told") --------------------------


@jax.jit
def _allocate_plain(g, b, q_max, limit):
    return allocate_charges(g, b, q_max, prefer_tension=False, potential=limit)


@jax.jit
def _allocate_stiff(g, b, q_max, row, limit):
    return allocate_charges(
        g, b, q_max, stiffness_row=row, min_stiffness=0.0, stiffen=True, potential=limit
    )


def _formation_elastance(lam):
    """E = C^-1 of three 2 m spheres on the radial 40 m / 30 m line (numpy MSM reference)."""
    from msm_reference import msm

    rho = np.array([[40.0, 0, 0], [0.0, 0, 0], [-30.0, 0, 0]])
    _, _, _, cap = msm(rho, [[((0, 0, 0), 2.0)]] * 3, np.zeros(3), lam=lam)
    return np.linalg.inv(cap)


@pytest.mark.slow
@pytest.mark.parametrize(
    "b", [(1.1e-6, 1.8e-6), (-1e-6, -5e-7), (3e-7, -2e-7), (4e-6, 4e-6)]
)  # fmt: skip
def test_potential_limit_allocation_against_a_scan(b):
    """With the formation's potential limit (|V_i| <= 40 kV on V = E q) the min-max member
    minimises max |V_i| over the family, the stiffest member (``stiffen``) is the stiffest with
    every |V_i| <= 40 kV, both found by a dense numpy scan; an unaffordable demand (the last b)
    is scaled until the largest |V_i| is 40 kV."""
    from coulomb_formation.control.allocation import (
        PotentialLimit,
        middle_stiffness_row,
        product_family,
    )

    lam = 525.66
    e = _formation_elastance(lam)
    v_max = np.full(3, 4e4)
    limit = PotentialLimit(elastance=jnp.asarray(e), max_potential_V=jnp.asarray(v_max))
    q_max = jnp.asarray(v_max / np.diag(e))
    g = jnp.asarray(g_lengths(40.0, 30.0))
    b = jnp.asarray(b)
    row = middle_stiffness_row(40.0, 30.0, COULOMB_CONSTANT_CODATA, 100.0, jnp.inf)
    u_p, n = (np.asarray(v) for v in product_family(g, b))
    scale = np.linalg.norm(u_p)
    alpha = scale * np.tan(np.pi * (np.linspace(0, 1, 2_000_001)[1:-1] - 0.5))
    u = u_p[None] + alpha[:, None] * n[None]
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.stack(
            [np.sqrt(u[:, 0] * u[:, 1] / u[:, 2]), np.sign(u[:, 0]) * np.sqrt(u[:, 0] * u[:, 2] /
             u[:, 1]), np.sign(u[:, 1]) * np.sqrt(u[:, 1] * u[:, 2] / u[:, 0])], -1
        )  # fmt: skip
    realizable = u[:, 0] * u[:, 1] * u[:, 2] > 0
    cost = np.where(realizable, np.max((q @ e.T) ** 2 / v_max**2, axis=1), np.inf)
    stiffness = u @ np.asarray(row)
    plain = _allocate_plain(g, b, q_max, limit)
    v = e @ np.asarray(plain.charges)
    best = float(np.nanmin(cost))
    if best <= 1:
        assert float(plain.fraction) == 1.0
        assert np.max(v**2 / v_max**2) == pytest.approx(best, rel=1e-5)
        stiff = _allocate_stiff(g, b, q_max, row, limit)
        v_stiff = e @ np.asarray(stiff.charges)
        assert np.abs(v_stiff).max() <= 4e4 * (1 + 1e-8)
        k_best = stiffness[cost <= 1].max()
        assert float(stiff.products @ row) == pytest.approx(k_best, rel=1e-5)
        assert np.abs(v_stiff).max() == pytest.approx(4e4, rel=1e-8)  # on the budget's edge
    else:  # scaled: the most-loaded craft exactly at the limit, the demand's direction kept
        assert float(plain.fraction) < 1.0
        assert np.abs(v).max() == pytest.approx(4e4, rel=1e-9)
        achieved = np.asarray(g) @ np.asarray(plain.products)
        np.testing.assert_allclose(achieved, float(plain.fraction) * np.asarray(b), rtol=1e-9)
        assert float(plain.fraction) == pytest.approx(1.0 / best, rel=1e-4)
