"""Interactive, self-contained HTML pages: a run, a campaign, the reproduction report (plotly).

Every page carries plotly.js once, inlined in its head (`plotly.offline.get_plotlyjs`), and each
figure as JSON with its numbers base64-packed (plotly's typed arrays): it opens offline, from a
file, on an air-gapped network; it loads no script, style or font from anywhere else.

Inputs are plain data, never the internals of the static reports:

* a run: the xarray Dataset of `simulate` / ``result.nc`` (the variables of ``to_dataset`` and,
  on the truth model, ``cartesian_dataset``; the scenario TOML in ``attrs["scenario_toml"]``);
* a campaign: its store's Dataset (run x time), per-run statistics and percentile envelopes;
* the reproduction report: claims and the software's numbers as strings, figures, tables.

What a page shows is a display of the data, not the data (``result.nc`` and the store are):

* numbers are sent in single precision (7 significant digits; result.nc keeps float64);
* a time history longer than `MAX_POINTS` samples is decimated for display: the samples are cut
  into equal buckets of consecutive samples and each bucket keeps its smallest and largest value
  (in time order), so every peak and trough stays visible; the page says which traces were;
* the 3D view animates `FRAMES` evenly spaced samples and draws each trajectory through at most
  `TRAJECTORY_POINTS` evenly spaced samples.

The 3D view is in the Hill frame (x radial, y along-track, z orbit normal; docs/physics.md#frames).
On the reduced model the craft positions are `models.conversions.reduced_to_cartesian` of
(theta, psi, l12, l23): equal masses, centre of mass at the origin (the reduced model has no
centre-of-mass motion). On the truth model they are the simulated ``position``. Craft are spheres
of their scenario radius, to scale unless that would make them smaller than `MIN_SPHERE_FRACTION`
of the formation's size, where they are magnified and labelled so. Craft 2's distance from the
line 1-3 (``middle_offset``, centimetres against a 70 m line) is drawn magnified by a stated
factor, beside its time history.

    >>> from coulomb_formation.reporting.html import run_page, write_page
    >>> write_page("runs/keeping/report.html", run_page(ds))
"""

from __future__ import annotations

import html
import math
import re
import textwrap
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import plotly.graph_objects as go
import xarray as xr
from plotly.offline import get_plotlyjs
from plotly.subplots import make_subplots

from coulomb_formation import provenance
from coulomb_formation.reporting import units
from coulomb_formation.reporting.campaign_figures import Panel as Histogram
from coulomb_formation.reporting.campaign_figures import constant_text, constant_value
from coulomb_formation.reporting.metrics import fmt

#: A time history with more samples than this is decimated for display (min/max per bucket).
MAX_POINTS = 6000
#: Samples animated by the 3D view's slider and play button.
FRAMES = 120
#: Samples through which the 3D view draws each trajectory.
TRAJECTORY_POINTS = 1500
#: Craft spheres smaller than this fraction of the formation's size are magnified for display.
MIN_SPHERE_FRACTION = 0.01
#: What craft 2's magnified offset from the line is scaled to, as a fraction of the formation.
OFFSET_DISPLAY_FRACTION = 0.15
#: One colour per craft (and per series of a panel).
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf")
#: plotly's options for every figure: no logo, resizes with the page.
CONFIG = {"displaylogo": False, "responsive": True}

UC = 1e-6  # C per microcoulomb
UC2 = 1e-12  # C^2 per microcoulomb^2
HOUR = 3600.0

# A small template: plotly's default one adds ~10 kB to every figure.
_TEMPLATE = go.layout.Template(
    layout=dict(
        font=dict(family="system-ui, sans-serif", size=12),
        colorway=list(COLORS),
        paper_bgcolor="white",
        plot_bgcolor="white",
        hovermode="x unified",
        margin=dict(l=70, r=20, t=40, b=45),
        legend=dict(orientation="h", yanchor="bottom", y=1.0, xanchor="left", x=0.0),
        xaxis=dict(showgrid=True, gridcolor="#e5e5e5", zeroline=False, showline=True,
                   linecolor="#888", ticks="outside", exponentformat="e"),
        yaxis=dict(showgrid=True, gridcolor="#e5e5e5", zeroline=True, zerolinecolor="#ccc",
                   showline=True, linecolor="#888", ticks="outside", exponentformat="e"),
    )
)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# display data


def display_array(values) -> np.ndarray:
    """``values`` as float32, the precision a page shows (values beyond its range become inf)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.asarray(values, dtype=np.float64).astype(np.float32)


def decimate(
    t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS
) -> tuple[np.ndarray, np.ndarray, bool]:
    """(t, y) with at most ``max_points`` + 2 samples, and whether any were dropped.

    The samples are cut into equal buckets of consecutive samples; each keeps its smallest and
    largest finite value and its first NaN, if any (gaps stay gaps), plus the first and last
    sample, in time order: every extreme of the series survives.
    """
    t, y = np.asarray(t), np.asarray(y, dtype=float)
    n = len(t)
    if n <= max_points:
        return t, y, False
    size = -(-n // max(max_points // 2, 1))
    buckets = -(-n // size)
    padded = np.concatenate([y, np.full(buckets * size - n, np.nan)]).reshape(buckets, size)
    nan = np.isnan(padded)
    lo = np.where(nan, np.inf, padded).argmin(axis=1)
    hi = np.where(nan, -np.inf, padded).argmax(axis=1)
    start = np.arange(buckets) * size
    gaps = (start + nan.argmax(axis=1))[nan.any(axis=1)]  # first NaN of a bucket: a gap
    idx = np.unique(np.concatenate([start + lo, start + hi, gaps, [0, n - 1]]))
    idx = idx[idx < n]
    return t[idx], y[idx], True


def even_indices(n: int, count: int) -> np.ndarray:
    """At most ``count`` evenly spaced indices of 0 ... n - 1, the first and the last included."""
    if n <= count:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, count).round().astype(int))


def _meta(fig: go.Figure) -> dict[str, Any]:
    meta = fig.layout.meta
    return dict(meta) if isinstance(meta, dict) else {}


def _note_display(fig: go.Figure, **counts: int) -> None:
    """Add display counts (decimated traces, frames, ...) to ``fig.layout.meta``."""
    meta = _meta(fig)
    for key, value in counts.items():
        meta[key] = meta.get(key, 0) + value
    fig.layout.meta = meta


# ---------------------------------------------------------------------------------------------
# scenario facts from the Dataset


def scenario_of(ds: xr.Dataset) -> dict[str, Any]:
    """The run's scenario as a dict (its TOML attribute); {} if the Dataset has none."""
    text = ds.attrs.get("scenario_toml")
    return tomllib.loads(text) if isinstance(text, str) else {}


def craft_radii_m(ds: xr.Dataset, n_craft: int) -> np.ndarray:
    """Sphere radius of each craft (m): [[craft]] radius_m, else formation.radius_m (default 1)."""
    sc = scenario_of(ds)
    default = float(sc.get("formation", {}).get("radius_m", 1.0))
    tables = sc.get("craft", [])
    radii = [float(c.get("radius_m") or default) for c in tables][:n_craft]
    return np.array(radii + [default] * (n_craft - len(radii)))


