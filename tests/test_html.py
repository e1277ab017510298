"""The interactive HTML pages without a browser: self-contained, sized, units on every axis,
decimation that keeps the extremes, 3D positions consistent with the states they come from."""

import re

import numpy as np
import plotly.graph_objects as go
import pytest
import xarray as xr
from html_support import (
    assert_self_contained,
    campaign_html,
    campaign_statistics,
    envelopes,
    reproduce_sections,
    synthetic_store,
)

from coulomb_formation.reporting import html as h

UNIT = re.compile(r"\([^()]+\)")
MB = 1e6


@pytest.fixture(scope="module")
def paper(paper_run):
    return paper_run[1]


@pytest.fixture(scope="module")
def truth(truth_cli_run):
    return truth_cli_run[1]


def figures_of(sections):
    return [p for s in sections for p in s.parts if isinstance(p, go.Figure)]


def axis_problems(fig: go.Figure) -> list[str]:
    """Axes used by a trace whose title has no unit in parentheses (a shared x axis counts by
    the axis it matches)."""
    lay = fig.layout
    problems = []
    for trace in fig.data:
        if trace.type in ("scatter3d", "mesh3d"):
            scene = lay[trace.scene or "scene"]
            for name in ("xaxis", "yaxis", "zaxis"):
                if not UNIT.search(scene[name].title.text or ""):
                    problems.append(f"{trace.name}: scene {name}")
            continue
        for letter in ("x", "y"):
            ref = trace[f"{letter}axis"] or letter
            axis = lay[f"{letter}axis{ref[1:]}"]
            if axis.matches:
                axis = lay[f"{letter}axis{axis.matches[1:]}"]
            if not UNIT.search(axis.title.text or ""):
                problems.append(f"{trace.name}: {letter}axis {ref} {axis.title.text!r}")
    return problems


