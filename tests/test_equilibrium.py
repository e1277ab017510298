"""Static collinear equilibria: the product family, realizability, the min-max-charge member."""

import numpy as np
import pytest
import scipy.constants
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from coulomb_formation.analysis import equilibrium as E
from coulomb_formation.control.allocation import charges_from_products
from coulomb_formation.models.collinear import CollinearParams
from coulomb_formation.models.conversions import cartesian_params_from_collinear

# Hill-frame tidal + centrifugal stiffness along the line (diag(3, 0, -1) W^2), by hand
TIDAL = {"radial": 3.0, "along-track": 0.0, "orbit-normal": -1.0}


def static_residuals(config, l12, l23, products, params):
    """Net along-line force on each craft (N), written out by hand (not via the models)."""
    w2, m, k, lam = (
        params.mean_motion**2,
        params.mass_kg,
        params.coulomb_constant,
        params.debye_length_m,
    )
    s = np.array([-(2 * l12 + l23) / 3, (l12 - l23) / 3, (l12 + 2 * l23) / 3])
    dist = np.array([l12, l12 + l23, l23])
    h = (1 + dist / lam) * np.exp(-dist / lam)
    f12, f13, f23 = k * np.asarray(products) * h / dist**2
    tidal = m * TIDAL[config] * w2 * s
    return tidal + np.array([-f12 - f13, f12 - f23, f13 + f23])


def params(debye=np.inf, k=8.99e9):
    return CollinearParams(7.2921159e-5, 100.0, k, debye)


@settings(max_examples=15, deadline=None)
@given(
    st.sampled_from(E.CONFIGURATIONS),
    st.floats(5.0, 80.0),
    st.floats(5.0, 80.0),
    st.sampled_from([np.inf, 200.0, 50.0]),
)
def test_family_satisfies_static_equations(config, l12, l23, debye):
    p = params(debye)
    fam = E.product_family(E.static_state(config, l12, l23), p)
    tidal = p.mass_kg * p.mean_motion**2 * (l12 + l23)  # N: the size of the tidal force
    q0 = max(np.max(np.abs(fam.base)), 1e-11)
    dist = np.array([l12, l12 + l23, l23])
    for q13 in np.array([-3.0, -0.5, 0.0, 1.0, 4.0]) * q0:
        u = fam.at(q13)
        scale = tidal + np.max(np.abs(p.coulomb_constant * u / dist**2))  # round-off of the sums
        res = static_residuals(config, l12, l23, u, p)
        assert np.max(np.abs(res)) < 1e-13 * scale
    # the direction is a null direction of the forces: (F12, F13, F23) along (1, -1, 1)
    f = fam.direction * (1 + dist / debye) * np.exp(-dist / debye) / dist**2
    np.testing.assert_allclose(f / f[0], [1.0, -1.0, 1.0], rtol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("config", E.CONFIGURATIONS)
def test_members_are_static_equilibria_of_the_truth_model(paper_params, config):
    """Linear gravity: exact to round-off. Exact gravity: off by ~W^2 l^2/r_c (docstring)."""
    eq = E.equilibrium(40.0, 30.0, paper_params, configuration=config, Q13=2e-11)
    if not eq.realizable:
        pytest.skip("no real charges for this member")
    lin = cartesian_params_from_collinear(paper_params, gravity="linear")
    ex = cartesian_params_from_collinear(paper_params, gravity="exact")
    accel_scale = paper_params.mean_motion**2 * 70.0
    assert E.cartesian_static_residual(eq, lin) < 1e-13 * accel_scale
    tidal_2nd = paper_params.mean_motion**2 * 70.0**2 / float(ex.orbit_radius_m)
    assert E.cartesian_static_residual(eq, ex) < 3 * tidal_2nd


def test_realizable_intervals_match_a_scan(paper_params):
    for config in E.CONFIGURATIONS:
        fam = E.product_family(E.static_state(config, 40.0, 30.0), paper_params)
        iv = E.realizable_intervals(fam)
        t = np.linspace(-1e-10, 1e-10, 20001)
        u = fam.at(t)
        by_hand = u[:, 0] * u[:, 1] * u[:, 2] > 0
        inside = np.zeros_like(by_hand)
        for lo, hi in iv:
            inside |= (t > lo) & (t < hi)
        edge = np.zeros_like(by_hand)
        for lo, hi in iv:
            edge |= np.isclose(t, lo, atol=1e-20) | np.isclose(t, hi, atol=1e-20)
        assert np.all((inside == by_hand) | edge)


def test_charges_reproduce_products():
    rng = np.random.default_rng(5)
    q = rng.normal(scale=2e-6, size=(50, 3))
    u = np.stack([q[:, 0] * q[:, 1], q[:, 0] * q[:, 2], q[:, 1] * q[:, 2]], axis=1)
    back = np.asarray(charges_from_products(u))
    np.testing.assert_allclose(np.abs(back), np.abs(q), rtol=1e-12)
    prod = np.stack([back[:, 0] * back[:, 1], back[:, 0] * back[:, 2], back[:, 1] * back[:, 2]], 1)
    np.testing.assert_allclose(prod, u, rtol=1e-12)
    # not realizable: negative product, or exactly one zero
    bad = np.asarray(charges_from_products(np.array([[1e-12, 1e-12, -1e-12], [0.0, 1e-12, 1e-12]])))
    assert np.all(np.isnan(bad))
    # two zeros: q1 = 0 and q2 q3 = Q23
    two = np.asarray(charges_from_products(np.array([0.0, 0.0, -4e-12])))
    np.testing.assert_allclose(two, [0.0, 2e-6, -2e-6], atol=1e-18)


def _max_abs_charge_by_hand(u):
    q12, q13, q23 = u
    if q12 * q13 * q23 <= 0:
        return np.inf
    return np.sqrt(max(q12 * q13 / q23, q12 * q23 / q13, q13 * q23 / q12))


def _scipy_min_max(fam):
    """Independent search: dense grid per realizable interval, then bounded Brent around it."""
    best = (np.inf, None)
    # beyond ~20 |base| the charges grow like sqrt|Q13|: the minimum is inside that span
    span = 20 * max(np.max(np.abs(fam.base)), 1e-14)
    for lo, hi in E.realizable_intervals(fam):
        a, b = max(lo, -span), min(hi, span)
        grid = np.linspace(a, b, 20001)[1:-1]
        cost = np.array([_max_abs_charge_by_hand(fam.at(t)) for t in grid])
        i = int(np.argmin(cost))
        bracket = (grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)])
        r = scipy.optimize.minimize_scalar(
            lambda t: _max_abs_charge_by_hand(fam.at(t)),
            bounds=bracket,
            method="bounded",
            options={"xatol": 1e-12 * span},
        )
        if r.fun < best[0]:
            best = (r.fun, r.x)
    return best


