"""Statistics of a Monte Carlo campaign store (`coulomb campaign-report STORE`).

Definitions (all from the store and the scenario TOML it carries):

* error e_k(t) = |x_k(t) - x_k,d| for k = theta, psi (rad) and l12, l23 (m), x_d = [target].
* success: the run finished (status "ok") and over the last `metrics.WINDOW_H` = 6 h of the
  run (the whole run if shorter) the largest length errors are at most ``length_tol_m`` and the
  largest angle errors at most ``angle_tol_rad`` (scenario ``[campaign]``, or the CLI options):
  `metrics.window_max_abs_of`, the steady-state measure of ``coulomb reproduce`` and its
  keeping tables, so that a librating angle is not judged by the phase it ends on.
* settling time: the first output time after which all four errors stay within those
  tolerances to the end (NaN if never; `metrics.settling_time_s`); ``length_settling_time_s``
  uses the two lengths only. Both are output times: quantised by the output grid
  (``output_dt_s``).
* peak charge: max over time and craft of |q_i| (C); peak potential: the potential of a sphere of
  radius R carrying it, V = k_c q / (R (1 + R/lambda)) (physics/coulomb.py), with R =
  formation.radius_m of the scenario unless given.
* envelopes: 5, 25, 50, 75, 95 % percentiles over the successful-or-not finished runs at each
  output time.

Writes `REPORT_FILES`: ``summary.md``, ``summary.csv`` (one row per statistic), ``runs.csv``
(one row per run), ``envelopes.png``, ``distributions.png`` (`campaign_figures`) and
``report.html``: the interactive page of the same numbers (`html.campaign_page`: envelopes,
histograms, a run picker, the tables). A folder that holds any of them is not overwritten
unless ``force`` (`results.check_output_folder`, the rule of ``coulomb run``).
"""

from __future__ import annotations

import csv
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from coulomb_formation import provenance
from coulomb_formation.campaign import open_campaign
from coulomb_formation.errors import UserError
from coulomb_formation.physics.coulomb import sphere_potential
from coulomb_formation.reporting import units
from coulomb_formation.reporting.campaign_figures import Panel, save_distributions
from coulomb_formation.reporting.figures import COORDS, envelopes_figure
from coulomb_formation.reporting.html import campaign_page, write_page
from coulomb_formation.reporting.metrics import (
    WINDOW_H,
    settling_time_s,
    tolerances,
    window_max_abs_of,
)
from coulomb_formation.results import check_output_folder
from coulomb_formation.scenario import Scenario, validate_scenario

PERCENTILES = (5, 25, 50, 75, 95)
#: The files of a report (a folder holding any of them is not overwritten without ``force``).
REPORT_FILES = ("summary.md", "summary.csv", "runs.csv", "envelopes.png", "distributions.png",
                "report.html")  # fmt: skip


@dataclass
class CampaignReport:
    per_run: dict[str, np.ndarray]
    summary: list[tuple[str, str, float, float, float, float]]  # name, unit, p5, p50, p95, max
    success_rate: float
    n_ok: int
    n_failed: int
    n_pending: int
    files: list[Path]
    #: runs produced by each integrator (the store's ``integrator``; {} for older stores)
    integrators: dict[str, int]
    n_resolved: int


def integrator_counts(ds: xr.Dataset) -> tuple[dict[str, int], int]:
    """({integrator: runs produced}, runs re-solved) of the finished runs of a store."""
    if "integrator" not in ds:
        return {}, 0
    done = np.array(ds["status"].values.tolist(), dtype=object) != "pending"
    labels = [str(v) for v in ds["integrator"].values[done].tolist()]
    counts = {k: labels.count(k) for k in sorted(set(labels))}
    return counts, int(np.asarray(ds["resolved"].values)[done].sum())


def unchecked_runs(counts: dict[str, int]) -> int:
    """Runs of ``counts`` on the scenario's own [solver] ("adaptive-*", `campaign.integrator =
    "adaptive"`): as accurate as its tolerances, not checked against the guarantee."""
    return sum(v for k, v in counts.items() if k.startswith("adaptive-"))


