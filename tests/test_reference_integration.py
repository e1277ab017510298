"""The project's `coulomb run paper` against the independent SciPy reference, over 24 h.

The project side is the command line exactly as a user runs it (`coulomb run paper --out DIR`
through typer's CliRunner on `coulomb_formation.cli.app`, the session fixture `paper_run` of
tests/conftest.py), with the scenario's own settings and the project's default solver (nothing
overridden), read back from DIR/result.nc. The reference
side is tests/reference/scipy_collinear.py (NumPy/SciPy DOP853 at rtol 1e-12, atol 1e-14),
which imports nothing from the package and is accurate to ~1e-14 rad / 1e-11 m over the day
(its docstring's tolerance study), so every difference found here is the project's.

Tolerances: |theta|, |psi| <= 1e-6 rad and |l12|, |l23| <= 1e-5 m, at 24 h and at every output
sample; the charge products the run reports must be those the reference controller commands
at the run's own states.
"""

import tomllib

import numpy as np
import pytest
from reference.scipy_collinear import paper_smc_products, simulate_paper

DAY = 86400.0
ANGLE_TOL = 1e-6  # rad
LENGTH_TOL = 1e-5  # m
STATE_NAMES = ("theta", "psi", "l12", "l23", "theta_dot", "psi_dot", "l12_dot", "l23_dot")


@pytest.fixture(scope="module")
def cli_run(paper_run):
    """result.nc of the session's ``coulomb run paper --out DIR`` (tests/conftest.py)."""
    out, ds, _, _ = paper_run
    assert (out / "result.nc").is_file()
    return ds


@pytest.fixture(scope="module")
def reference(cli_run):
    t = np.asarray(cli_run["time"].values, dtype=float)
    t_ref, X = simulate_paper(duration_s=DAY, t_eval=t, disturbance_known=True)
    return t_ref, X


@pytest.mark.slow
def test_run_is_the_paper_scenario_for_a_day(cli_run):
    t = cli_run["time"].values
    assert t[0] == 0.0 and t[-1] == pytest.approx(DAY, abs=1e-9)
    assert np.all(np.diff(t) > 0)
    assert cli_run.attrs.get("scenario") == "paper"
    # What was run (the TOML stored with the result): the paper's numbers, nothing else.
    sc = tomllib.loads(cli_run.attrs["scenario_toml"])
    assert sc["orbit"]["mean_motion"] == 7.2921159e-5
    assert sc["physics"]["coulomb_constant"] == 8.99e9
    assert sc["physics"]["debye_length_m"] == float("inf")
    assert sc["formation"]["mass_kg"] == 100.0
    assert sc["controller"]["name"] == "paper-smc"
    assert sc["controller"]["disturbance_known"] is True


@pytest.mark.slow
def test_paper_run_matches_scipy_reference_at_24h(cli_run, reference):
    _, X = reference
    got = np.array([float(cli_run[name].values[-1]) for name in STATE_NAMES[:4]])
    diff = np.abs(got - X[-1, :4])
    solver = tomllib.loads(cli_run.attrs["scenario_toml"]).get("solver", "default")
    msg = f"project {got} vs reference {X[-1, :4]} (diff {diff}), solver {solver}"
    assert diff[0] <= ANGLE_TOL and diff[1] <= ANGLE_TOL, msg
    assert diff[2] <= LENGTH_TOL and diff[3] <= LENGTH_TOL, msg


@pytest.mark.slow
def test_paper_run_matches_scipy_reference_over_the_day(cli_run, reference):
    t, X = reference
    got = np.column_stack([cli_run[name].values for name in STATE_NAMES[:4]])
    diff = np.abs(got - X[:, :4])
    worst = diff.max(axis=0)
    where = t[diff.argmax(axis=0)]
    msg = f"worst |diff| {worst} at t = {where} s"
    assert worst[:2].max() <= ANGLE_TOL, msg
    assert worst[2:].max() <= LENGTH_TOL, msg


@pytest.mark.slow
def test_reported_products_are_the_controllers(cli_run):
    """Q12, Q13, Q23 in result.nc are the paper-smc products at the run's own saved states."""
    t = cli_run["time"].values
    x = np.column_stack([cli_run[name].values for name in STATE_NAMES])
    got = np.column_stack([cli_run[name].values for name in ("Q12", "Q13", "Q23")])
    idx = np.unique(np.r_[np.arange(0, len(t), 37), len(t) - 1])
    ref = np.array([paper_smc_products(t[i], x[i]) for i in idx])
    # Relative to the largest product at each sample: the law's demand is a difference of terms
    # (drift, gains, disturbance), so round-off shows up relative to the sample's products.
    rel = np.abs(got[idx] - ref).max(axis=1) / np.abs(ref).max(axis=1)
    worst_t = t[idx][rel.argmax()]
    assert rel.max() <= 1e-10, f"worst relative difference {rel.max():.2e} at t = {worst_t} s"