def craft_positions_m(ds: xr.Dataset) -> np.ndarray:
    """Craft positions (time, craft, axis) in the Hill frame, m.

    The truth model's ``position``; on the reduced model `reduced_to_cartesian` of the states
    (equal masses, centre of mass at the origin).
    """
    if "position" in ds:
        return np.asarray(ds["position"].transpose("time", "craft", "axis").values, dtype=float)
    import jax

    from coulomb_formation.models.collinear import STATE_NAMES
    from coulomb_formation.models.conversions import reduced_to_cartesian

    x = np.stack([ds[n].values for n in STATE_NAMES], axis=-1)
    return np.asarray(jax.vmap(reduced_to_cartesian)(x))[:, :, :3]


def middle_offset_vector_m(positions: np.ndarray) -> np.ndarray:
    """Craft 2's offset vector from the line 1-3 (time, 3), m (`middle_craft_offset_state`)."""
    import jax
    import jax.numpy as jnp

    from coulomb_formation.models.conversions import middle_craft_offset_state

    y = jnp.asarray(np.concatenate([positions, np.zeros_like(positions)], axis=-1))
    return np.asarray(jax.vmap(middle_craft_offset_state)(y))[:, :3]


def nice_factor(x: float, up: bool = False) -> float:
    """A readable magnification: the number 1, 2 or 5 x 10^k nearest below ``x`` (``up``: at or
    above it); 1 for x <= 1."""
    if not x > 1:
        return 1.0
    k = math.floor(math.log10(x))
    steps = [m * 10.0**e for e in (k, k + 1) for m in (1, 2, 5)]
    return min(v for v in steps if v >= x) if up else max(v for v in steps if v <= x)


# ---------------------------------------------------------------------------------------------
# the 3D view