def integrators_line(ds: xr.Dataset) -> str:
    """The summary's line of integrators, e.g. 'Integrators: etdrk4 990, safe-dopri8 10 (10
    re-solved: error estimate above the guarantee).'; the runs of "adaptive-*" (the scenario's
    [solver], `campaign.integrator = "adaptive"`) are said to be unchecked; "" for a store
    without the record."""
    counts, resolved = integrator_counts(ds)
    if not counts:
        return ""
    parts = ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))
    unchecked = unchecked_runs(counts)
    note = (
        f"; {unchecked} on the scenario's [solver], not checked against the guarantee"
        if unchecked
        else ""
    )
    return f"Integrators: {parts} ({resolved} re-solved: error estimate above the guarantee{note})."


def with_tolerances(
    sc: Scenario, length_tol_m: float | None = None, angle_tol_rad: float | None = None
) -> Scenario:
    """``sc`` with the success tolerances given (``--length-tol-m``, ``--angle-tol-rad``) in its
    ``[campaign]``, so that `metrics.tolerances` and `metrics.final_window` judge with them."""
    update = {
        k: v
        for k, v in (("length_tol_m", length_tol_m), ("angle_tol_rad", angle_tol_rad))
        if v is not None
    }
    for key, value in update.items():
        if not (math.isfinite(value) and value > 0):
            raise UserError(f"--{key.replace('_', '-')}: a positive tolerance, not {value:g}")
    return sc.model_copy(update={"campaign": sc.campaign.model_copy(update=update)})


#: Display kind (`reporting.units`) of each SI unit of the summary rows.
_KINDS = {"s": "time", "C": "charge", "V": "potential", "rad": "angle", "m": "length"}


def display_rows(summary) -> list[tuple[str, str, float, float, float, float]]:
    """The summary rows (SI, as summary.csv) in display units (`reporting.units`), the SI unit
    dropped from the name (``peak_charge_C`` -> ``peak_charge``, μC): what the Markdown summary
    and the command's table show."""
    out = []
    for name, unit, *values in summary:
        kind = _KINDS.get(unit)
        if kind is None:
            out.append((name, unit, *values))
        else:
            shown = [float(units.to_display(kind, v)) for v in values]
            out.append((name.removesuffix(f"_{unit}"), units.unit(kind).symbol, *shown))
    return out


def campaign_statistics(
    ds: xr.Dataset,
    *,
    radius_m: float | None = None,
    length_tol_m: float | None = None,
    angle_tol_rad: float | None = None,
) -> tuple[Scenario, dict[str, np.ndarray], float]:
    """The store's scenario (with the tolerances given, `with_tolerances`), the per-run
    statistics (see the module docstring) and the success rate over all N runs."""
    sc = with_tolerances(
        validate_scenario(tomllib.loads(ds.attrs["scenario_toml"])), length_tol_m, angle_tol_rad
    )
    radius = radius_m if radius_m is not None else sc.formation.radius_m
    target = dict(zip(("theta", "psi", "l12", "l23"), sc.target.as_list(), strict=True))
    time_s = ds["time"].values
    status = np.array(ds["status"].values.tolist(), dtype=object)
    ok = status == "ok"
    errs = {k: np.abs(ds[k].values - target[k]) for k, _ in COORDS}
    tol = tolerances(sc)
    within = {k: errs[k] <= tol[k] for k in errs}
    all_in = within["theta"] & within["psi"] & within["l12"] & within["l23"]
    len_in = within["l12"] & within["l23"]
    window = {k: window_max_abs_of(time_s, errs[k]) for k in errs}  # NaN: a non-finite sample
    success = ok & np.all([window[k] <= tol[k] for k in errs], axis=0)
    q = np.stack([np.abs(ds[f"q{i}"].values) for i in (1, 2, 3)])
    with np.errstate(all="ignore"):
        peak_q = np.where(
            np.isfinite(q).any(axis=(0, 2)),
            np.nanmax(np.where(np.isfinite(q), q, -1), axis=(0, 2)),
            np.nan,
        )
    peak_v = np.asarray(
        sphere_potential(peak_q, radius, sc.physics.debye_length_m, sc.physics.coulomb_constant)
    )
    per_run = {
        "run": ds["run"].values,
        "status": status,
        "success": success,
        **{f"window_max_error_{k}": np.where(ok, window[k], np.nan) for k, _ in COORDS},
        **{f"final_error_{k}": errs[k][:, -1] for k, _ in COORDS},
        "settling_time_s": np.where(ok, settling_time_s(time_s, all_in), np.nan),
        "length_settling_time_s": np.where(ok, settling_time_s(time_s, len_in), np.nan),
        "peak_charge_C": np.where(ok, peak_q, np.nan),
        "peak_potential_V": np.where(ok, peak_v, np.nan),
        "realizable_fraction": ds["realizable"].values.mean(axis=1),
    }
    for key in ds.attrs.get("dispersed_keys", []):
        per_run[key] = ds[key].values
    return sc, per_run, float(success.mean())


