"""Figures of runs and campaigns, as PNG, PDF or SVG files: a run in the layout of the seed
paper's Figures 3-6 (with its sphere potentials, its emitter and, on the truth model, its
Hill-frame trajectories), several runs overlaid, a campaign's percentile envelopes and
distributions.

Every axis is linear and names its unit (`reporting.units`: products in μC², potentials in kV,
time in h, the first minutes in min). A run longer than an hour is drawn in two panels side by
side: its first `FIRST_S` seconds (every output sample marked) and the whole run, whose y axis
spans the values after the first minutes (the paper law's first-minute charge products are
1000 times its steady ones: one linear axis could show only one of the two). Errors are drawn
from the scenario's targets with its ``[campaign]`` tolerances as a band; potentials and
charge products against the scenario's sphere limit. The title names the scenario and, when
it differs from the built-in scenario of its name (``--set``), the keys that differ.

Figures are `matplotlib.figure.Figure` objects saved directly (no pyplot: no backend is
chosen, none is needed, and a program that imports this module keeps its own matplotlib
settings), each written atomically (`results.atomic_write`).
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure
from matplotlib.ticker import ScalarFormatter

from coulomb_formation.errors import CoulombError, UserError
from coulomb_formation.reporting import metrics, units
from coulomb_formation.results import atomic_write

#: File formats of the figures (matplotlib's savefig formats), the first the default.
FORMATS = ("png", "pdf", "svg")
#: Span of the first-minutes panel, s; runs up to twice as long get the whole-run panel only.
FIRST_S = 1800.0
DPI = 120

#: Quantities of the overlay and envelope figures: (name, unit).
COORDS = (("theta", "rad"), ("psi", "rad"), ("l12", "m"), ("l23", "m"))
#: The kind of quantity (`units.DISPLAY`) of each reduced coordinate.
KINDS = {"theta": "angle", "psi": "angle", "l12": "length", "l23": "length"}
SYMBOLS = {"theta": r"\theta", "psi": r"\psi", "l12": "l_{12}", "l23": "l_{23}"}

Series = list[tuple[str, np.ndarray]]
#: Line styles of the series of a panel: curves that coincide stay visible.
LINES: list[dict[str, Any]] = [
    {"lw": 1.7},
    {"lw": 1.3, "ls": (0, (5, 2))},
    {"lw": 1.3, "ls": (0, (1, 1))},
]


def check_format(fmt: str) -> str:
    """``fmt`` if it is one of `FORMATS`; UserError naming the option otherwise."""
    if fmt not in FORMATS:
        raise UserError(f"--format: one of {', '.join(FORMATS)}, not {fmt!r}")
    return fmt


def _save(fig: Figure, path: Path, dpi: int) -> Path:
    """Write ``fig`` to ``path`` atomically, in the format its suffix names."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = check_format(path.suffix.removeprefix("."))
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format=fmt))
    return path


# ---------------------------------------------------------------------------------------------
# the run's scenario


def scenario_of(ds: xr.Dataset):
    """The run's `Scenario` (its ``scenario_toml`` attribute); None if the Dataset has none or
    one this version cannot read (the figures then draw values without targets or limits)."""
    from coulomb_formation.scenario import validate_scenario

    text = ds.attrs.get("scenario_toml")
    if not isinstance(text, str):
        return None
    try:
        return validate_scenario(tomllib.loads(text))
    except (CoulombError, tomllib.TOMLDecodeError):  # a file this version cannot read
        return None


def scenario_changes(sc) -> dict[str, Any]:
    """{dotted key: value} where ``sc`` differs from the built-in scenario of its name ({} if
    it has no built-in namesake or does not differ): what ``--set`` changed."""
    from coulomb_formation.scenario import builtin_scenarios, load_scenario

    if sc.name not in builtin_scenarios():
        return {}
    changes: dict[str, Any] = {}

    def walk(base: Any, mine: Any, key: str) -> None:
        if isinstance(base, dict) and isinstance(mine, dict):
            for k in dict.fromkeys([*base, *mine]):
                walk(base.get(k), mine.get(k), f"{key}.{k}" if key else k)
        elif base != mine:
            changes[key] = mine

    walk(load_scenario(sc.name).as_mapping(), sc.as_mapping(), "")
    return changes


