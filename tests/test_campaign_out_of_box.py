"""Campaigns out of the box (issue 15): the built-in `paper` and `keeping` scenarios carry the
README's dispersions, the command says how to give some to a scenario without, the progress
line says when the batch program compiles, and campaign-report judges success as the
reproduction report does (the maximum over the final 6 h), draws distributions that say what
they show, refuses to overwrite a report and writes a store xarray opens without a warning."""

import io
import re
import shlex
import tomllib
import warnings

import numpy as np
import pytest
import xarray as xr
from campaign_support import DISPERSIONS, RUNS, SHORT
from rich.console import Console
from test_progress import Clock

from coulomb_formation.cli import app
from coulomb_formation.scenario import ScenarioError, load_scenario
from coulomb_formation.scenario.sources import apply_overrides

README_DISPERSIONS = apply_overrides({}, DISPERSIONS)["dispersions"]


@pytest.mark.parametrize("name", ["paper", "keeping"])
def test_builtin_campaign_scenarios_carry_the_readme_dispersions(runner, name):
    sc = load_scenario(name)
    got = {k: v.model_dump() for k, v in sc.dispersions.items()}
    assert got == README_DISPERSIONS
    # `coulomb show` prints them, and what it prints loads back to the same scenario
    shown = runner.invoke(app, ["show", name])
    assert shown.exit_code == 0, shown.output
    assert '[dispersions."initial.l12"]' in shown.output
    assert tomllib.loads(shown.output)["dispersions"] == README_DISPERSIONS
    # --set dispersions={} clears them (the nominal scenario without a campaign)
    assert load_scenario(name, ["dispersions={}"]).dispersions == {}


@pytest.mark.parametrize("name", ["paper", "keeping"])
def test_the_nominal_run_does_not_see_the_dispersions(name):
    """What `coulomb run` solves (the assembled loop and its initial state) is the same with and
    without the default dispersions, leaf for leaf."""
    import jax

    from coulomb_formation.simulation.assemble import assemble

    with_, without = (assemble(load_scenario(name, extra)) for extra in ([], ["dispersions={}"]))
    a, b = (jax.tree_util.tree_leaves((x.loop, x.x0, x.ts)) for x in (with_, without))
    assert len(a) == len(b)
    for u, v in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


def test_montecarlo_without_dispersions_shows_the_set_form_that_works(runner, tmp_path):
    result = runner.invoke(
        app, ["montecarlo", "truth-open-loop", "--runs", "2", "--out", str(tmp_path / "x.zarr")]
    )
    assert result.exit_code == 2, result.output
    text = " ".join(result.output.split())
    assert "has no [dispersions] table" in text
    match = re.search(r"--set ('dispersions\.[^']*')", text)
    assert match, text
    (override,) = shlex.split(match.group(1))  # as a shell passes it
    sc = load_scenario("truth-open-loop", [override])
    assert list(sc.dispersions) == ["initial.l12"]
    assert not (tmp_path / "x.zarr").exists()


@pytest.mark.parametrize(
    ("key", "suggestion"),
    [
        ("intial.theta", "initial.theta"),
        ("formation.mas_kg", "formation.mass_kg"),
        ("initial.l1", "initial.l12"),
        ("orbit.mean_moton", "orbit.mean_motion"),
    ],
)
def test_unknown_dispersion_key_gets_did_you_mean(key, suggestion):
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper", [f'dispersions."{key}"={{dist="normal",mean=1,std=1}}'])
    assert f"dispersions.{key}: no such key in the scenario; did you mean {suggestion!r}?" in str(
        info.value
    )


def test_did_you_mean_never_suggests_a_key_that_cannot_be_dispersed():
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper", ['dispersions."solver.rtl"={dist="normal",mean=1,std=1}'])
    assert "solver.rtol" not in str(info.value)


