"""Linearised modes of both models against closed forms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from truth_support import integrate

from coulomb_formation.analysis import linear
from coulomb_formation.analysis.equilibrium import equilibrium
from coulomb_formation.models import collinear
from coulomb_formation.models.conversions import (
    cartesian_params_from_collinear,
    reduced_to_cartesian,
)


def frozen_length_field(t, x, params):
    """The reduced model with l12, l23 frozen (rates zero, no length accelerations)."""
    acc = collinear.drift(x, params)
    return jnp.concatenate([x[4:6], jnp.zeros(2), acc[:2], jnp.zeros(2)])


@pytest.mark.slow
def test_rigid_line_librates_at_sqrt3_and_2_times_W(paper_params):
    """Frozen lengths: psi'' = -3 W^2 psi and theta'' = -4 W^2 theta at small amplitude
    (gravity-gradient dumbbell; docs/physics.md#reduced-model). Linearisation and a nonlinear
    simulation."""
    w = paper_params.mean_motion
    x0 = jnp.array([0.0, 0.0, 40.0, 30.0, 0.0, 0.0, 0.0, 0.0])
    a = np.asarray(jax.jacfwd(lambda x: frozen_length_field(0.0, x, paper_params))(x0))
    angle_rows = [0, 1, 4, 5]
    lam = np.linalg.eigvals(a[np.ix_(angle_rows, angle_rows)])
    np.testing.assert_allclose(
        np.sort(np.abs(lam.imag)) / w, [np.sqrt(3)] * 2 + [2.0] * 2, rtol=1e-12
    )
    np.testing.assert_allclose(lam.real, 0.0, atol=1e-12 * w)

    # simulate 1e-4 rad of each angle for two in-plane periods; find the zero crossings
    period_psi, period_theta = 2 * np.pi / (np.sqrt(3) * w), 2 * np.pi / (2 * w)
    ts = jnp.linspace(0.0, 2 * period_psi, 61)
    xs = np.asarray(
        integrate(frozen_length_field, x0.at[0].set(1e-4).at[1].set(1e-4), paper_params, ts)
    )
    fine = np.linspace(0.0, float(ts[-1]), 200001)
    for k, period in ((1, period_psi), (0, period_theta)):
        # cos-like from rest: crossings at (2n+1) T/4; interpolate the sampled curve with a spline
        from scipy.interpolate import CubicSpline

        y = CubicSpline(np.asarray(ts), xs[:, k])(fine)
        crossings = fine[np.nonzero(np.diff(np.sign(y)))[0]]
        measured = (crossings[-1] - crossings[0]) / (len(crossings) - 1) * 2
        assert measured == pytest.approx(period, rel=1e-5)


@pytest.fixture(scope="session")
def paper_modes(paper_params):
    eq = equilibrium(40.0, 30.0, paper_params)
    red = linear.reduced_modes(eq.state, eq.products, paper_params)
    cp = cartesian_params_from_collinear(paper_params, gravity="linear")
    cart = linear.cartesian_modes(reduced_to_cartesian(jnp.asarray(eq.state)), eq.charges, cp)
    return eq, red, cart


def _by_name(modes, name):
    return np.array([m.eigenvalue for m in modes if m.name == name])


@pytest.mark.slow
def test_centre_of_mass_modes_are_clohessy_wiltshire(paper_params, paper_modes):
    """Linear gravity: the CoM obeys CW, eigenvalues 0, 0, +-iW (in plane), +-iW (out of plane)."""
    _, _, cart = paper_modes
    w = paper_params.mean_motion
    com = _by_name(cart, "centre of mass")
    assert com.size == 6
    np.testing.assert_allclose(np.sort(np.abs(com)) / w, [0, 0, 1, 1, 1, 1], atol=1e-6)


@pytest.mark.slow
def test_out_of_plane_modes_closed_form(paper_params, paper_modes):
    """Out of plane (z) the truth model decouples: z_i'' = -W^2 z_i + sum_j w_ij (z_i - z_j)/m
    with w_ij = F_ij / l_ij. Rigid rotation: 2 W in both models. The third pattern (craft 2 off
    the line) has omega^2 = -2 W^2 - (2/m) sum_{i<j} F_ij / l_ij (trace of the 3x3 system minus
    the translation (-W^2) and rotation (-4 W^2) eigenvalues)."""
    eq, red, cart = paper_modes
    w, m = paper_params.mean_motion, paper_params.mass_kg
    for modes in (red, cart):
        np.testing.assert_allclose(
            np.abs(_by_name(modes, "out-of-plane libration").imag), 2 * w, rtol=1e-9
        )
    f12, f13, f23 = eq.forces
    omega2 = -2 * w**2 - 2 / m * (f12 / 40.0 + f13 / 70.0 + f23 / 30.0)
    bend = _by_name(cart, "middle-craft transverse (out-of-plane)")
    np.testing.assert_allclose(np.abs(bend.imag), np.sqrt(omega2), rtol=1e-9)
    np.testing.assert_allclose(bend.real, 0.0, atol=1e-9 * w)


@pytest.mark.slow
def test_mode_inventory(paper_modes):
    """The truth model has 18 modes: the reduced model's 8 classes plus the centre of mass (6)
    and the middle craft leaving the line (4)."""
    _, red, cart = paper_modes
    count = lambda modes, name: sum(m.name == name for m in modes)  # noqa: E731
    assert len(red) == 8 and len(cart) == 18
    assert count(red, "length") == 4 and count(cart, "length") == 4
    for name in ("in-plane libration", "out-of-plane libration"):
        assert count(red, name) == 2 and count(cart, name) == 2
    assert count(red, "centre of mass") == 0 and count(cart, "centre of mass") == 6
    for name in ("middle-craft transverse (in-plane)", "middle-craft transverse (out-of-plane)"):
        assert count(red, name) == 0 and count(cart, name) == 2


def test_constant_charges_leave_the_lengths_unstable(paper_modes, paper_params):
    """Held at constant charges, the radial equilibrium is a saddle in the lengths (Coulomb
    forces weaken as 1/l^2 while the tidal force grows as l): real eigenvalue pairs +-a."""
    _, red, cart = paper_modes
    w = paper_params.mean_motion
    for modes in (red, cart):
        unstable = [m for m in modes if m.unstable]
        assert len(unstable) == 2 and all(m.name == "length" for m in unstable)
        assert all(abs(m.eigenvalue.imag) < 1e-9 * w and m.eigenvalue.real > w for m in unstable)
        # eigenvalues come in +- pairs (a Hamiltonian system)
        lam = np.array([m.eigenvalue for m in modes])
        np.testing.assert_allclose(np.sort(lam.real), -np.sort(lam.real)[::-1], atol=1e-6 * w)


def test_reduced_modes_refused_on_the_orbit_normal_line(paper_params):
    """theta = +-90 deg: the reduced equations hold tan(theta) (docs/physics.md#reduced-model),
    the Jacobian terms like 2 W tan(theta) ~ 1e12: the Python API refuses, as the CLI does."""
    eq = equilibrium(40.0, 30.0, paper_params, configuration="orbit-normal")
    with pytest.raises(ValueError, match="singular at \\|theta\\| = 90 deg"):
        linear.reduced_modes(eq.state, eq.products, paper_params)
    with pytest.raises(ValueError, match="89.5 deg"):
        linear.reduced_jacobian(eq.state, eq.products, paper_params, max_abs_theta_deg=89.5)
    # the truth model has no such angle: its modes there are computed
    cp = cartesian_params_from_collinear(paper_params, gravity="linear")
    y = reduced_to_cartesian(jnp.asarray(eq.state))
    assert len(linear.cartesian_modes(y, eq.charges, cp)) == 18


def test_scenario_modes_refuse_a_target_at_the_singularity():
    from coulomb_formation.scenario import load_scenario

    sc = load_scenario("paper")
    sc.target.theta = float(np.pi / 2)  # assignment validates the field, not the whole scenario
    with pytest.raises(ValueError, match="not linearised at \\|theta\\| >= 89 deg"):
        linear.scenario_modes(sc)
