"""Run faults (docs/errors.md): the run stops at the fault, keeps its results, exit code 3.

The event cases share one compiled solve: the same open-loop law (constant-product), the same
output grid and solver settings, so only values differ between them (no recompilation).
"""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

from coulomb_formation.cli import app
from coulomb_formation.errors import EXIT_RUN_FAULT, EXIT_USER_ERROR, RunFault
from coulomb_formation.faults import FaultKind
from coulomb_formation.scenario import load_scenario
from coulomb_formation.simulation import assemble, output_times, simulate, solve

OPEN_LOOP = [
    "disturbance={kind='none'}",
    "initial.theta=0",
    "initial.psi=0",
    "duration_h=3",
]


def open_loop(products="", *extra):
    """The paper's formation (l12 = 41 m, l23 = 31 m) under fixed products, 3 h."""
    return load_scenario(
        "paper", [f"controller={{name='constant-product'{products}}}", *OPEN_LOOP, *extra]
    )


COLLIDE = (", Q12=-2e-11", "limits.min_distance_m=2")
ESCAPE = (", Q12=1e-9, Q13=1e-9, Q23=1e-9", "limits.max_length_m=100")
TIP_OVER = ("", "initial.theta=1.2", "initial.theta_dot=1e-3")


def fault_of(scenario, law=None) -> RunFault:
    with pytest.raises(RunFault) as info:
        simulate(scenario, law=law)
    return info.value


@pytest.mark.slow
def test_collision_stops_at_the_contact_distance():
    fault = fault_of(open_loop(*COLLIDE))
    ds = fault.dataset
    assert fault.fault.kind == "collision" and fault.fault.pair == "12"
    assert fault.fault.as_dict()["craft"] == [1, 2]
    # the run ends at the event, its sample included, on the contact distance (bisection root)
    assert ds["time"].values[-1] == pytest.approx(fault.fault.time_s, abs=0)
    assert float(ds["l12"][-1]) == pytest.approx(2.0, abs=1e-6)
    assert (ds["l12"].values[:-1] > 2.0).all()
    assert np.all(np.diff(ds["time"].values) > 0)
    assert np.allclose(np.diff(ds["time"].values[:-1]), 60.0)
    assert ds.attrs["status"] == "collision" and ds.attrs["fault_pair"] == "12"
    assert "collision of craft 1 and 2" in str(fault)


@pytest.mark.slow
def test_escape_and_singularity_stop_at_their_bounds():
    escape = fault_of(open_loop(*ESCAPE))
    ds = escape.dataset
    assert (escape.fault.kind, escape.fault.pair) == ("escape", "13")
    assert float(ds["l12"][-1] + ds["l23"][-1]) == pytest.approx(100.0, abs=1e-6)

    tip = fault_of(open_loop(*TIP_OVER))
    ds = tip.dataset
    assert tip.fault.kind == "singularity"
    assert np.degrees(float(ds["theta"][-1])) == pytest.approx(89.0, abs=1e-6)
    assert (np.abs(np.degrees(ds["theta"].values)) <= 89.0 + 1e-6).all()  # never beyond


@pytest.mark.slow
def test_same_case_without_the_bound_completes():
    ds = simulate(open_loop(", Q12=1e-9, Q13=1e-9, Q23=1e-9"))
    assert ds.attrs["status"] == "completed"
    assert ds["time"].values[-1] == 3 * 3600.0
    assert float(ds["l12"][-1] + ds["l23"][-1]) > 100.0  # the escape case went past its bound