def run_title(ds: xr.Dataset, sc=None) -> str:
    """The run's name for titles: the scenario's name, with the keys that differ from the
    built-in scenario of that name (``paper, modified: formation.model = cartesian``)."""
    sc = sc if sc is not None else scenario_of(ds)
    name = ds.attrs.get("scenario", "") if sc is None else sc.name
    changes = scenario_changes(sc) if sc is not None else {}
    if not changes:
        return name
    shown = [f"{k} = {v}" for k, v in changes.items() if len(repr(v)) <= 24]
    if len(changes) > 3 or len(shown) < len(changes):
        return f"{name}, modified ({len(changes)} keys: {', '.join(list(changes)[:3])}" + (
            ", ...)" if len(changes) > 3 else ")"
        )
    return f"{name}, modified: {', '.join(shown)}"


# ---------------------------------------------------------------------------------------------
# time histories in two phases


def history_axes(
    fig: Figure | SubFigure, time_s: np.ndarray
) -> list[tuple[Axes, np.ndarray, np.ndarray]]:
    """The panels of a time history: [(axes, x values, mask of the samples drawn)]; the first
    `FIRST_S` (x in min) and the whole run (x in h) for a run longer than 2 `FIRST_S`, the
    whole run alone otherwise."""
    t = np.asarray(time_s, dtype=float)
    whole_h = units.to_display("time", t)
    if t[-1] <= 2 * FIRST_S:
        ax = fig.subplots()
        ax.set_xlabel(units.label("time", "time"))
        return [(ax, whole_h, np.ones(t.shape, bool))]
    first, whole = fig.subplots(1, 2, width_ratios=[1.0, 2.4])
    first.set_xlabel(units.label("time", "time_short"))
    first.set_title(f"first {units.to_display('time_short', FIRST_S):g} min (every sample)")
    whole.set_xlabel(units.label("time", "time"))
    whole.set_title(f"whole run ({units.to_display('time', float(t[-1])):g} h)")
    return [
        (first, units.to_display("time_short", t), t <= FIRST_S + 1e-9),
        (whole, whole_h, np.ones(t.shape, bool)),
    ]


def draw_history(
    fig: Figure | SubFigure,
    time_s: np.ndarray,
    series: Series,
    ylabel: str,
    *,
    band: tuple[float, str] | None = None,
    limits: Sequence[tuple[float, str]] = (),
    shade: tuple[np.ndarray, str] | None = None,
    dotted: tuple[str, Series] | None = None,
) -> list[Axes]:
    """``series`` [(label, values)] against time on `history_axes`, with the target (y = 0)
    and a tolerance band ``band`` (half-width, label), horizontal ``limits`` [(y, label)] and
    the samples where ``shade`` (mask, label) holds shaded, ``dotted`` (label, series) thin and
    dotted in the colours of ``series`` (commands of the same quantities; ``series`` solid
    then). The whole-run panel of a two-panel figure spans the values after the first
    minutes, the band and the limits; it says so when earlier values fall outside. Legend
    below the panels."""
    t = np.asarray(time_s, dtype=float)
    panels = history_axes(fig, t)
    for i, (ax, x, drawn) in enumerate(panels):
        style: dict[str, Any] = {"marker": ".", "ms": 3} if len(panels) == 2 and i == 0 else {}
        for j, (label, values) in enumerate(series):
            line = LINES[0] if dotted is not None else LINES[j % len(LINES)]
            ax.plot(x[drawn], values[drawn], color=f"C{j}", label=label, **line, **style)
        if dotted is not None:
            text, commands = dotted
            for j, (_, values) in enumerate(commands):
                label = text if j == 0 else "_nolegend_"
                ax.plot(x[drawn], values[drawn], lw=0.8, ls=":", color=f"C{j}", label=label)
        if band is not None:
            half, text = band
            ax.axhspan(-half, half, color="tab:green", alpha=0.15, lw=0, label=text)
            ax.axhline(0.0, color="k", lw=0.8, ls="--", label="target")
        for y, text in limits:
            ax.axhline(y, color="tab:red", lw=0.9, ls="-.", label=text)
        if shade is not None and shade[0][drawn].any():
            ax.fill_between(
                x[drawn],
                0,
                1,
                where=shade[0][drawn],
                color="red",
                alpha=0.08,
                transform=ax.get_xaxis_transform(),
                label=shade[1],
                lw=0,
            )
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        formatter = ScalarFormatter(useMathText=True, useOffset=False)
        formatter.set_powerlimits((-3, 5))
        ax.yaxis.set_major_formatter(formatter)
    if len(panels) == 2:
        _span_steady(panels[1][0], t, series, band, limits)
    unique: dict[str, Any] = {}
    for ax, _, _ in reversed(panels):  # the whole run's lines (no markers) first
        handles, labels = ax.get_legend_handles_labels()
        unique |= {k: v for k, v in zip(labels, handles, strict=True) if k not in unique}
    fig.legend(
        unique.values(),
        unique.keys(),
        loc="outside lower center",
        ncols=min(len(unique), 5),
        fontsize=9,
        frameon=False,
    )
    return [ax for ax, _, _ in panels]


