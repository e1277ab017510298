"""Tests of the N-craft Cartesian truth model against independent references."""

import jax
import jax.numpy as jnp
import mpmath as mp
import numpy as np
import pytest
from truth_support import clohessy_wiltshire, integrate

from coulomb_formation.models import cartesian as C

SIX_HOURS_S = 6 * 3600.0
TS = jnp.linspace(0.0, SIX_HOURS_S, 61)  # one output grid for every run: one compilation each
accelerations = jax.jit(C.accelerations)
coulomb_forces = jax.jit(C.coulomb_forces)


def _formation(scale_m, w):
    """Three craft at offsets ~scale_m, relative speeds ~ W scale_m (a generic, drifting state)."""
    base = np.array(
        [
            [1.0, -0.5, 0.3, 0.2 * w, -0.1 * w, 0.3 * w],
            [-0.4, 0.8, -0.6, -0.3 * w, 0.5 * w, 0.1 * w],
            [0.2, 0.3, 0.9, 0.1 * w, -0.4 * w, -0.2 * w],
        ]
    )
    return jnp.asarray(base * scale_m)


@pytest.fixture(scope="session")
def cw_runs():
    """No charges, 6 h, exact and linear gravity, offsets of 40 m and 20 m."""
    ts = TS
    out = {}
    for gravity in ("exact", "linear"):
        p = C.make_params([100.0, 100.0, 100.0], gravity=gravity)
        w = float(p.mean_motion)
        for scale in (40.0, 20.0):
            y0 = _formation(scale, w)
            ys = integrate(C.vector_field, y0, (jnp.zeros(3), p), ts)
            ref = np.stack(
                [clohessy_wiltshire(y0[i], w, ts) for i in range(3)], axis=1
            )  # (time, craft, 3)
            err = np.max(np.abs(np.asarray(ys[:, :, :3]) - ref))
            rho_max = np.max(np.linalg.norm(ref, axis=-1))
            out[gravity, scale] = (err, rho_max, float(p.orbit_radius_m))
    return out


def test_exact_gravity_matches_high_precision_reference():
    """The round-off-safe gravity formulas equal the naive ones evaluated with 50 digits."""
    p = C.make_params([100.0])
    rng = np.random.default_rng(1)
    rho = rng.normal(scale=40.0, size=(20, 3))
    g = np.asarray(jax.jit(C.gravity_acceleration)(jnp.asarray(rho), p))
    u = np.asarray(jax.jit(C.gravity_potential)(jnp.asarray(rho), p))
    mp.mp.dps = 50
    w, r_c = mp.mpf(float(p.mean_motion)), mp.mpf(float(p.orbit_radius_m))
    mu = w**2 * r_c**3
    for k, r in enumerate(rho):
        big = [r_c + mp.mpf(r[0]), mp.mpf(r[1]), mp.mpf(r[2])]
        d = mp.sqrt(sum(c**2 for c in big))
        ref = [-mu * c / d**3 for c in big]
        ref[0] += mu / r_c**2
        ref_u = -mu / d + mu / r_c - mu * mp.mpf(r[0]) / r_c**2
        scale = float(w**2) * np.linalg.norm(r)
        # naive float64 subtraction would be off by ~ eps r_c/rho ~ 1e-10 relative
        assert np.max(np.abs(g[k] - np.array([float(c) for c in ref]))) < 1e-14 * scale
        assert abs(u[k] - float(ref_u)) < 1e-13 * scale * np.linalg.norm(r)


def test_linear_gravity_is_clohessy_wiltshire():
    """gravity='linear' + frame terms give x''=3W^2x+2Wy', y''=-2Wx', z''=-W^2 z exactly."""
    p = C.make_params([100.0], gravity="linear")
    w = float(p.mean_motion)
    y = jnp.array([[3.0, -2.0, 5.0, 1e-3, -2e-3, 4e-4]])
    a = np.asarray(accelerations(y, jnp.zeros(1), p))[0]
    x, yy, z, vx, vy, vz = np.asarray(y[0])
    np.testing.assert_allclose(
        a, [3 * w**2 * x + 2 * w * vy, -2 * w * vx, -(w**2) * z], rtol=1e-14, atol=0
    )


@pytest.mark.slow
def test_no_charge_agrees_with_clohessy_wiltshire(cw_runs):
    """Uncharged craft follow the closed-form CW solution.

    linear gravity: the CW equations exactly, so only integration error remains (Dopri8 at
    rtol 1e-12, stepping onto the output times): measured 1e-13 m on trajectories reaching
    235 m over 6 h; we allow 1e-10 m.
    exact gravity: the first neglected term of the two-body expansion is quadratic,
    |delta a| ~ 3 W^2 |rho|^2 / r_c, driving a response that grows over the quarter orbit; the
    measured error is 0.35 |rho_max|^2 / r_c (4.6e-4 m), and we allow 1.0 |rho_max|^2 / r_c.
    That the deviation *is* this quadratic term is checked by halving the offsets: the error
    falls by 4 (to 1 %).
    """
    err, rho_max, r_c = cw_runs["linear", 40.0]
    assert err < 1e-10
    err40, rho_max, r_c = cw_runs["exact", 40.0]
    assert err40 < 1.0 * rho_max**2 / r_c
    err20, _, _ = cw_runs["exact", 20.0]
    assert err40 / err20 == pytest.approx(4.0, rel=1e-2)


