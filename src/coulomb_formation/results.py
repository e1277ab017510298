"""Writing a run's results: result.nc (NetCDF, h5netcdf), summary.json and figures."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

FINAL_KEYS = ("theta", "psi", "l12", "l23", "Q12", "Q13", "Q23")
PEAK_KEYS = ("theta", "psi", "Q12", "Q13", "Q23", "F12", "F13", "F23", "q1", "q2", "q3")


def _num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def summary(ds: xr.Dataset) -> dict[str, Any]:
    """The run's key numbers (SI): final state and products, peaks, realizability, wall time."""
    last = ds.isel(time=-1)
    peak = {
        k: _num(np.nanmax(np.abs(ds[k].values))) if np.isfinite(ds[k].values).any() else None
        for k in PEAK_KEYS
        if k in ds
    }
    out: dict[str, Any] = {
        "scenario": ds.attrs.get("scenario"),
        "model": ds.attrs.get("model"),
        "controller": ds.attrs.get("controller"),
        "duration_s": float(ds["time"].values[-1]),
        "final": {k: _num(last[k]) for k in FINAL_KEYS if k in ds},
        "realizable_fraction": float(np.mean(ds["realizable"].values))
        if "realizable" in ds
        else None,
        "peak_abs": peak,
        "wall_time_s": ds.attrs.get("wall_time_s"),
        "solver_steps": ds.attrs.get("solver_steps"),
        "version": ds.attrs.get("coulomb_formation_version"),
    }
    return out


def _atomic_write(path: Path, write) -> None:
    """Write through a temporary file in the same folder, then rename over ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_dataset(ds: xr.Dataset, path: Path) -> None:
    """NetCDF4 via h5netcdf, bools stored as int8 with a flag attribute (NetCDF has no bool)."""
    enc = ds.copy()
    for name, var in ds.data_vars.items():
        if var.dtype == bool:
            enc[name] = var.astype("i1")
            enc[name].attrs.update(var.attrs, flag_values=[0, 1], flag_meanings="false true")
    _atomic_write(path, lambda tmp: enc.to_netcdf(tmp, engine="h5netcdf"))


def write_json(data: dict, path: Path) -> None:
    _atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2) + "\n"))


def write_run(ds: xr.Dataset, folder: Path, figures: bool = True) -> dict[str, Any]:
    """result.nc, summary.json and figures/ in ``folder``; returns the summary."""
    from coulomb_formation.plots import paper_figures

    folder.mkdir(parents=True, exist_ok=True)
    write_dataset(ds, folder / "result.nc")
    info = summary(ds)
    write_json(info, folder / "summary.json")
    if figures and "l12" in ds:  # the paper's figures need the reduced states (three craft)
        paper_figures(ds, folder / "figures")
    return info
