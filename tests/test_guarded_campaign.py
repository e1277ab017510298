"""Campaigns store a run ``ok`` only with an error estimate within the scenario's guarantee, the
others re-solved (campaign/batch.py, docs/physics.md#error-estimates): every run stored ``ok``
matches a single adaptive run of the same initial state, for widely dispersed paper runs (large
pitch and yaw, lengths far from the target, lines tumbling in plane) on ETDRK4 and for the
formation-keeping law (charge limits, a moving reference) on the guarded fixed Bosh3 grid."""

import numpy as np
import pytest
from campaign_support import DISPERSIONS

from coulomb_formation.campaign import open_campaign, run_campaign
from coulomb_formation.scenario import load_scenario
from coulomb_formation.simulation import simulate

STATE = ("theta", "psi", "l12", "l23")
WIDE = {
    "theta": (-0.6, 0.6),
    "psi": (-1.5, 1.5),
    "l12": (20.0, 60.0),
    "l23": (20.0, 60.0),
    "theta_dot": (-2e-4, 2e-4),
    "psi_dot": (-3e-4, 3e-4),
    "l12_dot": (-0.02, 0.02),
    "l23_dot": (-0.02, 0.02),
}
WIDE_DISPERSIONS = [
    f'dispersions."initial.{k}"={{dist="uniform",low={lo},high={hi}}}'
    for k, (lo, hi) in WIDE.items()
]


def _check(name, base, ds, rtol, angle_tol, length_tol):
    """Every run stored ok equals `simulate` of its initial state (Dopri8 at ``rtol``) at every
    sample, to the guarantee; returns the worst differences (rad, m)."""
    keys = [k for k in ds.data_vars if k.startswith("initial.")]
    solver = ["solver.method=dopri8", f"solver.rtol={rtol:g}", "solver.atol=1e-14"]
    worst = [0.0, 0.0]
    ok = np.flatnonzero(ds["status"].values == "ok")
    assert ok.size
    for i in ok:
        initial = [f"{k}={float(ds[k][i])!r}" for k in keys]
        single = simulate(load_scenario(name, base + initial + solver), on_fault="return")
        assert single.attrs["status"] == "completed", (i, single.attrs["status"])
        for j, var in enumerate(STATE):
            d = float(np.max(np.abs(ds[var].values[i] - single[var].values)))
            worst[j // 2] = max(worst[j // 2], d)
            tol = angle_tol if j < 2 else length_tol
            assert d <= tol, (i, var, d, str(ds["integrator"].values[i]))
    return worst


@pytest.mark.slow
def test_widely_dispersed_paper_runs_are_stored_only_when_right(tmp_path):
    """12 paper runs of 6 h from wide dispersions: ETDRK4's frozen Jacobian does not hold for
    most of them, their estimates exceed 1e-6, they are re-solved, and every run stored ok
    (re-solved or not) is within 1e-6 rad / 1e-6 m of Dopri8 at rtol 1e-12 at every sample."""
    base = ["duration_h=6", "output_dt_s=600"]
    path = tmp_path / "wide.zarr"
    run_campaign(load_scenario("paper", base + WIDE_DISPERSIONS), 12, path, seed=3,
                 batch_size=12)  # fmt: skip
    ds = open_campaign(path).load()
    psi = ds["psi"].values
    assert np.any(np.nanmax(np.abs(psi), axis=1) > np.pi / 2), "no line tumbled in plane"
    labels = ds["integrator"].values
    assert set(labels) <= {"etdrk4", "safe-dopri8"}
    assert np.sum(labels == "safe-dopri8") >= 4 and np.all(ds.resolved == (labels != "etdrk4"))
    assert np.all(ds["error_estimate"].values[~ds.resolved.values] <= 1.0)
    _check("paper", base, ds, 1e-12, 1e-6, 1e-6)


@pytest.mark.slow
def test_keeping_runs_match_single_runs_to_the_guarantee(tmp_path):
    """formation-keeping on the reduced model (auto: the guarded Bosh3 grid), 6 h, the README's
    dispersions: every run within 1e-5 rad and 1e-3 m of `simulate` on Dopri8 at rtol 1e-11,
    charge-limit kinks included."""
    base = ["duration_h=6", "output_dt_s=600"]
    path = tmp_path / "keeping.zarr"
    run_campaign(load_scenario("keeping", base + DISPERSIONS), 4, path, seed=5, batch_size=4)
    ds = open_campaign(path).load()
    assert list(ds.status.values) == ["ok"] * 4
    assert set(ds["integrator"].values) <= {"bosh3", "safe-dopri8"}
    worst = _check("keeping", base, ds, 1e-11, 1e-5, 1e-3)
    assert worst[0] > 0  # the runs are compared