def envelopes(ds: xr.Dataset) -> dict[str, np.ndarray]:
    """Percentiles (len(PERCENTILES), time) over the finished runs of theta, psi, l12, l23."""
    ok = np.array(ds["status"].values.tolist(), dtype=object) == "ok"
    out = {}
    for k, _ in COORDS:
        values = ds[k].values[ok]
        out[k] = (
            np.nanpercentile(values, PERCENTILES, axis=0)
            if values.size
            else np.full((len(PERCENTILES), ds.sizes["time"]), np.nan)
        )
    return out


def campaign_report(
    store: str | Path,
    out: str | Path,
    *,
    radius_m: float | None = None,
    length_tol_m: float | None = None,
    angle_tol_rad: float | None = None,
    force: bool = False,
) -> CampaignReport:
    """Statistics, tables and figures of the campaign in ``store``, written to ``out``
    (`OutputExistsError` where ``out`` holds a report already, unless ``force``)."""
    folder = Path(out)
    check_output_folder(folder, force=force, names=REPORT_FILES)
    ds = open_campaign(store).load()
    folder.mkdir(parents=True, exist_ok=True)
    sc, per_run, rate = campaign_statistics(
        ds, radius_m=radius_m, length_tol_m=length_tol_m, angle_tol_rad=angle_tol_rad
    )
    status = per_run["status"]
    summary = []
    units = {"settling_time_s": "s", "length_settling_time_s": "s", "peak_charge_C": "C",
             "peak_potential_V": "V", "realizable_fraction": "1"} | {
                 f"window_max_error_{k}": u for k, u in COORDS} | {
                 f"final_error_{k}": u for k, u in COORDS}  # fmt: skip
    for name, unit in units.items():
        v = per_run[name][np.isfinite(per_run[name])]
        stats = (
            (np.percentile(v, [5, 50, 95]).tolist() + [float(v.max())]) if v.size else [np.nan] * 4
        )
        summary.append((name, unit, *stats))
    files = [folder / "summary.md", folder / "summary.csv", folder / "runs.csv"]
    _write_tables(files, per_run, summary, rate, ds, sc)
    bands = envelopes(ds)
    files += _figures(folder, ds, sc, per_run, bands)
    page = campaign_page(ds, per_run, bands, percentiles=PERCENTILES, success_rate=rate,
                         summary_rows=summary, panels=distribution_panels(ds, sc))  # fmt: skip
    files.append(write_page(folder / "report.html", page))
    return CampaignReport(
        per_run=per_run,
        summary=summary,
        success_rate=rate,
        n_ok=int((status == "ok").sum()),
        n_failed=int((status == "failed").sum()),
        n_pending=int((status == "pending").sum()),
        files=files,
        integrators=integrator_counts(ds)[0],
        n_resolved=integrator_counts(ds)[1],
    )


