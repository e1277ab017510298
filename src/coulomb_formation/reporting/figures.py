"""Figures (PNG): a run in the layout of the seed paper's Figures 3-6, several runs overlaid, a
campaign's percentile envelopes and distributions.

Figures are `matplotlib.figure.Figure` objects saved directly (the Agg canvas for PNG), without
pyplot: no backend is chosen, none is needed, and a program that imports this module keeps its
own matplotlib settings.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.figure import Figure

C2_TO_UC2 = 1e12

#: Quantities of the overlay and envelope figures: (name, unit).
COORDS = (("theta", "rad"), ("psi", "rad"), ("l12", "m"), ("l23", "m"))


def panel(ax, hours, series, ylabel, title) -> None:
    """One time-series panel: ``series`` [(label, values)] against ``hours``, grid, legend."""
    for label, values in series:
        ax.plot(hours, values, label=label, lw=1.4)
    ax.set_xlabel("time (h)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()


def _save(fig: Figure, path: Path, dpi: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def paper_figures(ds: xr.Dataset, folder: Path) -> list[Path]:
    """Write fig3_lengths.png, fig4_angles.png, fig5_charge_products.png, fig6_forces.png of a
    run with reduced states (none for a truth-model run of other than three craft), and the
    `actuation_figures` of a run that has them."""
    if "l12" not in ds:
        return actuation_figures(ds, folder)
    folder = Path(folder)
    hours = ds["time"].values / 3600.0
    name = ds.attrs.get("scenario", "")
    specs = [
        (
            "fig3_lengths.png",
            "distance (m)",
            "Fig. 3: craft distances",
            [("$l_{12}$", ds["l12"].values), ("$l_{23}$", ds["l23"].values)],
        ),
        (
            "fig4_angles.png",
            "angle (rad)",
            "Fig. 4: attitude of the line",
            [
                (r"$\theta$ (out of plane)", ds["theta"].values),
                (r"$\psi$ (in plane)", ds["psi"].values),
            ],
        ),
        (
            "fig5_charge_products.png",
            r"charge product ($\mu$C$^2$)",
            "Fig. 5: charge products",
            [(f"$Q_{{{p}}}$", ds[f"Q{p}"].values * C2_TO_UC2) for p in ("12", "13", "23")],
        ),
        (
            "fig6_forces.png",
            "force (N), + repulsive",
            "Fig. 6: Coulomb forces",
            [(f"$F_{{{p}}}$", ds[f"F{p}"].values) for p in ("12", "13", "23")],
        ),
    ]
    paths = []
    for filename, ylabel, title, series in specs:
        fig = Figure(figsize=(6.4, 4.0), layout="constrained")
        ax = fig.subplots()
        panel(ax, hours, series, ylabel, f"{title} — {name}")
        if filename.startswith(("fig5", "fig6")):
            # the first minutes' transient is 1000x the steady values: symmetric log scale
            tail = np.concatenate([v[len(v) // 2 :] for _, v in series])
            tail = np.abs(tail[np.isfinite(tail)])  # a run stopped by a fault may have NaN
            steady = float(tail.max()) if tail.size else 0.0
            ax.set_yscale("symlog", linthresh=max(steady, 1e-30))
        if filename.startswith("fig5") and "realizable" in ds:
            bad = ~ds["realizable"].values.astype(bool)
            if bad.any():
                ax.fill_between(
                    hours,
                    0,
                    1,
                    where=bad,
                    transform=ax.get_xaxis_transform(),
                    color="red",
                    alpha=0.08,
                    label="not realizable",
                )
                ax.legend()
        paths.append(_save(fig, folder / filename, dpi=120))
    return paths + actuation_figures(ds, folder)


def actuation_figures(ds: xr.Dataset, folder: Path) -> list[Path]:
    """fig7_potentials.png (craft potentials and their commands, kV, with the potential limit)
    and fig8_power.png (emitter power, W, and emitter current, mA, with its limit) of a
    truth-model run with actuation (result.nc ``potential``, ``power``); none otherwise."""
    if "potential" not in ds or "power" not in ds:
        return []
    folder = Path(folder)
    hours = ds["time"].values / 3600.0
    name = ds.attrs.get("scenario", "")
    craft = ds["craft"].values

    def per_craft(var, scale=1.0):
        v = ds[var].transpose("time", "craft").values * scale
        return [(f"craft {c}", v[:, i]) for i, c in enumerate(craft)]

    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.subplots()
    panel(ax, hours, per_craft("potential", 1e-3), "potential (kV)", f"Craft potentials — {name}")
    if "commanded_potential" in ds:
        cmd = ds["commanded_potential"].transpose("time", "craft").values * 1e-3
        for i in range(cmd.shape[1]):
            label = "commands (dotted)" if i == 0 else None
            ax.plot(hours, cmd[:, i], lw=0.8, ls=":", color=f"C{i}", label=label)
    cmd_attrs = ds["commanded_potential"].attrs if "commanded_potential" in ds else {}
    limit = cmd_attrs.get("max_potential_V")
    if limit is not None and np.isfinite(limit):
        for sign in (1, -1):
            label = f"±{limit / 1e3:g} kV limit" if sign == 1 else None
            ax.axhline(sign * limit * 1e-3, color="k", lw=0.8, ls="--", label=label)
    ax.legend()
    paths = [_save(fig, folder / "fig7_potentials.png", dpi=120)]
    fig = Figure(figsize=(6.4, 6.0), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    panel(top, hours, per_craft("power"), "emitter power (W)", f"Emitter power — {name}")
    panel(
        bottom,
        hours,
        per_craft("emitter_current", 1e3),
        "emitter current (mA)",
        "Emitter current (+ = positive charge gained)",
    )
    limits = np.atleast_1d(ds["emitter_current"].attrs.get("max_current_A", [np.inf]))
    for lim in np.unique(limits[np.isfinite(limits)]):
        for sign in (1, -1):
            label = f"±{lim * 1e3:g} mA limit" if sign == 1 else None
            bottom.axhline(sign * lim * 1e3, color="k", lw=0.8, ls="--", label=label)
    bottom.legend()
    paths.append(_save(fig, folder / "fig8_power.png", dpi=120))
    return paths


def overlay_figure(runs: list[tuple[str, xr.Dataset]], path: Path, title: str) -> Path | None:
    """Angles and lengths of several runs [(label, Dataset)] on one 2x2 figure; None if none."""
    if not runs:
        return None
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(2, 2)
    for ax, (name, unit) in zip(axes.flat, COORDS, strict=True):
        for label, ds in runs:
            ax.plot(ds["time"].values / 3600.0, ds[name].values, label=label, lw=1.2)
        panel(ax, [], [], f"{name} ({unit})", name)
    fig.suptitle(title)
    return _save(fig, path, dpi=110)


def envelopes_figure(
    hours: np.ndarray, envelopes: dict[str, np.ndarray], path: Path, title: str
) -> Path:
    """Percentile bands 5-95 %, 25-75 % and the median over time of theta, psi, l12, l23
    (``envelopes[k]``: (5, time), the 5, 25, 50, 75, 95 % percentiles)."""
    fig = Figure(figsize=(10, 7), layout="tight")
    axes = fig.subplots(2, 2, sharex=True)
    for ax, (k, unit) in zip(axes.ravel(), COORDS, strict=True):
        p = envelopes[k]
        ax.fill_between(hours, p[0], p[4], alpha=0.25, label="5-95 %")
        ax.fill_between(hours, p[1], p[3], alpha=0.45, label="25-75 %")
        ax.plot(hours, p[2], lw=1.2, label="median")
        ax.set_ylabel(f"{k} ({unit})")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("time (h)")
    fig.suptitle(title)
    return _save(fig, path, dpi=120)


def distributions_figure(
    per_run: dict[str, Any], panels: list[tuple[str, float, str]], path: Path
) -> Path:
    """Histograms of per-run statistics: ``panels`` [(key, scale, axis label)], 2 x 3."""
    fig = Figure(figsize=(12, 6.5), layout="tight")
    axes = fig.subplots(2, 3)
    for ax, (k, scale, label) in zip(axes.ravel(), panels, strict=True):
        v = per_run[k][np.isfinite(per_run[k])] * scale
        if v.size:
            bins, span = histogram_bins(v)
            ax.hist(v, bins=bins, range=span)
        else:
            ax.text(0.5, 0.5, "none", ha="center", transform=ax.transAxes)
        ax.set_xlabel(label)
        ax.set_ylabel("runs (count)")
        ax.grid(alpha=0.3)
    return _save(fig, path, dpi=120)


def histogram_bins(values: np.ndarray, bins: int = 30) -> tuple[int, tuple[float, float] | None]:
    """(bins, range) for a histogram of ``values``: ``bins`` over the data's range, or one bin
    around the value when all are equal to round-off (e.g. every run's peak charge at the sphere
    limit), where numpy cannot make finite-sized bins."""
    centre = float(np.median(values))
    if np.ptp(values) > 1e-9 * abs(centre):
        return bins, None
    half = 0.01 * abs(centre) if centre else 0.5
    return 1, (centre - half, centre + half)
