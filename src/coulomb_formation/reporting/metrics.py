"""Numbers of runs: settling times, values at given times, final-window maxima, peaks.

A settling time is the first output time from which a condition holds at every later sample
(`settling_time_s`); the reproduction report's condition is |x - x_d| < band for one quantity
(`settling_time_in_band_s`), campaign-report's all four errors within the success tolerances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import xarray as xr

from coulomb_formation.control import allocation
from coulomb_formation.models import collinear
from coulomb_formation.physics.coulomb import sphere_potential
from coulomb_formation.results import summary
from coulomb_formation.scenario import Scenario

#: Settling bands of the run metrics: |l - l_d| < 0.01 m, |angle| < 0.01 rad.
LENGTH_BAND_M = 0.01
ANGLE_BAND_RAD = 0.01
#: Final window for the steady-state maxima, h (clipped to the run's length).
WINDOW_H = 6.0


def settling_time_s(time_s: np.ndarray, within: np.ndarray) -> np.ndarray:
    """First time (s) from which ``within`` holds at every later sample; NaN where it does
    not hold at the last one. ``within`` is boolean with time on its last axis (e.g. (run,
    time)); the result has the other axes."""
    within = np.asarray(within, dtype=bool)
    n = within.shape[-1]
    outside = ~within
    any_out = outside.any(axis=-1)
    last_out = np.where(any_out, n - 1 - np.argmax(outside[..., ::-1], axis=-1), -1)
    first_in = last_out + 1
    return np.where(first_in < n, np.asarray(time_s)[np.minimum(first_in, n - 1)], np.nan)


def settling_time_in_band_s(time_s: np.ndarray, error: np.ndarray, band: float) -> float | None:
    """First time after which |error| < band at every later sample (NaN counts as outside);
    None if not in the band at the end."""
    t = float(settling_time_s(time_s, np.isfinite(error) & (np.abs(error) < band)))
    return None if math.isnan(t) else t


def value_at(ds: xr.Dataset, name: str, t_s: float) -> float | None:
    """ds[name] linearly interpolated at t_s; None beyond the run."""
    t = ds["time"].values
    if t_s > t[-1] + 1e-9:
        return None
    return float(np.interp(t_s, t, ds[name].values))


def window_max_abs_of(
    time_s: np.ndarray, values: np.ndarray, hours: float = WINDOW_H
) -> np.ndarray:
    """max |values| over the samples at times >= t_end - ``hours`` (the whole run if shorter),
    time on the last axis of ``values``: a scalar array for one run (time,), one value per run
    for (run, time); NaN where a sample in the window is not finite. The steady-state measure
    of the reproduction report, the keeping tables and campaign-report's success."""
    t = np.asarray(time_s, dtype=float)
    v = np.abs(np.asarray(values, dtype=float)[..., t >= t[-1] - hours * 3600.0])
    return np.where(np.all(np.isfinite(v), axis=-1), np.max(v, axis=-1), np.nan)


def window_max_abs(ds: xr.Dataset, values: np.ndarray, hours: float = WINDOW_H) -> float:
    """max |values| over the last ``hours`` of the run ``ds`` (`window_max_abs_of`); NaN counts."""
    return float(window_max_abs_of(ds["time"].values, values, hours))


def first_time(ds: xr.Dataset, mask: np.ndarray) -> float | None:
    """First time (s) where ``mask`` is true, None if never."""
    idx = np.nonzero(mask)[0]
    return float(ds["time"].values[idx[0]]) if idx.size else None


def fmt(x: Any, digits: int = 4) -> str:
    """A number as the reports print it (``digits`` significant digits); n/a for None, NaN,
    inf and -inf as such."""
    if x is None:
        return "n/a"
    x = float(x)
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}g}"


def nanmax_abs(a: Any) -> float | None:
    """max |a| over its finite elements; None if none is finite."""
    a = np.asarray(a, dtype=float)
    return float(np.nanmax(np.abs(a))) if np.isfinite(a).any() else None


REDUCED_ERRORS = ("theta", "psi", "l12", "l23")


def reduced_errors(ds: xr.Dataset, sc: Scenario) -> dict[str, np.ndarray]:
    """theta - theta_d, psi - psi_d (rad), l12 - l12_d, l23 - l23_d (m) over the run."""
    return {k: ds[k].values - getattr(sc.target, k) for k in REDUCED_ERRORS}


def tolerances(sc: Scenario) -> dict[str, float]:
    """The scenario's tolerance of each reduced error: ``campaign.angle_tol_rad`` on theta and
    psi (rad), ``campaign.length_tol_m`` on l12 and l23 (m)."""
    angle, length = sc.campaign.angle_tol_rad, sc.campaign.length_tol_m
    return {"theta": angle, "psi": angle, "l12": length, "l23": length}


def final_window(ds: xr.Dataset, sc: Scenario) -> dict[str, Any] | None:
    """Whether the scenario's `tolerances` hold over the final window: `window_max_abs` of each
    error over the last `WINDOW_H` (clipped to the run), the definition of the reproduction
    report and the keeping tables. None for a run without the reduced state (not 3 craft).

    {"window_h", "max_abs_error": {"theta_rad", "psi_rad", "l12_m", "l23_m"}, "tolerance":
    {same keys}, "within": bool} (a NaN error is outside).
    """
    if not all(k in ds for k in REDUCED_ERRORS):
        return None
    t = ds["time"].values
    unit = {"theta": "rad", "psi": "rad", "l12": "m", "l23": "m"}
    tol = {f"{k}_{unit[k]}": v for k, v in tolerances(sc).items()}
    errors = reduced_errors(ds, sc)
    worst = {key: window_max_abs(ds, errors[key.rpartition("_")[0]]) for key in tol}
    return {
        "window_h": min(WINDOW_H, float(t[-1]) / 3600.0),
        "max_abs_error": {k: None if math.isnan(v) else v for k, v in worst.items()},
        "tolerance": tol,
        "within": all(worst[k] <= tol[k] for k in tol),  # NaN <= x is False
    }


