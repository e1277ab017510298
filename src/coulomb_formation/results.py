"""Writing a run's results: result.nc (NetCDF, h5netcdf), summary.json, report.html, figures.

A run folder is written all or nothing: every file goes into a hidden staging folder inside it
first, and only a complete set is moved into place, with Ctrl-C held back during those few
renames (`write_run`). A folder that already holds results is not overwritten unless asked
(``force``; ``coulomb run --force``). The page and the figures are the caller's: `write_run`
calls the functions it is given (``coulomb run``: `reporting.html.run_page` and
`reporting.figures.paper_figures`) on the staging folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import xarray as xr

from coulomb_formation import provenance
from coulomb_formation.errors import OutputExistsError, UserError
from coulomb_formation.reporting.units import key_suffix

if TYPE_CHECKING:
    from coulomb_formation.scenario import Scenario

#: What a run writes into its folder; any of them present means the folder holds results.
RESULT_NAMES = ("result.nc", "summary.json", "report.html", "figures")

FINAL_KEYS = ("theta", "psi", "l12", "l23", "Q12", "Q13", "Q23")
PEAK_KEYS = ("theta", "psi", "Q12", "Q13", "Q23", "F12", "F13", "F23", "q1", "q2", "q3")


def _num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def si_key(ds: xr.Dataset, name: str) -> str:
    """The summary.json key of variable ``name``: the name and its SI unit (``l12_m``,
    ``Q12_C2``, ``theta_rad``, ``q1_C``)."""
    unit = str(ds[name].attrs.get("units", "1"))
    return name if unit == "1" else f"{name}_{key_suffix(unit)}"


def summary(ds: xr.Dataset, scenario: Scenario | None = None) -> dict[str, Any]:
    """The run's key numbers, SI with the unit in every key name: final state and products,
    peaks, peak sphere potential, the final-window check of the scenario's tolerances
    (`reporting.metrics.final_window`), realizability, the ``--set`` overrides (attribute
    ``scenario_overrides``), wall time and `provenance`.

    ``scenario``: the run's scenario (default: the one in ``ds.attrs["scenario_toml"]``; the
    scenario-dependent numbers are left out when there is none).
    """
    from coulomb_formation.reporting import metrics

    last = ds.isel(time=-1)
    peak = {
        si_key(ds, k): _num(np.nanmax(np.abs(ds[k].values)))
        if np.isfinite(ds[k].values).any()
        else None
        for k in PEAK_KEYS
        if k in ds
    }
    if scenario is None and isinstance(ds.attrs.get("scenario_toml"), str):
        from coulomb_formation.errors import CoulombError
        from coulomb_formation.scenario import validate_scenario

        try:
            scenario = validate_scenario(tomllib.loads(ds.attrs["scenario_toml"]))
        except (CoulombError, tomllib.TOMLDecodeError):  # a file this version cannot read
            scenario = None
    out: dict[str, Any] = {
        "scenario": ds.attrs.get("scenario"),
        "model": ds.attrs.get("model"),
        "controller": ds.attrs.get("controller"),
        "overrides": json.loads(ds.attrs.get("scenario_overrides", "[]")),
        "duration_s": float(ds["time"].values[-1]),
        "final": {si_key(ds, k): _num(last[k]) for k in FINAL_KEYS if k in ds},
        "realizable_fraction": float(np.mean(ds["realizable"].values))
        if "realizable" in ds
        else None,
        "peak_abs": peak,
        "peak_abs_potential_V": None
        if scenario is None
        else metrics.peak_abs_potential_V(ds, scenario),
        "final_window": None if scenario is None else metrics.final_window(ds, scenario),
        "wall_time_s": ds.attrs.get("wall_time_s"),
        "solver_steps": ds.attrs.get("solver_steps"),
        "version": ds.attrs.get("coulomb_formation_version"),
        "provenance": provenance.from_attributes(ds.attrs),
        "status": ds.attrs.get("status", "completed"),
        "fault": _fault_record(ds),
    }
    if "power" in ds:
        out["actuation"] = actuation_summary(ds)
    return out


SECONDS_PER_DAY = 86400.0


def actuation_summary(ds: xr.Dataset) -> dict[str, Any]:
    """Per craft (lists in craft order): peak and mean emitter power (W), energy per day (J:
    the mean power over the run times 86 400 s), peak |V| (V), peak |emitter current| and its
    limit (A), the fraction of samples with the emitter saturated, the largest quasi-static lag
    (V) and the least emitter headroom (A) where the run has them (docs/actuation.md)."""
    t = np.asarray(ds["time"].values, dtype=float)

    def per_craft(name, fn):
        if name not in ds:
            return None
        v = np.asarray(ds[name].transpose("time", "craft").values, dtype=float)
        return [_num(fn(v[:, c])) for c in range(v.shape[1])]

    def mean(v):
        ok = np.isfinite(v)
        if ok.sum() < 2:
            return np.nan
        return np.trapezoid(v[ok], t[ok]) / (t[ok][-1] - t[ok][0])

    peak = lambda v: np.nanmax(np.abs(v)) if np.isfinite(v).any() else np.nan  # noqa: E731
    mean_power = per_craft("power", mean)
    limit = ds["emitter_current"].attrs.get("max_current_A")
    return {
        "kind": ds.attrs.get("actuation"),
        "peak_power_W": per_craft("power", peak),
        "mean_power_W": mean_power,
        "energy_per_day_J": [None if p is None else p * SECONDS_PER_DAY for p in mean_power or []],
        "peak_abs_potential_V": per_craft("potential", peak),
        "peak_abs_emitter_current_A": per_craft("emitter_current", peak),
        "max_current_A": None if limit is None else [_num(x) for x in np.atleast_1d(limit)],
        "saturated_fraction": per_craft("saturated", np.mean),
        "max_quasi_static_lag_V": per_craft("quasi_static_lag", peak),
        "min_emitter_headroom_A": per_craft(
            "emitter_headroom", lambda v: np.nanmin(v) if np.isfinite(v).any() else np.nan
        ),
    }


def _fault_record(ds: xr.Dataset) -> dict[str, Any] | None:
    """The ``fault_*`` attributes (simulation.record_fault) as a dict: kind, time_s, message, ..."""
    record = {
        k.removeprefix("fault_"): v.tolist() if isinstance(v, np.ndarray | np.generic) else v
        for k, v in ds.attrs.items()
        if k.startswith("fault_")
    }
    return record or None


def atomic_write(path: Path, write) -> None:
    """Write through a temporary file in the same folder, then rename over ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it private; a result is not
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_dataset(ds: xr.Dataset, path: Path) -> None:
    """NetCDF4 via h5netcdf, bools stored as int8 with a flag attribute (NetCDF has no bool)."""
    enc = ds.copy()
    for name, var in ds.data_vars.items():
        if var.dtype == bool:
            enc[name] = var.astype("i1")
            enc[name].attrs.update(var.attrs, flag_values=[0, 1], flag_meanings="false true")
    atomic_write(path, lambda tmp: enc.to_netcdf(tmp, engine="h5netcdf"))