def heading(fig: Figure, what: str, title: str) -> None:
    """The figure's title: what it shows — the run's `run_title`, on two lines when long."""
    one = f"{what} — {title}"
    fig.suptitle(one if len(one) <= 90 else f"{what}\n{title}")


def symmetric(y: float, label: str) -> list[tuple[float, str]]:
    """The limit lines at +-``y``, labelled once."""
    return [(y, label), (-y, "_nolegend_")]


def _span_steady(ax: Axes, t: np.ndarray, series: Series, band, limits) -> None:
    """y limits of the whole-run panel: the values after `FIRST_S`, the band and the limits,
    with a margin; a note when values of the first minutes fall outside."""
    late = np.concatenate([v[t > FIRST_S] for _, v in series])
    every = np.concatenate([v for _, v in series])
    late, every = late[np.isfinite(late)], every[np.isfinite(every)]
    if not late.size:
        return
    ys = [late.min(), late.max()]
    if band is not None:
        ys += [-2.5 * band[0], 2.5 * band[0]]
    ys += [y for y, _ in limits]
    lo, hi = min(ys), max(ys)
    pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1e-30) * 0.1
    lo, hi = lo - pad, hi + pad
    ax.set_ylim(lo, hi)
    if every.size and (every.min() < lo or every.max() > hi):
        ax.text(
            0.99,
            0.98,
            "first minutes off this scale: left panel",
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize=8,
            color="0.3",
        )


# ---------------------------------------------------------------------------------------------
# a run


def paper_figures(ds: xr.Dataset, folder: Path, fmt: str = "png") -> list[Path]:
    """The figures of a run, in the format ``fmt`` (`FORMATS`): fig3_lengths, fig4_angles,
    fig5_charge_products, fig6_forces of a run with reduced states (none for a truth-model run
    of other than three craft); fig7_potentials (the sphere potentials against the limit) of a
    run with a potential limit (`_sphere_potentials`); the `actuation_figures` of a run that
    has them (fig7, fig8); fig9_hill_trajectories of a truth-model run (`hill_figure`)."""
    check_format(fmt)
    folder = Path(folder)
    sc = scenario_of(ds)
    title = run_title(ds, sc)
    paths = []
    if "l12" in ds:
        paths += _reduced_figures(ds, sc, title, folder, fmt)
    paths += actuation_figures(ds, folder, fmt, title=title)
    potentials = _sphere_potentials(ds, sc)
    if potentials is not None and "potential" not in ds:
        fig = Figure(figsize=(10.5, 4.4), layout="constrained")
        v_max = units.to_display("potential", sc.formation.max_potential_V)
        shade = None
        if "realizable" in ds and not ds["realizable"].values.all():
            shade = (~ds["realizable"].values.astype(bool), "not realizable: no charges")
        draw_history(
            fig,
            ds["time"].values,
            potentials,
            units.label("sphere potential", "potential"),
            limits=symmetric(v_max, f"±{v_max:g} kV limit"),
            shade=shade,
        )
        heading(fig, "Fig. 7: sphere potentials $k_c q / (R (1 + R/λ))$ against the limit", title)
        paths.append(_save(fig, folder / f"fig7_potentials.{fmt}", dpi=DPI))
    if "position" in ds:
        paths.append(hill_figure(ds, folder / f"fig9_hill_trajectories.{fmt}", sc, title))
    return paths