def peak_abs_potential_V(ds: xr.Dataset, sc: Scenario) -> float | None:
    """The largest |craft potential| of the run, V: the simulated potentials where the run has
    them (``actuation.kind = "potential"``), else the largest of `sphere_potentials_V`. None
    where neither is known or no value is finite."""
    if "potential" in ds:
        return nanmax_abs(ds["potential"].values)
    v = sphere_potentials_V(ds, sc)
    return None if v is None else nanmax_abs(v)


def sphere_potentials_V(ds: xr.Dataset, sc: Scenario) -> np.ndarray | None:
    """The isolated-sphere potential of each craft's charge (time, craft), V:
    V = k_c q / (R (1 + R/lambda)) (physics/coulomb.py `sphere_potential`; the scenario's radius
    per craft), from the truth model's ``charge`` or the reduced model's q1-q3 (NaN where the
    products are not realizable). None for craft of several spheres, a run without charges or
    results that are not the scenario's craft."""
    from coulomb_formation.scenario.schema import craft_spheres

    layouts = craft_spheres(sc)
    if any(len(s) != 1 or any(s[0][0]) for _, s in layouts):
        return None
    radii = np.array([s[0][1] for _, s in layouts])
    if "charge" in ds:
        q = ds["charge"].transpose(..., "craft").values
    elif all(f"q{i}" in ds for i in (1, 2, 3)):
        q = np.stack([ds[f"q{i}"].values for i in (1, 2, 3)], axis=-1)
    else:
        return None
    if q.shape[-1] != radii.size:  # results that are not this scenario's craft
        return None
    lam, kc = sc.physics.debye_length_m, sc.physics.coulomb_constant
    return np.asarray(sphere_potential(q, radii, lam, kc))


@dataclass
class RunMetrics:
    """The numbers of one run of the reduced states (SI units; times in s unless _h).

    settling_s: `settling_time_in_band_s` of theta, psi, l12, l23 (bands `ANGLE_BAND_RAD`,
    `LENGTH_BAND_M`); at: {t_h: {quantity: value at t_h or None}}; window_max_abs: max |error|
    over the last `WINDOW_H` (``window_h`` once clipped); peaks of |q|, of the craft potential
    (`peak_abs_potential_V`) and of |Q|; realizable_fraction,
    within_limits_fraction (realizable and |q| within the sphere limit); first_unrealizable_s,
    failed_at_s (first non-finite state); final products and forces; wall_s.
    """

    summary: dict[str, Any]
    duration_h: float
    radius_m: float
    settling_s: dict[str, float | None]
    at: dict[float, dict[str, float | None]]
    window_max_abs: dict[str, float]
    window_h: float
    peak_abs_q_C: float | None
    peak_abs_V: float | None
    peak_abs_Q_C2: float | None
    realizable_fraction: float
    within_limits_fraction: float
    first_unrealizable_s: float | None
    failed_at_s: float | None
    solver_result: int
    final_products: list[float]
    final_forces: list[float]
    wall_s: float | None


def run_metrics(ds: xr.Dataset, sc: Scenario, *, at_h: tuple[float, ...] = ()) -> RunMetrics:
    """`RunMetrics` of the run ``ds`` of scenario ``sc``, with the values at the times ``at_h``
    (hours)."""
    info = summary(ds, sc)
    t = ds["time"].values
    errors = reduced_errors(ds, sc)
    bands = {
        "theta": ANGLE_BAND_RAD,
        "psi": ANGLE_BAND_RAD,
        "l12": LENGTH_BAND_M,
        "l23": LENGTH_BAND_M,
    }
    states = np.stack([ds[n].values for n in collinear.STATE_NAMES], axis=-1)
    finite = np.all(np.isfinite(states), axis=-1)
    q = np.stack([ds[f"q{i}"].values for i in (1, 2, 3)], axis=-1)
    radius, lam, kc = sc.formation.radius_m, sc.physics.debye_length_m, sc.physics.coulomb_constant
    q_max = allocation.sphere_charge_limit(radius, sc.formation.max_potential_V, lam, kc)
    realizable = ds["realizable"].values.astype(bool)
    within = realizable & np.all(np.abs(q) <= float(q_max) * (1 + 1e-9), axis=-1)
    return RunMetrics(
        summary=info,
        duration_h=float(t[-1]) / 3600.0,
        radius_m=radius,
        settling_s={k: settling_time_in_band_s(t, e, bands[k]) for k, e in errors.items()},
        at={h: {k: value_at(ds, k, h * 3600.0) for k in errors} for h in at_h},
        window_max_abs={k: window_max_abs(ds, e) for k, e in errors.items()},
        window_h=min(WINDOW_H, float(t[-1]) / 3600.0),
        peak_abs_q_C=nanmax_abs(q),
        peak_abs_V=info["peak_abs_potential_V"],
        peak_abs_Q_C2=nanmax_abs(np.stack([ds[k].values for k in ("Q12", "Q13", "Q23")])),
        realizable_fraction=info["realizable_fraction"],
        within_limits_fraction=float(np.mean(within)),
        first_unrealizable_s=first_time(ds, ~realizable),
        failed_at_s=first_time(ds, ~finite),
        solver_result=int(ds.attrs.get("solver_result", 0)),
        final_products=[float(ds[k].values[-1]) for k in ("Q12", "Q13", "Q23")],
        final_forces=[float(ds[k].values[-1]) for k in ("F12", "F13", "F23")],
        wall_s=ds.attrs.get("wall_time_s"),
    )
