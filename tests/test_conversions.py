"""Reduced <-> Cartesian conversions, and the truth model against the reduced model."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from truth_support import integrate

from coulomb_formation.analysis.equilibrium import equilibrium
from coulomb_formation.models import cartesian, collinear
from coulomb_formation.models.conversions import (
    cartesian_params_from_collinear,
    cartesian_to_reduced,
    middle_craft_offset,
    reduced_to_cartesian,
)

angles = st.floats(-1.4, 1.4)
lengths = st.floats(1.0, 100.0)
rates = st.floats(-1e-3, 1e-3)


def _positions_by_hand(th, ps, l12, l23):
    """docs/physics.md#frames: b1 = (cos th cos ps, cos th sin ps, -sin th), rho_i = s_i b1."""
    b = np.array([np.cos(th) * np.cos(ps), np.cos(th) * np.sin(ps), -np.sin(th)])
    s = np.array([-(2 * l12 + l23) / 3, (l12 - l23) / 3, (l12 + 2 * l23) / 3])
    return s[:, None] * b


@settings(max_examples=40, deadline=None)
@given(angles, st.floats(-3.1, 3.1), lengths, lengths, rates, rates, rates, rates)
def test_round_trip_reduced_cartesian_reduced(th, ps, l12, l23, thd, psd, l12d, l23d):
    x = jnp.array([th, ps, l12, l23, thd, psd, l12d, l23d])
    back = np.asarray(cartesian_to_reduced(reduced_to_cartesian(x)))
    np.testing.assert_allclose(back[:4], np.asarray(x[:4]), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(back[4:], np.asarray(x[4:]), rtol=1e-9, atol=1e-15)


@settings(max_examples=20, deadline=None)
@given(angles, st.floats(-3.1, 3.1), lengths, lengths, rates, rates, rates, rates)
def test_placement_against_hand_formula_and_finite_differences(th, ps, l12, l23, a, b, c, d):
    x = np.array([th, ps, l12, l23, a, b, c, d])
    y = np.asarray(reduced_to_cartesian(jnp.asarray(x)))
    np.testing.assert_allclose(y[:, :3], _positions_by_hand(*x[:4]), rtol=1e-13, atol=1e-12)
    assert np.allclose(y.sum(axis=0), 0.0, atol=1e-12)  # centre of mass at rest at the origin
    # velocities: central difference of the hand formula along the rates
    h = 1e-2
    fd = (_positions_by_hand(*(x[:4] + h * x[4:])) - _positions_by_hand(*(x[:4] - h * x[4:]))) / (
        2 * h
    )
    np.testing.assert_allclose(y[:, 3:], fd, rtol=1e-6, atol=1e-11)


def test_centre_of_mass_offset():
    x = jnp.array([0.1, 0.2, 40.0, 30.0, 1e-5, 0.0, 1e-3, 0.0])
    y = np.asarray(reduced_to_cartesian(x, (1.0, 2.0, 3.0), (4e-3, 5e-3, 6e-3)))
    np.testing.assert_allclose(y.mean(axis=0), [1.0, 2.0, 3.0, 4e-3, 5e-3, 6e-3], rtol=1e-13)


def test_reduced_state_of_any_three_craft():
    """Non-collinear craft: lengths are distances, the line runs from craft 1 to craft 3,
    the rates are the time derivatives (checked by central differences along the velocities)."""
    rng = np.random.default_rng(7)
    for _ in range(10):
        y = rng.normal(size=(3, 6)) * np.array([30, 30, 30, 1e-2, 1e-2, 1e-2])
        x = np.asarray(cartesian_to_reduced(jnp.asarray(y)))

        def config(r):
            b = (r[2] - r[0]) / np.linalg.norm(r[2] - r[0])
            return np.array(
                [
                    np.arcsin(-b[2]),
                    np.arctan2(b[1], b[0]),
                    np.linalg.norm(r[1] - r[0]),
                    np.linalg.norm(r[2] - r[1]),
                ]
            )

        np.testing.assert_allclose(x[:4], config(y[:, :3]), rtol=1e-12)
        h = 1e-2
        fd = (config(y[:, :3] + h * y[:, 3:]) - config(y[:, :3] - h * y[:, 3:])) / (2 * h)
        np.testing.assert_allclose(x[4:], fd, rtol=1e-6, atol=1e-12)
        assert float(middle_craft_offset(jnp.asarray(y))) > 0


def reduced_field(t, x, args):
    products, params = args
    return collinear.state_derivative(x, products, params)


@jax.jit
def _reduced_acceleration_from_cartesian(y, charges, params):
    """d^2/dt^2 of the reduced configuration at rest: J(r) a (the v-v terms vanish)."""
    a = cartesian.accelerations(y, charges, params)
    jac = jax.jacfwd(lambda r: cartesian_to_reduced(jnp.concatenate([r, 0 * r], 1))[:4])(y[:, :3])
    return jnp.einsum("kij,ij->k", jac, a)


@pytest.mark.slow
@pytest.mark.parametrize("gravity, rtol", [("linear", 1e-10), ("exact", 1e-5)])
def test_models_agree_at_rest(paper_params, gravity, rtol):
    """From a rigid collinear state at rest the two independent models give the same
    (theta'', psi'', l12'', l23''): the Cartesian accelerations mapped through the Jacobian of the
    reduced state (velocity terms vanish at rest). Exact for linear gravity; with exact gravity
    to the O(l/r_c) ~ 1e-6 of the neglected tidal terms."""
    eq = equilibrium(40.0, 30.0, paper_params)
    x = jnp.array([0.1, -0.2, 41.0, 29.0, 0.0, 0.0, 0.0, 0.0])
    acc_red = np.asarray(jax.jit(collinear.acceleration)(x, eq.products, paper_params))
    cp = cartesian_params_from_collinear(paper_params, gravity=gravity)
    acc_cart = np.asarray(
        _reduced_acceleration_from_cartesian(reduced_to_cartesian(x), eq.charges, cp)
    )
    np.testing.assert_allclose(acc_cart, acc_red, rtol=rtol, atol=1e-12 * np.abs(acc_red).max())


@pytest.fixture(scope="session")
def model_runs(paper_params):
    """Both models for 1 h from the paper's initial errors, min-max equilibrium charges held."""
    eq = equilibrium(40.0, 30.0, paper_params)
    x0 = jnp.array([0.1, 0.1, 41.0, 31.0, 0.0, 0.0, 0.0, 0.0])
    ts = jnp.linspace(0.0, 3600.0, 61)
    xr = integrate(reduced_field, x0, (jnp.asarray(eq.products), paper_params), ts)
    cp = cartesian_params_from_collinear(paper_params, gravity="exact")
    yc = integrate(
        cartesian.vector_field, reduced_to_cartesian(x0), (jnp.asarray(eq.charges), cp), ts
    )
    xc = jax.vmap(cartesian_to_reduced)(yc)
    offset = jax.vmap(middle_craft_offset)(yc)
    return np.asarray(ts), np.asarray(xr), np.asarray(xc), np.asarray(offset)


@pytest.mark.slow
def test_truth_and_reduced_models_agree_over_a_short_horizon(model_runs):
    """Same rigid collinear initial state, same constant charges (exact gravity truth model).

    The reduced model holds craft 2 on the line; in the truth model Coriolis forces from the
    unequal length rates push it off (the rates grow ~t, the off-line acceleration ~t, the
    offset ~t^3). Measured: |dl| 2e-6 m at 10 min, 1.5e-4 m at 30 min, 2.5e-3 m at 1 h (then
    4.7e-2 m at 2 h, 0.3 m at 3 h: the open loop itself is unstable). Bounds asserted with a
    factor ~2 margin.
    """
    ts, xr, xc, offset = model_runs
    d = np.abs(xc - xr)
    at = {m: int(np.argmin(np.abs(ts - 60.0 * m))) for m in (10, 20, 30, 60)}
    assert d[at[10], 2:4].max() < 5e-6 and d[at[10], :2].max() < 3e-7
    assert d[at[30], 2:4].max() < 3e-4 and d[at[30], :2].max() < 1e-5
    assert d[at[60], 2:4].max() < 5e-3 and d[at[60], :2].max() < 5e-5
    # the parting is the middle craft leaving the line, growing like t^3 at first
    assert offset[at[20]] / offset[at[10]] == pytest.approx(8.0, rel=0.1)
    assert d[at[60], 2:4].max() > 1e-3  # and it is real: the models do part


def test_middle_craft_offset_state():
    """The offset vector is perpendicular to the line 1-3, its norm is `middle_craft_offset`,
    and its rate is the time derivative along the velocities (central differences)."""
    from coulomb_formation.models.conversions import middle_craft_offset_state

    rng = np.random.default_rng(11)
    for _ in range(5):
        y = rng.normal(size=(3, 6)) * np.array([30, 30, 30, 1e-2, 1e-2, 1e-2])
        out = np.asarray(middle_craft_offset_state(jnp.asarray(y)))

        def offset(r):
            b = (r[2] - r[0]) / np.linalg.norm(r[2] - r[0])
            d = r[1] - r[0]
            return d - d.dot(b) * b

        r = y[:, :3]
        np.testing.assert_allclose(out[:3], offset(r), rtol=1e-12, atol=1e-12)
        assert abs(out[:3] @ (r[2] - r[0])) < 1e-9
        assert np.linalg.norm(out[:3]) == pytest.approx(float(middle_craft_offset(jnp.asarray(y))))
        h = 1e-2
        fd = (offset(r + h * y[:, 3:]) - offset(r - h * y[:, 3:])) / (2 * h)
        np.testing.assert_allclose(out[3:], fd, rtol=1e-6, atol=1e-12)