def _errors(ds: xr.Dataset, sc, names: tuple[str, str]) -> tuple[Series, str]:
    """The series of two reduced coordinates: errors from the scenario's targets (their values
    without a scenario) and the part of the title naming the targets."""
    unit = units.unit(KINDS[names[0]]).symbol
    if sc is None:
        return [(f"${SYMBOLS[n]}$", ds[n].values) for n in names], ""
    tgt = {n: float(getattr(sc.target, n)) for n in names}
    errors = metrics.reduced_errors(ds, sc)
    series = [(f"${SYMBOLS[n]} - {SYMBOLS[n]}^d$", errors[n]) for n in names]
    said = ", ".join(f"${SYMBOLS[n]}^d$ = {tgt[n]:g}" for n in names)
    return series, f" from the targets ({said} {unit})"


def _band(sc, names: tuple[str, str]) -> tuple[float, str] | None:
    if sc is None:
        return None
    tol = max(metrics.tolerances(sc)[n] for n in names)
    return tol, f"tolerance ±{tol:g} {units.unit(KINDS[names[0]]).symbol} (scenario's [campaign])"


def _reduced_figures(ds: xr.Dataset, sc, title: str, folder: Path, fmt: str) -> list[Path]:
    """Figures 3-6 of a run with reduced states."""
    t = ds["time"].values
    bad = ~ds["realizable"].values.astype(bool) if "realizable" in ds else None
    shade = (bad, "products not realizable by real charges") if bad is not None else None
    out = []

    def figure(name: str, text: str, series: Series, ylabel: str, **kw) -> None:
        fig = Figure(figsize=(10.5, 4.4), layout="constrained")
        draw_history(fig, t, series, ylabel, **kw)
        heading(fig, text, title)
        out.append(_save(fig, folder / f"{name}.{fmt}", dpi=DPI))

    lengths, said = _errors(ds, sc, ("l12", "l23"))
    figure(
        "fig3_lengths",
        f"Fig. 3: craft distances{said}",
        lengths,
        units.label("distance error" if sc else "distance", "length"),
        band=_band(sc, ("l12", "l23")),
    )
    angles, said = _errors(ds, sc, ("theta", "psi"))
    angles = [
        (f"{lab} ({w})", v)
        for (lab, v), w in zip(angles, ("out of plane", "in plane"), strict=True)
    ]
    figure(
        "fig4_angles",
        f"Fig. 4: attitude of the line{said}",
        angles,
        units.label("angle error" if sc else "angle", "angle"),
        band=_band(sc, ("theta", "psi")),
    )
    q_max = _charge_limit_C(sc)
    limits = []
    if q_max is not None:
        q2 = units.to_display("product", q_max**2)
        limits = symmetric(q2, f"±$q_{{max}}^2$ = ±{q2:.3g} μC² (sphere limit)")
    products = [
        (f"$Q_{{{p}}}$", units.to_display("product", ds[f"Q{p}"].values))
        for p in ("12", "13", "23")
    ]
    figure(
        "fig5_charge_products",
        "Fig. 5: charge products",
        products,
        units.label("charge product", "product"),
        limits=limits,
        shade=shade,
    )
    forces = [
        (f"$F_{{{p}}}$", units.to_display("force", ds[f"F{p}"].values)) for p in ("12", "13", "23")
    ]
    figure(
        "fig6_forces", "Fig. 6: Coulomb forces", forces, units.label("force, + repulsive", "force")
    )
    return out


def _sphere_potentials(ds: xr.Dataset, sc) -> Series | None:
    """Each craft's isolated-sphere potential (kV, `metrics.sphere_potentials_V`) for a
    scenario with a potential limit; None otherwise or where it is not known."""
    if sc is None or not np.isfinite(sc.formation.max_potential_V):
        return None
    v = metrics.sphere_potentials_V(ds, sc)
    if v is None:
        return None
    return [(f"craft {i + 1}", units.to_display("potential", v[:, i])) for i in range(v.shape[1])]


def _charge_limit_C(sc) -> float | None:
    """Largest |q| of a craft of the reduced model under the scenario's potential limit
    (`allocation.sphere_charge_limit`, docs/physics.md#realizability); None without a limit or
    off the reduced model (the truth model's spheres interact: no per-craft bound)."""
    if (
        sc is None
        or sc.formation.model != "collinear"
        or not np.isfinite(sc.formation.max_potential_V)
    ):
        return None
    from coulomb_formation.control import allocation

    f, p = sc.formation, sc.physics
    return float(
        allocation.sphere_charge_limit(
            f.radius_m, f.max_potential_V, p.debye_length_m, p.coulomb_constant
        )
    )


