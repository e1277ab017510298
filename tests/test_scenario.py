"""Scenario schema, built-in scenarios and overrides."""

import math

import pytest

from coulomb_formation.scenario import (
    ScenarioError,
    apply_overrides,
    builtin_scenarios,
    load_scenario,
    parse_override,
)


def test_builtin_paper_values():
    sc = load_scenario("paper")
    assert sc.orbit.mean_motion == 7.2921159e-5
    assert sc.physics.coulomb_constant == 8.99e9
    assert math.isinf(sc.physics.debye_length_m)
    assert sc.formation.mass_kg == 100.0
    assert sc.initial.as_list() == [0.1, 0.1, 41.0, 31.0, 0, 0, 0, 0]
    assert sc.target.as_list() == [0.0, 0.0, 40.0, 30.0]
    gains = sc.controller_settings()
    assert gains.xi == [0.002, 0.002, 0.001, 0.001]
    assert gains.disturbance_known is True
    assert sc.disturbance.kind == "paper"
    assert (sc.disturbance.a1, sc.disturbance.a2) == (1.76e-6, 2.33e-6)
    assert sc.duration_h == 24.0 and sc.output_dt_s == 60.0


def test_printed_omega_variant_differs_only_in_mean_motion():
    a = load_scenario("paper").model_dump()
    b = load_scenario("paper-printed-omega").model_dump()
    assert b["orbit"]["mean_motion"] == 2.661699e-6
    for key in ("physics", "formation", "initial", "target", "controller", "disturbance"):
        assert a[key] == b[key], key


def test_builtins_listed():
    names = builtin_scenarios()
    assert {"paper", "paper-printed-omega"} <= set(names)
    assert all(names.values())


def test_override_values_are_toml():
    assert parse_override("duration_h=48") == ("duration_h", 48)
    assert parse_override("controller.disturbance_known=false") == (
        "controller.disturbance_known",
        False,
    )
    assert parse_override("physics.debye_length_m=inf")[1] == math.inf
    assert parse_override("controller.name=paper-smc")[1] == "paper-smc"
    assert parse_override("controller.xi=[1e-3, 1e-3, 1e-3, 1e-3]")[1] == [1e-3] * 4
    with pytest.raises(ScenarioError, match="KEY=VALUE"):
        parse_override("duration_h")


def test_override_into_value_is_an_error():
    with pytest.raises(ScenarioError, match="duration_h"):
        apply_overrides({"duration_h": 1.0}, ["duration_h.x=2"])


def test_unknown_builtin_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="unknown scenario 'papr'"):
        load_scenario("papr")
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nope.toml")


def test_invalid_toml_reports_line(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\nduration_h = = 3\n')
    with pytest.raises(ScenarioError, match="line 2"):
        load_scenario(path)
