"""Figures of a run, in the layout of the seed paper's Figures 3-6 (hours on the time axis)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

C2_TO_UC2 = 1e12


def _panel(ax, hours, series, ylabel, title):
    for label, values in series:
        ax.plot(hours, values, label=label, lw=1.4)
    ax.set_xlabel("time (h)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()


def paper_figures(ds: xr.Dataset, folder: Path) -> list[Path]:
    """Write fig3_lengths.png, fig4_angles.png, fig5_charge_products.png, fig6_forces.png."""
    folder.mkdir(parents=True, exist_ok=True)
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
        fig, ax = plt.subplots(figsize=(6.4, 4.0), constrained_layout=True)
        _panel(ax, hours, series, ylabel, f"{title} — {name}")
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
        path = folder / filename
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths
