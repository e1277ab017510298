"""Error estimates of the campaign integrators (integrators/etdrk4.py, fixed.py, error_control.py):
the ETDRK4 step-doubling estimate sees a change of the position stiffness that a spectral bound
of dF/dx - L cannot (issue 10's finding), it bounds the actual error against exact solutions and
scipy's DOP853, and the summed Bosh3 estimate bounds Bosh3's error on the same problems."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from coulomb_formation.integrators.etdrk4 import doubling_schedule, etdrk4_guarded_solve
from coulomb_formation.integrators.fixed import Segment, fixed_grid_solve

C = np.diag([0.21, 0.15])  # damping (velocity stiffness): the same in J and in L
K0 = np.array([[0.002, 0.0], [0.0, 0.003]])  # position stiffness of L
K = np.array([[0.009, 0.002], [0.001, 0.0012]])  # the field's: only dA/dq differs


def _block(k, c):
    return np.block([[np.zeros((2, 2)), np.eye(2)], [-k, -c]])


A, L = _block(K, C), _block(K0, C)
X0 = np.array([1.0, -0.5, 0.0, 0.01])
TS = np.linspace(0.0, 3000.0, 6)  # outputs every 600 s


def _solve(field, lin, h, ts=TS):
    """ETDRK4 with the doubling estimate: (ys, max_i |eps_i| at each output)."""
    segments = (Segment(0, len(ts) - 1, int(round((ts[1] - ts[0]) / h))),)
    run = jax.jit(lambda x0: etdrk4_guarded_solve(field, lin, x0, ts, segments))
    ys, eps = run(jnp.asarray(X0))
    return np.asarray(ys), np.max(np.abs(np.asarray(eps)), axis=1)


def test_position_stiffness_change_is_invisible_to_the_spectral_radius():
    """D = A - L has only the block -(K - K0) below the diagonal: D^2 = 0, so rho(D) = 0 (the
    quantity the old hourly check bounded) whatever K - K0."""
    d = A - L
    assert np.all(d[:2] == 0) and np.all(d[2:, 2:] == 0) and np.any(d[2:, :2] != 0)
    assert np.all(d @ d == 0)
    assert np.max(np.abs(np.linalg.eigvals(d))) == 0.0


@pytest.mark.slow
def test_the_estimate_sees_it_and_bounds_the_error():
    """x' = A x with ETDRK4 built on L: the error against expm(A t) is above 1e-6 with 100 s and
    50 s steps, the estimate is above the error at every sample and step size, and it falls with
    the step (it measures the step, not a fixed bound)."""
    a = jnp.asarray(A)
    exact = np.array([scipy.linalg.expm(A * t) @ X0 for t in TS])
    finals = []
    for h in (100.0, 50.0, 20.0):
        ys, measure = _solve(lambda t, x: a @ x, jnp.asarray(L), h)
        actual = np.max(np.abs(ys - exact), axis=1)
        if h >= 50:
            assert actual[1] > 1e-6
        assert np.all(measure[1:] >= actual[1:]), (h, measure, actual)
        finals.append(measure[-1])
    assert finals[0] > 1e6 * finals[2] and finals[1] > finals[2], finals


@pytest.mark.slow
def test_no_estimate_where_the_scheme_is_exact():
    """x' = L x + b with b constant: ETDRK4 is exact, and the estimate is 0 to round-off."""
    lin = jnp.asarray(L)
    b = jnp.asarray([0.0, 0.0, 3e-6, -1e-6])
    ys, measure = _solve(lambda t, x: lin @ x + b, lin, 300.0)
    x_eq = -np.linalg.solve(L, np.asarray(b))
    exact = np.array([x_eq + scipy.linalg.expm(L * t) @ (X0 - x_eq) for t in TS])
    assert np.max(np.abs(ys - exact)) < 1e-13
    assert np.max(measure) < 1e-15


def _nonlinear(t, x, xp=jnp):
    """q'' = -k0 (1 + 2 q^2) q - c q' (a position stiffness growing with |q|)."""
    q, v = x[:2], x[2:]
    acc = -(np.diag(K0) * (1 + 2 * q**2)) * q - np.diag(C) * v
    return xp.concatenate([v, acc])


@pytest.fixture(scope="module")
def nonlinear_reference():
    return solve_ivp(
        lambda t, x: _nonlinear(t, x, np), (0, TS[-1]), X0, method="DOP853", t_eval=FINE,
        rtol=1e-13, atol=1e-15,
    ).y.T  # fmt: skip


FINE = np.linspace(0.0, 3000.0, 21)  # outputs every 150 s


@pytest.mark.slow
@pytest.mark.parametrize("h", [150.0, 120.0, 100.0, 75.0, 50.0, 30.0, 20.0, 10.0])
def test_nonlinear_position_stiffness(nonlinear_reference, h):
    """Against scipy's DOP853: the estimate bounds the error of every sample, with pairs that
    straddle outputs (150 s steps, outputs every 150 s) and an odd step count per segment
    (120 s: five per output interval, the last as two half steps)."""
    ts = FINE if h == 150 else TS
    ys, measure = _solve(_nonlinear, jnp.asarray(L), h, ts)
    actual = np.max(np.abs(ys - nonlinear_reference[:: (len(FINE) - 1) // (len(ts) - 1)]), axis=1)
    assert np.all(measure[1:] >= actual[1:] - 1e-14), (h, measure, actual)  # round-off
    if h <= 10:
        assert actual[1] < 1e-5 and measure[-1] < 1e-4  # small steps: small error and estimate


def test_doubling_schedule_lands_on_the_outputs():
    """Pairs of equal steps cover the grid; each output is the end of a step at its time."""
    ts = np.array([0.0, 10.0, 20.0, 30.0, 630.0, 1230.0, 1830.0])
    segments = (Segment(0, 3, 5), Segment(3, 3, 2))  # 15 steps of 2 s (odd), 6 of 300 s
    t0, h, at = doubling_schedule(ts, segments)
    ends = np.stack([t0 + h, t0 + 2 * h], axis=1).ravel()
    np.testing.assert_allclose(ends[at[1:]], ts[1:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(t0[1:], t0[:-1] + 2 * h[:-1], rtol=0, atol=1e-9)  # contiguous
    assert list(h) == [2.0] * 7 + [1.0] + [300.0] * 3


@pytest.mark.slow
def test_bosh3_summed_estimate_bounds_its_error(nonlinear_reference):
    """The fixed grid's summed embedded estimates (`fixed_grid_solve`) bound Bosh3's error on
    the nonlinear problem at every sample, and fall with the step."""
    finals = []
    for k in (60, 200):  # 10 s and 3 s steps (the explicit limit: 2.5 / 0.21 = 12 s)
        run = jax.jit(
            lambda x0, k=k: fixed_grid_solve(
                lambda t, x, args: _nonlinear(t, x), x0, TS, (Segment(0, 5, k),), "bosh3"
            )
        )
        ys, eps = (np.asarray(a) for a in run(jnp.asarray(X0)))
        actual = np.max(np.abs(ys - nonlinear_reference[::4]), axis=1)
        measure = np.max(np.abs(eps), axis=1)
        assert np.all(measure[1:] >= actual[1:]), (k, measure, actual)
        finals.append(measure[-1])
    assert finals[1] < finals[0] / 5, finals
