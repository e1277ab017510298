"""Shared fixtures: one paper run through the CLI, reused by every test that reads its files;
the paper's reduced-model parameters for the truth-model and analysis tests."""

import json
import os

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from coulomb_formation.cli import app
from coulomb_formation.constants import COULOMB_CONSTANT_PAPER, GEO_MEAN_MOTION
from coulomb_formation.models.collinear import CollinearParams

# The command's persistent compilation cache (compilation_cache.py) stays off in the tests, also
# for the `coulomb` processes they start: every test compiles what it runs.
os.environ["COULOMB_FORMATION_CACHE"] = "off"


@pytest.fixture(scope="session")
def runner():
    return CliRunner()


@pytest.fixture(scope="session")
def paper_run(tmp_path_factory, runner):
    """``coulomb run paper --out DIR`` once per session: (folder, dataset, summary, cli result)."""
    out = tmp_path_factory.mktemp("paper_run")
    result = runner.invoke(app, ["run", "paper", "--out", str(out)])
    assert result.exit_code == 0, result.output
    ds = xr.load_dataset(out / "result.nc", engine="h5netcdf")
    info = json.loads((out / "summary.json").read_text())
    return out, ds, info, result


@pytest.fixture(scope="session")
def paper_params() -> CollinearParams:
    """The seed paper's reduced-model parameters at GEO (m = 100 kg, k_c = 8.99e9, vacuum)."""
    return CollinearParams(
        mean_motion=GEO_MEAN_MOTION,
        mass_kg=100.0,
        coulomb_constant=COULOMB_CONSTANT_PAPER,
        debye_length_m=np.inf,
    )
