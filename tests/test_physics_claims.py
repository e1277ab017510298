"""Numbers that docs/physics.md, docs/truth-model.md and docs/formation-keeping.md state, each
computed here independently (closed forms, hand-written formulas, sympy, SciPy) and compared with
what the code gives.

Constants are written out with their sources instead of imported, except where the claim is about
the project's constants themselves.
"""

from functools import cache

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from coulomb_formation.analysis import linear
from coulomb_formation.analysis.equilibrium import equilibrium, product_family, static_state
from coulomb_formation.control.allocation import products_from_charges, sphere_charge_limit
from coulomb_formation.control.formation_keeping import (
    FormationKeepingSettings,
    formation_keeping,
    size_exponent,
    smc_realizable,
)
from coulomb_formation.control.registry import ControlContext
from coulomb_formation.models import cartesian, collinear
from coulomb_formation.models.conversions import (
    cartesian_params_from_collinear,
    reduced_to_cartesian,
)
from coulomb_formation.models.disturbance import NoDisturbance
from coulomb_formation.physics.coulomb import coulomb_force
from coulomb_formation.scenario import load_scenario

W = 7.2921159e-5  # rad/s, the project's GEO rate (docs/physics.md#constants)
K_PAPER = 8.99e9  # N m^2/C^2, seed paper below Eq. 10
MASS = 100.0  # kg, seed paper Section 3
L12, L23 = 40.0, 30.0  # m, the paper's target line
PAPER = collinear.CollinearParams(W, MASS, K_PAPER, np.inf)
PAPER_Q13 = 33.24e-12  # C^2, the paper's final Q13
MEMBERS = [None, PAPER_Q13, 20e-12]  # the min-max-charge member and two others of the family


# --------------------------------------------------------------------------------------------
# docs/physics.md#modes, docs/truth-model.md: modes of the radial line at constant charges


def breathing_quartic_roots():
    """Roots s/W of s^4 - 2 s^2 - 27 = 0 (docs/physics.md#modes): s^2 = 1 +- sqrt(28)."""
    return np.roots([1.0, 0.0, -2.0, 0.0, -27.0])


def coulomb_length_stiffness(products, l12, l23, k=K_PAPER, m=MASS):
    """G = d(Coulomb length accelerations)/d(l12, l23) in vacuum, written out by hand from
    l12'' = (k/m)(2 Q12/l12^2 + Q13/l13^2 - Q23/l23^2), l23'' = (k/m)(2 Q23/l23^2 + Q13/l13^2
    - Q12/l12^2)."""
    q12, q13, q23 = products
    l13 = l12 + l23
    a = k / m
    return a * np.array(
        [
            [-4 * q12 / l12**3 - 2 * q13 / l13**3, -2 * q13 / l13**3 + 2 * q23 / l23**3],
            [2 * q12 / l12**3 - 2 * q13 / l13**3, -4 * q23 / l23**3 - 2 * q13 / l13**3],
        ]
    )


@cache
def modes_at(q13):
    """(equilibrium, reduced modes, {gravity: truth-model modes}, reduced Jacobian) at the radial
    40 m / 30 m line with the family member of the given Q13 (None: min-max charge)."""
    eq = equilibrium(L12, L23, PAPER, Q13=q13)
    red = linear.reduced_modes(eq.state, eq.products, PAPER)
    y = reduced_to_cartesian(jnp.asarray(eq.state))
    cart = {
        g: linear.cartesian_modes(y, eq.charges, cartesian_params_from_collinear(PAPER, gravity=g))
        for g in ("linear", "exact")
    }
    return eq, red, cart, linear.reduced_jacobian(eq.state, eq.products, PAPER)


def _closest(modes, target_W):
    return min(modes, key=lambda mo: abs(mo.in_units_of_W - target_W))


