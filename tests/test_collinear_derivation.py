"""Independent symbolic derivation of the reduced collinear model, checked against the code.

The reference side never uses the implementation: the Lagrangian L = T - V_g - V_e is built with
sympy from the craft positions themselves (not from the printed kinetic energy of the paper or of
docs/physics.md#reduced-model), Lagrange's equations are formed for q = (theta, psi, l12, l23),
the linear system M(q) q'' = r(q, q', u) is solved symbolically and the result is lambdified
with NumPy. Only then is it compared with `drift(x) + control_matrix(x) @ u` of
`coulomb_formation.models.collinear`.

Model (docs/physics.md#frames):

* b1 = (cos th cos psi, cos th sin psi, -sin th) in the Hill frame (x radial, y along-track,
  z orbit normal); rho1 = -(2 l12 + l23)/3 b1, rho2 = (l12 - l23)/3 b1, rho3 = (l12 + 2 l23)/3 b1.
* Inertial velocity seen in the Hill frame rotating at W about z, including the circular motion
  of the centre of mass at radius r_c: v_i = rho_i' + W z x (rho_i + r_c x_hat). The r_c terms are
  kept and shown to leave only a constant in L (the positions sum to zero).
* T = sum m/2 |v_i|^2, V_g = -(m W^2 / 2) sum (3 x_i^2 - |rho_i|^2) (second-order tidal
  expansion), V_e = k_c sum Q_ij exp(-l_ij / lam) / l_ij with l13 = l12 + l23.
"""

from functools import cache

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sympy as sp

from coulomb_formation.models.collinear import CollinearParams, control_matrix, drift

jax.config.update("jax_enable_x64", True)

GEO_RATE = 7.2921159e-5  # rad/s, written here on purpose (no import of the project's constants)
K_PAPER = 8.99e9
MASS = 100.0
REL_TOL = 1e-10
N_STATES = 24


@cache
def derivation():
    """Derive the equations of motion once per session (about 1 s); return lambdified callables.

    The Debye length enters as kappa = 1/lambda so that vacuum is kappa = 0 (no inf/inf).

    Returns a dict with
      "acc":   (q, qd, u, W, m, kc, kappa) -> q'' (4,)
      "scale": same arguments -> (4,) sum of |additive terms| of each component of q''
      "L_rc":  the part of L that depends on r_c (expected: a constant)
      "M":     the symbolic mass matrix (for a structural check)
    """
    th, ps, l12, l23 = sp.symbols("theta psi l12 l23", real=True)
    thd, psd, l12d, l23d = sp.symbols("theta_d psi_d l12_d l23_d", real=True)
    thdd, psdd, l12dd, l23dd = sp.symbols("theta_dd psi_dd l12_dd l23_dd", real=True)
    W, m, kc, rc = sp.symbols("W m k_c r_c", positive=True)
    kappa = sp.symbols("kappa", nonnegative=True)
    Q12, Q13, Q23 = sp.symbols("Q12 Q13 Q23", real=True)

    q = [th, ps, l12, l23]
    qd = [thd, psd, l12d, l23d]
    qdd = [thdd, psdd, l12dd, l23dd]

    def ddt(expr):
        """Total time derivative along q(t) (chain rule on the symbols)."""
        return sum(sp.diff(expr, a) * b for a, b in zip(q + qd, qd + qdd, strict=True))

    b1 = sp.Matrix([sp.cos(th) * sp.cos(ps), sp.cos(th) * sp.sin(ps), -sp.sin(th)])
    coeffs = [-(2 * l12 + l23) / 3, (l12 - l23) / 3, (l12 + 2 * l23) / 3]
    zhat = sp.Matrix([0, 0, 1])
    xhat = sp.Matrix([1, 0, 0])

    T = 0
    Vg = 0
    for c in coeffs:
        rho = c * b1
        v = rho.applyfunc(ddt) + (W * zhat).cross(rho + rc * xhat)
        T += m / 2 * v.dot(v)
        Vg += -(m * W**2 / 2) * (3 * rho[0] ** 2 - rho.dot(rho))

    l13 = l12 + l23
    Ve = kc * (
        Q12 * sp.exp(-kappa * l12) / l12
        + Q13 * sp.exp(-kappa * l13) / l13
        + Q23 * sp.exp(-kappa * l23) / l23
    )
    L = sp.expand(T - Vg - Ve)

    # The centre-of-mass orbital motion contributes only a constant: collect the r_c terms.
    L_rc = sp.expand(L - L.subs(rc, 0))
    L = L.subs(rc, 0)
    # Pythagoras only (exact, and much faster than trigsimp): sin^2 -> 1 - cos^2.
    L = sp.expand(L.subs(sp.sin(ps) ** 2, 1 - sp.cos(ps) ** 2))
    L = sp.expand(L.subs(sp.sin(th) ** 2, 1 - sp.cos(th) ** 2))

    # Lagrange: d/dt(dL/dq') - dL/dq = 0, linear in q'': M(q) q'' = rhs(q, q', u).
    eqs = [sp.expand(ddt(sp.diff(L, b)) - sp.diff(L, a)) for a, b in zip(q, qd, strict=True)]
    M = sp.Matrix([[sp.diff(e, a) for a in qdd] for e in eqs])
    assert all(sp.diff(M, a) == sp.zeros(4, 4) for a in qdd)  # linear in q''
    rhs = -sp.Matrix([e.subs(dict.fromkeys(qdd, 0)) for e in eqs])
    sol = [sp.expand(s) for s in M.LUsolve(rhs)]

    args = (q, qd, [Q12, Q13, Q23], W, m, kc, kappa)
    acc = sp.lambdify(args, sol, modules="numpy")
    # Scale of each component: sum of the absolute values of its additive terms. Floating-point
    # evaluation of a sum makes errors of order eps * (this scale); a relative error against
    # |q''| itself would be meaningless where terms cancel (near an equilibrium, or where the
    # charges balance gravity gradient), and an absolute tolerance would have to be chosen per
    # component (angle accelerations ~1e-9 rad/s^2, length ones ~1e-6 m/s^2).
    scale_exprs = [sum(sp.Abs(t) for t in sp.Add.make_args(s)) for s in sol]
    scale = sp.lambdify(args, scale_exprs, modules="numpy")
    return {"acc": acc, "scale": scale, "L_rc": L_rc, "M": M, "syms": (m, W, rc, q)}


