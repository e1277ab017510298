"""Input errors (docs/errors.md): one line naming the key and the rule, exit code 2, nothing run.

Nothing here integrates: every case is refused before the solver starts.
"""

import subprocess
import sys

import pytest

from coulomb_formation.cli import app
from coulomb_formation.errors import EXIT_USER_ERROR, did_you_mean
from coulomb_formation.scenario import (
    ScenarioError,
    contact_distances_m,
    load_scenario,
    validate_scenario,
)

# (override, text the message must contain)
BAD_OVERRIDES = [
    ("orbit.mean_motoin=1e-5", "orbit.mean_motoin: unknown key; did you mean 'mean_motion'?"),
    ("disturbance.a11=3", "disturbance.a11: unknown key; did you mean 'a1'?"),
    ("nmae=x", "nmae: unknown key; did you mean 'name'?"),
    ("controller.xii=[1, 1, 1, 1]", "controller.xii: unknown key; did you mean 'xi'?"),
    ("controller.name=paper-sm", "controller.name: unknown controller 'paper-sm'; did you mean"),
    ("disturbance.kind=papr", "disturbance.kind: unknown disturbance kind 'papr'; did you mean"),
    ("solver.method=tsit", "solver.method: unknown value 'tsit'; did you mean 'tsit5'?"),
    ("formation.mass_kg=-5", "formation.mass_kg: Input should be greater than 0 (got -5)"),
    ("formation.mass_kg=0", "formation.mass_kg: Input should be greater than 0"),
    ("initial.l12=-1", "initial.l12: Input should be greater than 0"),
    ("target.l23=0", "target.l23: Input should be greater than 0"),
    ("duration_h=0", "duration_h: Input should be greater than 0"),
    ("duration_h=nan", "duration_h: Input should be a finite number (got nan)"),
    ("duration_h=inf", "duration_h: Input should be a finite number"),
    ("output_dt_s=-60", "output_dt_s: Input should be greater than 0"),
    ("physics.debye_length_m=-1", "physics.debye_length_m: Input should be greater than 0"),
    ("physics.debye_length_m=nan", "physics.debye_length_m"),
    ("initial.theta=nan", "initial.theta: Input should be a finite number"),
    ("duration_h=abc", "duration_h: Input should be a valid number (got 'abc')"),
    ('duration_h="2"', "duration_h: Input should be a valid number (got '2')"),
    ("duration_h=true", "duration_h: Input should be a valid number (got True)"),
    ("solver.max_steps=2e5", "solver.max_steps: Input should be a valid integer"),
    ("controller.disturbance_known=yes", "controller.disturbance_known: Input should be a valid"),
    ("controller.c=[1, 2]", "controller.c: give one value or four"),
    ("controller.xi=[1, 1, 1, nan]", "controller.xi: gains must be positive and finite"),
    ("output_dt_s=1e9", "output_dt_s: 1e+09 s is longer than the duration"),
    ("output_dt_s=1e-6", "output_dt_s: 1e-06 s gives 8.64e+10 samples"),
    ("limits.max_length_m=50", "initial.l12 + initial.l23: craft 1 and 3 at 72 m"),
    ("limits.min_distance_m=35", "initial.l23: craft 2 and 3 at 31 m: the distance must exceed"),
    ("initial.theta=1.56", "initial.theta: |1.56 rad| is not below limits.max_abs_theta_deg"),
    ("limits.max_abs_theta_deg=90", "limits.max_abs_theta_deg: Input should be less than 90"),
    ("orbit=5", "orbit: Input should be a valid dictionary"),
    ("duration_h.x=2", "duration_h is a value, not a table"),
    ("=3", "expected KEY=VALUE"),
    ("a..b=1", "expected KEY=VALUE"),
]


@pytest.mark.parametrize(("override", "expected"), BAD_OVERRIDES)
def test_bad_override_message(override, expected):
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper", [override])
    message = str(info.value)
    assert expected in message
    assert "\n" not in message