def _sphere_mesh(n_lon: int = 12, n_lat: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Unit-sphere vertices (V, 3) and triangles (F, 3): a UV sphere with poles."""
    lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    ring = np.stack(
        [
            np.outer(np.sin(lat), np.cos(lon)).ravel(),
            np.outer(np.sin(lat), np.sin(lon)).ravel(),
            np.repeat(np.cos(lat), n_lon),
        ],
        axis=-1,
    )
    verts = np.concatenate([[[0, 0, 1]], ring, [[0, 0, -1]]])
    faces = []
    rings, bottom = len(lat), len(verts) - 1
    for j in range(n_lon):
        k = (j + 1) % n_lon
        faces.append((0, 1 + j, 1 + k))
        faces.append((bottom, 1 + (rings - 1) * n_lon + k, 1 + (rings - 1) * n_lon + j))
        for r in range(rings - 1):
            a, b = 1 + r * n_lon + j, 1 + r * n_lon + k
            faces.append((a, a + n_lon, b))
            faces.append((b, a + n_lon, b + n_lon))
    return verts, np.asarray(faces)


@dataclass
class _Scene3D:
    """Everything the 3D view draws, per frame and static."""

    t_s: np.ndarray
    positions: np.ndarray  # (T, N, 3)
    radii_m: np.ndarray
    sphere_scale: float
    offset_point: np.ndarray | None = None  # (T, 3): craft 2's foot + magnified offset
    offset_foot: np.ndarray | None = None
    offset_factor: float = 1.0


def _scene(ds: xr.Dataset, radii_m: np.ndarray | None) -> _Scene3D:
    pos = craft_positions_m(ds)
    t = np.asarray(ds["time"].values, dtype=float)
    n = pos.shape[1]
    radii = (
        craft_radii_m(ds, n) if radii_m is None else np.broadcast_to(radii_m, (n,)).astype(float)
    )
    finite = pos[np.all(np.isfinite(pos), axis=(1, 2))]
    span = float(np.ptp(finite.reshape(-1, 3), axis=0).max()) if len(finite) else 1.0
    span = max(span, float(2 * radii.max()))
    scale = nice_factor(MIN_SPHERE_FRACTION * span / float(radii.min()), up=True)
    scene = _Scene3D(t, pos, radii, scale)
    if n == 3 and "middle_offset" in ds:
        vec = middle_offset_vector_m(pos)
        largest = float(np.nanmax(np.linalg.norm(vec, axis=-1))) if np.isfinite(vec).any() else 0
        if largest > 0:
            factor = nice_factor(OFFSET_DISPLAY_FRACTION * span / largest)
            foot = pos[:, 1] - vec
            scene.offset_foot, scene.offset_point = foot, foot + factor * vec
            scene.offset_factor = factor
    return scene


def formation_figure(
    ds: xr.Dataset,
    frames: int = FRAMES,
    radii_m: np.ndarray | None = None,
    title: str | None = None,
) -> go.Figure:
    """The formation in the Hill frame: spheres, the line 1-3, trajectories, slider and play.

    On three craft with ``middle_offset`` (truth model) craft 2's offset from the line is drawn
    magnified (foot on the line -> magnified point, and its trajectory). ``radii_m`` overrides
    the scenario's sphere radii.
    """
    sc = _scene(ds, radii_m)
    pos, n = sc.positions, sc.positions.shape[1]
    verts, faces = _sphere_mesh()
    frame_idx = even_indices(len(sc.t_s), frames)
    path_idx = even_indices(len(sc.t_s), TRAJECTORY_POINTS)
    scale_label = "to scale" if sc.sphere_scale == 1 else f"radius magnified x{sc.sphere_scale:g}"
    fig = go.Figure()
    for i in range(n):
        fig.add_trace(
            go.Scatter3d(
                x=display_array(pos[path_idx, i, 0]),
                y=display_array(pos[path_idx, i, 1]),
                z=display_array(pos[path_idx, i, 2]),
                mode="lines",
                line=dict(color=COLORS[i % len(COLORS)], width=2),
                opacity=0.45,
                name=f"craft {i + 1} trajectory",
                legendgroup=f"craft{i + 1}",
                hoverinfo="skip",
            )
        )
    if sc.offset_point is not None:
        op = sc.offset_point[path_idx]
        fig.add_trace(
            go.Scatter3d(
                x=display_array(op[:, 0]),
                y=display_array(op[:, 1]),
                z=display_array(op[:, 2]),
                mode="lines",
                line=dict(color="black", width=1, dash="dot"),
                name=f"craft 2 off the line, offset x{sc.offset_factor:g}: trajectory",
                legendgroup="offset",
                hoverinfo="skip",
            )
        )
    n_static = len(fig.data)

    def xyz(points: np.ndarray) -> dict[str, np.ndarray]:
        return {a: display_array(points[:, j]) for j, a in enumerate("xyz")}

    def moving(k: int) -> list[np.ndarray]:
        """The points of each moving trace at sample k: spheres, centres, line, offset."""
        p = pos[k]
        points = [p[i] + sc.sphere_scale * sc.radii_m[i] * verts for i in range(n)]
        points.append(p)
        if n == 3:
            points.append(p[[0, 2]])
        if sc.offset_point is not None and sc.offset_foot is not None:
            points.append(np.stack([sc.offset_foot[k], sc.offset_point[k]]))
        return points

    first = moving(int(frame_idx[0]))
    for i in range(n):
        fig.add_trace(
            go.Mesh3d(
                **xyz(first[i]),
                i=faces[:, 0],
                j=faces[:, 1],
                k=faces[:, 2],
                color=COLORS[i % len(COLORS)],
                flatshading=False,
                name=f"craft {i + 1}: sphere R = {sc.radii_m[i]:g} m, {scale_label}",
                legendgroup=f"craft{i + 1}",
                showlegend=True,
                hoverinfo="skip",
            )
        )
    fig.add_trace(
        go.Scatter3d(
            **xyz(first[n]),
            mode="markers+text",
            marker=dict(size=2, color="black"),
            text=[str(i + 1) for i in range(n)],
            textposition="top center",
            name="craft centres",
            showlegend=False,
            hovertemplate="craft %{text}<br>x %{x:.3f} m<br>y %{y:.3f} m<br>z %{z:.3f} m"
            "<extra></extra>",
        )
    )
    if n == 3:
        fig.add_trace(
            go.Scatter3d(
                **xyz(first[n + 1]),
                mode="lines",
                line=dict(color="#444", width=4),
                name="line 1-3",
                hoverinfo="skip",
            )
        )
    if sc.offset_point is not None:
        fig.add_trace(
            go.Scatter3d(
                **xyz(first[-1]),
                mode="lines+markers",
                marker=dict(size=[0, 5], color="black", symbol="diamond"),
                line=dict(color="black", width=3),
                name=f"craft 2 off the line 1-3, offset x{sc.offset_factor:g}",
                legendgroup="offset",
                hoverinfo="skip",
            )
        )
    animated = list(range(n_static, len(fig.data)))
    # a frame sends only the coordinates (plotly keeps every other attribute of the trace),
    # built unvalidated: validating 120 frames took ~1.5 s
    frame_list = [
        go.Frame(
            data=[dict(type=fig.data[t].type, **xyz(pts)) for t, pts in zip(animated, moving(k),
                                                                             strict=True)],
            traces=animated,
            name=f"f{j}",
            _validate=False,
        )
        for j, k in enumerate(int(k) for k in frame_idx)
    ]  # fmt: skip
    fig = go.Figure(data=fig.data, layout=fig.layout, frames=frame_list, _validate=False)
    lo, hi = _scene_bounds(sc)
    extent = hi - lo
    ratio = extent / extent.max()
    axes = ("x, radial (m)", "y, along-track (m)", "z, orbit normal (m)")
    scene_axes = {
        name: dict(title=dict(text=label), range=[float(a), float(b)], autorange=False)
        for name, label, a, b in zip(("xaxis", "yaxis", "zaxis"), axes, lo, hi, strict=True)
    }
    play = dict(frame=dict(duration=80, redraw=True), transition=dict(duration=0),
                fromcurrent=True, mode="immediate")  # fmt: skip
    pause = dict(frame=dict(duration=0, redraw=False), transition=dict(duration=0),
                 mode="immediate")  # fmt: skip
    fig.update_layout(
        template=_TEMPLATE,
        title=dict(text=title, x=0.01) if title else None,
        height=700,
        hovermode="closest",
        margin=dict(l=0, r=0, t=90, b=0),
        legend=dict(orientation="h", y=1.0, x=0.0, yanchor="bottom", font=dict(size=11)),
        scene=dict(
            **scene_axes,
            aspectmode="manual",
            aspectratio=dict(x=float(ratio[0]), y=float(ratio[1]), z=float(ratio[2])),
            camera=dict(eye=dict(x=0.25, y=-0.75, z=0.4), center=dict(x=0, y=0, z=-0.05)),
        ),
        uirevision="formation",
        updatemenus=[
            dict(
                type="buttons",
                direction="left",
                x=0.0,
                y=0.0,
                xanchor="left",
                yanchor="top",
                pad=dict(t=8, r=8),
                showactive=False,
                buttons=[
                    dict(label="play", method="animate", args=[None, play]),
                    dict(label="pause", method="animate", args=[[None], pause]),
                ],
            )
        ],
        sliders=[
            dict(
                active=0,
                x=0.12,
                len=0.86,
                y=0.0,
                yanchor="top",
                pad=dict(t=8),
                currentvalue=dict(prefix="t = ", suffix=" h", font=dict(size=13, color="#222")),
                font=dict(color="rgba(0,0,0,0)"),  # 120 step labels would overlap
                ticklen=3,
                minorticklen=0,
                steps=[
                    dict(
                        label=f"{sc.t_s[k] / HOUR:.2f}",
                        method="animate",
                        args=[[f"f{j}"], pause | dict(frame=dict(duration=0, redraw=True))],
                    )
                    for j, k in enumerate(frame_idx)
                ],
            )
        ],
    )
    _note_display(fig, frames=len(frame_idx), samples=len(sc.t_s))
    fig.layout.meta = _meta(fig) | {
        "sphere_scale": sc.sphere_scale,
        "offset_factor": sc.offset_factor if sc.offset_point is not None else 0,
    }
    return fig


def _scene_bounds(sc: _Scene3D) -> tuple[np.ndarray, np.ndarray]:
    pts = [sc.positions.reshape(-1, 3)]
    if sc.offset_point is not None:
        pts.append(sc.offset_point)
    allp = np.concatenate(pts)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    if not len(allp):
        allp = np.zeros((1, 3))
    pad = 1.15 * sc.sphere_scale * float(sc.radii_m.max())
    return allp.min(axis=0) - pad, allp.max(axis=0) + pad


# ---------------------------------------------------------------------------------------------
# time histories


@dataclass
class Series:
    """One trace of a time history: values at times t_s (s), shown against hours."""

    name: str
    t_s: np.ndarray
    values: np.ndarray
    color: str | None = None
    dash: str | None = None
    group: str | None = None  # traces of one group toggle together from the legend
    show_legend: bool = True


@dataclass
class Panel:
    """One row of a time-history figure: a y label with its unit, series, reference lines."""

    ylabel: str
    series: list[Series]
    references: list[tuple[str, float]] = field(default_factory=list)
    unit: str = ""  # shown after the values when hovering


def history_figure(
    panels: Sequence[Panel], title: str = "", row_height: int = 210, max_points: int = MAX_POINTS
) -> go.Figure:
    """Panels stacked on one time axis (h): zooming or panning one zooms them all."""
    panels = [p for p in panels if p.series]
    fig = make_subplots(rows=max(len(panels), 1), cols=1, shared_xaxes=True, vertical_spacing=0.045)
    decimated, colour = 0, 0
    for row, panel in enumerate(panels, start=1):
        for s in panel.series:
            t, y, cut = decimate(np.asarray(s.t_s, dtype=float), s.values, max_points)
            decimated += cut
            fig.add_trace(
                go.Scatter(
                    x=display_array(t / HOUR),
                    y=display_array(y),
                    mode="lines",
                    name=s.name + (" (decimated)" if cut else ""),
                    line=dict(
                        color=s.color or COLORS[colour % len(COLORS)], dash=s.dash, width=1.5
                    ),
                    legendgroup=s.group or s.name,
                    showlegend=s.show_legend,
                    hovertemplate=f"%{{y:.6g}} {panel.unit}",
                ),
                row=row,
                col=1,
            )
            colour += s.color is None
        for label, value in panel.references:
            fig.add_hline(
                y=value,
                line=dict(color="#777", dash="dash", width=1),
                annotation_text=label,
                annotation_position="top right",
                annotation_font_size=10,
                row=row,  # type: ignore[arg-type]
                col=1,  # type: ignore[arg-type]
            )
        fig.update_yaxes(title_text=panel.ylabel, row=row, col=1)
    fig.update_xaxes(title_text="time (h)", row=len(panels), col=1)
    fig.update_xaxes(hoverformat=".4f")
    fig.update_layout(
        template=_TEMPLATE,
        title=dict(text=title, x=0.01, y=0.995, yanchor="top") if title else None,
        margin=dict(t=90) if title else None,
        height=row_height * len(panels) + 120,
    )
    _note_display(fig, traces=sum(len(p.series) for p in panels), decimated_traces=decimated)
    return fig


def _t(ds: xr.Dataset) -> np.ndarray:
    return np.asarray(ds["time"].values, dtype=float)


def _has(ds: xr.Dataset, *names: str) -> bool:
    return all(n in ds for n in names)


def _target(ds: xr.Dataset, key: str) -> float | None:
    value = scenario_of(ds).get("target", {}).get(key)
    return None if value is None else float(value)


def shape_panels(ds: xr.Dataset) -> list[Panel]:
    """theta, psi (rad), l12, l23 (m) with their targets; craft 2's offset when present."""
    t = _t(ds)
    panels = []
    for name, label, unit in (("theta", "θ, out of plane", "rad"), ("psi", "ψ, in plane", "rad"),
                              ("l12", "l12", "m"), ("l23", "l23", "m")):  # fmt: skip
        if name not in ds:
            continue
        target = _target(ds, name)
        panels.append(
            Panel(
                f"{label} ({unit})",
                [Series(name if name[0] == "l" else label.split(",")[0], t, ds[name].values)],
                [(f"target {target:g} {unit}", target)] if target is not None else [],
                unit,
            )
        )
    if "middle_offset" in ds:
        panels.append(
            Panel(
                "craft 2 from line 1-3 (m)",
                [Series("craft 2's distance from the line 1-3", t, ds["middle_offset"].values)],
                unit="m",
            )
        )
    return panels


def charges_C(ds: xr.Dataset) -> np.ndarray | None:
    """Charges (time, craft), C: ``charge`` (truth model) or q1, q2, q3; None if absent."""
    if "charge" in ds:
        return np.asarray(ds["charge"].transpose("time", "craft").values, dtype=float)
    names = [n for n in ("q1", "q2", "q3") if n in ds]
    return np.stack([ds[n].values for n in names], axis=-1) if names else None


def potentials_V(ds: xr.Dataset, q: np.ndarray | None) -> np.ndarray | None:
    """Sphere potentials (time, craft), V: the run's ``potential`` if it has one, else those of
    isolated spheres carrying q (`physics.coulomb.sphere_potential`, docs/physics.md#coulomb)."""
    if "potential" in ds:
        return np.asarray(ds["potential"].transpose("time", ...).values, dtype=float)
    if q is None:
        return None
    from coulomb_formation.physics.coulomb import sphere_potential

    lam = float(scenario_of(ds).get("physics", {}).get("debye_length_m", math.inf))
    return np.asarray(sphere_potential(q, craft_radii_m(ds, q.shape[1]), lam))


def charge_panels(ds: xr.Dataset) -> list[Panel]:
    """Charges (uC) and sphere potentials (kV) per craft, with the potential limit."""
    t, q = _t(ds), charges_C(ds)
    if q is None:
        return []
    v = potentials_V(ds, q)
    panels = [
        Panel(
            "charge (μC)",
            [
                Series(f"q{i + 1}", t, q[:, i] / UC, COLORS[i % 8], group=f"craft {i + 1}")
                for i in range(q.shape[1])
            ],  # fmt: skip
            unit="μC",
        )
    ]
    if v is not None:
        limit = scenario_of(ds).get("formation", {}).get("max_potential_V")
        finite = limit is not None and math.isfinite(float(limit))
        refs = [(f"±{limit / 1e3:g} kV limit", s * limit / 1e3) for s in (1, -1)] if finite else []
        panels.append(
            Panel(
                "sphere potential (kV)",
                [
                    Series(f"V{i + 1}", t, v[:, i] / 1e3, COLORS[i % 8], group=f"craft {i + 1}")
                    for i in range(v.shape[1])
                ],  # fmt: skip
                refs,
                "kV",
            )
        )
    return panels


def product_panels(ds: xr.Dataset) -> list[Panel]:
    """Charge products Q12, Q13, Q23 (uC^2) and whether they are realizable (1) or not (0)."""
    t = _t(ds)
    panels = []
    if _has(ds, "Q12", "Q13", "Q23"):
        panels.append(
            Panel(
                "charge product (μC²)",
                [Series(k, t, ds[k].values / UC2) for k in ("Q12", "Q13", "Q23")],
                unit="μC²",
            )
        )
    if "realizable" in ds:
        panels.append(
            Panel(
                "realizable (1 yes, 0 no)",
                [Series("realizable", t, ds["realizable"].values.astype(float), "#555")],
            )
        )
    return panels


def force_panels(ds: xr.Dataset) -> list[Panel]:
    """Coulomb forces F12, F13, F23 (N, positive = repulsive)."""
    if not _has(ds, "F12", "F13", "F23"):
        return []
    t = _t(ds)
    series = [Series(k, t, ds[k].values) for k in ("F12", "F13", "F23")]
    return [Panel("force, + repulsive (N)", series, unit="N")]


_SHOWN = {"theta", "psi", "l12", "l23", "middle_offset", "charge", "q1", "q2", "q3",
          "potential", "Q12", "Q13", "Q23", "realizable", "F12", "F13", "F23", "position",
          "velocity"}  # fmt: skip
#: Display units of quantities whose SI values are awkward to read.
_SCALES = {"A": (1e-6, "μA"), "C": (UC, "μC"), "V": (1e3, "kV"), "C^2": (UC2, "μC²")}
#: ... and of the actuation variables whose size differs from their unit's usual one.
_NAME_SCALES = {
    "emitter_current": (1e-3, "mA"),
    "environment_current": (1e-3, "mA"),
    "emitter_headroom": (1e-3, "mA"),
    "quasi_static_lag": (1.0, "V"),
}


def other_panels(ds: xr.Dataset, skip: set[str] = _SHOWN) -> list[Panel]:
    """One panel per remaining time-dependent variable (rates, and what later versions add:
    power, emitter currents, ...), labelled with its ``units`` attribute ("1" without one)."""
    t = _t(ds)
    panels = []
    for name, var in ds.data_vars.items():
        if name in skip or var.dims[:1] != ("time",) or var.dtype.kind not in "fiub":
            continue
        if var.ndim > 2:
            continue
        unit = str(var.attrs.get("units", "1"))
        scale, shown = _NAME_SCALES.get(str(name), _SCALES.get(unit, (1.0, unit)))
        values = np.asarray(var.values, dtype=float) / scale
        if var.ndim == 1:
            series = [Series(str(name), t, values)]
        else:
            other = var.dims[1]
            labels = [f"{name} {c}" for c in ds[other].values] if other in ds.coords else None
            series = [
                Series(labels[i] if labels else f"{name}[{i}]", t, values[:, i], COLORS[i % 8])
                for i in range(values.shape[1])
            ]
        panels.append(Panel(f"{name} ({shown})", series, unit=shown))
    return panels


# ---------------------------------------------------------------------------------------------
# page assembly


@dataclass
class Section:
    """A titled part of a page: HTML strings and figures, in order."""

    title: str
    parts: list[str | go.Figure]
    anchor: str | None = None

    def slug(self) -> str:
        return self.anchor or re.sub(r"[^a-z0-9]+", "-", self.title.lower()).strip("-")


_STYLE = """
body{font-family:system-ui,sans-serif;margin:0;color:#222;line-height:1.45}
main{max-width:1200px;margin:0 auto;padding:1em 1.5em 4em}
h1{font-size:1.6em;margin:.6em 0 .2em}h2{font-size:1.25em;border-bottom:1px solid #ddd;
padding-bottom:.2em;margin-top:2em}
nav.contents{background:#f6f6f6;border:1px solid #e2e2e2;padding:.5em 1em;display:inline-block}
nav.contents ol{margin:.3em 0;padding-left:1.4em}
.table-wrap{overflow-x:auto;max-width:100%;margin:.8em 0}
.table-wrap.tall{max-height:28em;overflow-y:auto}
table{border-collapse:collapse;font-size:.88em}
th,td{border:1px solid #ccc;padding:3px 7px;vertical-align:top;text-align:left}
th{background:#eee;position:sticky;top:0}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
.claim{display:grid;grid-template-columns:1fr 1fr;gap:1em;margin:.8em 0}
.claim>div{border:1px solid #ddd;border-radius:4px;padding:.5em .9em}
.claim .paper{background:#fbf7ee}.claim .software{background:#eef6fb}
.claim h3{font-size:.8em;text-transform:uppercase;letter-spacing:.05em;margin:.2em 0;color:#666}
@media (max-width:800px){.claim{grid-template-columns:1fr}}
.note{color:#555;font-size:.9em}
.head{display:flex;flex-wrap:wrap;gap:0 1.5em;align-items:flex-start}
code,pre{background:#f4f4f4}pre{padding:.6em;overflow-x:auto;font-size:.85em}
.plot{margin:.5em 0 1.2em}
"""


# plotly.js rejects the promise of an animation that a newer one interrupts (pause, a slider step
# while playing) with no reason, and its own buttons leave it unhandled: mark those handled.
_QUIET_INTERRUPTS = (
    "window.addEventListener('unhandledrejection',function(e){if(e.reason===undefined)"
    "e.preventDefault();});"
)


def table(
    header: Sequence[str], rows: Sequence[Sequence[Any]], caption: str = "", tall: bool = False
) -> str:
    """An HTML table that scrolls sideways (and, ``tall``, down) instead of overflowing the page.

    Cells are escaped, `code` spans become <code>; numbers (and text that reads as one, such as
    "37.0%") are right-aligned, floats shown with 4 significant digits (`metrics.fmt`).
    """

    def cell(v: Any, tag: str) -> str:
        if isinstance(v, float | np.floating):
            return f'<{tag} class="num">{fmt(v)}</{tag}>'
        if isinstance(v, int | np.integer) and not isinstance(v, bool):
            return f'<{tag} class="num">{v}</{tag}>'
        text = _code(html.escape(str(v), quote=False))
        if tag == "td" and _NUMBER.fullmatch(str(v)):
            return f'<td class="num">{text}</td>'
        return f"<{tag}>{text}</{tag}>"

    head = "".join(cell(h, "th") for h in header)
    body = "".join("<tr>" + "".join(cell(c, "td") for c in r) + "</tr>" for r in rows)
    cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
    cls = "table-wrap tall" if tall else "table-wrap"
    return (
        f'<div class="{cls}"><table>{cap}<thead><tr>{head}</tr></thead>'
        f"<tbody>{body}</tbody></table></div>"
    )


_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*%?")


def _code(escaped: str) -> str:
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", escaped)


def paragraph(text: str) -> str:
    """Escaped text as a paragraph; `code` spans become <code>."""
    return "<p>" + _code(html.escape(text, quote=False)) + "</p>"


def display_note(figures: Sequence[go.Figure]) -> str:
    """What the page's figures show of the data: precision, decimation, animation frames."""
    traces = sum(_meta(f).get("traces", 0) for f in figures)
    cut = sum(_meta(f).get("decimated_traces", 0) for f in figures)
    text = (
        "Display: values are shown in single precision (7 significant digits; the result files "
        "keep double precision). "
        f"A time history of more than {MAX_POINTS} samples is decimated for display: its samples "
        f"are cut into about {MAX_POINTS // 2} equal buckets and each keeps its smallest and "
        f"largest value, so peaks and troughs stay visible. On this page {cut} of {traces} "
        "time-history traces are decimated"
        + (" (marked '(decimated)' in their legends)." if cut else ": every sample is shown.")
    )
    for f in figures:
        m = _meta(f)
        if "frames" in m:
            text += (
                f" The 3D view animates {m['frames']} of the run's {m['samples']} samples "
                f"(evenly spaced) and draws each trajectory through at most {TRAJECTORY_POINTS}."
            )
    return f'<p class="note" id="display-note">{html.escape(text)}</p>'


def page(
    title: str, sections: Sequence[Section], intro: str = "", footer: str = "", lead: str = ""
) -> str:
    """A complete HTML page: title, contents, sections, the display note; plotly.js inlined once.

    ``lead`` (under the title), ``intro`` (beside the contents: e.g. summary tables) and
    ``footer`` are HTML. Figures get the ids fig-1, fig-2, ... in page order.
    """
    figures: list[go.Figure] = []
    body: list[str] = []
    for s in sections:
        body.append(f'<section id="{s.slug()}"><h2>{_code(html.escape(s.title))}</h2>')
        for part in s.parts:
            if isinstance(part, go.Figure):
                figures.append(part)
                div = part.to_html(
                    full_html=False,
                    include_plotlyjs=False,
                    div_id=f"fig-{len(figures)}",
                    config=CONFIG,
                    default_width="100%",
                    default_height=f"{part.layout.height or 450}px",
                    auto_play=False,  # the 3D view waits for its play button
                )
                body.append(f'<div class="plot">{div}</div>')
            else:
                body.append(part)
        body.append("</section>")
    contents = "".join(
        f'<li><a href="#{s.slug()}">{_code(html.escape(s.title))}</a></li>' for s in sections
    )
    nav = f'<nav class="contents"><strong>Contents</strong><ol>{contents}</ol></nav>'
    head = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style>"
        f'<script type="text/javascript">{get_plotlyjs()}</script>'
        f"<script>{_QUIET_INTERRUPTS}</script></head>\n"
    )
    return (
        f'{head}<body><main><h1>{html.escape(title)}</h1>{lead}<div class="head">{intro}{nav}'
        "</div>\n" + "\n".join(body) + f"\n{display_note(figures)}{footer}</main></body></html>\n"
    )


