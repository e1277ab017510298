"""Shared fixtures: one paper run through the CLI, reused by every test that reads its files."""

import json

import pytest
import xarray as xr
from typer.testing import CliRunner

from coulomb_formation.cli import app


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
