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

from coulomb_formation.cli import app
from coulomb_formation.control import register_controller
from coulomb_formation.control.allocation import min_norm_products
from coulomb_formation.control.formation_keeping import (
    FLOOR_SMOOTHING,
    FormationKeepingSettings,
    size_exponent,
)
from coulomb_formation.integrators.fixed import fixed_grid, fixed_grid_solve
from coulomb_formation.models.collinear import control_matrix, drift
from coulomb_formation.scenario import ScenarioError, load_scenario, validate_scenario
from coulomb_formation.simulation.assemble import assemble, output_times
from coulomb_formation.tuning.cost import BOUND_OFFSET, KeepingCost, TuningError, TuningProblem
from coulomb_formation.tuning.grid import rk_solve, step_times
from coulomb_formation.tuning.optimise import _Objective, tune, tuned_scenario, write_outputs
from coulomb_formation.tuning.search import search


@pytest.mark.slow
def test_rk_solve_matches_the_campaign_fixed_grid():
    """The flattened scan takes diffrax's Bosh3 steps on the same grid: same states. (The
    reference is jitted as the campaign's batch jits it: one compilation, not one per op.)"""
    sc = load_scenario("keeping", ["duration_h=1", "output_dt_s=300"])
    loop = assemble(sc).loop
    ts = output_times(3600.0, 300.0)
    segments = fixed_grid(ts, 600.0, 1.0, 17.0)
    x0 = jnp.asarray(sc.initial.as_list())
    # (states, estimate)
    ref = np.asarray(jax.jit(lambda x: fixed_grid_solve(loop, x, ts, segments, "bosh3")[0])(x0))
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


@pytest.mark.slow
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
    # the values of the compiled cost-and-gradient program (no second compilation)
    costs = np.array([pb.cost_and_grad(row)[0] for row in rows]).reshape(-1, 2)
    fd = (costs[:, 0] - costs[:, 1]) / (2 * h * g)
    np.testing.assert_allclose(grad, fd, rtol=1e-4)
    assert np.all(np.abs(grad * g) > 1e-6 * value)  # every gain matters over these 2 h


@pytest.mark.slow
def test_unknown_key_and_missing_dispersions_are_clear_errors():
    sc = load_scenario("keeping", ["duration_h=1", "campaign.dt_s=17", "dispersions={}"])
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


#: The PD tests' cost: (1 / T) int e12^2 dt from t = 0 (the angles and the other terms off).
PD_COST = KeepingCost(
    kind="squared",
    theta_tol_rad=1e3,
    psi_tol_rad=1e3,
    length_tol_m=1.0,
    settle_h=0.0,
    ramp_h=1e-3,
    worst=0.0,
    late=0.0,
    effort=0.0,
)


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


@pytest.fixture(scope="module")
def pd_problem():
    """The PD scenario's problem in kd under `PD_COST`, compiled once for the two tunes below."""
    return TuningProblem(_pd_scenario(), params=["kd"], cost=PD_COST)