def write_page(path: str | Path, text: str) -> Path:
    """Write a page atomically (a reader never sees half of it)."""
    from coulomb_formation.results import atomic_write

    path = Path(path)
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return path


# ---------------------------------------------------------------------------------------------
# the run page


def run_figures(ds: xr.Dataset) -> list[Section]:
    """The sections of a run's page: the 3D view and the time histories it has data for."""
    sections = []
    has_positions = "position" in ds or _has(ds, "theta", "psi", "l12", "l23")
    if has_positions:
        fig = formation_figure(ds)
        m = _meta(fig)
        notes = [
            "Drag to rotate, scroll to zoom, play or move the slider to see the formation move; "
            "click a legend entry to hide it."
        ]
        if "position" not in ds:
            notes.append(
                "Reduced model: the positions follow from θ, ψ, l12, l23 with equal masses and "
                "the centre of mass at the origin."
            )
        if m.get("sphere_scale", 1) != 1:
            notes.append(f"Spheres are magnified x{m['sphere_scale']:g} to be visible.")
        else:
            notes.append("Spheres are to scale.")
        if m.get("offset_factor"):
            notes.append(
                f"Craft 2's offset from the line 1-3 is drawn magnified x{m['offset_factor']:g} "
                "(black diamond and dotted trajectory); its true size is the time history "
                "'craft 2 from line 1-3' below."
            )
        sections.append(
            Section("Formation in the Hill frame (3D)", [paragraph(" ".join(notes)), fig])
        )
    potential = (
        "the potentials the run recorded."
        if "potential" in ds
        else "potentials of isolated spheres carrying those charges, V = q / (4 pi eps0 R "
        "(1 + R/lambda)) (docs/physics.md#coulomb), with the potential limit."
    )
    groups = [
        ("Line attitude and lengths", shape_panels(ds), "Targets dashed."),
        ("Charges and potentials", charge_panels(ds), "Charges of the craft and " + potential),
        ("Charge products", product_panels(ds), "Commanded products; realizable means real "
         "charges give them (Q12 Q13 Q23 >= 0)."),
        ("Coulomb forces", force_panels(ds), "Positive = repulsive."),
        ("Other outputs", other_panels(ds), "Every other time-dependent variable of the run."),
    ]  # fmt: skip
    hint = (
        " Drag to zoom (the panels of a figure share the time axis), double-click to reset, "
        "hover to read values, click a legend entry to hide a trace."
    )
    for title, panels, note in groups:
        if panels:
            sections.append(Section(title, [paragraph(note + hint), history_figure(panels)]))
    return sections


