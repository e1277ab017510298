"""Realistic actuation through scenarios and the CLI (docs/actuation.md): the ``[[craft]]`` /
``formation`` spheres, ``[actuation]`` and ``[plasma]`` keys, the Debye length from the plasma,
contact distances of multi-sphere craft, and ``coulomb electrostatics`` against the numpy solve of
tests/msm_reference.py. Nothing here integrates a closed loop (tests/test_actuation_loop.py does).
"""

import json
import math
import re
import subprocess
import sys
import tomllib

import numpy as np
import pytest
import tomli_w
from msm_reference import msm
from scipy import constants as sc

from coulomb_formation.cli import app
from coulomb_formation.errors import EXIT_USER_ERROR
from coulomb_formation.models.conversions import reduced_to_cartesian
from coulomb_formation.scenario import (
    ScenarioError,
    contact_distances_m,
    load_scenario,
    read_scenario_data,
    validate_scenario,
)

STORM = {"electron_density_m3": 1e6, "electron_temperature_eV": 5e3, "ion_temperature_eV": 1e4}
BOOMS = [
    {"offset_m": [0.0, 0.0, 0.0], "radius_m": 2.0},
    {"offset_m": [0.0, 3.0, 0.0], "radius_m": 1.0},
    {"offset_m": [0.0, -3.0, 0.0], "radius_m": 1.0},
]


def _storm(**extra):
    """keeping-storm's mapping with ``extra``: [plasma] replaced, other tables merged."""
    data = read_scenario_data("keeping-storm")
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict) and key != "plasma":
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return data


def _debye_m(n_e, t_e):
    """Electron Debye length sqrt(eps0 k T_e / (n_e e^2)), T_e in eV (scipy constants)."""
    return math.sqrt(sc.epsilon_0 * t_e / (n_e * sc.e))


def test_debye_length_follows_the_plasma_unless_given():
    sc_ = load_scenario("keeping-storm")
    assert sc_.debye_from_plasma
    assert sc_.physics.debye_length_m == pytest.approx(_debye_m(1e6, 5e3), rel=1e-8)
    assert sc_.physics.debye_length_m == pytest.approx(525.66, rel=1e-4)
    # the scenario's TOML leaves it out, so that it follows the plasma when read back
    data = tomllib.loads(sc_.to_toml())
    assert "debye_length_m" not in data["physics"]
    data["plasma"]["electron_temperature_eV"] = 2000.0
    assert validate_scenario(data).physics.debye_length_m == pytest.approx(
        _debye_m(1e6, 2e3), rel=1e-8
    )
    # combined electron + ion screening
    both = load_scenario("keeping-storm", ["plasma.debye=combined"]).physics.debye_length_m
    lam_i = _debye_m(1e6, 1e4)
    lam_e = _debye_m(1e6, 5e3)
    assert both == pytest.approx((lam_e**-2 + lam_i**-2) ** -0.5, rel=1e-8)
    # given explicitly, it wins (also inf: vacuum) and stays in the TOML
    for value, expected in (("200", 200.0), ("inf", math.inf)):
        given = load_scenario("keeping-storm", [f"physics.debye_length_m={value}"])
        assert not given.debye_from_plasma and given.physics.debye_length_m == expected
        assert "debye_length_m" in tomllib.loads(given.to_toml())["physics"]