def test_decimation_keeps_every_bucket_extreme_and_the_ends():
    rng = np.random.default_rng(3)
    n, m = 100_003, 6000
    t = np.arange(n, dtype=float)
    y = np.cumsum(rng.standard_normal(n))
    y[500] = 1e6  # a spike a uniform subsample would likely miss
    y[70_000:70_010] = np.nan
    td, yd, cut = h.decimate(t, y, m)
    assert cut and len(td) <= 1.01 * m
    assert np.all(np.diff(td) > 0) and td[0] == 0 and td[-1] == n - 1
    assert np.nanmax(yd) == 1e6 and np.nanmin(yd) == np.nanmin(y)
    kept = set(td.astype(int))
    size = -(-n // (m // 2))
    for start in range(0, n, size):  # each bucket's min and max survive
        block = y[start : start + size]
        if np.isfinite(block).any():
            assert start + int(np.nanargmax(block)) in kept
            assert start + int(np.nanargmin(block)) in kept
    assert np.isnan(yd).any()  # the gap stays a gap
    short = np.arange(10.0)
    assert h.decimate(short, short, m)[2] is False


def test_nice_factor():
    assert [h.nice_factor(x) for x in (0.3, 1, 1.5, 3, 7, 23, 999)] == [1, 1, 1, 2, 5, 20, 500]
    assert [h.nice_factor(x, up=True) for x in (1.5, 3, 7, 23, 1000)] == [2, 5, 10, 50, 1000]


@pytest.mark.slow
def test_reduced_positions_reproduce_the_states(paper):
    pos = h.craft_positions_m(paper)
    assert pos.shape == (paper.sizes["time"], 3, 3)
    np.testing.assert_allclose(
        np.linalg.norm(pos[:, 1] - pos[:, 0], axis=-1), paper["l12"], rtol=1e-12
    )
    np.testing.assert_allclose(
        np.linalg.norm(pos[:, 2] - pos[:, 1], axis=-1), paper["l23"], rtol=1e-12
    )
    np.testing.assert_allclose(pos.mean(axis=1), 0, atol=1e-10)  # centre of mass at the origin
    b = pos[:, 2] - pos[:, 0]
    theta = np.arctan2(-b[:, 2], np.hypot(b[:, 0], b[:, 1]))  # docs/physics.md#frames
    np.testing.assert_allclose(theta, paper["theta"], atol=1e-12)
    np.testing.assert_allclose(np.arctan2(b[:, 1], b[:, 0]), paper["psi"], atol=1e-12)


@pytest.mark.slow
def test_truth_view_shows_craft_2_offset_magnified(truth):
    fig = h.formation_figure(truth)
    meta = fig.layout.meta
    factor = meta["offset_factor"]
    assert factor >= 1 and meta["sphere_scale"] == 1  # 1 m spheres at 40 m: to scale
    segment = next(t for t in fig.data if t.name.startswith("craft 2 off the line 1-3"))
    index = list(fig.data).index(segment)
    last = fig.frames[-1].data[fig.frames[-1].traces.index(index)]
    shown = np.linalg.norm(
        np.array([last.x[1] - last.x[0], last.y[1] - last.y[0], last.z[1] - last.z[0]])
    )
    true = float(truth["middle_offset"].values[-1])  # the simulation's own middle_offset
    assert shown == pytest.approx(factor * true, rel=1e-5, abs=1e-6)
    assert meta["frames"] == len(fig.frames) == min(h.FRAMES, truth.sizes["time"])


@pytest.mark.slow
def test_sphere_radius_to_scale_or_magnified_and_labelled(paper):
    fig = h.formation_figure(paper)
    mesh = next(t for t in fig.data if t.type == "mesh3d")
    radius = h.craft_radii_m(paper, 3)[0]
    assert (np.max(mesh.z) - np.min(mesh.z)) / 2 == pytest.approx(radius, rel=1e-3)
    assert "to scale" in mesh.name
    small = h.formation_figure(paper, radii_m=np.array([0.01]))
    mesh = next(t for t in small.data if t.type == "mesh3d")
    scale = small.layout.meta["sphere_scale"]
    assert scale > 1 and f"magnified x{scale:g}" in mesh.name
    assert (np.max(mesh.z) - np.min(mesh.z)) / 2 == pytest.approx(0.01 * scale, rel=1e-3)


@pytest.mark.slow
def test_every_axis_has_a_unit(paper, truth):
    figs = figures_of(h.run_figures(paper)) + figures_of(h.run_figures(truth))
    figs += figures_of(reproduce_sections(paper, truth))
    store = synthetic_store(paper)
    _, stats, _ = campaign_statistics(store)
    figs += [
        h.envelope_figure(store["time"].values, envelopes(store)),
        h.histogram_figure(stats),
        h.run_picker_figure(store, [0, 7]),
    ]
    assert len(figs) >= 14
    problems = [p for f in figs for p in axis_problems(f)]
    assert not problems, problems


def test_an_axis_without_unit_is_caught():
    fig = h.history_figure([h.Panel("no unit here", [h.Series("a", np.arange(3.0), np.ones(3))])])
    assert axis_problems(fig)


@pytest.mark.slow
def test_pages_are_self_contained_with_a_display_note(paper, truth):
    pages = [h.run_page(paper), h.run_page(truth), campaign_html(synthetic_store(paper))]
    pages.append(h.page("reproduce", reproduce_sections(paper, truth)))
    for text in pages:
        assert_self_contained(text)
        assert len(text) < 8 * MB
    assert "every sample is shown" in pages[0]


def long_truth_like(ds: xr.Dataset, hours: float, dt_s: float) -> xr.Dataset:
    """The truth run's variables on a longer grid (its samples repeated): the size of a page."""
    t = np.arange(0.0, hours * 3600.0 + dt_s / 2, dt_s)
    idx = np.arange(len(t)) % ds.sizes["time"]
    out = ds.isel(time=idx).assign_coords(time=t)
    out.attrs = dict(ds.attrs)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("dt_s", [60.0, 1.0])
def test_a_96_h_truth_page_stays_under_10_mb(truth, dt_s):
    ds = long_truth_like(truth, 96.0, dt_s)
    text = h.run_page(ds)
    assert_self_contained(text)
    assert len(text.encode()) <= 10 * MB
    decimated = dt_s < 60
    assert ("(decimated)" in text) == decimated
    if decimated:  # 345 601 samples: shown as min/max buckets, said on the page
        assert re.search(r"On this page (\d+) of \1 time-history traces are decimated", text)


@pytest.mark.slow
def test_optional_outputs_get_their_panels(paper):
    ds = paper.copy()
    t = ds["time"].values
    ds["power"] = (("time", "craft"), np.ones((len(t), 3)), {"units": "W"})
    ds["emitter_current"] = (("time", "craft"), np.full((len(t), 3), 2e-3), {"units": "A"})
    ds = ds.assign_coords(craft=[1, 2, 3])
    figs = figures_of(h.run_figures(ds))
    labels = [f.layout[k].title.text for f in figs for k in f.layout if k.startswith("yaxis")]
    assert "power (W)" in labels and "emitter_current (mA)" in labels  # emitters: milliamperes
    other = next(f for f in figs if any(t.name == "emitter_current 2" for t in f.data))
    trace = next(t for t in other.data if t.name == "emitter_current 2")
    assert np.allclose(trace.y, 2.0)  # shown in milliamperes


@pytest.mark.slow
def test_a_run_stopped_by_a_fault_and_four_craft_get_pages(paper, truth):
    stopped = paper.copy(deep=True)
    half = stopped.sizes["time"] // 2
    for name in ("theta", "psi", "l12", "l23", "q1", "q2", "q3"):
        stopped[name][half:] = np.nan
    stopped.attrs.update(status="nonfinite", fault_kind="nonfinite", fault_time_s=3600.0)
    text = h.run_page(stopped)
    assert_self_contained(text)
    assert "nonfinite" in text
    fig = h.formation_figure(stopped)
    assert np.all(np.isfinite(fig.layout.scene.xaxis.range))
    # four craft on the truth model: no reduced states, one charge per craft
    four = xr.Dataset(
        {
            "position": (("time", "craft", "axis"),
                         np.concatenate([truth["position"].values,
                                         truth["position"].values[:, :1] + 5.0], axis=1)),
            "charge": (("time", "craft"), np.zeros((truth.sizes["time"], 4)), {"units": "C"}),
        },
        coords={"time": truth["time"], "craft": [1, 2, 3, 4], "axis": ["x", "y", "z"]},
        attrs={k: v for k, v in truth.attrs.items() if k != "solver_steps"},
    )  # fmt: skip
    sections = h.run_figures(four)
    assert [s.title for s in sections][:2] == [
        "Formation in the Hill frame (3D)",
        "Charges and potentials",
    ]
    fig3d = figures_of(sections)[0]
    assert sum(t.type == "mesh3d" for t in fig3d.data) == 4
    assert not any(t.name == "line 1-3" for t in fig3d.data)
    assert_self_contained(h.run_page(four))


@pytest.mark.slow
def test_every_png_axis_has_a_unit(paper, monkeypatch, tmp_path):
    """The PNG figures (reporting/figures.py) of a run, of runs overlaid and of a campaign: a
    unit in parentheses on every axis label (a shared x axis: on the bottom row's)."""
    from coulomb_formation.reporting import campaign_figures, figures

    saved = []
    monkeypatch.setattr(figures, "_save", lambda fig, path, dpi: saved.append(fig) or path)
    figures.paper_figures(paper, tmp_path)
    figures.overlay_figure([("a", paper), ("b", paper)], tmp_path / "o.png", "two runs")
    store = synthetic_store(paper)
    _, stats, _ = campaign_statistics(store)
    hours = store["time"].values / 3600
    figures.envelopes_figure(hours, envelopes(store), tmp_path / "e.png", "envelopes")
    saved.append(campaign_figures.distributions_figure(stats, list(h.DEFAULT_PANELS), "runs"))
    assert len(saved) >= 7  # 4 of the run, the overlay, the two of the campaign
    problems = []
    for fig in saved:
        for ax in fig.axes:
            if not ax.get_visible() or (ax.texts and not len(ax.get_yticks())):
                continue  # unused, or a panel said in words (no values to read off an axis)
            shared = ax.get_shared_x_axes().get_siblings(ax)
            xlabels = [a.get_xlabel() for a in shared]
            if not any(UNIT.search(x) for x in xlabels):
                problems.append(f"{ax.get_title() or fig}: x {xlabels}")
            if not UNIT.search(ax.get_ylabel()):
                problems.append(f"{ax.get_title() or fig}: y {ax.get_ylabel()!r}")
    assert not problems, problems


@pytest.mark.slow
def test_run_page_shows_the_summary_in_display_units_with_its_provenance(paper):
    from coulomb_formation.results import summary

    info = summary(paper)
    text = h.run_page(paper, summary=info)
    q12 = info["final"]["Q12_C2"]
    row = re.search(r"Q12 \(μC²\)</td>\s*<td[^>]*>([^<]+)</td>", text)
    assert row is not None, "no Q12 row in display units"
    assert float(row.group(1)) == pytest.approx(q12 * 1e12, rel=1e-3)
    assert "_C2" not in text.split("<table", 2)[2].split("</table>")[0]  # no SI key as a row name
    commit = info["provenance"]["commit"]
    assert commit is None or commit[:12] in text


def test_campaign_histograms_say_why_a_panel_has_no_bars():
    """The page's histograms follow distributions.png: display units, a constant statistic and
    an empty one said in words instead of drawn."""
    from coulomb_formation.reporting.campaign_figures import Panel

    rng = np.random.default_rng(1)
    per_run = {
        "peak_potential_V": rng.uniform(2e4, 3e4, 50),
        "window_max_error_l12": np.full(50, 1.9e-13) + rng.normal(0, 1e-20, 50),
        "settling_time_s": np.full(50, np.nan),
    }
    panels = [
        Panel("peak_potential_V", "peak sphere potential", "potential"),
        Panel("window_max_error_l12", "max |l12 error|", "length", scale_si=40.0),
        Panel("settling_time_s", "settling time", "time", empty="no run settles"),
    ]
    fig = h.histogram_figure(per_run, panels)
    bars = [t for t in fig.data if t.type == "histogram"]
    assert len(bars) == 1 and float(np.max(bars[0].x)) <= 30.0  # kV, not V
    notes = " ".join(a.text for a in fig.layout.annotations)
    assert "no run settles" in notes and "round-off" in notes
    assert fig.layout.xaxis.title.text.startswith("peak sphere potential (kV)")
    assert "50 NaN" in fig.layout.xaxis3.title.text
