"""Monte Carlo campaigns (campaign/): sampling, batches, the zarr store, resume, dask, CLI.

Campaigns here are short (0.5 h, 5 min outputs, a few runs, batches of 4) and share one
compiled batch function per (scenario, batch size) through campaign.plan_for's cache.
"""

import os
import signal
import threading
import time
import tomllib

import numpy as np
import pytest
import xarray as xr
from campaign_support import BATCH, DISPERSIONS, RUNS, SEED, SHORT, assert_same_store

from coulomb_formation import campaign
from coulomb_formation.campaign import CampaignError, open_campaign, run_campaign, sample
from coulomb_formation.scenario import ScenarioError, load_scenario

MODEL_VARS = ["theta", "psi", "l12", "l23", "theta_dot", "psi_dot", "l12_dot", "l23_dot",
              "Q12", "Q13", "Q23", "F12", "F13", "F23", "realizable", "q1", "q2", "q3"]  # fmt: skip


@pytest.fixture(scope="session")
def scenario(campaign_scenario):
    return campaign_scenario


@pytest.fixture(scope="session")
def local_store(campaign_store):
    """The session's campaign (conftest.py): (zarr path, its Dataset)."""
    return campaign_store


@pytest.mark.slow
def test_sampling_is_a_pure_function_of_seed_and_run(scenario):
    whole = sample(scenario, SEED, np.arange(10))
    parts = [sample(scenario, SEED, np.arange(0, 3)), sample(scenario, SEED, np.arange(3, 10))]
    for key in whole:
        joined = np.concatenate([p[key] for p in parts])
        assert np.array_equal(whole[key].view(np.int64), joined.view(np.int64)), key
    other = sample(scenario, SEED + 1, np.arange(10))
    assert not np.any(other["initial.l12"] == whole["initial.l12"])
    # A key's stream does not depend on which other keys are dispersed.
    alone = load_scenario("paper", [*SHORT, "dispersions={}", DISPERSIONS[0]])
    assert np.array_equal(sample(alone, SEED, np.arange(10))["initial.l12"], whole["initial.l12"])


@pytest.mark.slow
def test_samples_follow_their_distributions(scenario):
    values = sample(scenario, 0, np.arange(4000))
    l12, theta = values["initial.l12"], values["initial.theta"]
    assert l12.min() >= 40.5 and l12.max() < 41.5
    assert abs(l12.mean() - 41.0) < 0.02  # std of the mean: 0.29 / sqrt(4000) = 0.005
    assert abs(theta.mean() - 0.1) < 0.001 and abs(theta.std() - 0.01) < 0.0005


