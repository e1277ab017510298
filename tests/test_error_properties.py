"""Property and fuzz tests (docs/errors.md): whatever the input, a documented outcome.

- any scenario mapping either is refused with a one-line ScenarioError naming a key, or runs to
  completion, or stops with a RunFault of a documented kind -- never anything else;
- malformed TOML and ``--set`` values end in exit code 2 with one line naming the key (or the
  line of the file), never a traceback.

Runs share their compilation: the output grid, solver method and max_steps (compile-time
constants) are fixed, and the controller is one of two, so only values vary.
"""

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from coulomb_formation.cli import app
from coulomb_formation.errors import EXIT_USER_ERROR, RunFault
from coulomb_formation.faults import FaultKind
from coulomb_formation.scenario import Scenario, ScenarioError, load_scenario, validate_scenario
from coulomb_formation.simulation import simulate

DURATION_H, OUTPUT_DT_S = 0.1, 60.0
BASE = {
    "name": "prop",
    "duration_h": DURATION_H,
    "output_dt_s": OUTPUT_DT_S,
    "disturbance": {"kind": "none"},
    "solver": {"method": "tsit5", "max_steps": 20_000},
}
KINDS = {k.label for k in FaultKind} - {"completed"}

# finite values over many decades of both signs, plus the values that break rules
wild = st.one_of(
    st.floats(min_value=-1e3, max_value=1e3, allow_nan=False),
    st.floats(min_value=1e-14, max_value=1e-6),
    st.sampled_from([0.0, -1.0, math.nan, math.inf, -math.inf, 1e30]),
)
product = st.floats(min_value=-1e-9, max_value=1e-9)


@st.composite
def scenarios(draw):
    """Physical values for every key, and (half the time) one key given a wild value."""
    data = copy.deepcopy(BASE)
    data["initial"] = {
        "theta": draw(st.floats(-1.5, 1.5)),
        "psi": draw(st.floats(-3.2, 3.2)),
        "l12": draw(st.floats(3.0, 100.0)),
        "l23": draw(st.floats(3.0, 100.0)),
        "theta_dot": draw(st.floats(-1e-3, 1e-3)),
        "l12_dot": draw(st.floats(-0.1, 0.1)),
    }
    data["target"] = {"l12": 40.0, "l23": 30.0}
    data["formation"] = {
        "mass_kg": draw(st.floats(1.0, 1e3)),
        "radius_m": draw(st.floats(0.1, 1.4)),
    }
    data["physics"] = {"debye_length_m": draw(st.one_of(st.floats(10.0, 1e4), st.just(math.inf)))}
    data["limits"] = {
        "max_length_m": draw(st.floats(210.0, 1e4)),
        "max_abs_theta_deg": draw(st.floats(86.0, 89.9)),
    }
    data["solver"]["rtol"] = draw(st.sampled_from([1e-6, 1e-9]))
    if draw(st.booleans()):
        data["controller"] = {
            "name": "constant-product",
            "Q12": draw(product),
            "Q13": draw(product),
            "Q23": draw(product),
        }
    else:
        data["controller"] = {
            "name": "paper-smc",
            "c": draw(st.floats(1e-3, 0.1)),
            "xi": draw(st.floats(1e-4, 1e-2)),
            "delta": draw(st.floats(1e-3, 0.1)),
        }
    if draw(st.booleans()):  # break one key
        table = draw(st.sampled_from(["initial", "formation", "physics", "limits", "controller"]))
        key = draw(st.sampled_from(sorted(k for k in data[table] if k != "name")))
        data[table][key] = draw(wild)
    return data