@pytest.mark.parametrize("q13", MEMBERS)
def test_breathing_mode_is_the_quartic_root_in_both_models_for_every_member(q13):
    """Vacuum: +-2.5083 W (unstable) and +-2.0716i W are the roots of s^4 - 2 s^2 - 27 = 0,
    the same in the reduced and the truth model (linear and exact gravity), whatever member of
    the charge family holds the line."""
    roots = breathing_quartic_roots()
    s_b = float(np.max(roots.real))
    s_l = float(np.max(roots.imag))
    assert s_b == pytest.approx(np.sqrt(1 + np.sqrt(28)), rel=1e-12)
    assert (round(s_b, 4), round(s_l, 4)) == (2.5083, 2.0716)
    eq, red, cart, _ = modes_at(q13)
    assert eq.realizable
    for modes in (red, cart["linear"], cart["exact"]):
        for target in (s_b, -s_b, 1j * s_l, -1j * s_l):
            mode = _closest(modes, target)
            assert abs(mode.in_units_of_W - target) < 1e-6 * abs(target)
        assert _closest(modes, s_b).unstable  # real positive: an unstable mode, flagged
        assert _closest(modes, s_b).name == "length"
        assert _closest(modes, 1j * s_l).name == "in-plane libration"


def test_breathing_and_sliding_eigenvectors():
    """Breathing: (dl12, dl23) along (l12, l23) = 4 : 3 with psi = -2 s / (s^2 + 3) of dl/l
    (from the quartic's psi equation); the other length pair is craft 2 sliding along the line,
    dl12 : dl23 = (l12 + 2 l23) : -(2 l12 + l23) = 0.909 : -1, which keeps L2 and so gets no psi."""
    _, _, _, jac = modes_at(None)
    lam, vec = np.linalg.eig(jac)
    s_b = np.sqrt(1 + np.sqrt(28))
    i_b = int(np.argmin(np.abs(lam / W - s_b)))
    v = np.real(vec[:, i_b] / vec[2, i_b])
    assert v[3] == pytest.approx(L23 / L12, rel=1e-9)
    assert v[1] / (v[2] / L12) == pytest.approx(-2 * s_b / (s_b**2 + 3), rel=1e-8)
    assert abs(v[0]) < 1e-9
    i_s = int(np.argmax(lam.real))  # the fastest unstable pair
    v = np.real(vec[:, i_s] / vec[3, i_s])
    assert -v[2] == pytest.approx((L12 + 2 * L23) / (2 * L12 + L23), rel=1e-9)
    assert round(-v[2], 3) == 0.909
    assert abs(v[1]) < 1e-9 * abs(v[2] / L12)  # no psi


@pytest.mark.parametrize("q13", MEMBERS)
def test_sliding_mode_closed_forms(q13):
    """Reduced model: s^2 = 3 W^2 + g2, g2 the eigenvalue of the hand-written Coulomb stiffness
    on the sliding pattern. Truth model: the sliding couples by Coriolis to craft 2 leaving the
    line in plane (stiffness kappa = -3 W^2 - (2/m) sum F_ij/l_ij), so (s^2 - sigma^2)(s^2 + kappa)
    + 4 W^2 s^2 = 0: 5.0297 W -> 4.7559 W and 3.5312i W for the min-max member."""
    eq, red, cart, _ = modes_at(q13)
    g = coulomb_length_stiffness(eq.products, L12, L23)
    v = np.array([L12 + 2 * L23, -(2 * L12 + L23)])
    g_v = g @ v
    g2 = g_v[0] / v[0]
    assert g_v[1] / v[1] == pytest.approx(g2, rel=1e-9)  # v is an eigenvector of G
    sigma2 = 3.0 + g2 / W**2  # units of W^2
    assert _closest(red, np.sqrt(sigma2)).in_units_of_W.real == pytest.approx(
        np.sqrt(sigma2), rel=1e-9
    )
    f12, f13, f23 = eq.forces
    kappa = -3.0 - 2.0 / MASS * (f12 / L12 + f13 / (L12 + L23) + f23 / L23) / W**2
    roots = np.roots([1.0, 0.0, kappa - sigma2 + 4.0, 0.0, -sigma2 * kappa])
    for modes in cart.values():
        for r in roots:
            assert abs(_closest(modes, r).in_units_of_W - r) < 1e-6 * abs(r)
    if q13 is None:
        assert round(np.sqrt(sigma2), 4) == 5.0297
        assert sorted(np.round(np.abs(roots), 4)) == [3.5312, 3.5312, 4.7559, 4.7559]


# --------------------------------------------------------------------------------------------
# docs/formation-keeping.md, "Out of plane": what the libration damping reaches

KEEPING = FormationKeepingSettings()
A0 = 0.1  # rad, the keeping scenario's initial theta (theta_dot = 0)