def run_page(ds: xr.Dataset, title: str | None = None, summary: Mapping | None = None) -> str:
    """The interactive page of one run (``report.html`` beside ``result.nc``).

    ``summary`` is the run's summary.json dict (`results.summary`; computed when not given).
    """
    from coulomb_formation.results import si_key
    from coulomb_formation.results import summary as run_summary

    info = dict(summary) if summary is not None else run_summary(ds)
    name = ds.attrs.get("scenario", "run")
    title = title or f"coulomb run {name}: {ds.attrs.get('controller', '')} on the " \
        f"{ds.attrs.get('model', '')} model"  # fmt: skip
    facts = [
        ("scenario", name),
        ("model", ds.attrs.get("model", "")),
        ("controller", ds.attrs.get("controller", "")),
        ("status", info.get("status", "")),
        ("duration (h)", float(info.get("duration_s", _t(ds)[-1])) / HOUR),
        ("output samples", ds.sizes["time"]),
        ("solver steps", info.get("solver_steps", "")),
        ("wall time (s)", info.get("wall_time_s", "")),
        (
            "made by",
            provenance.line(info.get("provenance") or provenance.from_attributes(ds.attrs)),
        ),
    ]
    if ds.attrs.get("gravity"):
        facts.insert(3, ("gravity", ds.attrs["gravity"]))
    fault = info.get("fault")
    if fault:
        facts.append(("fault", ", ".join(f"{k} {v}" for k, v in fault.items())))
    rows = [(k, v if v is not None else "") for k, v in facts]
    final, peak = info.get("final", {}), info.get("peak_abs", {})
    quantities = []
    for name in ds.data_vars:  # summary.json keys carry the SI unit; shown in display units
        key = si_key(ds, str(name))
        if key not in final and key not in peak:
            continue
        kind = units.kind_of(str(ds[name].attrs.get("units", "1")))

        def shown(v, kind=kind):
            if v is None or isinstance(v, str):
                return math.nan if v is None else v
            return units.to_display(kind, v) if kind else v

        head = units.label(str(name), kind) if kind else str(name)
        quantities.append((head, shown(final.get(key, "")), shown(peak.get(key, ""))))
    intro = table(("run", ""), rows) + table(("quantity", "final", "peak |.|"), quantities)
    lead = paragraph(
        "Made from the run's result.nc by coulomb-formation; the page is self-contained and "
        "works offline."
    )
    sections = run_figures(ds)
    toml = ds.attrs.get("scenario_toml")
    if isinstance(toml, str):
        sections.append(
            Section(
                "Scenario",
                [
                    f"<details><summary>complete scenario TOML</summary><pre>"
                    f"{html.escape(toml)}</pre></details>"
                ],
            )  # fmt: skip
        )
    return page(title, sections, intro, lead=lead)


