"""Shared fixtures: the runs, campaign and reports that several test files read, made once per
session through the command line or the library as a user makes them; the paper's reduced-model
parameters for the truth-model and analysis tests.

* `paper_run`: ``coulomb run paper`` (24 h, reduced model): result.nc, summary.json, report.html,
  figures/;
* `keeping_run`: `simulate` of the built-in `keeping` (reduced model, 96 h);
* `truth_cli_run`: ``coulomb run truth-open-loop --set duration_h=2`` (truth model, 2 h);
* `campaign_store`: a small campaign (tests/campaign_support.py) and `campaign_report_run`,
  ``coulomb campaign-report`` of it;
* `reproduce_report`: ``build_report`` (what ``coulomb reproduce`` runs) on 1 h runs of the
  paper scenarios and the three controllers on the reduced `keeping`.
"""

import json
import os

import numpy as np
import pytest
import xarray as xr
from campaign_support import BATCH, DISPERSIONS, RUNS, SEED, SHORT
from typer.testing import CliRunner

from coulomb_formation.cli import app
from coulomb_formation.constants import COULOMB_CONSTANT_PAPER, GEO_MEAN_MOTION
from coulomb_formation.models.collinear import CollinearParams

# The command's persistent compilation cache (compilation_cache.py) stays off in the tests, also
# for the `coulomb` processes they start: every test compiles what it runs.
os.environ["COULOMB_FORMATION_CACHE"] = "off"

#: The runs of the session's reproduction report (`reproduce_report`), 1 h each.
REPRODUCE_KEYS = [
    "paper",
    "paper-printed-omega",
    "keeping/paper-smc/collinear",
    "keeping/smc-realizable/collinear",
    "keeping/formation-keeping/collinear",
]


@pytest.fixture(scope="session")
def runner():
    return CliRunner()


def cli_run(runner, out, *args):
    """``coulomb run ARGS --out OUT`` through the CLI: (folder, dataset, summary, cli result)."""
    result = runner.invoke(app, ["run", *args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    ds = xr.load_dataset(out / "result.nc", engine="h5netcdf")
    info = json.loads((out / "summary.json").read_text())
    return out, ds, info, result


@pytest.fixture(scope="session")
def paper_run(tmp_path_factory, runner):
    """``coulomb run paper --out DIR`` once per session: (folder, dataset, summary, cli result)."""
    return cli_run(runner, tmp_path_factory.mktemp("paper_run"), "paper")


@pytest.fixture(scope="session")
def keeping_run():
    """`simulate` of the built-in `keeping` as it is (reduced model, 96 h), once per session
    (tests/test_formation_keeping.py, tests/test_physics_claims.py)."""
    from coulomb_formation.scenario import load_scenario
    from coulomb_formation.simulation import simulate

    return simulate(load_scenario("keeping"))


@pytest.fixture(scope="session")
def truth_cli_run(tmp_path_factory, runner):
    """``coulomb run truth-open-loop --set duration_h=2`` (the truth model: positions, craft 2's
    offset from the line, charges), as `paper_run`."""
    out = tmp_path_factory.mktemp("truth_run")
    return cli_run(runner, out, "truth-open-loop", "--set", "duration_h=2", "--no-figures")


@pytest.fixture(scope="session")
def campaign_scenario():
    """The built-in `paper` as it is (its [dispersions] are the README's, `DISPERSIONS`),
    shortened."""
    from coulomb_formation.scenario import load_scenario

    sc = load_scenario("paper", SHORT)
    assert sc == load_scenario("paper", SHORT + DISPERSIONS)
    return sc


@pytest.fixture(scope="session")
def campaign_store(tmp_path_factory, campaign_scenario):
    """`RUNS` runs of `campaign_scenario` in batches of `BATCH`: (zarr path, its Dataset)."""
    from coulomb_formation.campaign import open_campaign, run_campaign

    path = tmp_path_factory.mktemp("mc") / "local.zarr"
    run_campaign(campaign_scenario, RUNS, path, seed=SEED, batch_size=BATCH)
    return path, open_campaign(path).load()


@pytest.fixture(scope="session")
def campaign_report_run(tmp_path_factory, runner, campaign_store):
    """``coulomb campaign-report STORE --out DIR`` of `campaign_store`: (DIR, cli result)."""
    out = tmp_path_factory.mktemp("campaign_report") / "report"
    result = runner.invoke(app, ["campaign-report", str(campaign_store[0]), "--out", str(out)])
    return out, result


@pytest.fixture(scope="session")
def reproduce_report(tmp_path_factory):
    """`build_report` of `REPRODUCE_KEYS` shortened to 1 h: (Report, the progress calls)."""
    from coulomb_formation.reporting.reproduce import build_report

    calls = []
    rep = build_report(
        tmp_path_factory.mktemp("reproduce"),
        duration_h=1.0,
        keys=REPRODUCE_KEYS,
        progress=lambda i, n, s, o: calls.append((i, n, s.key, o)),
    )
    return rep, calls


@pytest.fixture(scope="session")
def paper_params() -> CollinearParams:
    """The seed paper's reduced-model parameters at GEO (m = 100 kg, k_c = 8.99e9, vacuum)."""
    return CollinearParams(
        mean_motion=GEO_MEAN_MOTION,
        mass_kg=100.0,
        coulomb_constant=COULOMB_CONSTANT_PAPER,
        debye_length_m=np.inf,
    )