def actuation_figures(
    ds: xr.Dataset, folder: Path, fmt: str = "png", *, title: str | None = None
) -> list[Path]:
    """fig7_potentials (craft potentials and their commands, kV, against the potential limit)
    and fig8_power (emitter power, W, and emitter current, mA, against its limit) of a
    truth-model run with actuation (result.nc ``potential``, ``power``); none otherwise."""
    if "potential" not in ds or "power" not in ds:
        return []
    folder = Path(folder)
    title = title if title is not None else run_title(ds)
    t = ds["time"].values
    craft = ds["craft"].values

    def per_craft(var: str, kind: str) -> Series:
        v = units.to_display(kind, ds[var].transpose("time", "craft").values)
        return [(f"craft {c}", v[:, i]) for i, c in enumerate(craft)]

    limit = (
        ds["commanded_potential"].attrs.get("max_potential_V")
        if ("commanded_potential" in ds)
        else None
    )
    limits = []
    if limit is not None and np.isfinite(limit):
        v_max = units.to_display("potential", float(limit))
        limits = symmetric(v_max, f"±{v_max:g} kV limit")
    commands = None
    if "commanded_potential" in ds:
        commands = ("commands (dotted)", per_craft("commanded_potential", "potential"))
    fig = Figure(figsize=(10.5, 4.4), layout="constrained")
    draw_history(
        fig,
        t,
        per_craft("potential", "potential"),
        units.label("craft potential", "potential"),
        limits=limits,
        dotted=commands,
    )
    heading(fig, "Fig. 7: craft potentials and their commands", title)
    paths = [_save(fig, folder / f"fig7_potentials.{fmt}", dpi=DPI)]
    fig = Figure(figsize=(10.5, 6.4), layout="constrained")
    top, bottom = np.asarray(fig.subfigures(2, 1)).ravel()
    draw_history(top, t, per_craft("power", "power"), units.label("emitter power", "power"))
    limits = []
    caps = np.atleast_1d(ds["emitter_current"].attrs.get("max_current_A", [np.inf]))
    for cap in np.unique(caps[np.isfinite(caps)]):
        i_max = units.to_display("current", float(cap))
        limits += symmetric(i_max, f"±{i_max:g} mA limit")
    draw_history(
        bottom,
        t,
        per_craft("emitter_current", "current"),
        units.label("emitter current, + = charge gained", "current"),
        limits=limits,
    )
    heading(fig, "Fig. 8: emitter power and current", title)
    paths.append(_save(fig, folder / f"fig8_power.{fmt}", dpi=DPI))
    return paths


def hill_figure(ds: xr.Dataset, path: Path, sc=None, title: str | None = None) -> Path:
    """The craft's trajectories in the Hill frame (truth model, ``position``): radial x against
    along-track y and against cross-track z (equal scales), start (circle) and end (cross) of
    each craft; for three craft placed from ``[initial]`` the target configuration about the
    formation's centre of mass (`reduced_to_cartesian` of ``[target]``, equal masses) and each
    craft's distance from its target position over time."""
    sc = sc if sc is not None else scenario_of(ds)
    title = title if title is not None else run_title(ds, sc)
    pos = np.asarray(ds["position"].transpose("time", "craft", "axis").values, dtype=float)
    hours = units.to_display("time", ds["time"].values)
    target = _target_positions(sc, pos)
    fig = Figure(figsize=(13, 4.8), layout="constrained")
    inplane, cross, dist = fig.subplots(1, 3, width_ratios=[1.0, 1.0, 1.3])
    length = units.unit("length").symbol
    for ax, (h, name) in ((inplane, (1, "along-track y")), (cross, (2, "cross-track z"))):
        for i in range(pos.shape[1]):
            ax.plot(pos[:, i, h], pos[:, i, 0], lw=1.0, color=f"C{i}", label=f"craft {i + 1}")
            ax.plot(pos[0, i, h], pos[0, i, 0], "o", color=f"C{i}", ms=5, mfc="none")
            ax.plot(pos[-1, i, h], pos[-1, i, 0], "x", color=f"C{i}", ms=6)
        if target is not None:
            ax.plot(
                target[-1, :, h],
                target[-1, :, 0],
                "s",
                color="k",
                ms=7,
                mfc="none",
                label="target (at the end)",
            )
        ax.set_xlabel(f"{name} ({length})")
        ax.set_ylabel(f"radial x ({length})")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    inplane.set_title("orbit plane (x up, y along-track)")
    cross.set_title("radial / cross-track plane")
    inplane.plot([], [], "o", color="0.3", mfc="none", label="start")
    inplane.plot([], [], "x", color="0.3", label="end")
    inplane.legend(fontsize=8, loc="best")
    if target is not None:
        reference, what = target, "the target position"
    else:
        reference, what = np.repeat(pos.mean(axis=1, keepdims=True), pos.shape[1], 1), (
            "the craft's mean position"
        )
    for i in range(pos.shape[1]):
        dist.plot(hours, np.linalg.norm(pos[:, i] - reference[:, i], axis=-1), lw=1.2,
                  color=f"C{i}", label=f"craft {i + 1}")  # fmt: skip
    dist.set_title(f"distance from {what}")
    dist.set_ylabel(units.label("distance", "length"))
    dist.legend(fontsize=8)
    dist.set_xlabel(units.label("time", "time"))
    dist.grid(alpha=0.3)
    heading(fig, "Hill-frame trajectories (truth model)", title)
    return _save(fig, path, dpi=DPI)