def test_campaign_progress_says_compiling_until_the_first_batch():
    from coulomb_formation.campaign.run import Progress
    from coulomb_formation.reporting.progress import CampaignProgress

    out, clock = io.StringIO(), Clock()
    console = Console(file=out, force_terminal=True, width=120)
    with CampaignProgress(500, console, clock=clock) as p:
        assert p.describe() == "compiling the batch program..."
        clock.t = 30.0  # the first batch: compilation and 100 runs
        p.update(Progress(0, 100, 500, 30.0))
        assert p.describe() == "first batch after 30 s (compilation)"
        clock.t = 32.0
        p.update(Progress(1, 200, 500, 32.0))
        # the rate from the batches after the first: 100 runs in 2 s, 300 runs to go
        assert p.rate_runs_per_s() == pytest.approx(50.0)
        assert p.describe() == "50 runs/s, ETA 6 s"
    assert "compiling the batch program" in out.getvalue()


def test_campaign_progress_prints_nothing_in_a_log():
    from coulomb_formation.campaign.run import Progress
    from coulomb_formation.reporting.progress import CampaignProgress

    out = io.StringIO()
    with CampaignProgress(10, Console(file=out, force_terminal=False)) as p:
        p.update(Progress(0, 10, 10, 1.0))
    assert out.getvalue() == ""


@pytest.mark.parametrize(
    ("runs", "batch"), [(10_000, 500), (2_000, 500), (1_000, 250), (500, 100), (150, 100), (30, 30)]
)
def test_default_batch_size_gives_progress_and_keeps_large_batches(runs, batch):
    """500 runs in 5 batches of 100 (progress after the compilation, two threads busy); large
    campaigns in the batches of 500 that cost the least CPU per run; no padding below 100."""
    from coulomb_formation.campaign.plan import batch_size_for

    sc = load_scenario("paper")
    assert batch_size_for(sc, runs) == batch
    assert batch_size_for(sc, runs, batch_size=7) == 7  # --batch-size
    assert batch_size_for(load_scenario("paper", ["campaign.batch_size=64"]), runs) == 64


# --- campaign-report -------------------------------------------------------------------------


def _max_over_last_hours(ds, name, target, hours=6.0):
    """max |x - target| over the samples within ``hours`` of the end, run by run (a loop)."""
    t = ds["time"].values
    out = []
    for i in range(ds.sizes["run"]):
        x = ds[name].values[i]
        out.append(max(abs(x[j] - target) for j in range(t.size) if t[j] >= t[-1] - hours * 3600))
    return np.array(out)


@pytest.mark.slow
def test_success_is_the_maximum_over_the_final_window(campaign_store):
    """campaign-report's success uses the final-window maximum of `coulomb reproduce` (6 h,
    here the whole 0.5 h run), not the last sample: with tolerances the lengths meet at the
    end but not from the start, the rate is that of the window."""
    from coulomb_formation.reporting.campaign_report import campaign_statistics

    _, ds = campaign_store
    length_tol, angle_tol = 1.2, 0.5
    _, per_run, rate = campaign_statistics(ds, length_tol_m=length_tol, angle_tol_rad=angle_tol)
    windowed = np.all(
        [
            _max_over_last_hours(ds, k, tgt) <= tol
            for k, tgt, tol in (
                ("theta", 0.0, angle_tol),
                ("psi", 0.0, angle_tol),
                ("l12", 40.0, length_tol),
                ("l23", 30.0, length_tol),
            )
        ],  # fmt: skip
        axis=0,
    )
    last = ds.isel(time=-1)
    final = (np.abs(last["l12"].values - 40) <= length_tol) & (
        np.abs(last["l23"].values - 30) <= length_tol
    )
    assert final.all() and 0 < windowed.mean() < 1  # the two definitions differ here
    assert rate == windowed.mean()
    np.testing.assert_array_equal(per_run["success"], windowed)
    np.testing.assert_allclose(
        per_run["window_max_error_l12"], _max_over_last_hours(ds, "l12", 40.0), rtol=0, atol=0
    )
    # one definition: what `coulomb run` reports for a single run (summary.json's final window)
    from coulomb_formation.reporting.metrics import final_window

    sc = load_scenario(
        "paper",
        SHORT + [f"campaign.length_tol_m={length_tol}", f"campaign.angle_tol_rad={angle_tol}"],
    )
    singles = [final_window(ds.isel(run=i), sc)["within"] for i in range(ds.sizes["run"])]
    assert singles == list(per_run["success"])


@pytest.mark.slow
def test_campaign_store_opens_in_xarray_without_a_warning(campaign_store):
    path, _ = campaign_store
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = xr.open_zarr(path)  # consolidated=None: reads the consolidated metadata
        assert ds.sizes["run"] == RUNS
        xr.open_dataset(path, engine="zarr").close()