@pytest.mark.slow
def test_store_has_runs_times_variables_and_dispersed_keys(local_store, scenario):
    _, ds = local_store
    assert ds.sizes["run"] == RUNS and ds.sizes["time"] == 7  # 0, 5, ..., 30 min
    assert list(ds["run"].values) == list(range(RUNS))
    for name in MODEL_VARS:
        assert ds[name].dims == ("run", "time"), name
    assert ds["theta"].attrs["units"] == "rad" and ds["Q12"].attrs["units"] == "C^2"
    for key in ("initial.l12", "initial.theta", "status", "failure_reason", "solver_steps",
                "integrator", "resolved", "error_estimate"):  # fmt: skip
        assert ds[key].dims == ("run",)
    # the paper's law on ETDRK4, every run within its guarantee (1e-6 rad / m): none re-solved
    assert set(ds["integrator"].values) == {"etdrk4"} and not ds["resolved"].values.any()
    assert np.all((ds["error_estimate"].values > 0) & (ds["error_estimate"].values <= 1))
    assert list(ds["batch_done"].values) == [1, 1, 1]  # 10 runs in batches of 4
    assert set(ds["status"].values) == {"ok"}
    assert np.all(ds["failure_reason"].values == "")
    assert ds.attrs["seed"] == SEED and ds.attrs["runs"] == RUNS
    assert ds.attrs["batch_size"] == BATCH and ds.attrs["integrator"] == "exponential"
    # The stored dispersed values are the samples, and the runs started from them.
    values = sample(scenario, SEED, np.arange(RUNS))
    np.testing.assert_array_equal(ds["initial.l12"].values, values["initial.l12"])
    np.testing.assert_array_equal(ds["l12"].values[:, 0], values["initial.l12"])
    np.testing.assert_array_equal(ds["theta"].values[:, 0], values["initial.theta"])
    assert np.all(np.isfinite(ds["theta"].values))
    # The lengths move towards the target (40 m, 30 m) under the paper's controller.
    assert np.all(np.abs(ds["l12"].values[:, -1] - 40.0) < np.abs(values["initial.l12"] - 40.0))


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["exponential", "fixed"])
def test_a_batch_equals_a_single_adaptive_run(tmp_path, local_store, scenario, integrator):
    """Run 3 of the campaign against `simulate` of the same scenario (adaptive Tsit5 1e-9),
    for the default ETDRK4 grid and the explicit fixed grid."""
    from coulomb_formation.simulation import simulate

    _, ds = local_store
    if integrator != "exponential":
        path = tmp_path / f"{integrator}.zarr"
        other = load_scenario("paper", SHORT + DISPERSIONS + [f"campaign.integrator={integrator}"])
        run_campaign(other, RUNS, path, seed=SEED, batch_size=BATCH)
        ds = open_campaign(path).load()
    l12, theta = float(ds["initial.l12"][3]), float(ds["initial.theta"][3])
    single = simulate(
        load_scenario("paper", SHORT + [f"initial.l12={l12!r}", f"initial.theta={theta!r}"])
    )
    # measured: 3.7e-9 rad, 5.5e-7 m (exponential); 1.5e-10 rad, 3e-8 m (fixed)
    angle_tol, length_tol = (1e-8, 1e-6) if integrator == "exponential" else (1e-9, 1e-7)
    for name, tol in (("theta", angle_tol), ("psi", angle_tol), ("l12", length_tol),
                      ("l23", length_tol)):  # fmt: skip
        # rad, m; the largest errors follow the first minutes' transient (2 s / 1 s steps
        # until 1 200 s, then 300 s / ~11 s steps).
        np.testing.assert_allclose(ds[name].values[3], single[name].values, rtol=0, atol=tol)


@pytest.mark.slow
def test_resume_after_a_crash_gives_the_uninterrupted_store(tmp_path, local_store, scenario):
    path = tmp_path / "crash.zarr"
    seen = []

    def crash_after_two(progress):
        seen.append(progress.batch)
        if len(seen) == 2:
            raise KeyboardInterrupt  # as a Ctrl-C between batches

    with pytest.raises(KeyboardInterrupt):
        run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH, on_batch=crash_after_two)
    partial = open_campaign(path).load()
    assert list(partial["batch_done"].values) == [1, 1, 0]
    assert list(partial["status"].values[8:]) == ["pending", "pending"]
    assert np.all(np.isnan(partial["theta"].values[8:]))
    with pytest.raises(CampaignError, match="--resume"):
        run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH)
    with pytest.raises(CampaignError, match="different seed"):
        run_campaign(scenario, RUNS, path, seed=SEED + 1, batch_size=BATCH, resume=True)
    resumed = []
    run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH, resume=True,
                 on_batch=lambda p: resumed.append(p.batch))  # fmt: skip
    assert resumed == [2]  # only the missing batch is computed
    assert_same_store(open_campaign(path).load(), local_store[1])


@pytest.mark.slow
def test_a_half_written_batch_is_recomputed(tmp_path, local_store, scenario):
    """A process killed between a batch's data and its done flag: resume rewrites that batch."""
    path = tmp_path / "killed.zarr"
    run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH)
    flag = xr.Dataset({"batch_done": ("batch", np.zeros(1, dtype="i1"))})
    flag.to_zarr(path, region={"batch": slice(1, 2)}, consolidated=False)
    garbage = xr.Dataset({"theta": (("run", "time"), np.full((4, 7), 9.0))})
    garbage.to_zarr(path, region={"run": slice(4, 8)}, consolidated=False)
    resumed = []
    run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH, resume=True,
                 on_batch=lambda p: resumed.append(p.batch))  # fmt: skip
    assert resumed == [1]
    assert_same_store(open_campaign(path).load(), local_store[1])


