"""Scenarios: the schema of a scenario file, where scenarios come from, and their error messages.

    >>> from coulomb_formation.scenario import load_scenario
    >>> sc = load_scenario("paper", overrides=["duration_h=48"])
    >>> sc.value("initial.l12")
    41.0

`schema` (the pydantic models and the rules across keys), `sources` (files, built-in names,
``--set`` overrides), `messages` (pydantic's errors as one line naming the key), `keys` (dotted
key paths, read and written by one helper).
"""

from coulomb_formation.scenario.keys import KeyPathError, get_key, set_key, split_key
from coulomb_formation.scenario.messages import ScenarioError, format_errors
from coulomb_formation.scenario.schema import (
    MAX_OUTPUT_SAMPLES,
    Actuation,
    Campaign,
    Controller,
    Craft,
    Dispersion,
    Formation,
    Limits,
    NormalDispersion,
    Orbit,
    Physics,
    Plasma,
    ReducedState,
    Scenario,
    Solver,
    Sphere,
    Target,
    UniformDispersion,
    contact_distances_m,
    craft_pair_distances,
    craft_spheres,
    pair_distances_of,
    sphere_radii_m,
    validate_scenario,
)
from coulomb_formation.scenario.sources import (
    ALTERNATIVE_KEYS,
    apply_overrides,
    builtin_scenarios,
    load_scenario,
    parse_override,
    read_scenario_data,
)

__all__ = [
    "ALTERNATIVE_KEYS",
    "MAX_OUTPUT_SAMPLES",
    "Actuation",
    "Campaign",
    "Controller",
    "Craft",
    "Dispersion",
    "Formation",
    "KeyPathError",
    "Limits",
    "NormalDispersion",
    "Orbit",
    "Physics",
    "Plasma",
    "ReducedState",
    "Scenario",
    "ScenarioError",
    "Solver",
    "Sphere",
    "Target",
    "UniformDispersion",
    "apply_overrides",
    "builtin_scenarios",
    "contact_distances_m",
    "craft_pair_distances",
    "craft_spheres",
    "format_errors",
    "get_key",
    "load_scenario",
    "pair_distances_of",
    "parse_override",
    "read_scenario_data",
    "set_key",
    "sphere_radii_m",
    "split_key",
    "validate_scenario",
]