@pytest.mark.slow
def test_tune_finds_the_closed_form_optimum_of_a_user_law(tmp_path, pd_problem):
    """e'' + kd e' + kp e = 0 from e(0) = 1 m: int e^2 dt = (kd^2 + kp) / (2 kd kp), least at
    kd = sqrt(kp) (damping ratio 1/2). The tuner, through the user's registered law, finds it."""
    sc, pb = _pd_scenario(), pd_problem
    assert pb.scenario == sc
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
    assert info["provenance"]["version"] and info["provenance"]["created_utc"]
    assert (tmp_path / "tuning.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_public_cost_and_grad_of_a_user_law_is_the_closed_form_derivative():
    """`coulomb_formation.cost_and_grad` through the user's registered PD law: J = int e^2 dt / T
    = (kd^2 + kp) / (2 kd kp T), dJ/dkd = (1 / kp - 1 / kd^2) / (2 T), at kd = 3e-3."""
    import coulomb_formation

    value, grads = coulomb_formation.cost_and_grad(_pd_scenario(), ["kd"], cost=PD_COST)
    kd, kp, duration = 3e-3, 1e-6, 12 * 3600.0
    assert value == pytest.approx((kd**2 + kp) / (2 * kd * kp) / duration, rel=1e-3)
    assert grads["kd"] == pytest.approx((1 / kp - 1 / kd**2) / (2 * duration), rel=1e-3)


@pytest.mark.slow
def test_search_then_lbfgs_find_the_closed_form_optimum_from_far(pd_problem):
    """The search stage (`search.search`, vmapped populations) moves kd from 3x its optimum
    sqrt(kp) = 1e-3 to within 10 %, and L-BFGS from its best set to 1e-3 relative: the two
    stages of `run_tune`."""
    pb = pd_problem
    found = search([pb], generations=10, population=8, seed=1)
    duration = 12 * 3600.0
    optimum = (1e-6 + 1e-6) / (2 * 1e-3 * 1e-6) / duration  # (kd^2 + kp) / (2 kd kp T), kd = 1e-3
    assert found.gains["kd"] == pytest.approx(1e-3, rel=0.1)
    assert optimum <= found.cost <= 1.01 * optimum < found.start_cost
    assert [g.generation for g in found.history] == list(range(10))
    best = [g.best_so_far for g in found.history]
    assert best == sorted(best, reverse=True)
    result = tune([pb], iterations=20, z0=found.z)
    assert result.final_gains["kd"] == pytest.approx(1e-3, rel=1e-3)


def test_default_params_start_a_two_sided_setting_on_its_bound_inside():
    """modulation_floor = 0 in [0, 1]: the default params take it, 1 % of its range inside;
    a one-sided setting keeps its value."""
    pb = TuningProblem(load_scenario("keeping", ["duration_h=1", "campaign.dt_s=17"]))
    assert "modulation_floor" in pb.keys and "kappa_theta" in pb.keys
    gains = pb.gains_dict(pb.initial_gains)
    assert gains["modulation_floor"] == BOUND_OFFSET == 0.01
    assert gains["kappa_theta"] == 0.3


def test_cost_settings_are_checked():
    for bad, message in [
        ({"kind": "cubic"}, "cost.kind: one of hinge, squared"),
        ({"margin": 1.5}, "cost.margin"),
        ({"sharpness": 0.0}, "cost.sharpness"),
    ]:
        with pytest.raises(TuningError, match=message):
            KeepingCost(**bad)
    assert KeepingCost().late_weight() == 1.0 and KeepingCost(kind="squared").late_weight() == 10


def test_tuned_scenario_rejects_a_gain_outside_the_settings_model():
    with pytest.raises(ScenarioError, match=r"controller.kd: Input should be greater than 0"):
        tuned_scenario(_pd_scenario(), {"kd": -1.0})


# --- the command line -----------------------------------------------------------------------------


@register_controller("test-length-charges", LengthPDGains, "charges from length errors", "charges")
def length_charges(t, x, ctx):
    """Charges (C) q1 = q3 = Q, q2 = -Q / 2, Q = 1e-6 tanh(kp 1e6 e12 + kd 1e3 e12'): real
    charges (realizable by construction), cheap to differentiate; physics beside the point."""
    st = ctx.settings
    e, e_dot = x[2] - ctx.target[2], x[6]
    q = 1e-6 * jnp.tanh(st["kp"] * 1e6 * e + st["kd"] * 1e3 * e_dot)
    return jnp.stack([q, -q / 2, q])


def _pd_toml(tmp_path):
    """The PD scenario with a charges law (the default cost weighs the charge effort, which is
    NaN where a products law's products are not realizable), 2 h."""
    data = tomllib.loads(_pd_scenario().to_toml())
    data["controller"]["name"] = "test-length-charges"
    data["duration_h"] = 2.0
    path = tmp_path / "pd.toml"
    path.write_text(validate_scenario(data).to_toml())
    return path


@pytest.mark.slow
def test_cli_tune_writes_a_scenario_that_loads(tmp_path, runner):
    """``coulomb tune FILE --out DIR`` on a user's registered law (reduced model only): the
    three outputs, written atomically (no temporary file left), a tuned.toml that
    `load_scenario` accepts with the tuned gain, and an existing folder refused without --force."""
    out = tmp_path / "tuned"
    args = ["tune", str(_pd_toml(tmp_path)), "--out", str(out), "--params", "kd"]
    args += ["--models", "collinear", "--iterations", "2"]
    args += ["--generations", "2", "--population", "4"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "iter   0  cost" in result.output and "tuned scenario in" in result.output
    assert sorted(p.name for p in out.iterdir()) == ["tuned.toml", "tuning.json", "tuning.png"]
    info = json.loads((out / "tuning.json").read_text())
    kd = info["final_gains"]["kd"]
    assert info["final_cost"] <= info["initial_cost"] and info["initial_gains"]["kd"] == 3e-3
    assert info["models"] == ["collinear"] and len(info["history"]) >= 2
    assert len(info["search"]["generations"]) == 2 and "search  1  best" in result.output
    tuned = load_scenario(str(out / "tuned.toml"))
    assert tuned.controller_settings().kd == pytest.approx(kd, rel=1e-12)
    assert tuned.controller_settings().kp == pytest.approx(1e-6, rel=1e-12)
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "already holds results" in again.output


@pytest.mark.slow
def test_cli_tune_bad_input_is_one_line_naming_the_key(tmp_path, runner):
    pd = str(_pd_toml(tmp_path))
    cases = [
        (["--params", "kd,kq"], "params: 'kq' is not a continuous setting"),
        (["--models", "collinear,hill"], "models: 'hill' is not one of"),
        (["--set", "controller.kd=-1"], "controller.kd"),
    ]
    for extra, message in cases:
        result = runner.invoke(app, ["tune", pd, "--out", str(tmp_path / "o"), *extra])
        assert result.exit_code == 2, result.output
        assert message in result.output and "Traceback" not in result.output
        assert not (tmp_path / "o").exists()


# --- the modulation floor of formation-keeping ----------------------------------------------------


def test_modulation_floor_zero_is_the_law_without_it():
    """modulation_floor = 0 (the default) gives phi = kappa_psi psi + kappa_theta F(A) sigma,
    F = A^n / (A^n + A_off^n), sigma = theta theta' / (W A^2), bit for bit (docs/formation-
    keeping.md: existing results do not move)."""
    st = FormationKeepingSettings().model_dump()
    assert st["modulation_floor"] == 0.0
    w = 7.2921159e-5
    rng = np.random.default_rng(3)
    for _ in range(20):
        th, ps = rng.normal(0, 0.02, 2)
        thd = rng.normal(0, 0.02) * 2 * w
        x = jnp.array([th, ps, 40.0, 30.0, thd, 0.0, 0.0, 0.0])
        a2 = th**2 + (thd / (2 * w)) ** 2
        n = st["fade_exponent"]
        law = st["kappa_psi"] * ps + st["kappa_theta"] * (
            th * thd / w * a2 ** (n / 2 - 1) / (a2 ** (n / 2) + st["amplitude_off"] ** n)
        )
        assert float(size_exponent(x, st, w)) == float(law)


@pytest.mark.slow
def test_modulation_floor_is_the_least_modulation_depth():
    """Over one libration cycle theta = A cos u, theta' = -2 W A sin u (sigma = -sin 2u), the
    peak of phi is kappa_theta (F + f (1 - F)): kappa_theta f far below A_off, kappa_theta
    above."""
    w = 7.2921159e-5
    st = FormationKeepingSettings(modulation_floor=0.05, kappa_psi=0.0).model_dump()
    u = np.linspace(0, np.pi, 2001)
    phi = jax.vmap(lambda x: size_exponent(x, st, w))
    for amp in (1e-4, 3e-3, 0.012, 0.05):
        xs = np.zeros((u.size, 8))
        xs[:, 0], xs[:, 4] = amp * np.cos(u), -2 * w * amp * np.sin(u)
        f = amp**16 / (amp**16 + 0.012**16)
        smooth = amp**2 / (amp**2 + (FLOOR_SMOOTHING * 0.012) ** 2)  # 0.986 at 1e-4 rad
        peak = float(np.max(np.asarray(phi(jnp.asarray(xs)))))
        assert peak == pytest.approx(0.3 * (f + 0.05 * (1 - f) * smooth), rel=1e-5)


@pytest.mark.slow
def test_bounded_gain_variables_stay_inside_and_have_the_right_slope():
    """The optimiser's variables: log gains above a lower bound, the logistic between two
    (modulation_floor in [0, 1]); dg/dz against central differences."""
    fake = type("P", (), {})()
    fake.keys = ["kappa_theta", "modulation_floor"]
    fake.initial_gains = np.array([0.3, 0.05])
    fake.lower, fake.upper = np.array([0.0, 0.0]), np.array([np.inf, 1.0])
    obj = _Objective([fake])
    np.testing.assert_allclose(obj.gains(np.zeros(2)), [0.3, 0.05], rtol=1e-15)
    for z in ([-200.0, -200.0], [3.0, -7.0], [200.0, 200.0]):
        g = obj.gains(np.array(z))
        assert 0 <= g[1] <= 1 and g[0] >= 0
    z = np.array([3.0, -7.0])
    h = 1e-6
    fd = (obj.gains(z + h) - obj.gains(z - h)) / (2 * h)
    np.testing.assert_allclose(obj.dgains_dz(obj.gains(z)), fd, rtol=1e-7)
    with pytest.raises(TuningError, match="'modulation_floor' starts at 0, on a bound"):
        TuningProblem(
            load_scenario("keeping", ["duration_h=1", "campaign.dt_s=17"]),
            params=["modulation_floor"],
        )