@pytest.mark.slow
def test_other_batch_size_same_samples_results_to_round_off(tmp_path, local_store, scenario):
    path = tmp_path / "b5.zarr"
    run_campaign(scenario, RUNS, path, seed=SEED, batch_size=5)
    other, ds = open_campaign(path).load(), local_store[1]
    for key in ("initial.l12", "initial.theta"):
        np.testing.assert_array_equal(other[key].values, ds[key].values)
    for name in ("theta", "psi", "l12", "l23"):
        diff = np.max(np.abs(other[name].values - ds[name].values))
        assert diff <= 1e-12, (name, diff)  # measured: 0 (docs/monte-carlo.md)


@pytest.mark.slow
def test_failing_runs_are_recorded_and_the_campaign_goes_on(tmp_path):
    sc = load_scenario(
        "paper", SHORT + ['dispersions."initial.l23"={dist="uniform",low=-30,high=31}']
    )
    path = tmp_path / "fail.zarr"
    run_campaign(sc, 8, path, seed=1, batch_size=BATCH)
    ds = open_campaign(path).load()
    bad = ds["initial.l23"].values <= 2.0  # at or inside the contact distance 2 R (R = 1 m)
    assert bad.any() and (~bad).any()
    assert list(ds["status"].values[bad]) == ["failed"] * int(bad.sum())
    assert all(r == "collision at t = 0 s" for r in ds["failure_reason"].values[bad])
    assert set(ds["status"].values[~bad]) == {"ok"}
    assert np.all(np.isfinite(ds["l23"].values[~bad]))
    assert np.all(np.isnan(ds["l23"].values[bad]))


def test_dispersions_must_be_numeric_model_values():
    with pytest.raises(ScenarioError, match=r"dispersions\.initial\.l99: no such key"):
        load_scenario("paper", ['dispersions."initial.l99"={dist="normal",mean=1,std=1}'])
    with pytest.raises(ScenarioError, match=r"dispersions\.solver\.rtol: cannot be dispersed"):
        load_scenario("paper", ['dispersions."solver.rtol"={dist="normal",mean=1,std=1}'])
    with pytest.raises(ScenarioError, match=r"dispersions\.controller\.name: cannot be dispersed"):
        load_scenario("paper", ['dispersions."controller.name"={dist="normal",mean=1,std=1}'])
    with pytest.raises(ScenarioError, match=r"dispersions\.controller\.c: not a number"):
        load_scenario("paper", ['dispersions."controller.c"={dist="normal",mean=1,std=1}'])
    with pytest.raises(ScenarioError, match="high must be greater than low"):
        load_scenario("paper", ['dispersions."initial.l12"={dist="uniform",low=2,high=1}'])


@pytest.mark.slow
def test_campaigns_refuse_craft_tables(tmp_path):
    from coulomb_formation.scenario import validate_scenario

    data = tomllib.loads(load_scenario("truth-open-loop").to_toml())
    data["craft"] = [{"position_m": [10.0, 0.0, 0.0]}, {"position_m": [-10.0, 0.0, 0.0]}]
    data["controller"] = {"name": "constant-charge", "charges_C": [0.0, 0.0]}
    data["dispersions"] = {"formation.mass_kg": {"dist": "uniform", "low": 90, "high": 110}}
    with pytest.raises(ScenarioError, match=r"craft: campaigns batch the truth model of three"):
        run_campaign(validate_scenario(data), 2, tmp_path / "cart.zarr")
    assert not (tmp_path / "cart.zarr").exists()