def averaged_amplitude(t_s):
    """A(t) of the averaged law dA/dt = -kappa_theta W F(A) A, F = A^n / (A^n + A_off^n),
    solved in closed form: kappa_theta W t = ln(A0/A) + ((A_off/A)^n - (A_off/A0)^n) / n."""
    k, a_off, n = KEEPING.kappa_theta, KEEPING.amplitude_off, KEEPING.fade_exponent

    def elapsed(a):
        return (np.log(A0 / a) + ((a_off / a) ** n - (a_off / A0) ** n) / n) / (k * W)

    return brentq(lambda a: elapsed(a) - t_s, 1e-6, A0, xtol=1e-15)


def _amplitude(theta, theta_dot):
    return np.hypot(theta, theta_dot / (2 * W))


def test_averaged_amplitude_law_matches_an_ideal_loop():
    """theta'' = -sin th cos th 4 W^2 - eta theta' with the lengths tracking exactly
    (eta = d phi/dt, phi the code's `size_exponent`, psi = 0): the amplitude follows the averaged
    law, 0.82 A_off at 48 h and 0.76 A_off = 9.1e-3 rad at 96 h, not A_off / 2."""
    settings = KEEPING.model_dump() | {"kappa_psi": 0.0}
    grad_phi = jax.jit(jax.grad(lambda x: size_exponent(x, settings, W)))

    def rhs(t, y):
        th, thd = y
        x = jnp.array([th, 0.0, L12, L23, thd, 0.0, 0.0, 0.0])
        g = np.asarray(grad_phi(x))
        passive = -np.sin(th) * np.cos(th) * 4 * W**2
        eta = (g[0] * thd + g[4] * passive) / (1 + g[4] * thd)  # eta = phi' with theta'' in it
        return [thd, passive - eta * thd]

    hours = (48, 96)
    sol = solve_ivp(rhs, (0, 96 * 3600.0), [A0, 0.0], method="DOP853", rtol=1e-10, atol=1e-13,
                    t_eval=[h * 3600.0 for h in hours])  # fmt: skip
    a_off = KEEPING.amplitude_off
    for h, th, thd in zip(hours, *sol.y, strict=True):
        assert _amplitude(th, thd) == pytest.approx(averaged_amplitude(h * 3600.0), rel=0.01)
    assert averaged_amplitude(48 * 3600.0) / a_off == pytest.approx(0.82, abs=0.005)
    assert averaged_amplitude(96 * 3600.0) / a_off == pytest.approx(0.76, abs=0.005)
    assert averaged_amplitude(96 * 3600.0) == pytest.approx(9.1e-3, abs=0.05e-3)


def test_averaged_amplitude_decays_like_t_to_the_minus_1_over_16_below_A_off():
    """Below A_off, F ~ (A/A_off)^n: dA/dt ~ -kappa W A^(n+1)/A_off^n, A ~ t^(-1/n)."""
    n = KEEPING.fade_exponent
    t1, t2 = 1e4 * 3600.0, 1e5 * 3600.0  # the log term of the closed form fades slowly
    slope = np.log(averaged_amplitude(t2) / averaged_amplitude(t1)) / np.log(t2 / t1)
    assert slope == pytest.approx(-1 / n, rel=0.05)


@pytest.mark.slow
def test_keeping_theta_ends_near_the_fade_amplitude(keeping_run):
    """The full closed loop (reduced model, disturbance, charge limits) ends where the averaged
    law does: 9.6e-3 rad at 96 h against 9.1e-3 (the modulation also drives psi, which slows the
    first two days), i.e. about 0.8 A_off, and nowhere near A_off / 2."""
    ds = keeping_run
    a_off = KEEPING.amplitude_off
    end = float(_amplitude(ds.theta[-1], ds.theta_dot[-1]))
    assert end == pytest.approx(averaged_amplitude(96 * 3600.0), rel=0.1)
    assert 0.7 * a_off < end < a_off
    last = ds.where(ds.time >= float(ds.time[-1]) - 6 * 3600.0, drop=True)
    assert float(np.abs(last.theta).max()) > 0.75 * a_off  # 9.8e-3 rad
    assert float(np.abs(last.psi).max()) > 1e-3  # psi is not damped to zero either (3.0e-3)


# --------------------------------------------------------------------------------------------
# docs/formation-keeping.md, "Solver": the boundary-layer eigenvalues


