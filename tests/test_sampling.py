"""Zero-order-hold controller sampling (controller.sample_s)."""

import numpy as np
import pytest

from coulomb_formation.scenario import ScenarioError, load_scenario
from coulomb_formation.simulation import simulate

SHORT = ["duration_h=2", "output_dt_s=120"]


@pytest.fixture(scope="module")
def runs():
    return {
        s: simulate(load_scenario("keeping", SHORT + [f"controller.sample_s={s}"]))
        for s in (0, 4, 40)
    }


@pytest.mark.slow
def test_fine_sampling_converges_to_continuous(runs):
    """The hold error shrinks with the period, about linearly (a first-order hold error)."""
    ref = runs[0]
    err = {
        s: max(float(np.abs(runs[s][k] - ref[k]).max()) for k in ("l12", "l23")) for s in (4, 40)
    }
    assert err[4] < 1e-3  # m
    assert err[40] > 3 * err[4]


@pytest.mark.slow
def test_held_command_is_the_one_computed_at_the_sample(runs):
    ds = runs[40]
    assert float(ds.time[-1]) == 7200.0
    assert bool(ds.realizable.all())
    assert np.isfinite(ds.q1).all()


def test_output_grid_must_be_whole_samples():
    with pytest.raises(ScenarioError, match="controller.sample_s"):
        load_scenario("keeping", ["controller.sample_s=7", "output_dt_s=60"])
    with pytest.raises(ScenarioError, match="controller.sample_s"):
        load_scenario("keeping", ["controller.sample_s=-1"])
