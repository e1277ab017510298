"""``distributions.png`` of ``coulomb campaign-report``: histograms of per-run statistics that say
what they show.

Each panel is a `Panel`: a per-run statistic (SI, as in runs.csv), its display unit
(`reporting.units`) and a note. A panel whose runs have no finite value (a settling time where
no run settles) says so in words instead of drawing empty axes; a statistic equal in every run
to round-off (say a length error of 1.9e-13 m around a 40 m target) gets its value in words
instead of a histogram of one bar; the y axes count runs (integer ticks); the x axes have few
enough ticks for their labels not to overlap (`MaxNLocator`, scientific notation with an offset
for very small or large values), checked by tests/test_campaign_report.py.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from coulomb_formation.reporting import units
from coulomb_formation.reporting.figures import histogram_bins

#: Relative spread (to max(|median|, the panel's scale)) below which a statistic is constant.
CONSTANT_RTOL = 1e-12


@dataclass(frozen=True)
class Panel:
    """One histogram: ``key`` of the per-run statistics (SI), its quantity name and display
    ``kind`` (`units.DISPLAY`), ``scale_si``: the size of the quantity it is an error or a peak
    of (e.g. the 40 m target length), for telling a constant at round-off from a spread; ``note``:
    a line under the axis label (e.g. the output grid that quantises a settling time);
    ``empty``: why a panel without finite values is empty; ``step_si``: the grid of the values
    (bars one step wide, centred on the grid, where that makes at most 60 bars)."""

    key: str
    name: str
    kind: str
    scale_si: float = 0.0
    note: str = ""
    empty: str = "no finite value"
    #: the grid the values lie on (SI; e.g. the output step of a settling time): one bar per step
    step_si: float = 0.0


def constant_value(values: np.ndarray, scale: float = 0.0) -> float | None:
    """The common value of ``values`` if their spread is within `CONSTANT_RTOL` of
    max(|median|, ``scale``) (equal to round-off), else None."""
    centre = float(np.median(values))
    spread = float(np.ptp(values))
    return centre if spread <= CONSTANT_RTOL * max(abs(centre), abs(scale)) else None


def constant_text(p: Panel, values: np.ndarray) -> str:
    """What a panel of a constant statistic says: its range in every run, and why no bars."""
    lo, hi = (float(units.to_display(p.kind, v)) for v in (values.min(), values.max()))
    shown = f"{lo:.2g}" if f"{lo:.2g}" == f"{hi:.2g}" else f"{lo:.2g} to {hi:.2g}"
    scale = f" of {p.scale_si:g} {units.unit(p.kind).symbol}" if p.scale_si else ""
    return (
        f"every run ({values.size}): {shown} {units.unit(p.kind).symbol}, the same to "
        f"round-off{scale}: no histogram"
    )


def distributions_figure(per_run: dict[str, np.ndarray], panels: list[Panel], title: str) -> Figure:
    """Histograms of ``panels`` of ``per_run`` (2 rows of 3 for 6 panels), as the module says."""
    columns = 3
    rows = max(-(-len(panels) // columns), 1)
    fig = Figure(figsize=(13, 3.4 * rows + 0.6), layout="constrained")
    fig.suptitle(title)
    axes = np.atleast_1d(fig.subplots(rows, columns)).ravel()
    for ax, p in zip(axes, panels, strict=False):
        raw = np.asarray(per_run[p.key], dtype=float)
        finite = raw[np.isfinite(raw)]
        label = units.label(p.name, p.kind)
        ax.set_xlabel(label + (f"\n{p.note}" if p.note else ""))
        ax.set_ylabel("runs (count)")
        const = constant_value(finite, p.scale_si) if finite.size else None
        if not finite.size or const is not None:
            text = (
                f"{p.empty} (0 of {raw.size} runs)" if not finite.size else constant_text(p, finite)
            )
            ax.text(0.5, 0.5, textwrap.fill(text, 36), ha="center", va="center",
                    transform=ax.transAxes)  # fmt: skip
            ax.set_ylabel("")
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        v = units.to_display(p.kind, finite)
        step = float(units.to_display(p.kind, p.step_si)) if p.step_si else 0.0
        if step and (v.max() - v.min()) / step <= 60:
            edges = step * (np.arange(round(v.min() / step), round(v.max() / step) + 2) - 0.5)
            ax.hist(v, bins=edges)
        else:
            bins, span = histogram_bins(v, bins=int(np.clip(2 * np.sqrt(v.size), 5, 30)))
            ax.hist(v, bins=bins, range=span)
        ax.xaxis.set_major_locator(MaxNLocator(nbins=4))
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4), useOffset=True)
        ax.grid(alpha=0.3)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    return fig


def save_distributions(
    per_run: dict[str, np.ndarray], panels: list[Panel], title: str, path: Path
) -> Path:
    """`distributions_figure` written to ``path`` (PNG, 120 dpi)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    distributions_figure(per_run, panels, title).savefig(path, dpi=120)
    return path