@pytest.mark.slow
@pytest.mark.parametrize(
    "config, l12, l23, debye",
    [
        ("radial", 40.0, 30.0, np.inf),
        ("radial", 40.0, 30.0, 200.0),
        ("radial", 25.0, 60.0, np.inf),
        ("radial", 30.0, 30.0, 80.0),
        ("orbit-normal", 40.0, 30.0, np.inf),
        ("orbit-normal", 20.0, 50.0, 150.0),
    ],
)
def test_min_max_member_matches_independent_search(config, l12, l23, debye):
    p = params(debye)
    eq = E.equilibrium(l12, l23, p, configuration=config)
    ref_cost, ref_q13 = _scipy_min_max(eq.family)
    assert eq.realizable
    assert eq.max_abs_charge == pytest.approx(ref_cost, rel=1e-6)
    assert eq.max_abs_charge <= ref_cost * (1 + 1e-12)  # never worse than the numerical search
    assert eq.products[1] == pytest.approx(ref_q13, rel=1e-6)


def test_along_track_needs_no_charge(paper_params):
    """mu = 0 along-track: only force-free members, and the least charge is none at all."""
    eq = E.equilibrium(40.0, 30.0, paper_params, configuration="along-track")
    np.testing.assert_array_equal(eq.family.base, 0.0)
    assert eq.max_abs_charge == 0.0
    # force-free members are realizable for Q13 > 0 only (q1, q3 alike, q2 opposite)
    assert E.realizable_intervals(eq.family) == [(0.0, np.inf)]
    q = E.equilibrium(40.0, 30.0, paper_params, configuration="along-track", Q13=1e-11).charges
    assert q[0] * q[2] > 0 and q[0] * q[1] < 0


def test_potentials_and_forces(paper_params):
    """Potentials rest on the parameters' k_c (4 pi eps0 = 1/k_c): with CODATA's k_c they are
    those of scipy's eps0, with the paper's 8.99e9 they are 2.7e-4 higher (the forces' k_c)."""
    codata = 1 / (4 * np.pi * scipy.constants.epsilon_0)
    eq = E.equilibrium(40.0, 30.0, params(200.0, k=codata), radius_m=2.0)
    v = eq.charges / (4 * np.pi * scipy.constants.epsilon_0 * 2.0)
    np.testing.assert_allclose(eq.potential_V, v, rtol=1e-12)
    np.testing.assert_allclose(eq.potential_shielded_V, v / (1 + 2.0 / 200.0), rtol=1e-12)

    eq = E.equilibrium(40.0, 30.0, params(200.0), radius_m=2.0)
    v = eq.charges / (4 * np.pi * scipy.constants.epsilon_0 * 2.0) * (8.99e9 / codata)
    np.testing.assert_allclose(eq.potential_V, v, rtol=1e-12)
    np.testing.assert_allclose(eq.potential_shielded_V, v / (1 + 2.0 / 200.0), rtol=1e-12)
    dist = np.array([40.0, 70.0, 30.0])
    h = (1 + dist / 200.0) * np.exp(-dist / 200.0)
    np.testing.assert_allclose(eq.forces, 8.99e9 * eq.products * h / dist**2, rtol=1e-13)


def test_paper_section3_products_checked(paper_params):
    """Paper: Q13 = +33.24, Q12 = -21.13, Q23 = -18.72 uC^2, all forces 6.098e-5 N.

    F13 = k Q13 / 70^2 is indeed 6.098e-5 N, but the static equations with that Q13 need
    Q12 = -21.26 and Q23 = -11.43 uC^2: the printed Q23 does not hold the formation.
    """
    eq = E.equilibrium(40.0, 30.0, paper_params, Q13=33.24e-12)
    assert eq.forces[1] == pytest.approx(6.098e-5, rel=1e-3)
    np.testing.assert_allclose(eq.products * 1e12, [-21.26, 33.24, -11.43], atol=0.01)
    res = static_residuals("radial", 40.0, 30.0, [-21.13e-12, 33.24e-12, -18.72e-12], paper_params)
    assert np.max(np.abs(res)) > 1e-6  # N: comparable to the forces themselves