def _target_positions(sc, pos: np.ndarray) -> np.ndarray | None:
    """Target position of each craft (time, craft, axis), m: the target line about the craft's
    mean position (their centre of mass: equal masses); None unless three craft come from
    ``[initial]``."""
    if sc is None or sc.craft or pos.shape[1] != 3:
        return None
    from coulomb_formation.models.conversions import reduced_to_cartesian

    tgt = sc.target
    x = np.array([tgt.theta, tgt.psi, tgt.l12, tgt.l23, 0.0, 0.0, 0.0, 0.0])
    offsets = np.asarray(reduced_to_cartesian(x))[:, :3]
    return pos.mean(axis=1, keepdims=True) + offsets[None]


def overlay_figure(runs: list[tuple[str, xr.Dataset]], path: Path, title: str) -> Path | None:
    """Angles and lengths of several runs [(label, Dataset)] on one 2x2 figure, with the
    target and its tolerance band of the first run's scenario (`metrics.tolerances`); None if
    there are no runs."""
    if not runs:
        return None
    sc = scenario_of(runs[0][1])
    fig = Figure(figsize=(11, 7.4), layout="constrained")
    axes = fig.subplots(2, 2)
    for ax, (name, _) in zip(axes.flat, COORDS, strict=True):
        for i, (label, ds) in enumerate(runs):
            hours = units.to_display("time", ds["time"].values)
            style = LINES[i % len(LINES)] if i < 2 else {"lw": 1.3}  # dotted hides a curve
            ax.plot(hours, ds[name].values, label=label, color=f"C{i}", **style)
        symbol = units.unit(KINDS[name]).symbol
        if sc is not None:
            target, tol = float(getattr(sc.target, name)), metrics.tolerances(sc)[name]
            ax.axhspan(
                target - tol,
                target + tol,
                color="tab:green",
                alpha=0.15,
                lw=0,
                label="target ± tolerance (scenario's [campaign])",
            )
            ax.axhline(target, color="k", lw=0.8, ls="--", label="target")
            ax.set_title(f"${SYMBOLS[name]}$ (target {target:g} ± {tol:g} {symbol})")
        else:
            ax.set_title(f"${SYMBOLS[name]}$")
        ax.set_xlabel(units.label("time", "time"))
        ax.set_ylabel(units.label(f"${SYMBOLS[name]}$", KINDS[name]))
        ax.grid(alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="outside lower center",
        ncols=min(len(labels), 5),
        fontsize=9,
        frameon=False,
    )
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


def histogram_bins(values: np.ndarray, bins: int = 30) -> tuple[int, tuple[float, float] | None]:
    """(bins, range) for a histogram of ``values``: ``bins`` over the data's range, or one bin
    around the value when all are equal to round-off (e.g. every run's peak charge at the sphere
    limit), where numpy cannot make finite-sized bins."""
    centre = float(np.median(values))
    if np.ptp(values) > 1e-9 * abs(centre):
        return bins, None
    half = 0.01 * abs(centre) if centre else 0.5
    return 1, (centre - half, centre + half)