# ---------------------------------------------------------------------------------------------
# the reproduction report: building blocks


def claim_section(
    title: str,
    claim: str,
    software_value: str,
    figure: go.Figure | None = None,
    note: str = "",
    anchor: str | None = None,
) -> Section:
    """One claim of the paper beside what the software finds, and its interactive plot.

    ``claim`` quotes the paper (labelled as its claim); ``software_value`` is the software's
    number(s), as text; ``note`` says how it was found.
    """
    parts: list[str | go.Figure] = [
        '<div class="claim">'
        f'<div class="paper"><h3>the paper claims</h3>{paragraph(claim)}</div>'
        f'<div class="software"><h3>this software finds</h3>{paragraph(software_value)}</div>'
        "</div>"
    ]
    if note:
        parts.append(paragraph(note))
    if figure is not None:
        parts.append(figure)
    return Section(title, parts, anchor)


KEEPING_QUANTITIES = (("theta", "θ (rad)", "rad"), ("psi", "ψ (rad)", "rad"),
                      ("l12", "l12 (m)", "m"), ("l23", "l23 (m)", "m"))  # fmt: skip


def keeping_comparison(
    runs: Mapping[str, xr.Dataset | None],
    title: str = "",
    quantities: Sequence[tuple[str, str, str]] = KEEPING_QUANTITIES,
    max_points: int = 3000,
) -> go.Figure:
    """Several runs (e.g. the three controllers) on one figure, one row per quantity: each run
    is one legend entry that shows or hides it in every row. Targets from the first run's
    scenario are dashed lines. A run that is None (not run, failed to start) is left out; it
    keeps its colour, so that a run has the same colour in figures of the same ``runs`` keys."""
    colour = {k: COLORS[j % len(COLORS)] for j, k in enumerate(runs)}
    present = {k: ds for k, ds in runs.items() if ds is not None}
    panels = []
    for r, (name, label, unit) in enumerate(quantities):
        series = [
            Series(run, _t(ds), ds[name].values, colour[run], group=run, show_legend=r == 0)
            for run, ds in present.items()
            if name in ds
        ]
        first = next(iter(present.values()), None)
        target = _target(first, name) if first is not None else None
        refs = [(f"target {target:g} {unit}", target)] if target is not None else []
        panels.append(Panel(label, series, refs, unit))
    fig = history_figure(panels, title, row_height=190, max_points=max_points)
    fig.update_layout(hovermode="x")
    return fig