def _keeping_loop(law):
    sc = load_scenario("keeping")
    params = collinear.CollinearParams(
        sc.orbit.mean_motion, sc.formation.mass_kg, sc.physics.coulomb_constant,
        sc.physics.debye_length_m,
    )  # fmt: skip
    settings = {
        k: jnp.asarray(v, dtype=bool if isinstance(v, bool) else float)
        for k, v in KEEPING.model_dump().items()
    }
    limit = sphere_charge_limit(sc.formation.radius_m, sc.formation.max_potential_V)
    ctx = ControlContext(
        params=params,
        target=jnp.array([0.0, 0.0, L12, L23]),
        settings=settings,
        disturbance=NoDisturbance(),
        charge_limit_C=jnp.full(3, limit),
    )

    def field(x):
        return collinear.state_derivative(x, products_from_charges(law(0.0, x, ctx)), params)

    return field


@pytest.mark.slow
@pytest.mark.parametrize("law", [formation_keeping, smc_realizable])
def test_boundary_layer_eigenvalues_are_xi_over_delta_and_c(law):
    """Linearised at the target, each length loop e'' = -c e' - (xi/delta)(c e + e') has the
    roots -xi/delta = -0.1333 1/s and -c = -0.002 1/s; no eigenvalue at -(xi/delta + c)."""
    x_eq = jnp.array([0.0, 0.0, L12, L23, 0.0, 0.0, 0.0, 0.0])
    eig = np.linalg.eigvals(np.asarray(jax.jit(jax.jacfwd(_keeping_loop(law)))(x_eq)))
    fast = np.sort(eig.real)[:4]
    c, xi_delta = KEEPING.c, KEEPING.xi / KEEPING.delta
    rel = 1e-9 if law is smc_realizable else 2e-3  # formation-keeping couples in the angles
    np.testing.assert_allclose(fast, [-xi_delta, -xi_delta, -c, -c], rtol=rel)
    assert np.min(np.abs(eig + (xi_delta + c))) > 1e-3
    slow = np.abs(eig[np.abs(eig) < 1e-3])  # the librations, of order W
    assert slow.size == 4 and np.all(slow < 3 * W)


# --------------------------------------------------------------------------------------------
# docs/formation-keeping.md, "The middle craft on the truth model": the energy argument


def test_middle_craft_energy_rate_has_the_stiffness_rate_term():
    """z'' = -(W^2 + K) z, E = z'^2/2 + (W^2 + K0) z^2/2: dE/dt = -(K - K0) z z' + K0' z^2/2.

    The second term is not sign-definite, so dE/dt <= 0 does not follow; with K0 rising and no
    switching (K = K0) E grows while the action E / sqrt(W^2 + K0) stays (adiabatic invariant).
    """
    t = sp.symbols("t", real=True)
    w = sp.symbols("W", positive=True)
    z, k, k0 = (sp.Function(n)(t) for n in ("z", "K", "K0"))
    energy = sp.diff(z, t) ** 2 / 2 + (w**2 + k0) * z**2 / 2
    rate = sp.diff(energy, t).subs(sp.diff(z, t, 2), -(w**2 + k) * z)
    claimed = -(k - k0) * z * sp.diff(z, t)
    assert sp.simplify(rate - claimed - sp.diff(k0, t) * z**2 / 2) == 0

    def k0_of(t_s):  # from 4 W^2 to 16 W^2 over 40 periods: slow against the oscillation
        return W**2 * (4 + 12 * min(t_s / 2e6, 1.0))

    sol = solve_ivp(lambda s, y: [y[1], -(W**2 + k0_of(s)) * y[0]], (0, 2e6), [1e-2, 0.0],
                    method="DOP853", rtol=1e-11, atol=1e-16, dense_output=True)  # fmt: skip

    def energy_and_action(t_s):
        zz, zd = sol.sol(t_s)
        e = zd**2 / 2 + (W**2 + k0_of(t_s)) * zz**2 / 2
        return e, e / np.sqrt(W**2 + k0_of(t_s))

    (e0, j0), (e1, j1) = energy_and_action(0.0), energy_and_action(2e6)
    assert e1 / e0 == pytest.approx(np.sqrt(17 / 5), rel=0.02)  # E grows by omega1 / omega0
    assert j1 / j0 == pytest.approx(1.0, rel=0.02)


# --------------------------------------------------------------------------------------------
# models/cartesian.py docstring, docs/physics.md#truth-model: the tidal self-term