def write_json(data: dict, path: Path) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(json.dumps(data, indent=2) + "\n"))


def existing_results(folder: Path, names: tuple[str, ...] = RESULT_NAMES) -> list[str]:
    """The ``names`` (default `RESULT_NAMES`) already in ``folder`` (none if it does not exist)."""
    return [name for name in names if (Path(folder) / name).exists()]


def check_output_folder(
    folder: Path, *, force: bool = False, names: tuple[str, ...] = RESULT_NAMES
) -> None:
    """UserError if ``folder`` cannot take a run's results: it is a file, or it holds results
    (any of ``names``) and ``force`` is false (OutputExistsError). Call it before a run to fail
    early."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UserError(f"output folder {folder} is a file")
    found = existing_results(folder, names)
    if found and not force:
        raise OutputExistsError(
            f"output folder {folder} already holds results ({', '.join(found)}); "
            "use --force to overwrite them or --out to choose another folder"
        )


@contextlib.contextmanager
def interrupts_held():
    """Hold SIGINT (Ctrl-C) back until the block is done, then raise KeyboardInterrupt."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if received:
            raise KeyboardInterrupt


def _commit(stage: Path, folder: Path) -> None:
    """Replace the results in ``folder`` by those in ``stage``: old ones out, new ones in.

    Runs with Ctrl-C held: either the old set or the new one is in place, never a mix (a name
    the new run does not write, such as figures/ after --no-figures, is removed).
    """
    trash = Path(tempfile.mkdtemp(dir=folder, prefix=".replaced-"))
    try:
        with interrupts_held():
            for name in RESULT_NAMES:
                if (folder / name).exists():
                    os.replace(folder / name, trash / name)
            for name in RESULT_NAMES:
                if (stage / name).exists():
                    os.replace(stage / name, folder / name)
    finally:
        shutil.rmtree(trash, ignore_errors=True)


def write_run(
    ds: xr.Dataset,
    folder: Path,
    *,
    figures: Callable[[xr.Dataset, Path], Any] | None = None,
    report: Callable[[xr.Dataset, dict[str, Any]], str] | None = None,
    force: bool = False,
    scenario: Scenario | None = None,
) -> dict[str, Any]:
    """result.nc, summary.json, report.html (the text of ``report(ds, summary)``) and
    figures/ (``figures(ds, path)`` writes them there) in ``folder``, all or nothing; returns
    the summary (`summary` of ``ds`` and its ``scenario``).

    OutputExistsError if ``folder`` already holds results and not ``force``.
    """
    folder = Path(folder)
    check_output_folder(folder, force=force)
    folder.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=folder, prefix=".staging-"))
    try:
        write_dataset(ds, stage / "result.nc")
        info = summary(ds, scenario)
        write_json(info, stage / "summary.json")
        if report is not None:
            text = report(ds, info)
            atomic_write(stage / "report.html", lambda tmp: tmp.write_text(text, encoding="utf-8"))
        if figures is not None:
            figures(ds, stage / "figures")
        _commit(stage, folder)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return info