# ---------------------------------------------------------------------------------------------
# the campaign page


CAMPAIGN_QUANTITIES = KEEPING_QUANTITIES
#: The histograms of a campaign page made without the campaign report's panels
#: (`campaign_report.distribution_panels`, which knows the scenario's targets and output step).
DEFAULT_PANELS = (
    Histogram("settling_time_s", "settling time", "time"),
    Histogram("length_settling_time_s", "length settling time", "time"),
    Histogram("peak_charge_C", "peak |q|", "charge"),
    Histogram("peak_potential_V", "peak sphere potential", "potential"),
    Histogram("window_max_error_theta", "max |θ − θ_d| over the final window", "angle", 1.0),
    Histogram("window_max_error_l12", "max |l12 − l12_d| over the final window", "length"),
)


def envelope_figure(
    time_s: np.ndarray,
    envelopes: Mapping[str, np.ndarray],
    percentiles: Sequence[float] = (5, 25, 50, 75, 95),
    quantities: Sequence[tuple[str, str, str]] = CAMPAIGN_QUANTITIES,
) -> go.Figure:
    """Percentile bands over time: outer and inner bands filled, the median a line.

    ``envelopes[k]`` is (len(percentiles), time) with percentiles in increasing order.
    """
    p = list(percentiles)
    mid = len(p) // 2
    rows = [q for q in quantities if q[0] in envelopes]
    fig = make_subplots(rows=max(len(rows), 1), cols=1, shared_xaxes=True, vertical_spacing=0.045)
    hours = display_array(np.asarray(time_s, dtype=float) / HOUR)
    pairs = [(i, len(p) - 1 - i) for i in range(mid)]
    shades = ("rgba(31,119,180,0.18)", "rgba(31,119,180,0.35)", "rgba(31,119,180,0.5)")
    for r, (name, label, unit) in enumerate(rows, start=1):
        env = np.asarray(envelopes[name], dtype=float)
        for j, (lo, hi) in enumerate(pairs):
            group = f"{p[lo]:g}-{p[hi]:g} %"
            for k, idx in enumerate((lo, hi)):
                fig.add_trace(
                    go.Scatter(
                        x=hours,
                        y=display_array(env[idx]),
                        mode="lines",
                        line=dict(width=0),
                        fill="tonexty" if k else None,
                        fillcolor=shades[j % len(shades)],
                        name=group,
                        legendgroup=group,
                        showlegend=r == 1 and k == 1,
                        hovertemplate=f"p{p[idx]:g}: %{{y:.6g}} {unit}<extra></extra>",
                    ),
                    row=r,
                    col=1,
                )
        if len(p) % 2:
            fig.add_trace(
                go.Scatter(
                    x=hours,
                    y=display_array(env[mid]),
                    mode="lines",
                    line=dict(color=COLORS[0], width=1.5),
                    name=f"median (p{p[mid]:g})",
                    legendgroup="median",
                    showlegend=r == 1,
                    hovertemplate=f"median: %{{y:.6g}} {unit}<extra></extra>",
                ),
                row=r,
                col=1,
            )
        fig.update_yaxes(title_text=label, row=r, col=1)
    fig.update_xaxes(title_text="time (h)", row=len(rows), col=1)
    fig.update_layout(template=_TEMPLATE, height=190 * len(rows) + 120, hovermode="x")
    _note_display(fig, traces=len(fig.data))
    return fig


