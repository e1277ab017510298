"""The controller registry and the paper's law, checked against hand-computed values."""

import jax
import jax.numpy as jnp
import numpy as np
import pydantic
import pytest

from coulomb_formation.control import get_controller, register_controller
from coulomb_formation.control.allocation import charges_from_products, is_realizable
from coulomb_formation.models import collinear
from coulomb_formation.scenario import load_scenario, read_scenario_data, validate_scenario
from coulomb_formation.simulation import assemble, simulate


@pytest.mark.slow
def test_paper_smc_drives_the_length_rows_as_designed():
    """g u equals the commanded length accelerations; the angle rows get nothing."""
    loop = assemble(load_scenario("paper")).loop
    x = jnp.array([0.05, -0.02, 40.7, 30.4, 1e-5, -2e-5, -3e-3, 2e-3])
    t = 1234.0
    u = loop.control(t, x)
    g = collinear.control_matrix(x, loop.params)
    f = collinear.drift(x, loop.params)
    c = np.full(4, 0.01)
    xi = np.array([0.002, 0.002, 0.001, 0.001])
    e = np.asarray(x[:4]) - np.array([0, 0, 40.0, 30.0])
    s = c * e + np.asarray(x[4:])
    d = np.array([0, 0, 1.76e-6 * np.sin(1.3905e-5 * t), 2.33e-6 * np.sin(3.4327e-5 * t)])
    desired = -c * np.asarray(x[4:]) - xi * s / (np.abs(s) + 0.005) - np.asarray(f) - d
    achieved = np.asarray(g @ u)
    np.testing.assert_allclose(achieved[2:], desired[2:], rtol=1e-10)
    assert np.all(achieved[:2] == 0.0)
    # minimum norm: u is orthogonal to the null space of g's length rows
    null = np.linalg.svd(np.asarray(g[2:]))[2][-1]
    assert abs(null @ np.asarray(u)) < 1e-12 * np.linalg.norm(u)


@pytest.mark.slow
def test_user_controller_plugs_in_by_name():
    class Settings(pydantic.BaseModel):
        model_config = pydantic.ConfigDict(extra="forbid")
        q13: float = 1e-12

    @register_controller("test-constant-products", Settings)
    def constant(t, x, ctx):
        return jnp.array([0.0, ctx.settings["q13"], 0.0])

    assert get_controller("test-constant-products").law is constant
    data = read_scenario_data("paper")
    data["controller"] = {"name": "test-constant-products", "q13": 2e-12}
    data["duration_h"] = 0.2
    sc = validate_scenario(data)
    ds = simulate(sc)
    np.testing.assert_allclose(ds["Q13"], 2e-12)
    np.testing.assert_allclose(ds["Q12"], 0.0)


def test_unknown_controller_lists_known():
    with pytest.raises(KeyError, match="paper-smc"):
        get_controller("nope")


@pytest.mark.slow
def test_charges_from_products_roundtrip():
    key = jax.random.PRNGKey(0)
    q = jax.random.normal(key, (50, 3)) * 1e-6
    u = jnp.stack([q[:, 0] * q[:, 1], q[:, 0] * q[:, 2], q[:, 1] * q[:, 2]], axis=1)
    assert bool(is_realizable(u).all())
    back = charges_from_products(u)
    # charges are unique up to one overall sign
    sign = jnp.sign(back[:, :1] / q[:, :1])
    np.testing.assert_allclose(back * sign, q, rtol=1e-10)
    bad = jnp.array([-1e-12, -1e-12, -1e-12])
    assert not bool(is_realizable(bad))
    assert bool(jnp.isnan(charges_from_products(bad)).all())
