"""Truth model through scenarios, simulate and the CLI: keys, result.nc, equilibrium, modes."""

import json
import re

import numpy as np
import pytest
import tomli_w
import xarray as xr
from truth_support import clohessy_wiltshire

from coulomb_formation.cli import app
from coulomb_formation.constants import MU_EARTH
from coulomb_formation.scenario import ScenarioError, load_scenario, validate_scenario

W = 7.2921159e-5


def _open_loop(**extra):
    data = {
        "name": "open",
        "duration_h": 1.0,
        "output_dt_s": 600.0,
        "formation": {"model": "cartesian"},
        "controller": {"name": "constant-charge", "charges_C": [0.0, 0.0, 0.0]},
    }
    for key, value in extra.items():
        data[key] = value if not isinstance(value, dict) else {**data.get(key, {}), **value}
    return data


def test_orbit_radius_gives_mean_motion():
    sc = validate_scenario(_open_loop(orbit={"radius_m": 42_164_172.0}))
    assert sc.orbit.mean_motion == pytest.approx(np.sqrt(MU_EARTH / 42_164_172.0**3), rel=1e-15)
    with pytest.raises(ScenarioError, match="orbit"):
        validate_scenario(_open_loop(orbit={"radius_m": 4.2e7, "mean_motion": 7e-5}))
    # --set of one of the pair replaces the other given in the file
    sc = load_scenario("paper", ["orbit.radius_m=4.2e7"])
    assert sc.orbit.mean_motion == pytest.approx(np.sqrt(MU_EARTH / 4.2e7**3), rel=1e-15)


@pytest.mark.parametrize(
    "data, key",
    [
        (_open_loop(controller={"charges_C": [1e-6, 1e-6]}), "controller.charges_C"),
        (
            _open_loop(formation={"model": "collinear"}, craft=[{"position_m": [1, 2, 3]}]),
            "craft",
        ),
        (_open_loop(craft=[{"position_m": [1, 2]}]), "craft[0].position_m"),
        (_open_loop(formation={"gravity": "newton"}), "formation.gravity"),
    ],
)
def test_bad_truth_keys_name_the_key(data, key):
    with pytest.raises(ScenarioError, match=re.escape(key)):
        validate_scenario(data)


def test_products_controller_needs_three_craft():
    data = _open_loop(craft=[{"position_m": [10, 0, 0]}, {"position_m": [-10, 0, 0]}])
    data["controller"] = {"name": "paper-smc"}
    with pytest.raises(ScenarioError, match="controller.name"):
        validate_scenario(data)


def _run(runner, tmp_path, data, *args):
    path = tmp_path / "sc.toml"
    path.write_text(tomli_w.dumps(data))
    out = tmp_path / "out"
    result = runner.invoke(
        app, ["run", str(path), "--out", str(out), "--no-figures", "--force", *args]
    )
    assert result.exit_code == 0, result.output
    return xr.load_dataset(out / "result.nc", engine="h5netcdf")


def test_cartesian_result_nc_from_initial_line(runner, tmp_path):
    """Three craft placed from [initial]: positions, velocities, charges and the reduced states."""
    data = _open_loop(
        initial={"theta": 0.1, "psi": 0.1, "l12": 41.0, "l23": 31.0},
        controller={"charges_C": [3.54e-6, -3.54e-6, 1.84e-6]},
    )
    ds = _run(runner, tmp_path, data)
    assert ds["position"].dims == ("time", "craft", "axis") and ds["position"].attrs["units"] == "m"
    assert ds["velocity"].dims == ("time", "craft", "axis")
    assert ds["velocity"].attrs["units"] == "m/s"
    assert ds["charge"].dims == ("time", "craft") and ds["charge"].attrs["units"] == "C"
    for name in ("theta", "psi", "l12", "l23", "theta_dot", "psi_dot", "l12_dot", "l23_dot"):
        assert name in ds
    np.testing.assert_allclose(
        [ds[k].values[0] for k in ("theta", "psi", "l12", "l23")], [0.1, 0.1, 41.0, 31.0]
    )
    r = ds["position"].values
    np.testing.assert_allclose(ds["l12"].values, np.linalg.norm(r[:, 1] - r[:, 0], axis=-1))
    # the CoM stays at the origin (internal forces) up to exact gravity's tidal self-term
    np.testing.assert_allclose(r.mean(axis=1), 0.0, atol=1e-5)
    np.testing.assert_allclose(ds["Q12"].values, 3.54e-6 * -3.54e-6)
    assert ds["middle_offset"].values[-1] > 1e-3  # craft 2 leaves the line within the hour
    # the same scenario runs on the reduced model (products q_i q_j)
    red = _run(runner, tmp_path, data, "--set", "formation.model=collinear")
    assert abs(red["l12"].values[-1] - ds["l12"].values[-1]) < 1e-2