def _write_tables(files, per_run, summary, rate, ds, sc) -> None:
    md, summary_csv, runs_csv = files
    status = per_run["status"]
    never = int(np.isnan(per_run["settling_time_s"][status == "ok"]).sum())
    length_tol, angle_tol = sc.campaign.length_tol_m, sc.campaign.angle_tol_rad
    window_h = min(WINDOW_H, float(ds["time"].values[-1]) / 3600.0)
    step_s = _output_step_s(ds)
    lines = [
        f"# Campaign report: {ds.attrs.get('scenario')} ({ds.sizes['run']} runs, seed "
        f"{ds.attrs.get('seed')})",
        "",
        f"Dispersed: {', '.join(ds.attrs.get('dispersed_keys', []))}. Runs ok "
        f"{int((status == 'ok').sum())}, failed {int((status == 'failed').sum())}, pending "
        f"{int((status == 'pending').sum())}. {integrators_line(ds)}".rstrip(),
        "",
        f"**Success rate: {100 * rate:.1f} %**: runs whose largest errors over the last "
        f"{window_h:g} h are within |l - l_d| <= {length_tol:g} m and |angle - angle_d| <= "
        f"{angle_tol:g} rad (the maximum over the final window of `coulomb reproduce`). "
        f"{never} finished runs never settle within these tolerances; settling times are output "
        f"times, quantised by the output grid ({step_s:g} s).",
        "",
        "| statistic | unit | p5 | median | p95 | max |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {n} | {u} | {a:.4g} | {b:.4g} | {c:.4g} | {d:.4g} |"
        for n, u, a, b, c, d in display_rows(summary)
    ]
    lines += [
        "",
        "Peak charge and potential: the largest |q| over the output samples where the "
        "commanded products are realizable by real charges (realizable_fraction: the share "
        "of such samples); NaN for a run with none (Q12 Q13 Q23 < 0 throughout). Tables in "
        "display units; summary.csv and runs.csv in SI.",
        "",
        "Figures: envelopes.png (percentiles over time), distributions.png; the interactive "
        "page: report.html.",
        "",
        f"Store made by {provenance.line(provenance.from_attributes(ds.attrs))}; report made "
        f"by {provenance.line()}.",
        "",
    ]
    md.write_text("\n".join(lines))
    with summary_csv.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["statistic", "unit", "p5", "median", "p95", "max"])
        w.writerow(["success_rate", "1", "", rate, "", ""])
        w.writerows(summary)
    with runs_csv.open("w", newline="") as f:
        w = csv.writer(f)
        keys = list(per_run)
        w.writerow(keys)
        for i in range(len(per_run["run"])):
            w.writerow([per_run[k][i] for k in keys])


def _output_step_s(ds: xr.Dataset) -> float:
    """The store's output step, s (the grid that quantises settling times)."""
    t = ds["time"].values
    return float(np.median(np.diff(t))) if t.size > 1 else 0.0


def distribution_panels(ds: xr.Dataset, sc: Scenario) -> list[Panel]:
    """The panels of distributions.png: settling times (quantised by the output grid), peak
    charge and potential, the final-window maxima of the theta and l12 errors."""
    window_h = min(WINDOW_H, float(ds["time"].values[-1]) / 3600.0)
    step = _output_step_s(ds)
    grid = f"output times: steps of {step:g} s"
    length_tol, angle_tol = sc.campaign.length_tol_m, sc.campaign.angle_tol_rad
    return [
        Panel("settling_time_s", "settling time", "time", note=grid, step_si=step,
              empty=f"no run settles: the four errors are never all within {length_tol:g} m / "
                    f"{angle_tol:g} rad to the end"),
        Panel("length_settling_time_s", "length settling time", "time", note=grid, step_si=step,
              empty=f"no run's lengths settle within {length_tol:g} m"),
        Panel("peak_charge_C", "peak |q|", "charge",
              empty="no realizable sample: no real charges"),
        Panel("peak_potential_V", "peak sphere potential", "potential",
              note=f"sphere radius {sc.formation.radius_m:g} m",
              empty="no realizable sample: no real charges"),
        Panel("window_max_error_theta", f"max |θ − θ_d| over the last {window_h:g} h", "angle",
              scale_si=1.0),
        Panel("window_max_error_l12", f"max |l12 − l12_d| over the last {window_h:g} h", "length",
              scale_si=sc.target.l12),
    ]  # fmt: skip


def _figures(folder: Path, ds: xr.Dataset, sc, per_run, bands) -> list[Path]:
    hours = ds["time"].values / 3600.0
    title = f"{ds.attrs.get('scenario')}: percentile envelopes over {ds.sizes['run']} runs"
    env_png = envelopes_figure(hours, bands, folder / "envelopes.png", title)
    n_ok = int((per_run["status"] == "ok").sum())
    dist_png = save_distributions(
        per_run,
        distribution_panels(ds, sc),
        f"{ds.attrs.get('scenario')}: {ds.sizes['run']} runs ({n_ok} ok)",
        folder / "distributions.png",
    )
    return [env_png, dist_png]
