"""``coulomb run``, ``list`` and ``show``: files, variables, overrides and user errors."""

import json
import subprocess
import sys
import tomllib

import numpy as np
import pytest
import xarray as xr

from coulomb_formation.cli import app
from coulomb_formation.scenario import validate_scenario

STATE_VARS = ["theta", "psi", "l12", "l23", "theta_dot", "psi_dot", "l12_dot", "l23_dot"]
OUTPUT_VARS = STATE_VARS + [
    "Q12",
    "Q13",
    "Q23",
    "F12",
    "F13",
    "F23",
    "realizable",
    "q1",
    "q2",
    "q3",
]


def test_run_writes_result_with_named_variables(paper_run):
    out, ds, info, _ = paper_run
    for name in OUTPUT_VARS:
        assert name in ds, name
    assert ds["time"].values[0] == 0.0
    assert ds["time"].values[-1] == 86400.0  # the last sample exactly at the end time
    assert np.allclose(np.diff(ds["time"].values), 60.0)
    assert ds["theta"].attrs["units"] == "rad"
    assert ds["l12"].attrs["units"] == "m"
    assert ds["Q12"].attrs["units"] == "C^2"
    assert ds["F13"].attrs["units"] == "N"
    assert ds["q1"].attrs["units"] == "C"
    # the embedded scenario is complete and valid on its own
    embedded = validate_scenario(tomllib.loads(ds.attrs["scenario_toml"]))
    assert embedded.name == "paper"
    assert embedded.orbit.mean_motion == pytest.approx(7.2921159e-5)
    assert ds.attrs["coulomb_formation_version"]


def test_run_outputs_are_consistent(paper_run):
    _, ds, info, _ = paper_run
    # forces follow from products and distances (vacuum, paper k_c) -- an independent formula
    kc = 8.99e9
    l13 = ds["l12"] + ds["l23"]
    np.testing.assert_allclose(ds["F12"], kc * ds["Q12"] / ds["l12"] ** 2, rtol=1e-12)
    np.testing.assert_allclose(ds["F13"], kc * ds["Q13"] / l13**2, rtol=1e-12)
    np.testing.assert_allclose(ds["F23"], kc * ds["Q23"] / ds["l23"] ** 2, rtol=1e-12)
    # realizability and charges
    prod = (ds["Q12"] * ds["Q13"] * ds["Q23"]).values
    np.testing.assert_array_equal(ds["realizable"].values.astype(bool), prod >= 0)
    ok = ds["realizable"].values.astype(bool)
    q1, q2, q3 = (ds[k].values for k in ("q1", "q2", "q3"))
    assert np.isnan(q1[~ok]).all()
    np.testing.assert_allclose(q1[ok] * q2[ok], ds["Q12"].values[ok], rtol=1e-9)
    np.testing.assert_allclose(q1[ok] * q3[ok], ds["Q13"].values[ok], rtol=1e-9)
    np.testing.assert_allclose(q2[ok] * q3[ok], ds["Q23"].values[ok], rtol=1e-9)


def test_summary_json(paper_run):
    out, ds, info, result = paper_run
    assert info["scenario"] == "paper"
    keys = {"theta": "theta_rad", "psi": "psi_rad", "l12": "l12_m", "l23": "l23_m",
            "Q12": "Q12_C2", "Q13": "Q13_C2", "Q23": "Q23_C2"}  # fmt: skip
    assert sorted(info["final"]) == sorted(keys.values())  # SI, the unit in every key
    for name, key in keys.items():
        assert info["final"][key] == pytest.approx(float(ds[name][-1]), rel=1e-12)
    assert info["realizable_fraction"] == pytest.approx(float(ds["realizable"].mean()))
    assert info["peak_abs"]["Q12_C2"] == pytest.approx(float(np.abs(ds["Q12"]).max()))
    assert info["peak_abs"]["q1_C"] == pytest.approx(float(np.nanmax(np.abs(ds["q1"]))))
    assert info["wall_time_s"] > 0
    assert "wall time" in result.output


