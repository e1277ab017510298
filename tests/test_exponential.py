"""ETDRK4 (integrators/etdrk4.py) against independent references: scipy's expm, closed-form phi
functions, exact solutions, and the order of convergence on a nonlinear problem."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from coulomb_formation.integrators.etdrk4 import etdrk4_solve, expm, phi_functions


@pytest.mark.parametrize("scale", [0.0, 1e-3, 1.0, 40.0, 400.0])
def test_expm_matches_scipy(scale):
    a = np.random.default_rng(1).normal(size=(12, 12)) * scale / 4
    ref = scipy.linalg.expm(a)
    got = np.asarray(jax.jit(expm)(jnp.asarray(a)))
    assert np.max(np.abs(got - ref)) <= 1e-12 * max(1.0, np.max(np.abs(ref)))


def _phi_scalar(z: float, k: int) -> float:
    """phi_k(z) = sum_j z^j / (j + k)!, summed directly (no cancellation for small z)."""
    if abs(z) < 1.0:
        return sum(z**j / math.factorial(j + k) for j in range(40))
    value = math.exp(z)
    for j in range(k):
        value = (value - 1.0 / math.factorial(j)) / z
    return value


@pytest.mark.slow
def test_phi_functions_of_a_singular_defective_matrix():
    """Diagonal entries (including 0) give the scalar phi_k; a Jordan block's off-diagonal is
    the derivative phi_k'(z) = phi_{k+1}(z) - ... checked against scipy's expm of the
    augmented matrix [[A, I], [0, 0]] for phi_1 (an independent route)."""
    zs = [-12.0, -0.2, 0.0, 1e-9, 0.7]
    got = jax.jit(phi_functions)(jnp.diag(jnp.asarray(zs)))
    for k in range(4):
        for i, z in enumerate(zs):
            assert abs(float(got[k][i, i]) - _phi_scalar(z, k)) <= 1e-13 * max(
                1, abs(_phi_scalar(z, k))
            )
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -0.3]]) * 5.0
    aug = np.zeros((6, 6))
    aug[:3, :3], aug[:3, 3:] = a, np.eye(3)
    phi1 = scipy.linalg.expm(aug)[:3, 3:]
    np.testing.assert_allclose(
        np.asarray(jax.jit(phi_functions)(jnp.asarray(a))[1]), phi1, atol=1e-13
    )


def _segments(ts, k):
    return ((0, len(ts) - 1, k),)


@pytest.mark.slow
def test_exact_for_linear_dynamics_with_constant_forcing():
    """x' = L x + b with constant b is integrated exactly, whatever the step."""
    lin = jnp.asarray([[0.0, 1.0], [-0.01 * 0.2, -0.21]])  # the paper's closed-loop length block
    b = jnp.asarray([0.0, 3e-6])
    x0 = jnp.asarray([1.0, 0.0])
    ts = np.linspace(0.0, 3000.0, 4)
    ys = jax.jit(etdrk4_solve, static_argnums=(0, 4))(
        lambda t, x: lin @ x + b, lin, x0, ts, _segments(ts, 1)
    )
    lin_np, b_np = np.asarray(lin), np.asarray(b)
    x_eq = -np.linalg.solve(lin_np, b_np)
    exact = [x_eq + scipy.linalg.expm(lin_np * t) @ (np.asarray(x0) - x_eq) for t in ts]
    np.testing.assert_allclose(np.asarray(ys), np.array(exact), rtol=0, atol=1e-14)


@pytest.mark.slow
def test_order_on_a_stiff_nonlinear_problem():
    """A pendulum driven by a stiff, linearly damped coordinate, against scipy's Radau at rtol
    1e-12. With h * 50 = 10, 5, 2.5 (past the explicit stability limit of an RK4, 2.8) the
    scheme is stable and shows the known stiff order reduction of Cox-Matthews ETDRK4
    (Hochbruck & Ostermann 2005: between 2 and 4); with small steps it is fourth order."""

    def field(t, x, xp=jnp):
        th, om, s = x[0], x[1], x[2]
        return xp.stack([om, -xp.sin(th) + 0.3 * s, -50.0 * s + xp.cos(t) * th])

    x0 = jnp.asarray([0.5, 0.0, 0.1])
    lin = jax.jacfwd(lambda x: field(0.0, x))(jnp.zeros(3))
    ref = solve_ivp(lambda t, x: field(t, x, np), (0, 8.0), np.asarray(x0), method="Radau",
                    rtol=1e-13, atol=1e-15).y[:, -1]  # fmt: skip
    ts = np.array([0.0, 8.0])
    solve = jax.jit(etdrk4_solve, static_argnums=(0, 4))

    def error(k):
        ys = solve(field, lin, x0, ts, _segments(ts, k))
        return np.max(np.abs(np.asarray(ys[-1]) - ref))

    stiff = [error(k) for k in (40, 80, 160)]
    assert stiff[-1] < 1e-8
    assert np.all(np.log2(np.array(stiff[:-1]) / np.array(stiff[1:])) > 2.4), stiff
    fine = [error(k) for k in (800, 1600)]
    assert np.log2(fine[0] / fine[1]) > 3.6, fine