def histogram_figure(
    per_run: Mapping[str, np.ndarray],
    panels: Sequence[Histogram] = DEFAULT_PANELS,
    columns: int = 3,
) -> go.Figure:
    """Histograms of per-run statistics in display units (finite values; the count of runs on
    the y axes), as distributions.png draws them (`campaign_figures`): a panel without finite
    values says why, a statistic equal in every run to round-off is said in words, not drawn."""
    shown = [p for p in panels if p.key in per_run]
    rows = max(-(-len(shown) // columns), 1)
    fig = make_subplots(rows=rows, cols=columns, horizontal_spacing=0.08, vertical_spacing=0.2)
    for i, p in enumerate(shown):
        r, c = divmod(i, columns)
        values = np.asarray(per_run[p.key], dtype=float)
        finite = values[np.isfinite(values)]
        missing = int(values.size - finite.size)
        label = units.label(p.name, p.kind) + (f" ({missing} NaN)" if missing else "")
        text = None
        if finite.size == 0:
            text = p.empty
        elif finite.size > 1 and constant_value(finite, p.scale_si) is not None:
            text = constant_text(p, finite)
        if text is None:
            fig.add_trace(
                go.Histogram(
                    x=display_array(units.to_display(p.kind, finite)), nbinsx=30, name=p.name,
                    showlegend=False, marker_color=COLORS[0],
                    hovertemplate="%{x}: %{y} runs<extra></extra>",
                ),
                row=r + 1,
                col=c + 1,
            )  # fmt: skip
        else:
            fig.add_annotation(
                text="<br>".join(textwrap.wrap(text, 40)), showarrow=False, x=0.5, y=0.5,
                xref="x domain" if i == 0 else f"x{i + 1} domain",
                yref="y domain" if i == 0 else f"y{i + 1} domain",
            )  # fmt: skip
        note = f"<br><sub>{p.note}</sub>" if p.note else ""
        fig.update_xaxes(title_text=label + note, row=r + 1, col=c + 1)
        fig.update_yaxes(title_text="runs (count)", row=r + 1, col=c + 1)
    fig.update_layout(template=_TEMPLATE, height=320 * rows + 60, hovermode="closest",
                      bargap=0.05)  # fmt: skip
    return fig


def run_picker_figure(
    store: xr.Dataset,
    runs: Sequence[int],
    labels: Sequence[str] | None = None,
    quantities: Sequence[tuple[str, str, str]] = CAMPAIGN_QUANTITIES,
    max_points: int = 1500,
) -> go.Figure:
    """Time histories of the chosen runs (indices along ``run``), one at a time from a menu."""
    runs = list(runs)
    labels = list(labels) if labels is not None else [f"run {i}" for i in runs]
    rows = [q for q in quantities if q[0] in store]
    t = np.asarray(store["time"].values, dtype=float)
    fig = make_subplots(rows=max(len(rows), 1), cols=1, shared_xaxes=True, vertical_spacing=0.045)
    decimated = 0
    for j, i in enumerate(runs):
        for r, (name, label, unit) in enumerate(rows, start=1):
            tt, y, cut = decimate(t, store[name].isel(run=i).values, max_points)
            decimated += cut
            fig.add_trace(
                go.Scatter(
                    x=display_array(tt / HOUR),
                    y=display_array(y),
                    mode="lines",
                    line=dict(color=COLORS[0], width=1.5),
                    name=labels[j],
                    visible=j == 0,
                    showlegend=False,
                    hovertemplate=f"%{{y:.6g}} {unit}<extra>{html.escape(labels[j])}</extra>",
                ),
                row=r,
                col=1,
            )
            fig.update_yaxes(title_text=label, row=r, col=1)
    per = len(rows)
    buttons = [
        dict(
            label=labels[j],
            method="update",
            args=[
                {"visible": [k // per == j for k in range(per * len(runs))]},
                {"title.text": f"{labels[j]}"},
            ],
        )
        for j in range(len(runs))
    ]
    fig.update_xaxes(title_text="time (h)", row=len(rows), col=1)
    fig.update_layout(
        template=_TEMPLATE,
        height=190 * len(rows) + 140,
        hovermode="x",
        title=dict(text=labels[0] if labels else "", x=0.3),
        updatemenus=[dict(buttons=buttons, direction="down", x=0.0, xanchor="left", y=1.08,
                          yanchor="bottom", showactive=True)],
    )  # fmt: skip
    _note_display(fig, traces=len(fig.data), decimated_traces=decimated)
    return fig


def pick_runs(per_run: Mapping[str, np.ndarray], count: int = 40) -> tuple[list[int], list[str]]:
    """Runs for the picker: every failed run (up to a quarter of ``count``), the runs with the
    largest theta and l12 errors (over the final window), then evenly spaced ones, in run
    order; with labels."""
    n = len(per_run["run"])
    status = np.asarray(per_run.get("status", np.full(n, "ok")), dtype=object)
    chosen: dict[int, str] = {}
    for i in np.nonzero(status != "ok")[0][: max(count // 4, 1)]:
        chosen[int(i)] = str(status[i])
    for q in ("theta", "l12"):  # the final-window maxima (campaign_report), else final errors
        key = next((k for k in (f"window_max_error_{q}", f"final_error_{q}") if k in per_run), "")
        if key:
            err = np.where(np.isfinite(per_run[key]), per_run[key], -np.inf)
            for i in np.argsort(err)[::-1][: max(count // 8, 1)]:
                chosen.setdefault(int(i), f"largest {q} error")
    for i in even_indices(n, max(count - len(chosen), 0)):
        if len(chosen) >= count:
            break
        chosen.setdefault(int(i), "")
    order = sorted(chosen)
    run_ids = np.asarray(per_run["run"])
    labels = [f"run {run_ids[i]}" + (f" ({chosen[i]})" if chosen[i] else "") for i in order]
    return order, labels


def campaign_page(
    store: xr.Dataset,
    per_run: Mapping[str, np.ndarray],
    envelopes: Mapping[str, np.ndarray],
    *,
    percentiles: Sequence[float] = (5, 25, 50, 75, 95),
    success_rate: float | None = None,
    summary_rows: Sequence[Sequence[Any]] = (),
    title: str | None = None,
    picker_runs: int = 40,
    table_rows: int = 200,
    panels: Sequence[Histogram] = DEFAULT_PANELS,
) -> str:
    """The interactive page of a campaign: envelopes, histograms, a run picker, tables.

    ``per_run`` maps statistic names to arrays over the runs (``run`` and ``status`` included;
    campaign_statistics); ``envelopes[k]`` is (len(percentiles), time) for k = theta, psi, l12,
    l23; ``summary_rows`` are (statistic, unit, p5, median, p95, max) rows.
    """
    n = store.sizes["run"]
    status = np.asarray(per_run.get("status", []), dtype=object)
    counts = {s: int((status == s).sum()) for s in ("ok", "failed", "pending")}
    title = title or f"campaign {store.attrs.get('scenario', '')}: {n} runs"
    facts = [
        ("scenario", store.attrs.get("scenario", "")),
        ("runs", n),
        ("seed", store.attrs.get("seed", "")),
        ("dispersed", ", ".join(store.attrs.get("dispersed_keys", []))),
        ("ok / failed / pending", f"{counts['ok']} / {counts['failed']} / {counts['pending']}"),
        ("store made by", provenance.line(provenance.from_attributes(store.attrs))),
        ("page made by", provenance.line()),
    ]
    if success_rate is not None:
        facts.append(("success rate (%)", 100.0 * success_rate))
    intro = table(("campaign", ""), facts)
    sections = [
        Section(
            "Percentile envelopes",
            [
                paragraph(
                    f"Percentiles {', '.join(f'{x:g}' for x in percentiles)} % over the finished "
                    "runs at each output time. Click a band in the legend to hide it."
                ),
                envelope_figure(store["time"].values, envelopes, percentiles),
            ],
        ),
        Section(
            "Distributions over the runs",
            [
                paragraph(
                    "NaN values (runs that never settle, no realizable charge) are left out "
                    "and counted on the axis."
                ),
                histogram_figure(per_run, panels),
            ],  # fmt: skip
        ),
    ]
    if summary_rows:
        sections.append(
            Section(
                "Statistics",
                [table(("statistic", "unit", "p5", "median", "p95", "max"), summary_rows)],
            )
        )
    picked, labels = pick_runs(per_run, picker_runs)
    if picked:
        sections.append(
            Section(
                "Run picker",
                [
                    paragraph(
                        f"{len(picked)} of the {n} runs are embedded (failed runs, those with the "
                        "largest errors over the final window, and evenly spaced ones); choose "
                        "one. "
                        "Every run is in the store and in runs.csv."
                    ),
                    run_picker_figure(store, picked, labels),
                ],
            )
        )
    keys = [k for k in per_run if np.ndim(per_run[k]) == 1]
    shown = even_indices(n, table_rows)
    rows = [[_cell(per_run[k][i]) for k in keys] for i in shown]
    sections.append(
        Section(
            "Runs",
            [
                paragraph(
                    f"{len(shown)} of {n} runs"
                    + (" (evenly spaced; all of them are in runs.csv)" if len(shown) < n else "")
                ),
                table(keys, rows, tall=True),
            ],
        )
    )
    return page(title, sections, intro)


def _cell(v: Any) -> Any:
    if isinstance(v, np.bool_ | bool):
        return str(bool(v))
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v