def _ref(x, u, W, m, kc, lam):
    d = derivation()
    x = np.asarray(x, dtype=float)
    a = (list(x[:4]), list(x[4:]), list(u), W, m, kc, 1.0 / lam)
    return np.array(d["acc"](*a), dtype=float), np.array(d["scale"](*a), dtype=float)


def _impl(x, u, params):
    x = jnp.asarray(x)
    return np.asarray(drift(x, params) + control_matrix(x, params) @ jnp.asarray(u))


def _random_states(seed, n=N_STATES):
    rng = np.random.default_rng(seed)
    ang = rng.uniform(-0.5, 0.5, size=(n, 2))
    lengths = rng.uniform(10.0, 80.0, size=(n, 2))
    rates = rng.normal(0.0, 1e-4, size=(n, 4))
    products = rng.normal(0.0, 1e-11, size=(n, 3))
    return np.hstack([ang, lengths, rates]), products


@pytest.mark.slow
def test_centre_of_mass_orbit_adds_only_a_constant():
    m, W, rc, q = derivation()["syms"]
    # Three craft of mass m on the circle of radius r_c at rate W: 3 * m/2 * (W r_c)^2.
    assert sp.expand(derivation()["L_rc"] - sp.Rational(3, 2) * m * W**2 * rc**2) == 0


@pytest.mark.slow
def test_mass_matrix_structure():
    """The derived mass matrix is the (2m/3) L2 line inertia plus the length block."""
    M = derivation()["M"]
    m, W, rc, (th, ps, l12, l23) = derivation()["syms"]
    L2 = l12**2 + l12 * l23 + l23**2
    expected = sp.Matrix(
        [
            [2 * m * L2 / 3, 0, 0, 0],
            [0, 2 * m * L2 * sp.cos(th) ** 2 / 3, 0, 0],
            [0, 0, 2 * m / 3, m / 3],
            [0, 0, m / 3, 2 * m / 3],
        ]
    )
    assert sp.simplify(M - expected) == sp.zeros(4, 4)


@pytest.mark.slow
@pytest.mark.parametrize("debye_length_m", [150.0, np.inf])
def test_drift_plus_control_matches_derivation(debye_length_m):
    params = CollinearParams(GEO_RATE, MASS, K_PAPER, debye_length_m)
    states, products = _random_states(seed=1234)
    worst = 0.0
    for x, u in zip(states, products, strict=True):
        ref, scale = _ref(x, u, GEO_RATE, MASS, K_PAPER, debye_length_m)
        got = _impl(x, u, params)
        err = np.abs(got - ref) / scale
        worst = max(worst, float(err.max()))
        assert np.all(err <= REL_TOL), (x, u, got, ref, err)
    assert worst <= REL_TOL