def test_builtin_storm_scenarios_round_trip():
    for name in ("keeping-storm", "keeping-storm-booms"):
        sc_ = load_scenario(name)
        again = validate_scenario(tomllib.loads(sc_.to_toml()))
        assert again.to_toml() == sc_.to_toml()
    booms = load_scenario("keeping-storm-booms")
    assert [s.radius_m for s in booms.formation.spheres] == [2.0, 1.0, 1.0]
    # contact distance of two craft: the sum of their extents max |d_k| + R_k = 4 m
    assert set(contact_distances_m(booms).values()) == {8.0}
    assert set(contact_distances_m(load_scenario("keeping-storm")).values()) == {4.0}


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        ({"actuation": {"kind": "potentail"}}, "actuation.kind: unknown value 'potentail'; did"),
        ({"actuation": {"max_current_A": -1e-3}}, "actuation.max_current_A"),
        ({"actuation": {"max_current_A": [1e-3, 1e-3]}}, "actuation.max_current_A: 3 craft"),
        ({"actuation": {"loop_time_constant_s": 0.0}}, "actuation.loop_time_constant_s"),
        ({"actuation": {"emitter": 1}}, "actuation.emitter: unknown key"),
        ({"plasma": {**STORM, "sunlite": "never"}}, "plasma.sunlite: unknown key; did you mean"),
        ({"plasma": {**STORM, "sunlight": "eqinox"}}, "plasma.sunlight: unknown value 'eqinox'"),
        ({"plasma": {"electron_density_m3": 1e6}}, "plasma.electron_temperature_eV: missing"),
        ({"plasma": {**STORM, "electron_temperature_eV": 0.0}}, "plasma.electron_temperature_eV"),
        ({"plasma": {**STORM, "ion_density_m3": -1.0}}, "plasma.ion_density_m3"),
        ({"plasma": {**STORM, "ion_mass_amu": math.nan}}, "plasma.ion_mass_amu"),
        ({"plasma": 5}, "plasma: Input should be a valid dictionary"),
        (
            {"formation": {"model": "collinear"}},
            "actuation.kind: 'potential' needs formation.model = 'cartesian'",
        ),
        (
            {"physics": {"coulomb_constant": 8.9875517923e9}, "plasma": "drop"},
            "actuation.kind: 'potential' needs a [plasma] table",
        ),
        (
            {"formation": {"radius_m": 2.0, "spheres": BOOMS}},
            "formation.spheres: give formation.radius_m or formation.spheres, not both",
        ),
        (
            {"formation": {"spheres": [{"radius_m": 2.0}, {"offset_m": [1, 0, 0], "radius_m": 1}]}},
            "formation.spheres[1]: 1 m from sphere 1, a centre inside the other sphere",
        ),
        ({"formation": {"spheres": [{"radius_m": -2.0}]}}, "formation.spheres[0].radius_m"),
        ({"formation": {"spheres": [{"radiu_m": 2.0}]}}, "formation.spheres[0].radiu_m: unknown"),
        ({"formation": {"spheres": []}}, "formation.spheres: List should have at least 1"),
        (
            {"formation": {"spheres": [{"radius_m": 2.0, "offset_m": [0, 1]}]}},
            "formation.spheres[0].offset_m",
        ),
        (
            {"formation": {"spheres": [{"radius_m": 1.0, "offset_m": [0, 20, 0]}]}},
            "initial.l12: craft 1 and 2 at 41 m: the distance must exceed the contact distance 42",
        ),
    ],
)
def test_bad_actuation_keys_name_the_key(extra, expected):
    data = _storm(**{k: v for k, v in extra.items() if v != "drop"})
    if extra.get("plasma") == "drop":
        del data["plasma"]
    formation = extra.get("formation", {})
    if "spheres" in formation and "radius_m" not in formation:
        del data["formation"]["radius_m"]  # keeping-storm's, given
    with pytest.raises(ScenarioError) as info:
        validate_scenario(data)
    assert expected in str(info.value), str(info.value)
    assert "\n" not in str(info.value)


def test_sphere_layouts_need_the_truth_model_and_craft_tables_take_their_own():
    with pytest.raises(ScenarioError, match=re.escape("sphere layouts need formation.model")):
        load_scenario("keeping", ["formation.spheres=[{radius_m = 2.0}]", "formation.radius_m=2"])
    data = _storm(
        actuation={"kind": "charge"},
        craft=[
            {"position_m": [20.0, 0, 0], "spheres": BOOMS},
            {"position_m": [0.0, 0, 0], "radius_m": 2.0},
            {"position_m": [-20.0, 0, 0], "spheres": BOOMS, "radius_m": 2.0},
        ],
    )
    with pytest.raises(ScenarioError, match=re.escape("craft[2].spheres: give craft[2].radius_m")):
        validate_scenario(data)
    del data["craft"][2]["radius_m"]
    sc_ = validate_scenario(data)
    # craft 1 and 2: extents 4 m and 2 m
    assert contact_distances_m(sc_) == {(1, 2): 6.0, (1, 3): 8.0, (2, 3): 6.0}


# --- coulomb electrostatics ----------------------------------------------------------------------


