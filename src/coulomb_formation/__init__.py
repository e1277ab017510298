"""coulomb-formation: modelling, control and simulation of Coulomb spacecraft formations.

JAX is switched to float64 on import (every array in the package is double precision) without
importing JAX: through ``JAX_ENABLE_X64`` when JAX is not imported yet (JAX reads it on import),
through its config otherwise; so ``coulomb list`` and ``--help`` do not pay for JAX.

The public API (README, "Python API")::

    from coulomb_formation import load_scenario, simulate
    ds = simulate(load_scenario("paper", overrides=["duration_h=48"]))   # an xarray.Dataset

- scenarios: `load_scenario`, `validate_scenario`, `builtin_scenarios`, `Scenario`;
- one run: `simulate` (results as an xarray Dataset), `assemble` (the closed loop, initial state,
  output times, parameters and limits of a scenario: `Assembly`);
- campaigns: `run_campaign`, `open_campaign`; reports: `build_report`, `campaign_report`;
- controllers: `register_controller`, `ControlContext`, `available_controllers`;
- analysis: `equilibrium`, `scenario_modes`;
- tuning (docs/tuning.md): `TuningProblem` (the cost and its exact gradient over a controller's
  gains, a user's registered one included), `cost_and_grad`, `KeepingCost`, `run_tune`;
- errors: `CoulombError`, `UserError`, `ScenarioError`, `CampaignError`, `CampaignStalled`,
  `RunFault` (docs/errors.md).

The names are imported on first use, so ``import coulomb_formation`` costs almost nothing.
"""

import importlib
import os
import sys
from typing import Any

if "jax" in sys.modules:
    sys.modules["jax"].config.update("jax_enable_x64", True)
else:
    os.environ["JAX_ENABLE_X64"] = "1"  # read by JAX when it is imported

__version__ = "0.1.0"

#: Public name -> the module that defines it (imported on first use).
_PUBLIC = {
    "load_scenario": "coulomb_formation.scenario",
    "validate_scenario": "coulomb_formation.scenario",
    "builtin_scenarios": "coulomb_formation.scenario",
    "Scenario": "coulomb_formation.scenario",
    "ScenarioError": "coulomb_formation.scenario",
    "simulate": "coulomb_formation.simulation",
    "assemble": "coulomb_formation.simulation",
    "Assembly": "coulomb_formation.simulation",
    "run_campaign": "coulomb_formation.campaign",
    "open_campaign": "coulomb_formation.campaign",
    "build_report": "coulomb_formation.reporting.reproduce",
    "campaign_report": "coulomb_formation.reporting.campaign_report",
    "register_controller": "coulomb_formation.control",
    "ControlContext": "coulomb_formation.control",
    "available_controllers": "coulomb_formation.control",
    "equilibrium": "coulomb_formation.analysis.equilibrium",
    "scenario_modes": "coulomb_formation.analysis.linear",
    "TuningProblem": "coulomb_formation.tuning",
    "KeepingCost": "coulomb_formation.tuning",
    "cost_and_grad": "coulomb_formation.tuning",
    "run_tune": "coulomb_formation.tuning",
    "CoulombError": "coulomb_formation.errors",
    "UserError": "coulomb_formation.errors",
    "CampaignError": "coulomb_formation.errors",
    "CampaignStalled": "coulomb_formation.errors",
    "RunFault": "coulomb_formation.errors",
}

__all__ = ["__version__", *_PUBLIC]


def __getattr__(name: str) -> Any:
    if name not in _PUBLIC:
        raise AttributeError(f"module 'coulomb_formation' has no attribute {name!r}")
    value = getattr(importlib.import_module(_PUBLIC[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_PUBLIC})