def test_all_errors_of_a_file_in_one_message():
    data = {"name": "x", "duration_h": -1, "orbit": {"mean_motoin": 1}, "formation": {"mass_kg": 0}}
    with pytest.raises(ScenarioError) as info:
        validate_scenario(data)
    message = str(info.value)
    for key in ("duration_h:", "orbit.mean_motoin:", "formation.mass_kg:"):
        assert key in message


def test_missing_required_keys():
    with pytest.raises(ScenarioError, match="duration_h: missing required key"):
        validate_scenario({"name": "x"})
    with pytest.raises(ScenarioError, match="disturbance.kind: missing required key"):
        validate_scenario({"name": "x", "duration_h": 1, "disturbance": {}})


def test_contact_distance_rule_uses_the_limits_floor():
    sc = load_scenario("paper", ["limits.min_distance_m=3"])
    assert contact_distances_m(sc) == {(1, 2): 3.0, (1, 3): 3.0, (2, 3): 3.0}
    with pytest.raises(ScenarioError, match=r"target.l12: craft 1 and 2 at 40 m"):
        load_scenario("paper", ["limits.min_distance_m=40"])


def test_cartesian_craft_must_not_overlap():
    data = {
        "name": "x",
        "duration_h": 1,
        "formation": {"model": "cartesian", "radius_m": 1.0},
        "craft": [{"position_m": [0, 0, 0]}, {"position_m": [1.5, 0, 0]}],
        "controller": {"name": "constant-charge", "charges_C": [0.0, 0.0]},
    }
    with pytest.raises(ScenarioError, match=r"craft\[0\].position_m \+ craft\[1\].position_m: "):
        validate_scenario(data)
    data["controller"]["charges_C"] = [0.0, 0.0, 0.0]
    data["craft"][1]["position_m"] = [5.0, 0, 0]
    with pytest.raises(ScenarioError, match="controller.charges_C: 2 craft need 2 charges"):
        validate_scenario(data)


def test_did_you_mean():
    assert did_you_mean("papr", ["paper", "none"]) == "; did you mean 'paper'?"
    assert did_you_mean("zzz", ["paper", "none"]) == ""


def test_files_and_names(tmp_path):
    with pytest.raises(ScenarioError, match="unknown scenario 'papr'; did you mean 'paper'"):
        load_scenario("papr")
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load_scenario(str(tmp_path / "sub" / "x"))
    with pytest.raises(ScenarioError, match="is not a file"):
        load_scenario(tmp_path)
    binary = tmp_path / "b.toml"
    binary.write_bytes(b"name = \xff\xfe\n")
    with pytest.raises(ScenarioError, match="not a UTF-8 text file"):
        load_scenario(binary)
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduration_h = 1\n[orbit\n')
    with pytest.raises(ScenarioError, match=r"bad.toml: invalid TOML: .*line 3"):
        load_scenario(bad)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["rnu"], "No such command 'rnu'. Did you mean 'run'?"),
        (["run", "--ot", "x"], "No such option: --ot"),
        (["show"], "Missing argument"),
        (["list", "extra"], "unexpected extra argument"),
        (["run", "papr"], "unknown scenario 'papr'; did you mean 'paper'?"),
        (["show", "papr"], "unknown scenario 'papr'"),
        (["run", "paper", "--set", "formation.mass_kg=0"], "formation.mass_kg"),
        (["run", "paper", "--set", "duration_h"], "expected KEY=VALUE"),
    ],
)
def test_cli_user_errors_exit_2(runner, tmp_path, args, expected):
    args = [*args, "--out", str(tmp_path / "o")] if args[0] == "run" and len(args) > 1 else args
    result = runner.invoke(app, args)
    assert result.exit_code == EXIT_USER_ERROR, result.output
    assert expected in " ".join(result.output.split())
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_console_script_one_line_no_traceback():
    """The real entry point (python -m): usage and scenario errors, one line each, exit 2."""
    for args in (["run", "--ot", "x"], ["run", "paper", "--set", "nmae=x"], ["rnu"]):
        proc = subprocess.run(
            [sys.executable, "-m", "coulomb_formation", *args],
            capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
        assert proc.stdout == ""
