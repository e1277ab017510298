"""Plasma charging (physics/plasma.py) against numpy OML currents and scipy brentq roots written
in tests/msm_reference.py, scipy.constants, and the closed-form GEO eclipse geometry.

scipy.constants is CODATA 2022, the package CODATA 2018 (m_e, u and eps0 differ by ~1e-9
relative): hence REL = 1e-8 where a number depends on them."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from msm_reference import oml_current, root
from scipy import constants as sc

from coulomb_formation.constants import GEO_MEAN_MOTION, GEO_RADIUS_M
from coulomb_formation.physics import plasma as pl

floating_potential = jax.jit(pl.floating_potential)
balance_potential = jax.jit(pl.balance_potential)
STORM = dict(n_e=1e6, t_e=5e3, n_i=1e6, t_i=10e3)
PROTON_AMU = sc.m_p / sc.atomic_mass
REL = 1e-8


def storm(**kw):
    return pl.make_plasma(1e6, 5e3, 1e6, 10e3, **kw)


def one_craft(radius):
    return jnp.array([radius]), jnp.eye(1)


@pytest.mark.parametrize("sunlit", [0.0, 1.0])
@pytest.mark.parametrize("v", [-3e4, -12.9e3, -5.0, 0.0, 1.5, 2.0, 40.0, 4e4])
def test_currents_match_numpy(v, sunlit):
    p = storm(ion_mass_amu=PROTON_AMU)
    for r in (0.5, 2.0):
        ref = oml_current(v, r, **STORM, m_i_amu=PROTON_AMU, sunlit=sunlit)
        got = float(pl.sphere_current(v, r, p, sunlit))
        # near the floating potential the terms cancel: compare to the size of the terms
        electrons = abs(oml_current(v, r, 1e6, 5e3, 0.0, 1e4, j_ph=0.0))
        photo = abs(oml_current(v, r, 0.0, 5e3, 0.0, 1e4, sunlit=sunlit))
        assert got == pytest.approx(ref, rel=REL, abs=REL * (electrons + photo))


def test_eclipse_floating_potential():
    """About -12.9 kV in eclipse (n = 1e6 m^-3, T_e = 5 keV, T_i = 10 keV protons), the root of
    I_e + I_i = 0: -12.896 kV with ion_mass_amu = 1, -12.910 kV for protons (1.00728 u)."""
    for amu, expected in [(1.0, -12.896e3), (PROTON_AMU, -12.910e3)]:
        ref = root(lambda v, a=amu: oml_current(v, 1.0, **STORM, m_i_amu=a))
        radii, member = one_craft(1.0)
        got = float(floating_potential(radii, member, storm(ion_mass_amu=amu), 0.0)[0])
        assert got == pytest.approx(ref, rel=REL)
        assert got == pytest.approx(expected, abs=1.0)


def test_sunlit_floating_potential():
    """A few volts positive in sunlight (j_ph0 = 2e-5 A/m^2, T_ph = 2 eV): +2.006 V. The
    photocurrent on pi R^2 (5e-6 A per m^2 of surface) beats the electron flux, 1.89e-6 A/m^2."""
    ref = root(lambda v: oml_current(v, 1.0, **STORM, sunlit=1.0))
    radii, member = one_craft(1.0)
    got = float(floating_potential(radii, member, storm(), 1.0)[0])
    assert got == pytest.approx(ref, rel=REL)
    assert got == pytest.approx(2.006, abs=1e-3)


def test_two_metre_sphere_at_40_kV():
    """The design notes: a 2 m sphere held at +40 kV collects 0.857 mA of electrons (OML:
    e n_e 4 pi R^2 sqrt(kT_e/2 pi m_e) (1 + V/T_e) = 1.89e-6 A/m^2 x 50.3 m^2 x 9), 34.3 W."""
    i = float(pl.sphere_current(4e4, 2.0, storm(), 0.0))
    ref = oml_current(4e4, 2.0, **STORM)
    assert i == pytest.approx(ref, rel=REL)
    assert -i == pytest.approx(0.857e-3, rel=1e-3)
    assert -i * 4e4 == pytest.approx(34.3, rel=1e-3)


@pytest.mark.slow
def test_floating_potential_is_independent_of_the_layout_and_the_balance_has_offsets():
    """Every OML current scales as R^2, so a multi-sphere craft floats where one sphere does;
    with a fixed offset current (a saturated emitter) the balance matches brentq."""
    radii = jnp.array([1.0, 0.5, 0.5, 2.0])
    member = jnp.array([[1.0, 0], [1, 0], [1, 0], [0, 1]])
    p = storm()
    for sun in (0.0, 1.0):
        v = floating_potential(radii, member, p, sun)
        ref = root(lambda x, s=sun: oml_current(x, 1.0, **STORM, sunlit=s))
        np.testing.assert_allclose(v, [ref, ref], rtol=REL)
    offset = jnp.array([1e-4, -3e-5])
    v = balance_potential(offset, radii, member, p, 1.0)
    for c, rs in enumerate([(1.0, 0.5, 0.5), (2.0,)]):
        ref = root(
            lambda x, c=c, rs=rs: (
                sum(oml_current(x, r, **STORM, sunlit=1.0) for r in rs) + float(offset[c])
            )
        )
        assert float(v[c]) == pytest.approx(ref, rel=REL)


@pytest.mark.slow
def test_floating_potential_derivative_is_the_implicit_one():
    """d V_float / d T_e through the solve (its last Newton step) vs a central difference of
    brentq roots."""
    radii, member = one_craft(1.0)

    def v_of(t_e):
        p = pl.Plasma(*(jnp.asarray(x, dtype=float) for x in (1e6, t_e, 1e6, 1e4, 1.0, 2e-5, 2.0)))
        return pl.floating_potential(radii, member, p, 0.0)[0]

    d = float(jax.grad(v_of)(5e3))
    h = 1.0
    fd = (
        root(lambda v: oml_current(v, 1.0, 1e6, 5e3 + h, 1e6, 1e4))
        - root(lambda v: oml_current(v, 1.0, 1e6, 5e3 - h, 1e6, 1e4))
    ) / (2 * h)
    assert d == pytest.approx(fd, rel=1e-6)
    assert d == pytest.approx(-2.527, rel=1e-3)


def test_no_root_is_nan():
    """No plasma in eclipse (I = 0 everywhere), or only photoemission (I > 0 everywhere)."""
    radii, member = one_craft(1.0)
    empty = pl.make_plasma(0.0, 1.0, 0.0, 1.0)
    assert np.isnan(float(floating_potential(radii, member, empty, 0.0)[0]))
    assert np.isnan(float(floating_potential(radii, member, empty, 1.0)[0]))


@pytest.mark.slow
def test_balance_over_a_wide_range_of_plasmas_matches_brentq():
    """Newton from V = 0 on the root's side converges for any plasma, radius, sunlight and
    offset current (roots from -1.5e7 V to +2.4e6 V here)."""
    rng = np.random.default_rng(7)
    n = 64
    n_e = 10 ** rng.uniform(4, 8, n)
    t_e = 10 ** rng.uniform(0, 4.5, n)
    n_i = n_e * rng.uniform(0.5, 1.5, n)
    t_i = 10 ** rng.uniform(0, 4.5, n)
    radii = jnp.asarray(rng.uniform(0.2, 3.0, n))
    sun = jnp.asarray(rng.integers(0, 2, n).astype(float))
    offset = jnp.asarray(rng.choice([0.0, 1.0, -1.0], n) * 10 ** rng.uniform(-7, -2, n))

    def one(ne, te, ni, ti, r, s, o):
        p = pl.Plasma(*(jnp.asarray(x, dtype=float) for x in (ne, te, ni, ti, 1.0, 2e-5, 2.0)))
        return pl.balance_potential(jnp.array([o]), jnp.array([r]), jnp.eye(1), p, s)[0]

    got = np.asarray(jax.jit(jax.vmap(one))(n_e, t_e, n_i, t_i, radii, sun, offset))
    for k in range(n):
        args = (n_e[k], t_e[k], n_i[k], t_i[k])
        ref = root(
            lambda v, k=k, a=args: (
                oml_current(v, float(radii[k]), *a, sunlit=float(sun[k])) + float(offset[k])
            ),
            -1e10,
            1e10,
        )
        assert got[k] == pytest.approx(ref, rel=REL, abs=1e-9), k
    assert got.min() < -1e7 and got.max() > 1e6


def test_debye_length():
    """lambda_De = sqrt(eps0 k T_e / (n_e e^2)) = 525.7 m for the storm plasma; combined with
    the ions (T_i = 10 keV, lambda_Di = 743.4 m) 429.2 m."""
    p = storm()
    lam_e = math.sqrt(sc.epsilon_0 * 5e3 * sc.e / (1e6 * sc.e**2))
    lam_i = math.sqrt(sc.epsilon_0 * 10e3 * sc.e / (1e6 * sc.e**2))
    assert float(pl.debye_length(p)) == pytest.approx(lam_e, rel=REL)
    assert lam_e == pytest.approx(525.66, abs=0.01)
    combined = 1 / math.sqrt(1 / lam_e**2 + 1 / lam_i**2)
    assert float(pl.debye_length(p, "combined")) == pytest.approx(combined, rel=REL)
    assert combined == pytest.approx(429.20, abs=0.01)


@pytest.mark.slow
def test_equinox_eclipse_geometry():
    """Sun along +x at t = 0 (local noon): one eclipse per orbit centred at t = pi/W lasting
    2 asin(R_E / r_c) / W = 69.4 min at GEO; 'always' and 'never' are constant."""
    w, r_c = GEO_MEAN_MOTION, GEO_RADIUS_M
    period = 2 * np.pi / w
    ts = np.linspace(0.0, period, 200_001)
    rho = jnp.zeros((1, 3))
    lit = jax.jit(jax.vmap(lambda t: pl.sunlit_fraction(t, rho, w, r_c, "equinox")[0]))(ts)
    lit = np.asarray(lit)
    dark = ts[lit == 0]
    duration = 2 * math.asin(pl.EARTH_RADIUS_M / r_c) / w
    assert duration / 60 == pytest.approx(69.4, abs=0.1)
    assert dark.max() - dark.min() == pytest.approx(duration, abs=2 * (ts[1] - ts[0]))
    assert 0.5 * (dark.max() + dark.min()) == pytest.approx(np.pi / w, abs=ts[1] - ts[0])
    # Sun along +y (ahead, along-track) at t = 0: noon comes a quarter orbit later, mid-eclipse
    # at 3/4 of the orbit
    lit_q = jax.vmap(lambda t: pl.sunlit_fraction(t, rho, w, r_c, "equinox", np.pi / 2)[0])(ts)
    dark_q = ts[np.asarray(lit_q) == 0]
    assert 0.5 * (dark_q.max() + dark_q.min()) == pytest.approx(1.5 * np.pi / w, abs=ts[1] - ts[0])
    assert float(pl.sunlit_fraction(1.0, rho, w, r_c, "always")[0]) == 1.0
    assert float(pl.sunlit_fraction(1.0, rho, w, r_c, "never")[0]) == 0.0


def test_bad_plasma_is_an_error():
    with pytest.raises(ValueError, match="electron_temperature_eV"):
        pl.make_plasma(1e6, 0.0)
    with pytest.raises(ValueError, match="ion_density_m3"):
        pl.make_plasma(1e6, 1e3, -1.0)
    with pytest.raises(ValueError, match="sunlight"):
        pl.sunlit_fraction(0.0, jnp.zeros((1, 3)), 1.0, 1.0, "sometimes")  # type: ignore[arg-type]