@pytest.mark.slow
def test_truth_model_campaign_equals_single_truth_runs(tmp_path):
    """The `keeping` scenario on the truth model, dispersed: the store holds the truth-model
    variables with a run axis, its runs come from the safe integrator (adaptive Dopri8, chosen by
    auto), and run 1 equals `simulate` of the same scenario (adaptive Tsit5 1e-8) to 1e-6 m."""
    from coulomb_formation.simulation import simulate

    short = ["formation.model=cartesian", "duration_h=0.5", "output_dt_s=300"]
    sc = load_scenario("keeping", short + DISPERSIONS)
    path = tmp_path / "truth.zarr"
    run_campaign(sc, 3, path, seed=SEED, batch_size=3)
    ds = open_campaign(path).load()
    assert ds["position"].dims == ("run", "time", "craft", "axis")
    assert ds["middle_offset"].dims == ("run", "time")
    assert list(ds.status.values) == ["ok"] * 3
    # auto: the safe integrator from the start (no fast pass, nothing re-solved)
    assert list(ds.integrator.values) == ["safe-dopri8"] * 3
    assert not ds.resolved.values.any()
    l12, theta = float(ds["initial.l12"][1]), float(ds["initial.theta"][1])
    single = simulate(
        load_scenario("keeping", short + [f"initial.l12={l12!r}", f"initial.theta={theta!r}"])
    )
    err = np.max(np.abs(ds["position"].values[1] - single["position"].values))
    assert err <= 1e-6, err  # m
    for name in ("theta", "psi", "l12", "l23"):
        np.testing.assert_allclose(ds[name].values[1], single[name].values, rtol=1e-6, atol=1e-9)
    for name in ("q1", "q2", "q3"):  # C; the law's boundary layer (3e-5 m/s) magnifies the
        # velocity differences: measured 9e-9 C of 4e-6 C
        np.testing.assert_allclose(ds[name].values[1], single[name].values, rtol=0, atol=3e-8)
    offset = np.max(np.abs(ds["middle_offset"].values[1] - single["middle_offset"].values))
    assert offset <= 1e-6, offset  # m, like the positions (measured 4.2e-7)


@pytest.mark.slow
def test_runs_the_fast_integrator_cannot_do_are_re_solved_and_labelled(tmp_path):
    """`keeping`'s law (charges at their limits, a moving reference) on ETDRK4, forced: its
    Jacobian leaves the frozen one, the step-doubling estimate exceeds the guarantee (1e-5 rad,
    1e-3 m) on every run, and each run is re-solved by adaptive Dopri8, stored ok and labelled;
    the stored runs equal `simulate` at rtol 1e-11 to the guarantee."""
    from coulomb_formation.simulation import simulate

    short = ["duration_h=1.5", "output_dt_s=600"]
    sc = load_scenario("keeping", [*short, "campaign.integrator=exponential", *DISPERSIONS])
    path = tmp_path / "flagged.zarr"
    run_campaign(sc, 2, path, seed=SEED, batch_size=2)
    ds = open_campaign(path).load()
    assert list(ds.status.values) == ["ok"] * 2
    assert list(ds.integrator.values) == ["safe-dopri8"] * 2 and ds.resolved.values.all()
    assert np.all(ds.error_estimate.values > 1)  # measured: ~430
    l12, theta = float(ds["initial.l12"][1]), float(ds["initial.theta"][1])
    single = simulate(load_scenario("keeping", short + [
        f"initial.l12={l12!r}", f"initial.theta={theta!r}", "solver.method=dopri8",
        "solver.rtol=1e-11", "solver.atol=1e-13"]))  # fmt: skip
    for name, tol in (("theta", 1e-5), ("psi", 1e-5), ("l12", 1e-3), ("l23", 1e-3)):
        assert np.max(np.abs(ds[name].values[1] - single[name].values)) <= tol, name


def test_campaign_integrator_key_is_validated():
    with pytest.raises(ScenarioError, match=r"campaign\.integrator"):
        load_scenario("paper", ["campaign.integrator=rk4"])
    with pytest.raises(ScenarioError, match=r"campaign\.error_length_m"):
        load_scenario("paper", ["campaign.error_length_m=-1"])


def test_auto_chooses_per_scenario():
    from coulomb_formation.campaign.plan import choose_integrator

    keeping = load_scenario("keeping")
    assert keeping.campaign.integrator == "auto"
    assert choose_integrator(load_scenario("paper")) == "exponential"
    assert choose_integrator(keeping) == "fixed"  # formation-keeping: charges, limits
    assert choose_integrator(load_scenario("keeping", ["formation.model=cartesian"])) == "safe"
    assert choose_integrator(load_scenario("paper", ["formation.model=cartesian"])) == "safe"
    assert choose_integrator(load_scenario("keeping", ["controller.sample_s=60"])) == "adaptive"


