"""Datasets, pages and checks for the HTML tests (tests/test_html.py, tests/test_html_browser.py,
tests/test_report.py).

The runs are the session's (conftest.py: `paper_run`, `truth_cli_run`); for the unit tests of
the page builders a campaign-store-like Dataset is made from the paper run (perturbed copies
along ``run``, one failed run) and a reproduce-style page from plain building blocks.
"""

from __future__ import annotations

import re

import numpy as np
import xarray as xr

from coulomb_formation.reporting import html as h
from coulomb_formation.reporting.campaign_report import campaign_statistics, envelopes


def assert_self_contained(text: str) -> None:
    """plotly.js inlined once in the head; nothing else that refers to another file or host (the
    bundle itself names URLs of features not used here: maps, the logo)."""
    bundle = f'<script type="text/javascript">{h.get_plotlyjs()}</script>'
    assert text.count(bundle) == 1 and text.index(bundle) < text.index("<body>")
    rest = text.replace(bundle, "")
    assert "Plotly.newPlot(" in rest
    assert rest.count("<script") == rest.count("</script>")
    assert not re.search(r"<script[^>]*\bsrc\s*=", rest)  # every script inline
    assert not re.search(r"<link\b|<iframe\b|<img\b|@import", rest)
    assert not re.search(r"https?:|//cdn|file:", rest)
    assert 'id="display-note"' in rest


def synthetic_store(ds: xr.Dataset, n: int = 8, seed: int = 0) -> xr.Dataset:
    """A campaign-store-like Dataset (run x time) of ``n`` perturbed copies of a reduced run:
    the errors from the targets scaled by 1 +- 2 %, the last run failed half way (NaN after)."""
    rng = np.random.default_rng(seed)
    target = h.scenario_of(ds)["target"]
    runs = []
    for _ in range(n):
        r = ds.copy(deep=True)
        scale = 1.0 + 0.02 * rng.standard_normal()
        for k in ("theta", "psi", "l12", "l23"):
            r[k] = target[k] + (r[k] - target[k]) * scale
        runs.append(r)
    store = xr.concat(runs, dim="run", data_vars="all", coords="minimal", compat="override")
    store = store.assign_coords(run=np.arange(n))
    half = store.sizes["time"] // 2
    for k in ("theta", "psi", "l12", "l23", "q1", "q2", "q3"):
        store[k][-1, half:] = np.nan
    store["status"] = ("run", np.array(["ok"] * (n - 1) + ["failed"], dtype=object))
    store["failure_reason"] = ("run", np.array([""] * (n - 1) + ["nonfinite"], dtype=object))
    store["initial.l12"] = ("run", 41.0 + 0.1 * rng.standard_normal(n))
    store.attrs.update(dispersed_keys=["initial.l12"], seed=seed, runs=n)
    return store


def campaign_html(store: xr.Dataset) -> str:
    """The campaign page from campaign-report's own statistics of ``store``."""
    _, per_run, rate = campaign_statistics(store)
    env = envelopes(store)
    rows = [
        (k, "", *np.nanpercentile(v, [5, 50, 95]).tolist(), float(np.nanmax(v)))
        for k, v in per_run.items()
        if k.startswith("final_error")
    ]
    return h.campaign_page(store, per_run, env, success_rate=rate, summary_rows=rows)


def reproduce_sections(paper: xr.Dataset, truth: xr.Dataset) -> list[h.Section]:
    """A reproduce-style page: a claim with its plot, a comparison of three runs, a table."""
    shape = h.history_figure(h.shape_panels(paper), "lengths and angles")
    runs = {
        "paper-smc, reduced": paper,
        "constant-charge, truth": truth,
        "paper-smc, reduced, first hour": paper.sel(time=slice(0, 3600.0)),
    }
    rows = [(k, float(ds["l12"].values[-1]), float(ds["l23"].values[-1])) for k, ds in runs.items()]
    return [
        h.claim_section(
            "Lengths and angles",
            "l12 -> 40 m, l23 -> 30 m, theta and psi -> 0 after about 8 h (the paper's claim)",
            f"final l12 = {float(paper['l12'][-1]):.4f} m, l23 = {float(paper['l23'][-1]):.4f} m",
            shape,
            note="From the run `paper`.",
        ),
        h.Section(
            "Three runs side by side",
            [h.keeping_comparison(runs, "runs toggled from the legend")],
        ),
        h.Section("Final lengths", [h.table(("run", "l12 (m)", "l23 (m)"), rows)]),
    ]