def second_order_gravity(d, w, r_c):
    """Second-order term of the relative two-body gravity (Legendre P3 of -mu/|R + rho|):
    (3 W^2 / (2 r_c)) (-2 x^2 + y^2 + z^2, 2 x y, 2 x z)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return 1.5 * w**2 / r_c * np.stack([-2 * x**2 + y**2 + z**2, 2 * x * y, 2 * x * z], -1)


@pytest.mark.slow
def test_tidal_self_term_of_exact_gravity():
    """mean_i g(rho_i) - g(rho_cm) is W^2 |d|^2 / r_c in size: the second-order term averaged
    over the spreads d_i; -3 W^2 <s^2> / r_c = -3.1e-13 m/s^2 (radial) on the 40 m / 30 m line."""
    p = cartesian.make_params(jnp.full(3, MASS), mean_motion=W, gravity="exact")
    r_c = float(p.orbit_radius_m)
    rng = np.random.default_rng(11)
    for _ in range(5):
        d = rng.normal(size=(3, 3)) * 30.0
        d -= d.mean(axis=0)
        cm = rng.normal(size=3) * 50.0
        got = np.asarray(cartesian.gravity_acceleration(jnp.asarray(cm + d), p)).mean(axis=0)
        got -= np.asarray(cartesian.gravity_acceleration(jnp.asarray(cm), p))
        expected = second_order_gravity(d, W, r_c).mean(axis=0)
        np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4 * np.abs(expected).max())
        assert np.abs(expected).max() > 1e-14
    y = np.asarray(reduced_to_cartesian(jnp.array([0.0, 0.0, L12, L23, 0, 0, 0, 0])))
    g = np.asarray(cartesian.gravity_acceleration(jnp.asarray(y[:, :3]), p)).mean(axis=0)
    s = y[:, 0]
    assert g[0] == pytest.approx(-3 * W**2 * np.mean(s**2) / r_c, rel=1e-5)
    assert g[0] == pytest.approx(-3.11e-13, rel=1e-3)


# --------------------------------------------------------------------------------------------
# docs/physics.md#paper-errors


def test_e1_printed_positions_do_not_sum_to_zero():
    """Eq. 3 prints rho1 = +(2 l12 + l23)/3 b1: the three sum to (4 l12 + 2 l23)/3 b1, not 0."""
    x = jnp.array([0.2, -0.3, L12, L23, 0, 0, 0, 0])
    rho = np.asarray(collinear.craft_positions(x))
    np.testing.assert_allclose(rho.sum(axis=0), 0.0, atol=1e-13)
    b1 = rho[2] - rho[0]
    b1 /= np.linalg.norm(b1)
    printed = np.array([(2 * L12 + L23) / 3, (L12 - L23) / 3, (2 * L23 + L12) / 3])
    assert printed.sum() == pytest.approx((4 * L12 + 2 * L23) / 3)  # 73.3 m along b1
    np.testing.assert_allclose(rho @ b1, [-printed[0], printed[1], printed[2]], rtol=1e-12)


def test_e3_printed_gravity_sign_makes_the_radial_line_a_maximum():
    """Lagrange's psi equation at theta = 0 (lengths frozen, at rest): the printed sign of Eq. 9
    gives psi'' = +3 W^2 sin psi cos psi (radial line unstable), the corrected one
    -3 W^2 sin psi cos psi, which is what Eq. 13b prints and what the code implements."""
    psi, psid, w, m, big_l2 = sp.symbols("psi psi_d W m L2", real=True)
    kinetic = m / 3 * big_l2 * (psid + w) ** 2  # T at theta = 0, lengths frozen (Eq. 8)
    inertia = sp.diff(kinetic, psid, 2)  # 2 m L2 / 3
    for sign, expected in ((+1, +3), (-1, -3)):
        v_g = sign * m * w**2 * big_l2 / 3 * (3 * sp.cos(psi) ** 2 - 1)  # printed: sign = +1
        psidd = sp.simplify(-sp.diff(v_g, psi) / inertia)
        assert sp.simplify(psidd - expected * w**2 * sp.sin(psi) * sp.cos(psi)) == 0
    for p in (0.3, -0.7):
        x = jnp.array([0.0, p, L12, L23, 0.0, 0.0, 0.0, 0.0])
        got = float(collinear.drift(x, PAPER)[1])
        assert got == pytest.approx(-3 * W**2 * np.sin(p) * np.cos(p), rel=1e-12)


@pytest.mark.slow
def test_e5_printed_eq14b_sign_would_make_the_in_plane_libration_a_saddle():
    """Eq. 14b prints +3 W^2 sin psi cos psi (Eq. 13b: -): the code's rigid line librates at
    sqrt(3) W in plane; the printed sign would give real eigenvalues +-sqrt(3) W."""
    x0 = jnp.array([0.0, 0.0, L12, L23, 0.0, 0.0, 0.0, 0.0])

    def psi_rows(x, sign):
        acc = collinear.drift(x, PAPER)[1] + (sign - 1) * (
            -3 * W**2 * jnp.sin(x[1]) * jnp.cos(x[1])
        )
        return jnp.array([x[5], acc])

    for sign, expected in ((1, 1j * np.sqrt(3)), (-1, np.sqrt(3))):
        jac = np.asarray(jax.jacfwd(lambda x, s=sign: psi_rows(x, s))(x0))[:, [1, 5]]
        lam = np.linalg.eigvals(jac) / W
        np.testing.assert_allclose(np.sort_complex(lam), np.sort_complex([expected, -expected]),
                                   atol=1e-9)  # fmt: skip


def test_e6_dropping_the_debye_factor_overstates_the_forces():
    """At lambda = 140 m (the paper's lower bound for GEO) h(70 m) = 1.5 e^-0.5 = 0.910: the
    unshielded g of Eq. 14c/d overstates the 1-3 column by 9.9 % (h(40) = 0.966, h(30) = 0.980)."""
    lam = 140.0
    p = collinear.CollinearParams(W, MASS, K_PAPER, lam)
    x = jnp.array([0.0, 0.0, L12, L23, 0.0, 0.0, 0.0, 0.0])
    shielded = np.asarray(collinear.control_matrix(x, p))[2:]
    printed = np.asarray(collinear.control_matrix(x, PAPER))[2:]
    dist = np.array([L12, L12 + L23, L23])
    h = (1 + dist / lam) * np.exp(-dist / lam)
    np.testing.assert_allclose(shielded / printed, np.broadcast_to(h, (2, 3)), rtol=1e-13)
    assert printed[0, 1] / shielded[0, 1] - 1 == pytest.approx(0.099, abs=5e-4)


def test_e9_printed_mean_motion_is_the_moons():
    """2.661699e-6 rad/s = 2 pi / 27.321661 d (sidereal month); a circular Earth orbit at that
    rate has r = 383 000 km (the Moon's distance, 384 400 km); GEO is 27.4 times faster."""
    from coulomb_formation.constants import PAPER_PRINTED_MEAN_MOTION

    sidereal_month_s = 27.321661 * 86400.0
    assert PAPER_PRINTED_MEAN_MOTION == pytest.approx(2 * np.pi / sidereal_month_s, rel=1e-6)
    mu = 3.986004418e14  # IERS 2010 Table 1.1
    radius = (mu / PAPER_PRINTED_MEAN_MOTION**2) ** (1 / 3)
    assert radius == pytest.approx(384.4e6, rel=0.005)
    assert W / PAPER_PRINTED_MEAN_MOTION == pytest.approx(27.4, abs=0.01)


def test_e10_and_constants():
    """k_c: the paper's 8.99e9 is 1/(4 pi eps0) rounded (2.7e-4 high); GEO_MEAN_MOTION is the
    sidereal rate 2 pi 1.002737909350795 / 86400 s = 7.2921158553e-5 rad/s rounded, not the
    IERS 2010 nominal 7.292115e-5 (1.2e-7 lower); the GEO radius follows as 42 164 km."""
    from coulomb_formation.constants import (
        COULOMB_CONSTANT_CODATA,
        GEO_MEAN_MOTION,
        GEO_RADIUS_M,
    )

    eps0_codata_2018 = 8.8541878128e-12
    assert COULOMB_CONSTANT_CODATA == pytest.approx(1 / (4 * np.pi * eps0_codata_2018), rel=1e-10)
    assert K_PAPER / COULOMB_CONSTANT_CODATA - 1 == pytest.approx(2.72e-4, abs=0.01e-4)
    sidereal = 2 * np.pi * 1.002737909350795 / 86400.0  # Aoki et al. 1982, GMST rate
    assert sidereal == pytest.approx(7.2921158553e-5, rel=1e-10)
    assert abs(GEO_MEAN_MOTION / sidereal - 1) < 1e-8  # rounded to 8 digits
    assert GEO_MEAN_MOTION / 7.292115e-5 - 1 == pytest.approx(1.2e-7, abs=0.1e-7)
    assert GEO_RADIUS_M == pytest.approx(42_164e3, abs=1e3)


def test_e11_printed_products_leave_length_accelerations():
    """The printed final products at the static 40 m / 30 m radial line leave (7.43e-7,
    -1.46e-6) m/s^2 of length acceleration, larger than the gravity-gradient load
    3 W^2 (l12, l23) = (6.38e-7, 4.79e-7) m/s^2 they are meant to balance."""
    u = np.array([-21.13e-12, 33.24e-12, -18.72e-12])
    x = static_state("radial", L12, L23)
    got = np.asarray(collinear.acceleration(jnp.asarray(x), jnp.asarray(u), PAPER))[2:]
    l13 = L12 + L23
    k = K_PAPER / MASS
    hand = 3 * W**2 * np.array([L12, L23]) + k * np.array(
        [2 * u[0] / L12**2 + u[1] / l13**2 - u[2] / L23**2,
         2 * u[2] / L23**2 + u[1] / l13**2 - u[0] / L12**2]
    )  # fmt: skip
    np.testing.assert_allclose(got, hand, rtol=1e-12)
    np.testing.assert_allclose(got, [7.43e-7, -1.46e-6], rtol=5e-3)
    np.testing.assert_allclose(3 * W**2 * np.array([L12, L23]), [6.38e-7, 4.79e-7], rtol=5e-3)


def test_e12_printed_forces_fit_neither_the_products_nor_any_equilibrium():
    """Printed: F12 = F13 = F23 -> 6.098e-5 N (12, 23 attract, 13 repels). The printed products
    give (-1.187e-4, 6.099e-5, -1.870e-4) N; and no member of the static family has forces
    (-F, +F, -F): craft 1 would then feel no net Coulomb force against a tidal 5.85e-5 N."""
    dist = np.array([L12, L12 + L23, L23])
    u = np.array([-21.13e-12, 33.24e-12, -18.72e-12])
    f = np.asarray(coulomb_force(jnp.asarray(u), jnp.asarray(dist), K_PAPER, np.inf))
    np.testing.assert_allclose(f, K_PAPER * u / dist**2, rtol=1e-13)
    np.testing.assert_allclose(f, [-1.187e-4, 6.099e-5, -1.870e-4], rtol=1e-3)
    fam = product_family(static_state("radial", L12, L23), PAPER)
    f0, df = K_PAPER * fam.base / dist**2, K_PAPER * fam.direction / dist**2
    # best member for (-F, F, -F), any F and Q13: least squares in (F, Q13)
    a = np.stack([np.array([-1.0, 1.0, -1.0]), -df], axis=1)
    (big_f, q13), *_ = np.linalg.lstsq(a, f0, rcond=None)
    residual = np.abs(a @ [big_f, q13] - f0).max()
    assert residual > 0.3 * np.abs(f0).max()
    s1 = -(2 * L12 + L23) / 3
    assert abs(3 * MASS * W**2 * s1) == pytest.approx(5.85e-5, rel=2e-3)


def test_shielding_makes_the_breathing_rate_depend_on_the_member():
    """lambda = 200 m: h(l) breaks the homogeneity, the breathing pair moves with the member
    (2.5161 W min-max, 2.4885 W at Q13 = 33.24 uC^2) but stays the same in both models."""
    p = collinear.CollinearParams(W, MASS, K_PAPER, 200.0)
    rates = []
    for q13 in (None, PAPER_Q13):
        eq = equilibrium(L12, L23, p, Q13=q13)
        red = linear.reduced_modes(eq.state, eq.products, p)
        y = reduced_to_cartesian(jnp.asarray(eq.state))
        cart = linear.cartesian_modes(y, eq.charges, cartesian_params_from_collinear(p))
        s_red = _closest(red, 2.5).in_units_of_W.real
        assert _closest(cart, s_red).in_units_of_W.real == pytest.approx(s_red, rel=1e-6)
        rates.append(round(s_red, 4))
    assert rates == [2.5161, 2.4885]