@pytest.mark.slow
def test_solve_vmaps_with_a_status_per_run():
    """A batch (as in a Monte Carlo campaign): each run gets its own status and end time."""
    cases = [open_loop(*COLLIDE), open_loop(*ESCAPE), open_loop(", Q12=1e-12")]
    loops = [assemble(sc).loop for sc in cases]
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *loops)
    ts = jnp.asarray(output_times(3 * 3600.0, 60.0))
    x0 = jnp.asarray(cases[0].initial.as_list())
    cfg = cases[0].solver

    def one(loop):
        return solve(loop, x0, ts, cfg.method, cfg.rtol, cfg.atol, cfg.max_steps, cfg.min_step_s)

    out = eqx.filter_vmap(one)(batch)
    assert out.status.tolist() == [FaultKind.COLLISION, FaultKind.ESCAPE, FaultKind.COMPLETED]
    single = fault_of(cases[0])
    assert float(out.t_end[0]) == pytest.approx(single.fault.time_s, rel=1e-9)
    assert float(out.t_end[2]) == ts[-1]
    assert np.isnan(np.asarray(out.ys[0])[-1]).all()  # after the collision: no samples
    assert np.isfinite(np.asarray(out.ys[2])).all()


@pytest.mark.slow
def test_integrator_faults_keep_partial_results():
    fault = fault_of(open_loop(", Q12=1e-10", "solver.min_step_s=3000"))
    assert fault.fault.kind == "dt_min"
    assert "solver.min_step_s = 3000" in str(fault)
    assert fault.dataset["time"].size >= 1

    fault = fault_of(open_loop(", Q12=1e-10", "solver.max_steps=5"))
    assert fault.fault.kind == "max_steps"
    ds = fault.dataset
    assert 0 < ds["time"].values[-1] < 3 * 3600.0
    assert np.isfinite(ds["l12"].values).all()


@pytest.mark.slow
def test_nan_in_the_controller_is_nonfinite():
    sc = open_loop()

    def nan_beyond(t, x, ctx):  # NaN products once l12 passes 41.5 m
        return jnp.where(x[2] > 41.5, jnp.nan, 0.0) * jnp.ones(3)

    fault = fault_of(sc, law=nan_beyond)
    assert fault.fault.kind == "nonfinite"
    assert fault.fault.cause is None  # NaN products on the reduced model: no cause claimed
    ds = fault.dataset
    assert float(ds["l12"][-1]) == pytest.approx(41.5, abs=1e-3)
    assert np.isfinite(ds["l12"].values).all()
    assert ds["time"].size > 10


@pytest.mark.slow
def test_controller_exceptions():
    sc = open_loop()

    def branches_on_a_tracer(t, x, ctx):
        if x[2] > 3:  # Python control flow on a traced value: fails while JAX traces it
            return jnp.zeros(3)
        return jnp.ones(3)

    fault = fault_of(sc, law=branches_on_a_tracer)
    assert fault.fault.kind == "controller_error"
    assert "'branches_on_a_tracer' raised TracerBoolConversionError" in str(fault)
    assert fault.dataset["time"].values.tolist() == [0.0]  # the initial sample is kept
    assert float(fault.dataset["l12"][0]) == 41.0


@pytest.mark.slow
def test_exception_in_a_callback_keeps_the_results_before_it():
    sc = open_loop("", "duration_h=0.5", "output_dt_s=300")

    def host(l12):
        if l12 > 41.1:
            raise ValueError(f"cannot handle l12 = {l12:.3f} m")
        return np.zeros(3)

    def via_callback(t, x, ctx):
        out = jax.ShapeDtypeStruct((3,), jnp.float64)
        return jax.pure_callback(host, out, x[2], vmap_method="sequential")

    fault = fault_of(sc, law=via_callback)
    assert fault.fault.kind == "controller_error"
    assert "a callback raised ValueError: cannot handle l12" in str(fault)
    ds = fault.dataset
    assert 0 < ds["time"].values[-1] < 1800.0
    assert (ds["l12"].values <= 41.1).all()


