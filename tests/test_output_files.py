"""Run folders are written all or nothing, and results are not overwritten without --force.

The datasets here are built by `to_dataset` from made-up arrays: nothing is integrated.
"""

import json
import os
import signal
import stat

import numpy as np
import pytest
import xarray as xr

from coulomb_formation import results
from coulomb_formation.errors import OutputExistsError, UserError
from coulomb_formation.reporting.figures import paper_figures
from coulomb_formation.results import check_output_folder, interrupts_held, write_run
from coulomb_formation.scenario import load_scenario
from coulomb_formation.simulation import Outputs, to_dataset


def dataset(l12_value: float, n: int = 5) -> xr.Dataset:
    sc = load_scenario("paper", ["duration_h=0.1"])
    ts = np.linspace(0.0, 360.0, n)
    ys = np.tile([0.1, 0.1, l12_value, 31.0, 0, 0, 0, 0], (n, 1))
    u = np.full((n, 3), 1e-12)
    out = Outputs(
        charges=np.full((n, 3), 1e-6),
        reduced=ys,
        products=u,
        forces=u * 0.0,
        realizable=np.ones(n, bool),
    )
    return to_dataset(sc, ts, ys, out)


def names(folder):
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.slow
def test_existing_results_need_force(tmp_path):
    folder = tmp_path / "run"
    write_run(dataset(41.0), folder)
    with pytest.raises(OutputExistsError, match="already holds results.*--force"):
        write_run(dataset(42.0), folder)
    assert json.loads((folder / "summary.json").read_text())["final"]["l12_m"] == 41.0
    write_run(dataset(42.0), folder, force=True)
    assert json.loads((folder / "summary.json").read_text())["final"]["l12_m"] == 42.0
    # a folder with other files but no results is fine; a file is not a folder
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    check_output_folder(other)
    with pytest.raises(UserError, match="is a file"):
        check_output_folder(other / "notes.txt")


@pytest.mark.slow
def test_interrupt_while_writing_keeps_the_previous_complete_results(tmp_path):
    folder = tmp_path / "run"
    write_run(dataset(41.0), folder, figures=paper_figures)
    before = {p: (folder / p).read_bytes() for p in ("result.nc", "summary.json")}

    def interrupted(ds, where):
        (where).mkdir(parents=True)
        (where / "fig3_lengths.png").write_bytes(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_run(dataset(42.0), folder, figures=interrupted, force=True)
    assert names(folder) == ["figures", "result.nc", "summary.json"]  # no staging left behind
    for p, content in before.items():
        assert (folder / p).read_bytes() == content
    assert (folder / "figures" / "fig3_lengths.png").read_bytes()[:4] == b"\x89PNG"

    fresh = tmp_path / "fresh"
    with pytest.raises(KeyboardInterrupt):
        write_run(dataset(42.0), fresh, figures=interrupted)
    assert names(fresh) == []  # nothing half-written


@pytest.mark.slow
def test_rewrite_without_figures_removes_the_old_ones(tmp_path):
    folder = tmp_path / "run"
    write_run(dataset(41.0), folder, figures=paper_figures)
    write_run(dataset(42.0), folder, force=True)
    assert names(folder) == ["result.nc", "summary.json"]  # no figures of another run
    ds = xr.load_dataset(folder / "result.nc", engine="h5netcdf")
    assert float(ds["l12"][0]) == 42.0
    mode = stat.S_IMODE(os.stat(folder / "result.nc").st_mode)
    assert mode & stat.S_IRGRP  # not the private mode of a temporary file


def test_ctrl_c_is_held_until_the_commit_is_done():
    # Python's own handler, also where the suite was started in the background of a shell
    # (which starts it with SIGINT ignored)
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        done = []
        with pytest.raises(KeyboardInterrupt):
            with interrupts_held():
                signal.raise_signal(signal.SIGINT)
                done.append("renames finished")
        assert done == ["renames finished"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, outer)


def test_result_names_are_the_run_outputs():
    assert results.RESULT_NAMES == ("result.nc", "summary.json", "report.html", "figures")


def page(ds, info):
    return f"<p>l12 {info['final']['l12_m']:g}</p>"


@pytest.mark.slow
def test_report_page_is_written_with_the_results_all_or_nothing(tmp_path):
    folder = tmp_path / "run"
    write_run(dataset(41.0), folder, report=page)
    assert names(folder) == ["report.html", "result.nc", "summary.json"]
    assert (folder / "report.html").read_text() == "<p>l12 41</p>"  # given the summary

    def broken(ds, info):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_run(dataset(42.0), folder, report=broken, force=True)
    assert (folder / "report.html").read_text() == "<p>l12 41</p>"  # the previous set stays
    assert json.loads((folder / "summary.json").read_text())["final"]["l12_m"] == 41.0
    # report.html counts as results: refused without --force; a rewrite without it removes it
    with pytest.raises(OutputExistsError, match="report.html"):
        check_output_folder(folder)
    write_run(dataset(42.0), folder, force=True)
    assert names(folder) == ["result.nc", "summary.json"]


def test_reproduce_refuses_an_existing_report(runner, tmp_path):
    from coulomb_formation.cli import app

    (tmp_path / "report.md").write_text("an earlier report")
    result = runner.invoke(app, ["reproduce", "--out", str(tmp_path), "--duration-h", "0.1"])
    assert result.exit_code == 2
    assert "already holds results (report.md)" in " ".join(result.output.split())
    assert (tmp_path / "report.md").read_text() == "an earlier report"