def test_cartesian_craft_tables_follow_clohessy_wiltshire(runner, tmp_path):
    """Two uncharged craft from [[craft]] tables, linear gravity: the closed-form CW motion
    (tsit5 at the default rtol 1e-9: agreement to 1e-6 m on ~100 m trajectories)."""
    craft = [
        {"position_m": [10.0, -5.0, 3.0], "velocity_mps": [1e-4, -2e-4, 5e-5], "mass_kg": 50.0},
        {"position_m": [-8.0, 4.0, 0.0], "velocity_mps": [0.0, 2 * W * 8.0, 0.0]},
    ]
    data = _open_loop(
        craft=craft, formation={"gravity": "linear"}, controller={"charges_C": [0.0, 0.0]}
    )
    ds = _run(runner, tmp_path, data)
    assert ds["position"].shape == (7, 2, 3) and "l12" not in ds
    for i, c in enumerate(craft):
        ref = clohessy_wiltshire(c["position_m"] + c["velocity_mps"], W, ds["time"].values)
        np.testing.assert_allclose(ds["position"].values[:, i], ref, atol=1e-6)


def test_equilibrium_json(runner):
    result = runner.invoke(
        app, ["equilibrium", "--l12", "40", "--l23", "30", "--min-max-charge", "--json"]
    )
    assert result.exit_code == 0, result.output
    d = json.loads(result.output)
    for key in ("Q12", "Q13", "Q23", "q1", "q2", "q3", "F12", "F13", "F23", "potential_V"):
        assert key in d
    # products from the charges, forces from the products (k_c = 8.99e9 of the paper scenario)
    q = np.array([d["q1"], d["q2"], d["q3"]])
    np.testing.assert_allclose(
        [d["Q12"], d["Q13"], d["Q23"]], [q[0] * q[1], q[0] * q[2], q[1] * q[2]]
    )
    np.testing.assert_allclose(d["F13"], 8.99e9 * d["Q13"] / 70.0**2)
    assert max(abs(q)) == pytest.approx(3.5411e-6, rel=1e-4)
    # Q13 given; an orbit-normal line; a Debye length
    result = runner.invoke(
        app,
        ["equilibrium", "--Q13", "33.24", "--configuration", "orbit-normal",
         "--debye-length-m", "200", "--radius-m", "2", "--json"],
    )  # fmt: skip
    d = json.loads(result.output)
    assert d["configuration"] == "orbit-normal" and d["Q13"] == pytest.approx(33.24e-12)
    v = np.array(d["potential_V"]) / (1 + 2.0 / 200.0)
    np.testing.assert_allclose(d["potential_shielded_V"], v)


@pytest.mark.parametrize("args", [[], ["--Q13", "10", "--min-max-charge"]])
def test_equilibrium_member_choice_is_required_once(runner, args):
    result = runner.invoke(app, ["equilibrium", *args])
    assert result.exit_code == 2 and result.output.startswith("error: ")  # a UserError


def test_modes_json(runner):
    result = runner.invoke(app, ["modes", "paper", "--min-max-charge", "--json"])
    assert result.exit_code == 0, result.output
    d = json.loads(result.output)
    assert len(d["reduced"]) == 8 and len(d["cartesian"]) == 18
    lam = np.array([m["re"] + 1j * m["im"] for m in d["reduced"]])  # rad/s
    assert np.min(np.abs(np.abs(lam) - 2 * W)) < 1e-9 * W  # out-of-plane libration at 2 W
    names = {m["name"] for m in d["cartesian"]}
    assert "middle-craft transverse (in-plane)" in names and "centre of mass" in names