@pytest.mark.slow
def test_cli_fault_writes_partial_results_exit_3(runner, tmp_path):
    out = tmp_path / "collide"
    products, limit = COLLIDE
    args = ["run", "paper", "--out", str(out), "--no-figures"]
    for item in (f"controller={{name='constant-product'{products}}}", *OPEN_LOOP, limit):
        args += ["--set", item]
    result = runner.invoke(app, args)
    assert result.exit_code == EXIT_RUN_FAULT, result.output
    assert "run stopped: collision of craft 1 and 2" in " ".join(result.output.split())
    ds = xr.load_dataset(out / "result.nc", engine="h5netcdf")
    info = json.loads((out / "summary.json").read_text())
    assert info["status"] == "collision"
    assert info["fault"]["kind"] == "collision"
    assert info["fault"]["craft"] == [1, 2]
    assert info["fault"]["time_s"] == pytest.approx(float(ds["time"][-1]), rel=1e-12)
    assert info["duration_s"] == pytest.approx(info["fault"]["time_s"])
    assert float(ds["l12"][-1]) == pytest.approx(2.0, abs=1e-6)
    assert ds.attrs["fault_kind"] == "collision"

    # the folder now holds results: a second run is refused before running, unless --force
    again = runner.invoke(app, args)
    assert again.exit_code == EXIT_USER_ERROR
    assert "already holds results" in again.output and "--force" in again.output
    forced = runner.invoke(app, [*args, "--force"])
    assert forced.exit_code == EXIT_RUN_FAULT


@pytest.mark.slow
def test_campaign_records_failed_runs_with_their_fault_and_goes_on(tmp_path):
    """Monte Carlo (adaptive integrator: the events of `solve`, vmapped): a collision fails its
    run with the kind and time, the other runs of the batch complete."""
    from coulomb_formation.campaign import open_campaign, run_campaign

    sc = open_loop(
        *COLLIDE,
        "campaign.integrator='adaptive'",
        'dispersions."controller.Q12"={dist="uniform", low=-3e-11, high=1e-10}',
    )
    run_campaign(sc, 4, tmp_path / "mc.zarr", seed=3, batch_size=4)
    ds = open_campaign(tmp_path / "mc.zarr").load()
    q12 = ds["controller.Q12"].values
    failed = ds["status"].values == "failed"
    assert failed.any() and (~failed).any(), q12
    assert (q12[failed] < 0).all()
    single = fault_of(open_loop(*COLLIDE))  # Q12 = -2e-11
    for reason in ds["failure_reason"].values[failed]:
        assert reason.startswith("collision at t = ")
        t = float(reason.split("t = ")[1].split(" s")[0])
        assert 0 < t < 3 * 3600.0
    assert set(ds["failure_reason"].values[~failed]) == {""}
    l12 = ds["l12"].values[failed]
    assert np.isnan(l12[:, -1]).all() and (np.nanmin(l12, axis=1) > 2.0).all()
    assert single.fault.kind == "collision"


CARTESIAN = {
    "name": "cartesian-collision",
    "duration_h": 0.5,
    "formation": {"model": "cartesian", "mass_kg": 100.0, "radius_m": 1.0, "gravity": "exact"},
    "craft": [
        {"position_m": [0.0, -8.0, 0.0]},
        {"position_m": [0.0, 8.0, 0.0]},
        {"position_m": [0.0, 0.0, 30.0]},
    ],
    "controller": {"name": "constant-charge", "charges_C": [1e-5, -1e-5, 0.0]},
}


@pytest.mark.slow
def test_open_loop_cartesian_collision():
    """Truth model, open loop: two craft of opposite charge fall together and touch."""
    from coulomb_formation.scenario import validate_scenario

    fault = fault_of(validate_scenario(CARTESIAN))
    ds = fault.dataset
    assert fault.fault.kind == "collision" and fault.fault.craft == (1, 2)
    r = ds["position"].values[-1]
    assert np.linalg.norm(r[0] - r[1]) == pytest.approx(2.0, abs=1e-6)  # R1 + R2
    gaps = np.linalg.norm(ds["position"].values[:, 0] - ds["position"].values[:, 1], axis=-1)
    assert (gaps[:-1] > 2.0).all() and ds["time"].values[-1] == fault.fault.time_s
    assert 0 < fault.fault.time_s < 1800.0