@pytest.mark.parametrize("debye_length_m", [150.0, np.inf])
def test_drift_alone_matches_derivation(debye_length_m):
    params = CollinearParams(GEO_RATE, MASS, K_PAPER, debye_length_m)
    states, _ = _random_states(seed=99)
    for x in states:
        ref, scale = _ref(x, np.zeros(3), GEO_RATE, MASS, K_PAPER, debye_length_m)
        got = np.asarray(drift(jnp.asarray(x), params))
        np.testing.assert_array_less(np.abs(got - ref), REL_TOL * scale)


@pytest.mark.parametrize("debye_length_m", [150.0, np.inf])
def test_control_matrix_columns_match_derivation(debye_length_m):
    """Each column of g on its own, so that a sign error in one entry cannot hide.

    The derived q'' is affine in u, so column j of the reference g is q''(u = e_j) - q''(u = 0)
    with e_j a unit product (1 C^2). The entries are then ~1e5 m/s^2 against a drift of ~1e-7, so
    the subtraction costs nothing and a plain entrywise relative check applies; the angle rows
    must be exactly zero on both sides (the charges do not enter the angle equations).
    """
    params = CollinearParams(GEO_RATE, MASS, K_PAPER, debye_length_m)
    states, _ = _random_states(seed=7)
    for x in states:
        g_impl = np.asarray(control_matrix(jnp.asarray(x), params))
        assert g_impl.shape == (4, 3)
        base, _ = _ref(x, np.zeros(3), GEO_RATE, MASS, K_PAPER, debye_length_m)
        for j in range(3):
            col, _ = _ref(x, np.eye(3)[j], GEO_RATE, MASS, K_PAPER, debye_length_m)
            col = col - base
            assert col[0] == 0.0 and col[1] == 0.0
            assert g_impl[0, j] == 0.0 and g_impl[1, j] == 0.0
            np.testing.assert_allclose(g_impl[2:, j], col[2:], rtol=REL_TOL, atol=0)


def test_control_matrix_signs_by_hand():
    """Spot check at one state: repulsive Q12 pushes l12 apart and pulls l23 in (vacuum)."""
    params = CollinearParams(GEO_RATE, MASS, K_PAPER, np.inf)
    x = jnp.array([0.0, 0.0, 40.0, 30.0, 0.0, 0.0, 0.0, 0.0])
    g = np.asarray(control_matrix(x, params))
    k = K_PAPER / MASS
    expected = k * np.array(
        [
            [0, 0, 0],
            [0, 0, 0],
            [2 / 40**2, 1 / 70**2, -1 / 30**2],
            [-1 / 40**2, 1 / 70**2, 2 / 30**2],
        ]
    )
    np.testing.assert_allclose(g, expected, rtol=1e-14, atol=0)


@pytest.mark.parametrize("debye_length_m", [150.0, np.inf])
def test_scipy_reference_model_matches_derivation(debye_length_m):
    """The NumPy reference used for the integration tests is tied to the derivation too."""
    from reference.scipy_collinear import ModelParams
    from reference.scipy_collinear import control_matrix as ref_g
    from reference.scipy_collinear import drift as ref_f

    p = ModelParams(GEO_RATE, MASS, K_PAPER, debye_length_m)
    states, products = _random_states(seed=4321)
    for x, u in zip(states, products, strict=True):
        ref, scale = _ref(x, u, GEO_RATE, MASS, K_PAPER, debye_length_m)
        got = ref_f(x, p) + ref_g(x, p) @ u
        np.testing.assert_array_less(np.abs(got - ref), REL_TOL * scale)


def test_tolerance_detects_the_papers_printed_eta():
    """The check is sharp: the paper's eta (cross term counted twice, docs/physics.md#e4) fails it.

    The printed eta exceeds the derived one by (l12' l23 + l12 l23') / L2; that error enters
    theta'' as -d_eta theta' and psi'' as -d_eta (psi' + W).
    """
    params = CollinearParams(GEO_RATE, MASS, K_PAPER, 150.0)
    states, products = _random_states(seed=1234)
    worst = []
    for x, u in zip(states, products, strict=True):
        ref, scale = _ref(x, u, GEO_RATE, MASS, K_PAPER, 150.0)
        l12, l23, l12d, l23d = x[2], x[3], x[6], x[7]
        d_eta = (l12d * l23 + l12 * l23d) / (l12**2 + l12 * l23 + l23**2)
        paper = _impl(x, u, params) - d_eta * np.array([x[4], x[5] + GEO_RATE, 0.0, 0.0])
        worst.append((np.abs(paper - ref) / scale)[:2].max())
    assert min(worst) > 1e3 * REL_TOL
