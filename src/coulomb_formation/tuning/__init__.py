"""Controller tuning by gradient through the closed loop (docs/tuning.md).

>>> from coulomb_formation import load_scenario
>>> from coulomb_formation.tuning import TuningProblem, tune
>>> pb = TuningProblem(load_scenario("keeping"), params=["kappa_theta", "amplitude_off"])
>>> value, grad = pb.cost_and_grad(pb.initial_gains)     # J and dJ/dgains, compiled once
>>> result = tune([pb], iterations=10)                   # L-BFGS (what `coulomb tune` runs)
"""

from coulomb_formation.tuning.cost import (
    KeepingCost,
    TuningError,
    TuningProblem,
    cost_and_grad,
    tunable_keys,
)
from coulomb_formation.tuning.optimise import TuneResult, tune, tuned_scenario, write_outputs
from coulomb_formation.tuning.run import cli_tune, problems_for, run_tune

__all__ = [
    "KeepingCost",
    "TuneResult",
    "TuningError",
    "TuningProblem",
    "cli_tune",
    "cost_and_grad",
    "problems_for",
    "run_tune",
    "tunable_keys",
    "tune",
    "tuned_scenario",
    "write_outputs",
]
