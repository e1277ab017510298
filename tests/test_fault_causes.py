"""Faults said by their cause (docs/errors.md, "Unrealizable charge products"): a products law on
the truth model whose products no real charges give stops with that cause and the way out, in
the CLI, summary.json and the reproduction report; other NaN faults keep the generic message.

The diagnosis (`faults.unrealizable_command`) is checked on a small stand-in loop with a known
answer; the paper's law on the truth model (the case a user hit) compiles a closed loop (slow).
"""

import json

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

from coulomb_formation.cli import app
from coulomb_formation.control.allocation import charges_from_products
from coulomb_formation.errors import EXIT_RUN_FAULT
from coulomb_formation.faults import (
    REALIZABLE_LAWS,
    UNREALIZABLE_PRODUCTS,
    FaultKind,
    FaultLimits,
    describe,
    unrealizable_command,
)

REMEDY = "use smc-realizable or formation-keeping"


class StandIn(eqx.Module):
    """A loop of one coordinate y (1,) whose products law is (y, 1, 1) C^2 (realizable iff
    y > 0) and whose field is y' = speed + q1 (q1 the charge realizing the products: NaN where
    they are not realizable); ``nan_below``: the law returns NaN products below it instead."""

    speed: float
    converts_products: bool = eqx.field(static=True, default=True)
    nan_below: float = -jnp.inf

    def law_value(self, t, y):
        u = jnp.stack([y[0], jnp.ones(()), jnp.ones(())])
        return jnp.where(y[0] < self.nan_below, jnp.nan, u)

    def __call__(self, t, y, args=None):
        return self.speed + charges_from_products(self.law_value(t, y))[:1]


def test_products_unrealizable_at_the_last_state():
    u = unrealizable_command(StandIn(0.0), 10.0, jnp.array([-2.0]), 1e-6)
    assert u is not None and u.tolist() == [-2.0, 1.0, 1.0]


def test_products_unrealizable_just_ahead_of_the_last_state():
    """Realizable at y = 1e-4 (finite field, -1e3 + 0.01), not 1e-6 s ahead (y < 0): found there."""
    u = unrealizable_command(StandIn(-1e3), 10.0, jnp.array([1e-4]), 1e-6)
    assert u is not None and u[0] < 0 and u[0] == pytest.approx(1e-4 - 1e-6 * (1e3 - 1e-2))


@pytest.mark.parametrize(
    "loop, y",
    [
        (StandIn(0.0), [1.0]),  # the field is finite everywhere it looks: not this cause
        (StandIn(0.0, nan_below=0.0), [-2.0]),  # NaN products are not unrealizable ones
        (StandIn(0.0, converts_products=False), [-2.0]),  # the reduced model flies any products
        (StandIn(0.0), [np.nan]),  # a NaN state: something else went wrong first
    ],
)
def test_other_nan_faults_get_no_cause(loop, y):
    assert unrealizable_command(loop, 0.0, jnp.array(y), 1e-6) is None


def test_message_gives_the_cause_and_the_way_out_in_display_units():
    u = np.array([-1.0e-8, -4.0e-9, -6.0e-9])  # C^2: -1e4, -4e3, -6e3 uC^2
    args = (FaultKind.NONFINITE, 0.0, np.array([41.0, 72.0, 31.0]), FaultLimits.unbounded())
    fault = describe(*args, unrealizable=u, controller="paper-smc")
    assert fault.kind == "nonfinite" and fault.cause == UNREALIZABLE_PRODUCTS
    assert fault.remedy == REALIZABLE_LAWS == REMEDY
    assert "(Q12, Q13, Q23) = (-1e+04, -4000, -6000) μC²" in fault.message
    assert "no real charges" in fault.message and "Q12 Q13 Q23 < 0" in fault.message
    assert "'paper-smc'" in fault.message and REMEDY in fault.message
    assert fault.as_dict()["products_C2"] == u.tolist()

    plain = describe(*args)
    assert plain.cause is None and "NaN or inf" in plain.message
    assert "cause" not in {k for k, v in plain.as_dict().items() if v is not None}


@pytest.mark.slow
def test_paper_law_on_the_truth_model_says_why(runner, tmp_path):
    """The issue's case: ``coulomb run paper --set formation.model=cartesian``; and the same run
    in the reproduction report, reported by its cause, not as a crash."""
    from coulomb_formation.reporting.reproduce import RunSpec, run_one

    overrides = ("formation.model='cartesian'", "duration_h=0.05")
    args = ["run", "paper", "--out", str(tmp_path / "run"), "--no-figures", "--no-html"]
    result = runner.invoke(app, [*args, *(a for o in overrides for a in ("--set", o))])
    assert result.exit_code == EXIT_RUN_FAULT, result.output
    said = " ".join(result.output.split())
    assert "no real charges" in said and REMEDY in said and "NaN or inf" not in said

    info = json.loads((tmp_path / "run" / "summary.json").read_text())
    fault = info["fault"]
    assert (info["status"], fault["cause"], fault["remedy"]) == (
        "nonfinite",
        UNREALIZABLE_PRODUCTS,
        REMEDY,
    )
    ds = xr.load_dataset(tmp_path / "run" / "result.nc", engine="h5netcdf")
    assert ds.attrs["fault_cause"] == UNREALIZABLE_PRODUCTS
    # the products named are the law's at the last sample, and no real charges give them
    last = [float(ds[k][-1]) for k in ("Q12", "Q13", "Q23")]
    assert fault["products_C2"] == pytest.approx(last, rel=1e-12)
    assert np.prod(last) < 0
    assert fault["time_s"] == 0.0  # the paper's law is unrealizable from its first step

    outcome = run_one(RunSpec("truth-paper", "paper, truth model", "paper", overrides))
    assert outcome.fault is not None and outcome.fault.cause == UNREALIZABLE_PRODUCTS
    assert outcome.error is not None
    assert outcome.error.startswith("not realizable") and REMEDY in outcome.error
    assert "RunFault" not in outcome.error and "failed" not in outcome.error
