"""The public API of the package, the dotted-key helper, and one scenario, one Coulomb constant."""

import math
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.constants

import coulomb_formation
from coulomb_formation.scenario import KeyPathError, get_key, load_scenario, set_key, split_key


def test_public_names_resolve():
    for name in coulomb_formation.__all__:
        assert getattr(coulomb_formation, name) is not None, name
    from coulomb_formation.simulation import simulate

    assert coulomb_formation.simulate is simulate
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        coulomb_formation.nope  # noqa: B018


@pytest.mark.slow
def test_import_enables_float64_and_imports_little():
    code = (
        "import sys, coulomb_formation, jax.numpy as jnp; "
        "assert jnp.asarray(1.0).dtype == jnp.float64; "
        "print(' '.join(m for m in sys.modules if m.startswith('coulomb_formation')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["coulomb_formation"]  # the rest is imported on first use


def test_dotted_keys_one_walker():
    assert split_key('dispersions."initial.l12"') == ["dispersions", "initial.l12"]
    data = {"orbit": {"mean_motion": 1.0}, "name": "x"}
    assert get_key(data, "orbit.mean_motion") == 1.0
    with pytest.raises(KeyPathError) as missing:
        get_key(data, "orbit.radius_m")
    assert missing.value.prefix == "orbit.radius_m" and not missing.value.is_value
    with pytest.raises(KeyPathError) as value:
        set_key(data, "name.first", 1, create_tables=True)
    assert value.value.prefix == "name" and value.value.is_value
    set_key(data, "limits.max_length_m", 5.0, create_tables=True)
    assert data["limits"] == {"max_length_m": 5.0}
    with pytest.raises(KeyPathError):
        set_key(data, "solver.rtol", 1e-9)  # no table made unless asked
    sc = load_scenario("paper")
    assert sc.value("initial.l12") == sc.initial.l12
    assert sc.value("controller.delta") == sc.controller_settings().delta


def test_a_scenario_has_one_coulomb_constant():
    """Sphere charge limits use the scenario's k_c (4 pi eps0 = 1/k_c, docs/physics.md#coulomb):
    the paper's 8.99e9 gives q = R V / 8.99e9; CODATA's gives scipy's 4 pi eps0 R V."""
    over = ["formation.max_potential_V=40000", "formation.radius_m=2"]
    paper = coulomb_formation.assemble(load_scenario("paper", over))
    assert paper.charge_limit_C == pytest.approx(2.0 * 40e3 / 8.99e9, rel=1e-15)
    # what the law is told (the loop derives it: `ControlledLoop.context_at`)
    told = paper.loop.context_at(paper.x0).charge_limit_C
    np.testing.assert_allclose(told, paper.charge_limit_C, rtol=1e-15)
    codata = 1 / (4 * math.pi * scipy.constants.epsilon_0)
    sc = load_scenario("paper", [*over, f"physics.coulomb_constant={codata!r}"])
    q = coulomb_formation.assemble(sc).charge_limit_C
    assert q == pytest.approx(4 * math.pi * scipy.constants.epsilon_0 * 2.0 * 40e3, rel=1e-14)
    # the forces of that scenario use the same k_c
    assert float(sc.physics.coulomb_constant) == pytest.approx(codata, rel=1e-15)
    assert float(jnp.asarray(paper.collinear_params.coulomb_constant)) == 8.99e9