def test_safe_solver_scales_with_the_guarantee():
    from coulomb_formation.campaign.plan import SAFE_METHOD, safe_solver

    keeping, paper = safe_solver(load_scenario("keeping")), safe_solver(load_scenario("paper"))
    assert keeping.method == paper.method == SAFE_METHOD
    assert keeping.rtol == pytest.approx(1e-8) and keeping.atol <= 1e-2 * keeping.rtol
    assert paper.rtol == pytest.approx(1e-9)  # the paper's guarantee is 1e-6 rad, 1e-6 m
    tight = load_scenario("keeping", ["solver.rtol=1e-12", "solver.atol=1e-14"])
    assert safe_solver(tight).rtol == 1e-12 and safe_solver(tight).atol == 1e-14


def test_dispersed_model_parameters_reach_every_leaf():
    sc = load_scenario(
        "paper",
        [*SHORT, "dispersions={}",
         'dispersions."physics.debye_length_m"={dist="uniform",low=100,high=200}'],
    )  # fmt: skip
    plan, _ = campaign.plan_for(sc, 2)
    (targets,) = plan.targets
    assert len(targets) == 2  # the plant's params and the controller's copy


@pytest.mark.slow
def test_dask_cluster_store_equals_local_store(tmp_path, local_store, scenario):
    distributed = pytest.importorskip("distributed")
    path = tmp_path / "dask.zarr"
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:  # fmt: skip
        run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH, scheduler=client)
    assert_same_store(open_campaign(path).load(), local_store[1])


@pytest.mark.slow
def test_a_killed_dask_worker_loses_and_duplicates_no_runs(tmp_path, local_store, scenario):
    """Two worker processes; one is killed (SIGKILL) while it computes a batch. The scheduler
    gives its batch to a live worker; every batch is written once and the store equals the
    local one."""
    distributed = pytest.importorskip("distributed")
    path = tmp_path / "killed.zarr"
    written: list[int] = []
    killed: list[str] = []
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster, distributed.Client(cluster) as client:  # fmt: skip
        pids = client.run(os.getpid)

        def kill_a_busy_worker():
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline:
                busy = [w for w, keys in client.processing().items() if keys]
                if busy:
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    killed.append(busy[0])
                    return
                time.sleep(0.02)

        killer = threading.Thread(target=kill_a_busy_worker)
        killer.start()
        run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH, scheduler=client,
                     on_batch=lambda p: written.append(p.batch))  # fmt: skip
        killer.join()
    assert killed, "no worker was seen computing a batch"
    assert sorted(written) == [0, 1, 2]
    assert_same_store(open_campaign(path).load(), local_store[1])


@pytest.mark.slow
def test_compute_threads_do_not_change_the_store(tmp_path, local_store, scenario):
    """One compute thread or three (the fixture used one per CPU core): the same store."""
    for threads in (1, 3):
        path = tmp_path / f"threads{threads}.zarr"
        run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH, threads=threads)
        assert_same_store(open_campaign(path).load(), local_store[1])


@pytest.mark.slow
def test_worker_processes_store_equals_local_store(tmp_path, local_store, scenario):
    """Batches computed in two spawned processes give the same store, bit for bit."""
    path = tmp_path / "workers.zarr"
    run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH, workers=2)
    assert_same_store(open_campaign(path).load(), local_store[1])


@pytest.mark.slow
def test_cli_montecarlo_non_tty_is_quiet(tmp_path, runner, local_store, scenario):
    from coulomb_formation.cli import app

    toml = tmp_path / "mc.toml"
    toml.write_text(scenario.to_toml())
    out = tmp_path / "cli.zarr"
    args = ["montecarlo", str(toml), "--runs", str(RUNS), "--seed", str(SEED),
            "--batch-size", str(BATCH), "--out", str(out)]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert result.output.strip().splitlines() == [result.output.strip()]  # one line, no bar
    assert f"{RUNS} runs (0 failed)" in result.output
    assert_same_store(open_campaign(out).load(), local_store[1])
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "--resume" in again.output  # a user error (docs/errors.md)