def test_figures_written(paper_run):
    out, *_ = paper_run
    names = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert names == [
        "fig3_lengths.png",
        "fig4_angles.png",
        "fig5_charge_products.png",
        "fig6_forces.png",
    ]
    for name in names:
        assert (out / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_html_written_beside_the_results(paper_run):
    """report.html is the interactive page of the run's own result.nc (`html.run_page`): the
    run's numbers, one self-contained page, the 3D view and the time histories."""
    from html_support import assert_self_contained

    out, ds, info, _ = paper_run
    page = (out / "report.html").read_text()
    assert_self_contained(page)
    assert "coulomb run paper: paper-smc on the collinear model" in page
    assert "Formation in the Hill frame (3D)" in page and "Line attitude and lengths" in page
    assert f"{info['final']['theta_rad']:.4g}" in page  # the summary's final theta, in its table
    assert sorted(p.name for p in out.iterdir()) == [
        "figures", "report.html", "result.nc", "summary.json"
    ]  # fmt: skip


def test_set_overrides_apply(runner, tmp_path):
    out = tmp_path / "short"
    result = runner.invoke(
        app,
        [
            "run", "paper", "--out", str(out), "--no-figures",
            "--set", "duration_h=0.5",
            "--set", "controller.disturbance_known=false",
            "--set", "physics.debye_length_m=200",
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    ds = xr.load_dataset(out / "result.nc", engine="h5netcdf")
    assert ds["time"].values[-1] == 1800.0
    sc = tomllib.loads(ds.attrs["scenario_toml"])
    assert sc["controller"]["disturbance_known"] is False
    assert sc["physics"]["debye_length_m"] == 200.0
    # with lambda = 200 m the forces carry the Debye factor h(l) = (1 + l/lambda) exp(-l/lambda)
    h12 = (1 + ds["l12"] / 200.0) * np.exp(-ds["l12"] / 200.0)
    np.testing.assert_allclose(ds["F12"], 8.99e9 * ds["Q12"] * h12 / ds["l12"] ** 2, rtol=1e-12)
    info = json.loads((out / "summary.json").read_text())
    assert info["duration_s"] == 1800.0
    assert info["overrides"] == [
        "duration_h=0.5", "controller.disturbance_known=false", "physics.debye_length_m=200"
    ]  # fmt: skip
    assert json.loads(ds.attrs["scenario_overrides"]) == info["overrides"]


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("controller.gain=3", "controller.gain"),
        ("orbit.mean_motoin=1e-5", "orbit.mean_motoin"),
        ("formation.mass_kg=-5", "formation.mass_kg"),
        ("duration_h=abc", "duration_h"),
        ("physics.debye_length_m=-1", "physics.debye_length_m"),
        ("controller.name=nope", "controller.name"),
        ("disturbance.kind=wind", "disturbance"),
        ("controller.c=[1, 2]", "controller.c"),
    ],
)
def test_bad_override_names_the_key(runner, tmp_path, override, key):
    result = runner.invoke(app, ["run", "paper", "--out", str(tmp_path), "--set", override])
    assert result.exit_code != 0
    assert key in str(result.exception) or key in result.output
    assert not (tmp_path / "result.nc").exists()


def test_user_error_exits_2_without_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "coulomb_formation", "run", "paper", "--out", str(tmp_path),
         "--set", "formation.mass_kg=0"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "formation.mass_kg" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_list_and_show(runner, tmp_path):
    result = runner.invoke(app, ["list"])
    assert result.exit_code == 0
    assert "paper " in result.output and "paper-printed-omega" in result.output
    result = runner.invoke(app, ["show", "paper-printed-omega"])
    assert result.exit_code == 0
    shown = tomllib.loads(result.output)
    sc = validate_scenario(shown)
    assert sc.orbit.mean_motion == 2.661699e-6
    assert sc.physics.coulomb_constant == 8.99e9
    assert sc.physics.debye_length_m == float("inf")
    # the printed scenario is a usable scenario file
    path = tmp_path / "edited.toml"
    path.write_text(result.output.replace("duration_h = 24.0", "duration_h = 0.1"))
    result = runner.invoke(app, ["run", str(path), "--out", str(tmp_path / "o"), "--no-figures"])
    assert result.exit_code == 0, result.output