def _json(runner, *args):
    result = runner.invoke(app, ["electrostatics", *args, "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


@pytest.mark.parametrize(
    ("scenario", "sets"),
    [
        ("keeping-storm-booms", []),
        ("keeping-storm", []),
        ("keeping-storm-booms", ["physics.debye_length_m=inf"]),
    ],
)
def test_electrostatics_json_matches_the_numpy_solve(runner, scenario, sets):
    """Charges, forces and torques at the initial positions (the line of [initial], centre of
    mass at the origin) held at (+30, -20, +10) kV, against the loop-by-loop numpy MSM."""
    args = [scenario, "--voltages", "30,-20,10", *(a for s in sets for a in ("--set", s))]
    out = _json(runner, *args)
    assert set(out) == {"charges_C", "forces_N", "torques_Nm"}
    sc_ = load_scenario(scenario, sets)
    rho = np.asarray(reduced_to_cartesian(np.asarray(sc_.initial.as_list())))[:, :3]
    spheres = (
        [[(s.offset_m, s.radius_m) for s in sc_.formation.spheres]] * 3
        if (sc_.formation.spheres)
        else [[((0.0, 0.0, 0.0), 2.0)]] * 3
    )
    lam = sc_.physics.debye_length_m
    q, forces, torques, _ = msm(rho, spheres, [3e4, -2e4, 1e4], kc=sc_.physics.coulomb_constant,
                                lam=lam)  # fmt: skip
    for c in range(3):
        np.testing.assert_allclose(out["charges_C"][c], q[c], rtol=1e-11)
    np.testing.assert_allclose(
        out["forces_N"], forces, rtol=1e-10, atol=1e-12 * np.abs(forces).max()
    )
    np.testing.assert_allclose(
        out["torques_Nm"], torques, rtol=1e-9, atol=1e-11 * max(np.abs(torques).max(), 1e-30)
    )
    if len(spheres[0]) == 1:
        assert np.abs(out["torques_Nm"]).max() < 1e-30 * np.abs(out["forces_N"]).max() + 1e-30
    else:
        assert np.abs(torques).max() > 0  # the booms lie off the line: real torques


def test_electrostatics_table_and_user_errors(runner):
    args = ["electrostatics", "keeping-storm-booms", "--voltages=-30,30,0"]
    # a wide terminal: in 80 columns rich wraps the headers over two lines
    result = runner.invoke(app, args, env={"COLUMNS": "160"})
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "sphere charges (μC)" in text and "torque (N m)" in text
    assert f"Debye length {_debye_m(1e6, 5e3):.6g} m" in text  # 525.659 m, scipy's constants
    for voltages, expected in [
        ("1,2", "--voltages: the scenario has 3 craft, got 2 potentials"),
        ("1,2,x", "--voltages: 'x' is not a number"),
        ("1,2,nan", "--voltages: 'nan' is not a finite number"),
        ("1,,3", "--voltages: '' is not a number"),
    ]:
        result = runner.invoke(app, ["electrostatics", "keeping-storm", "--voltages", voltages])
        assert result.exit_code == EXIT_USER_ERROR, result.output
        assert expected in " ".join(result.output.split())
    result = runner.invoke(app, ["electrostatics", "keeping-storm"])
    assert result.exit_code == EXIT_USER_ERROR and "--voltages" in result.output


# --- bad keys through the CLI --------------------------------------------------------------------


def _storm_toml(tmp_path, name, edit):
    """keeping-storm's TOML with one table edited (a key set to None is removed), as a file."""
    data = _storm()
    edit(data)
    for key in [k for k, v in data.items() if v is None]:
        del data[key]
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(data))
    return path


BAD_FILES = {
    "actuation": (
        lambda d: d["actuation"].update(max_current_A=[5e-3, -1e-3, 5e-3]),
        "actuation.max_current_A[1]: Input should be greater than or equal to 0 (got -0.001)",
    ),
    "plasma": (
        lambda d: d["plasma"].update(electron_temperatur_eV=5e3),
        "plasma.electron_temperatur_eV: unknown key; did you mean 'electron_temperature_eV'",
    ),
    "craft": (
        lambda d: d.update(
            initial=None,
            craft=[
                {"position_m": [40.0, 0, 0], "spheres": [{"radius_m": 0.0}]},
                {"position_m": [0.0, 0, 0]},
                {"position_m": [-30.0, 0, 0]},
            ],
        ),
        "craft[0].spheres[0].radius_m",
    ),
}


@pytest.mark.parametrize("which", sorted(BAD_FILES))
def test_bad_actuation_files_exit_2_naming_the_key(runner, tmp_path, which):
    """`coulomb run FILE` with a bad [actuation], [plasma] or [[craft]] key: exit 2, one line
    naming the key, no results written."""
    edit, expected = BAD_FILES[which]
    path = _storm_toml(tmp_path, which, edit)
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(path), "--out", str(out)])
    assert result.exit_code == EXIT_USER_ERROR, result.output
    message = " ".join(result.output.split())
    assert message.startswith("error: ") and expected in message, message
    assert "Traceback" not in result.output and not out.exists()


def test_bad_sphere_key_console_script_one_line(tmp_path):
    """The real entry point (python -m coulomb_formation): one line on stderr, exit 2."""
    edit, expected = BAD_FILES["craft"]
    path = _storm_toml(tmp_path, "craft", edit)
    proc = subprocess.run(
        [sys.executable, "-m", "coulomb_formation", "run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == EXIT_USER_ERROR, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