@pytest.mark.slow
def test_campaign_report_tables_and_figures(campaign_report_run, local_store):
    from coulomb_formation.reporting.campaign_report import campaign_statistics

    _, ds = local_store
    out, result = campaign_report_run
    assert result.exit_code == 0, result.output
    for name in ("summary.md", "summary.csv", "runs.csv", "envelopes.png", "distributions.png",
                 "report.html"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    assert "Success rate" in (out / "summary.md").read_text()
    made = f"Store made by coulomb-formation {ds.attrs['coulomb_formation_version']}"
    assert made in (out / "summary.md").read_text()
    assert "store made by" in (out / "report.html").read_text()
    assert f"Integrators: etdrk4 {RUNS} (0 re-solved" in (out / "summary.md").read_text()
    assert f"integrators: etdrk4 {RUNS}, 0 re-solved" in " ".join(result.output.split())
    assert len((out / "runs.csv").read_text().splitlines()) == RUNS + 1
    # Success is judged on the maximum over the last 6 h (here the whole 0.5 h run, from the
    # initial errors of up to 1.5 m and 1 m on): it depends on the tolerance
    # (tests/test_campaign_out_of_box.py checks the window itself).
    _, per_run, strict = campaign_statistics(ds, length_tol_m=1e-3, angle_tol_rad=0.5)
    _, _, loose = campaign_statistics(ds, length_tol_m=2.0, angle_tol_rad=0.5)
    assert strict == 0.0
    assert loose == 1.0
    # Peak charge and potential: |q| from the store, V = q / (4 pi eps0 R) in vacuum (R = 1 m),
    # with 4 pi eps0 = 1/k_c of the scenario (the paper's 8.99e9, not CODATA's 8.98755e9)
    peak_q = np.nanmax(np.abs(np.stack([ds[f"q{i}"].values for i in (1, 2, 3)])), axis=(0, 2))
    np.testing.assert_allclose(per_run["peak_charge_C"], peak_q)
    np.testing.assert_allclose(per_run["peak_potential_V"], peak_q * 8.99e9, rtol=1e-12)
    # The settling time with loose tolerances is at or before the last sample.
    assert np.all(per_run["length_settling_time_s"] <= ds["time"].values[-1])


def test_histograms_of_equal_values_get_one_bin():
    """Every run's peak charge at the sphere limit (the truth-model `keeping` campaign): values
    equal to round-off, for which numpy cannot make 30 finite-sized bins."""
    from coulomb_formation.reporting.figures import histogram_bins

    limit = 8.901e-6 * (1 + np.array([0.0, 1e-16, -1e-16]))
    bins, span = histogram_bins(limit)
    assert bins == 1 and span[0] < limit.min() and span[1] > limit.max()
    np.histogram(limit, bins=bins, range=span)  # what failed before
    assert histogram_bins(np.array([1.0, 2.0])) == (30, None)
    assert histogram_bins(np.zeros(3)) == (1, (-0.5, 0.5))


def test_integrators_line_says_which_runs_were_not_checked():
    """The summary's integrator line: the safe integrator's runs (all of "safe"'s and the
    re-solved ones) carry their own label, and runs on the scenario's own [solver]
    (`campaign.integrator = "adaptive"`) are said to be unchecked against the guarantee."""
    import xarray as xr

    from coulomb_formation.campaign.plan import SAFE_LABEL
    from coulomb_formation.reporting.campaign_report import integrators_line

    def store(labels, resolved):
        n = len(labels)
        return xr.Dataset(
            {
                "status": ("run", np.array(["ok"] * (n - 1) + ["pending"], dtype=object)),
                "integrator": ("run", np.array(labels, dtype=object)),
                "resolved": ("run", np.array(resolved)),
            }
        )

    checked = integrators_line(store(["etdrk4", SAFE_LABEL, "etdrk4", ""], [0, 1, 0, 0]))
    resolved = "(1 re-solved: error estimate above the guarantee)."
    assert checked == f"Integrators: etdrk4 2, {SAFE_LABEL} 1 {resolved}"
    assert SAFE_LABEL != "adaptive-dopri8"
    mixed = integrators_line(store(["adaptive-dopri8", "adaptive-dopri8", "x"], [0, 0, 0]))
    assert mixed.endswith("2 on the scenario's [solver], not checked against the guarantee).")