@pytest.fixture(scope="session")
def charged_runs():
    """Three unequal craft with constant charges over 6 h, both gravity models, lambda = 200 m."""
    ts = TS
    y0 = jnp.array(
        [
            [30.0, 5.0, -3.0, 0.0, 0.0, 0.0],
            [-5.0, -2.0, 4.0, 1e-3, 0.0, 0.0],
            [-20.0, -3.0, 0.0, 0.0, -1e-3, 5e-4],
        ]
    )
    q = jnp.array([1e-6, 2e-6, 1.5e-6])
    runs = {}
    for gravity in ("exact", "linear"):
        p = C.make_params([100.0, 120.0, 80.0], gravity=gravity, debye_length_m=200.0)
        runs[gravity] = (ts, integrate(C.vector_field, y0, (q, p), ts), q, p)
    return runs


@pytest.mark.slow
@pytest.mark.parametrize("gravity", ["exact", "linear"])
def test_jacobi_integral_conserved(charged_runs, gravity):
    """Kinetic + centrifugal + gravitational + Coulomb energy is constant to <= 1e-10 relative
    over 6 h (measured 1.4e-14 with Dopri8 at rtol 1e-12)."""
    ts, ys, q, p = charged_runs[gravity]
    jac = np.asarray(jax.jit(jax.vmap(C.jacobi_integral, (0, None, None)))(ys, q, p))
    # the relative measure is meaningful: the Coulomb and kinetic terms are each of order |C|
    coulomb = np.asarray(jax.jit(jax.vmap(C.coulomb_energy, (0, None, None)))(ys[:, :, :3], q, p))
    assert np.ptp(coulomb) > 0.05 * abs(jac[0])
    assert np.max(np.abs(jac - jac[0])) <= 1e-10 * abs(jac[0])


@pytest.mark.slow
def test_coulomb_forces_are_internal():
    """Sum of m_i a_i is the same with and without charges at random states (both gravities)."""
    rng = np.random.default_rng(3)
    for gravity in ("exact", "linear"):
        p = C.make_params(rng.uniform(50, 150, 4), gravity=gravity, debye_length_m=150.0)
        for _ in range(5):
            y = jnp.asarray(rng.normal(size=(4, 6)) * np.array([30, 30, 30, 1e-3, 1e-3, 1e-3]))
            q = jnp.asarray(rng.normal(scale=2e-6, size=4))
            m = p.masses_kg[:, None]
            with_q = jnp.sum(m * accelerations(y, q, p), axis=0)
            without = jnp.sum(m * accelerations(y, jnp.zeros(4), p), axis=0)
            scale = jnp.sum(jnp.abs(m * accelerations(y, q, p)))  # round-off of the sum
            assert float(jnp.max(jnp.abs(with_q - without))) < 1e-14 * float(scale)
            # and the Coulomb forces themselves are not negligible against that scale
            assert float(jnp.max(jnp.abs(coulomb_forces(y[:, :3], q, p)))) > 1e-3 * float(scale)


@pytest.mark.slow
def test_centre_of_mass_moves_as_under_gravity_alone(charged_runs):
    """The charged formation's centre of mass follows the closed-form CW motion.

    linear gravity: exactly (integration error only, <= 1e-10 m).
    exact gravity: compared with a single point mass under exact gravity from the same state
    (no closed form exists). The centre of mass then also feels the tidal self-term
    mean_i[g(rho_i)] - g(rho_cm), quadratic in the spreads d_i = rho_i - rho_cm:
    |delta a| <= 3 W^2 D^2 / r_c with D^2 = sum m_i |d_i|^2 / M (the second-order two-body
    term). Over t = 6 h (W t = pi/2) the CW response to a forcing a is at most ~2 a t^2, so the
    allowed deviation is 15 D_max^2 / r_c (~4e-4 m here; measured 1.9e-4 m), while the Coulomb
    forces displace the individual craft by metres.
    """
    ts, ys, q, p = charged_runs["linear"]
    w = float(p.mean_motion)
    cm = np.asarray(C.centre_of_mass(ys, p.masses_kg))
    ref = clohessy_wiltshire(cm[0], w, ts)
    assert np.max(np.abs(cm[:, :3] - ref)) < 1e-10

    ts, ys, q, p = charged_runs["exact"]
    cm = np.asarray(C.centre_of_mass(ys, p.masses_kg))
    p1 = C.make_params(jnp.sum(p.masses_kg), gravity="exact")
    alone = np.asarray(integrate(C.vector_field, jnp.asarray(cm[:1]), (jnp.zeros(1), p1), ts))
    spread = np.asarray(ys[:, :, :3]) - cm[:, None, :3]
    m = np.asarray(p.masses_kg)
    d2_max = np.max(np.sum(m * np.sum(spread**2, axis=-1), axis=1) / m.sum())
    assert np.max(np.abs(cm[:, :3] - alone[:, 0, :3])) < 15 * d2_max / float(p.orbit_radius_m)
    # and the charges do move the craft relative to uncharged motion by far more than that
    uncharged = np.stack([clohessy_wiltshire(ys[0, i], w, ts) for i in range(3)], axis=1)
    assert np.max(np.abs(np.asarray(ys[:, :, :3]) - uncharged)) > 1.0
