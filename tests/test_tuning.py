"""Gradient tuning (coulomb_formation.tuning): the fixed-grid integrator, the gradient of the
closed-loop cost against central differences, and a tune whose optimum is known in closed form."""

import json
import math
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pydantic
import pytest

from coulomb_formation.control import register_controller
from coulomb_formation.control.allocation import min_norm_products
from coulomb_formation.integrators.fixed import fixed_grid, fixed_grid_solve
from coulomb_formation.models.collinear import control_matrix, drift
from coulomb_formation.scenario import ScenarioError, load_scenario, validate_scenario
from coulomb_formation.simulation.assemble import assemble, output_times
from coulomb_formation.tuning.cost import KeepingCost, TuningError, TuningProblem
from coulomb_formation.tuning.grid import rk_solve, step_times
from coulomb_formation.tuning.optimise import tune, tuned_scenario, write_outputs


def test_rk_solve_matches_the_campaign_fixed_grid():
    """The flattened scan takes diffrax's Bosh3 steps on the same grid: same states."""
    sc = load_scenario("keeping", ["duration_h=1", "output_dt_s=300"])
    loop = assemble(sc).loop
    ts = output_times(3600.0, 300.0)
    segments = fixed_grid(ts, 600.0, 1.0, 17.0)
    x0 = jnp.asarray(sc.initial.as_list())
    ref = np.asarray(fixed_grid_solve(loop, x0, ts, segments, "bosh3"))
    ours = np.asarray(jax.jit(lambda x: rk_solve(loop, x, *step_times(ts, segments)))(x0))
    assert ref.shape == ours.shape == (len(ts), 8)
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-14)


# --- gradient against central differences, through the formation-keeping closed loop ----------

KEYS = ["c", "xi", "delta", "kappa_psi", "kappa_theta", "amplitude_off", "fade_exponent"]
#: three points of gain space: the defaults and two others (factors on the defaults), where the
#: grid is stable (xi/delta at most the default's: `TuningProblem.stiffness_ratio` <= 1)
POINTS = [
    [1.0] * 7,
    [1.3, 0.9, 1.2, 0.8, 1.15, 1.15, 0.75],
    [0.8, 1.1, 1.2, 1.3, 0.85, 0.9, 1.25],
]


@pytest.fixture(scope="module")
def keeping_problem():
    """2 h of `keeping` (reduced model; the start at 1 s steps, then 16.9 s) with every sample
    weighted from 1 h on, from a libration near amplitude_off (so that the fade is active and
    every gain matters): compiled once for the module."""
    sc = load_scenario(
        "keeping",
        [
            "duration_h=2",
            "output_dt_s=600",
            "campaign.dt_s=16.9",
            "campaign.start_s=600",
            "initial.theta=0.013",
            "initial.psi=0.02",
        ],
    )
    cost = KeepingCost(settle_h=1.0, ramp_h=0.5, late_h=0.5)
    return TuningProblem(sc, params=KEYS, cost=cost)


@pytest.mark.parametrize("point", range(3))
def test_gradient_matches_central_differences(keeping_problem, point):
    """dJ/dg by autodiff against (J(g + h) - J(g - h)) / 2h on the same grid, h = 1e-5 g
    (from a sweep over 1e-2 ... 1e-8: docs/tuning.md), to 1e-4 relative."""
    pb = keeping_problem
    g = pb.initial_gains * np.asarray(POINTS[point])
    assert float(pb.stiffness_ratio(jnp.asarray(g))) <= 1.0 + 1e-9
    value, grad = pb.cost_and_grad(g)
    assert math.isfinite(value) and np.all(np.isfinite(grad))
    h = 1e-5
    rows = []
    for k in range(len(g)):
        for s in (1.0, -1.0):
            gg = g.copy()
            gg[k] *= 1 + s * h
            rows.append(gg)
    costs = np.asarray(jax.vmap(pb._batch_cost)(jnp.asarray(np.array(rows)))).reshape(-1, 2)
    fd = (costs[:, 0] - costs[:, 1]) / (2 * h * g)
    np.testing.assert_allclose(grad, fd, rtol=1e-4)
    assert np.all(np.abs(grad * g) > 1e-6 * value)  # every gain matters over these 2 h