@pytest.mark.slow
@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(scenarios())
def test_any_scenario_runs_or_fails_as_documented(data):
    try:
        sc = validate_scenario(data)
    except ScenarioError as exc:
        event("input error")
        message = str(exc)
        assert "\n" not in message
        assert message.split(":", 1)[0].split(".")[0] in Scenario.model_fields  # names a key
        return
    try:
        ds = simulate(sc)
    except RunFault as fault:
        event(f"fault: {fault.fault.kind}")
        assert fault.fault.kind in KINDS
        ds = fault.dataset
        assert ds.attrs["status"] == fault.fault.kind
        assert 0.0 <= fault.fault.time_s <= DURATION_H * 3600.0
        assert ds["time"].values[-1] == fault.fault.time_s
    else:
        event("completed")
        assert ds.attrs["status"] == "completed"
        assert ds["time"].values[-1] == DURATION_H * 3600.0
    t = ds["time"].values
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert np.isfinite(ds["l12"].values).all() and np.isfinite(ds["theta"].values).all()


# --- fuzz: malformed TOML files and --set values --------------------------------------------

PAPER_TOML = load_scenario("paper").to_toml()


@st.composite
def mangled_toml(draw):
    """The paper's TOML with a few characters deleted, inserted or replaced, or cut short."""
    text = PAPER_TOML
    for _ in range(draw(st.integers(1, 3))):
        if len(text) < 2:  # a cut to one character then a deletion would leave nothing to pick
            break
        i = draw(st.integers(0, len(text) - 1))
        action = draw(st.sampled_from(["delete", "insert", "cut"]))
        junk = draw(st.text(alphabet='[]="=.#\n\\{},x1-', min_size=1, max_size=3))
        if action == "delete":
            text = text[:i] + text[i + 1 :]
        elif action == "insert":
            text = text[:i] + junk + text[i:]
        else:
            text = text[: max(i, 1)]
    return text


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(mangled_toml())
def test_malformed_toml_is_a_one_line_input_error(runner, tmp_path, text):
    path = tmp_path / "fuzz.toml"
    path.write_text(text)
    result = runner.invoke(app, ["show", str(path)])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    if result.exit_code == 0:
        validate_scenario(__import__("tomllib").loads(result.output))  # still a valid scenario
        return
    assert result.exit_code == EXIT_USER_ERROR
    message = " ".join(result.output.split())
    assert message.startswith("error: ")
    assert "Traceback" not in result.output
    if "invalid TOML" in message:
        assert "line" in message


KEYS = [
    "duration_h",
    "output_dt_s",
    "orbit.mean_motion",
    "physics.debye_length_m",
    "formation.mass_kg",
    "formation.radius_m",
    "initial.l12",
    "initial.theta",
    "target.l23",
    "controller.c",
    "controller.name",
    "disturbance.kind",
    "solver.method",
    "solver.max_steps",
    "limits.max_length_m",
]
VALUES = st.one_of(
    st.sampled_from(["-1", "0", "nan", "inf", "-inf", "abc", "[1, 2]", "{x = 1}", '"3"', "true"]),
    st.sampled_from(["1e400", "[", "]", "=", "1.2.3", "'", '"', "[[1]]", "0x10", "1_0"]),
    st.text(alphabet="0123456789.-+eE[]{}\"'=, abcnai", max_size=8),
)


@pytest.mark.slow
@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.sampled_from(KEYS), VALUES)
def test_fuzzed_set_values_name_the_key(runner, tmp_path, key, value):
    override = f"{key}={value}"
    try:
        load_scenario("paper", [override])
    except ScenarioError as exc:
        event("input error")
        message = str(exc)
        assert "\n" not in message
        assert key in message or key.split(".")[0] in message, message
    else:
        return  # a valid value: nothing to refuse (and nothing to run here)
    result = runner.invoke(app, ["run", "paper", "--out", str(tmp_path / "o"), "--set", override])
    assert result.exit_code == EXIT_USER_ERROR, result.output
    assert " ".join(result.output.split()).startswith(f"error: {message[:40]}")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("key", KEYS)
def test_each_key_refuses_a_string(key):
    if key in ("controller.name", "disturbance.kind", "solver.method"):
        value = "zzz"  # strings there, but unknown names
    else:
        value = "abc"
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario("paper", [f"{key}={value}"])