@pytest.mark.slow
def test_a_second_report_needs_force(runner, campaign_report_run, campaign_store, tmp_path):
    import shutil

    out, first = campaign_report_run
    assert first.exit_code == 0, first.output
    again = runner.invoke(app, ["campaign-report", str(campaign_store[0]), "--out", str(out)])
    assert again.exit_code == 2
    assert "already holds results" in again.output and "--force" in again.output
    copy = tmp_path / "report"
    shutil.copytree(out, copy)
    (copy / "summary.md").write_text("stale")
    forced = runner.invoke(
        app, ["campaign-report", str(campaign_store[0]), "--out", str(copy), "--force"]
    )
    assert forced.exit_code == 0, forced.output
    def tables(path):  # the provenance line has the time the report was made
        return [ln for ln in path.read_text().splitlines() if not ln.startswith("Store made by")]

    assert tables(copy / "summary.md") == tables(out / "summary.md")


def _synthetic_runs(n=40, seed=0):
    """Per-run statistics like a 24 h paper campaign's: no run settles, lengths at round-off of
    their 40 m target (1.9e-13 m), peak charges of the first minutes."""
    rng = np.random.default_rng(seed)
    return {
        "status": np.array(["ok"] * n, dtype=object),
        "settling_time_s": np.full(n, np.nan),
        "length_settling_time_s": 60.0 * rng.integers(5, 9, n),
        "peak_charge_C": rng.uniform(2.9e-5, 3.6e-5, n),
        "peak_potential_V": rng.uniform(2.6e5, 3.23e5, n),
        "window_max_error_theta": rng.uniform(0.05, 0.12, n),
        "window_max_error_l12": 1.9e-13 + rng.uniform(-5e-14, 5e-14, n),
    }


@pytest.mark.slow
def test_distributions_say_what_they_show():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from coulomb_formation.reporting.campaign_figures import Panel, distributions_figure

    panels = [
        Panel("settling_time_s", "settling time", "time", note="output times: steps of 60 s",
              empty="no run settles"),
        Panel("length_settling_time_s", "length settling time", "time", note="steps of 60 s"),
        Panel("peak_charge_C", "peak |q|", "charge"),
        Panel("peak_potential_V", "peak sphere potential", "potential"),
        Panel("window_max_error_theta", "max |θ − θ_d| over the last 6 h", "angle", 1.0),
        Panel("window_max_error_l12", "max |l12 − l12_d| over the last 6 h", "length", 40.0),
    ]  # fmt: skip
    fig = distributions_figure(_synthetic_runs(), panels, "paper: 40 runs")
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    texts = [" ".join(t.get_text() for t in ax.texts) for ax in axes]
    assert "no run settles (0 of 40 runs)" in " ".join(texts[0].split())
    l12 = _synthetic_runs()["window_max_error_l12"]
    said = " ".join(texts[5].split())  # a constant: said in words, its range in every run
    assert f"every run (40): {l12.min():.2g} to {l12.max():.2g} m" in said, said
    assert "round-off of 40 m: no histogram" in said
    assert not axes[5].patches  # ... and no histogram bar
    xlabels = [ax.get_xlabel() for ax in axes]
    assert "steps of 60 s" in xlabels[0]
    assert xlabels[2] == "peak |q| (μC)" and xlabels[3] == "peak sphere potential (kV)"
    assert xlabels[1].startswith("length settling time (h)")
    assert not any("||" in label for label in xlabels)
    for ax in (axes[1], axes[2], axes[3], axes[4]):  # histograms: counts of runs, integer ticks
        assert ax.get_ylabel() == "runs (count)" and ax.patches
        assert all(float(v).is_integer() for v in ax.get_yticks())
        boxes = [t.get_window_extent(renderer) for t in ax.get_xticklabels() if t.get_text()]
        assert len(boxes) >= 2
        for a, b in zip(boxes, boxes[1:], strict=False):
            assert a.x1 < b.x0, (ax.get_xlabel(), [t.get_text() for t in ax.get_xticklabels()])
    # peak charges in μC on the axis: 29 ... 36, not 2.9e-5 C
    lo, hi = axes[2].get_xlim()
    assert 25 < lo < hi < 40