def test_unknown_key_and_missing_dispersions_are_clear_errors():
    sc = load_scenario("keeping", ["duration_h=1", "campaign.dt_s=17"])
    with pytest.raises(TuningError, match="params: 'disturbance_known' is not a continuous"):
        TuningProblem(sc, params=["disturbance_known"])
    with pytest.raises(TuningError, match=r"runs: 4 dispersed runs need a \[dispersions\]"):
        TuningProblem(sc, params=["c"], runs=4)


# --- a tune with a known optimum: a user's PD length law -----------------------------------------


class LengthPDGains(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")
    kp: float = pydantic.Field(default=1e-6, gt=0, description="1/s^2")
    kd: float = pydantic.Field(default=3e-3, gt=0, description="1/s")


@register_controller("test-length-pd", LengthPDGains, "PD on the lengths, drift cancelled")
def length_pd(t, x, ctx):
    """l'' = -kp e - kd e' exactly on the reduced model (drift cancelled, no limits)."""
    st = ctx.settings
    e = x[2:4] - ctx.target[2:]
    a = -st["kp"] * e - st["kd"] * x[6:8]
    v = jnp.concatenate([jnp.zeros(2), a - drift(x, ctx.params)[2:]])
    return min_norm_products(control_matrix(x, ctx.params), v)


def _pd_scenario(kd=3e-3):
    return validate_scenario(
        {
            "name": "pd",
            "duration_h": 12.0,
            "output_dt_s": 60.0,
            "initial": {"l12": 41.0},
            "controller": {"name": "test-length-pd", "kp": 1e-6, "kd": kd},
            "campaign": {"dt_s": 10.0, "start_s": 0.0},
        }
    )


def test_tune_finds_the_closed_form_optimum_of_a_user_law(tmp_path):
    """e'' + kd e' + kp e = 0 from e(0) = 1 m: int e^2 dt = (kd^2 + kp) / (2 kd kp), least at
    kd = sqrt(kp) (damping ratio 1/2). The tuner, through the user's registered law, finds it."""
    sc = _pd_scenario()
    cost = KeepingCost(
        theta_tol_rad=1e3,
        psi_tol_rad=1e3,
        length_tol_m=1.0,
        settle_h=0.0,
        ramp_h=1e-3,
        worst=0.0,
        late=0.0,
        effort=0.0,
    )
    pb = TuningProblem(sc, params=["kd"], cost=cost)
    lines = []
    result = tune([pb], iterations=20, progress=lambda it: lines.append(it))
    kd = result.final_gains["kd"]
    assert kd == pytest.approx(1e-3, rel=1e-3)
    duration = 12 * 3600.0
    closed_form = (kd**2 + 1e-6) / (2 * kd * 1e-6) / duration
    assert result.final_cost == pytest.approx(closed_form, rel=1e-3)
    assert result.final_cost < result.initial_cost
    assert [it.iteration for it in lines] == list(range(len(lines)))

    write_outputs(tmp_path, sc, result, {"models": ["collinear"]})
    tuned = tomllib.loads((tmp_path / "tuned.toml").read_text())
    assert tuned["controller"]["kd"] == pytest.approx(kd)
    assert validate_scenario(tuned).controller_settings().kd == pytest.approx(kd)
    info = json.loads((tmp_path / "tuning.json").read_text())
    assert info["final_gains"]["kd"] == pytest.approx(kd)
    assert len(info["history"]) == len(result.history)
    assert (tmp_path / "tuning.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tuned_scenario_rejects_a_gain_outside_the_settings_model():
    with pytest.raises(ScenarioError, match=r"controller.kd: Input should be greater than 0"):
        tuned_scenario(_pd_scenario(), {"kd": -1.0})
