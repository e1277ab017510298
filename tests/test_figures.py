"""The figures of a run (reporting/figures.py) as an engineer reads them: linear axes, a unit on
every axis, errors drawn from the scenario's targets with its tolerance band, the first minutes
in a panel of their own, limits where the scenario has them, the Hill frame for truth runs only,
titles that say what ``--set`` changed, the asked file format.

The datasets are built by `to_dataset` from made-up arrays (nothing is integrated) except in
the one slow test, which goes through ``coulomb run``.
"""

import re

import numpy as np
import pytest
from matplotlib.patches import Polygon, Rectangle

from coulomb_formation.reporting import figures
from coulomb_formation.scenario import load_scenario
from coulomb_formation.simulation import Outputs, to_dataset

UNIT = re.compile(r"\([^()]+\)")
T = np.arange(0.0, 7200.0 + 1, 60.0)  # 2 h, the output grid of the built-in scenarios
SPIKE_UC2, STEADY_UC2 = 1000.0, 10.0


def reduced_run(sc):
    """A reduced-model run of ``sc``: errors 1 m and 0.1 rad decaying over 2 min, products of
    SPIKE_UC2 in the first minutes over STEADY_UC2, charges of 1 μC."""
    n = T.size
    decay = np.exp(-T / 120.0)
    ys = np.zeros((n, 8))
    ys[:, 0] = sc.target.theta + 0.1 * decay
    ys[:, 1] = sc.target.psi + 0.1 * decay
    ys[:, 2] = sc.target.l12 + 1.0 * decay
    ys[:, 3] = sc.target.l23 + 1.0 * decay
    q_uc2 = SPIKE_UC2 * np.exp(-T / 60.0) + STEADY_UC2
    products = np.tile(q_uc2[:, None] * 1e-12, (1, 3))
    out = Outputs(
        charges=np.tile([1e-6, 2e-6, -3e-6], (n, 1)),
        reduced=ys,
        products=products,
        forces=products * 1e-2,
        realizable=T > 600.0,
    )
    return to_dataset(sc, T, ys, out)


def truth_run(sc):
    """A truth-model run of three craft of ``sc``: a radial line, craft 1 drifting along-track."""
    n = T.size
    ys = np.zeros((n, 3, 6))
    ys[:, :, 0] = [-40.0, 0.0, 30.0]
    ys[:, 0, 1] = 1e-4 * T
    reduced = np.tile([0.0, 0.0, 40.0, 30.0, 0, 0, 0, 0], (n, 1))
    out = Outputs(
        charges=np.tile([1e-6, -2e-6, 1e-6], (n, 1)),
        reduced=reduced,
        products=np.full((n, 3), 1e-12),
        forces=np.zeros((n, 3)),
        realizable=np.ones(n, bool),
        middle_offset=np.zeros(n),
    )
    return to_dataset(sc, T, ys, out)


@pytest.fixture
def drawn(monkeypatch, tmp_path):
    """``drawn(ds)``: {file name: Figure} of `paper_figures` of ``ds``, nothing written."""

    def draw(ds):
        saved = {}
        monkeypatch.setattr(
            figures, "_save", lambda fig, path, dpi: saved.setdefault(path.name, fig) and path
        )
        figures.paper_figures(ds, tmp_path)
        return saved

    return draw


def test_axes_are_linear_and_labelled_with_units(drawn):
    """No log or symlog scale anywhere (the old Fig. 5-6), and a unit in parentheses on every
    x and y label, of the reduced figures, the potentials and the Hill frame."""
    sc = load_scenario("keeping", ["duration_h=2"])
    truth = load_scenario("keeping", ["duration_h=2", "formation.model=cartesian"])
    saved = drawn(reduced_run(sc)) | {f"truth {k}": v for k, v in drawn(truth_run(truth)).items()}
    assert "fig9_hill_trajectories.png" not in saved and "truth fig9_hill_trajectories.png" in saved
    problems = []
    for name, fig in saved.items():
        for ax in fig.axes:
            if ax.get_xscale() != "linear" or ax.get_yscale() != "linear":
                problems.append(f"{name}: {ax.get_xscale()} / {ax.get_yscale()}")
            for letter, text in (("x", ax.get_xlabel()), ("y", ax.get_ylabel())):
                if not UNIT.search(text):
                    problems.append(f"{name} {ax.get_title()!r}: {letter} label {text!r}")
    assert not problems, problems


def band_extent(ax):
    """(lower, upper) y of the tolerance band of ``ax`` (its shaded span labelled tolerance)."""
    for patch in ax.patches:
        if "tolerance" not in patch.get_label():
            continue
        if isinstance(patch, Rectangle):
            return patch.get_y(), patch.get_y() + patch.get_height()
        if isinstance(patch, Polygon):
            ys = patch.get_xy()[:, 1]
            return float(ys.min()), float(ys.max())
    return None


def test_errors_from_the_targets_with_the_scenarios_tolerance(drawn):
    """Fig. 3-4 draw l - l_d and angle - angle_d (the scenario's targets, not 0 or the paper's),
    a target line at 0 and the band of the scenario's [campaign] tolerances, on both panels."""
    sc = load_scenario(
        "paper",
        ["duration_h=2", "target.l12=45.0", "campaign.length_tol_m=0.25",
         "campaign.angle_tol_rad=0.03"],
    )  # fmt: skip
    ds = reduced_run(sc)
    saved = drawn(ds)
    for name, var, tol in (("fig3_lengths", "l12", 0.25), ("fig4_angles", "theta", 0.03)):
        fig = saved[f"{name}.png"]
        first, whole = fig.axes
        line = next(
            ln for ln in whole.lines if ln.get_label().startswith(f"${figures.SYMBOLS[var]}")
        )
        target = 45.0 if var == "l12" else 0.0
        np.testing.assert_allclose(line.get_ydata(), ds[var].values - target, atol=1e-12)
        for ax in (first, whole):
            assert band_extent(ax) == pytest.approx((-tol, tol))
            assert any(ln.get_label() == "target" and set(ln.get_ydata()) == {0} for ln in ax.lines)
    assert "45" in saved["fig3_lengths.png"].get_suptitle()


def test_first_minutes_get_their_own_panel(drawn):
    """The 1000x first-minute products are shown (minutes, every sample) beside the whole run,
    whose linear axis spans the steady values and says the first minutes are off it."""
    ds = reduced_run(load_scenario("paper", ["duration_h=2"]))
    fig = drawn(ds)["fig5_charge_products.png"]
    first, whole = fig.axes
    assert first.get_xlabel() == "time (min)" and whole.get_xlabel() == "time (h)"
    assert first.get_xlim()[1] < 40 and whole.get_xlim()[1] == pytest.approx(2.0, rel=0.1)
    assert first.get_ylim()[1] >= SPIKE_UC2
    lo, hi = whole.get_ylim()
    assert STEADY_UC2 < hi < 2 * STEADY_UC2 and lo < STEADY_UC2
    assert any("off this scale" in t.get_text() for t in whole.texts)
    unrealizable = [c for c in first.collections if "not realizable" in c.get_label()]
    assert unrealizable  # the first 10 min of `reduced_run` are not realizable
    # a run of up to an hour is one panel
    short = reduced_run(load_scenario("paper", ["duration_h=2"])).isel(time=slice(0, 50))
    assert len(drawn(short)["fig5_charge_products.png"].axes) == 1


def test_potentials_and_products_against_the_sphere_limit(drawn):
    """A scenario with a potential limit gets fig7_potentials: k_c q / R (vacuum) of each craft,
    in kV, with the +-limit lines; Fig. 5 the products' bound (R V_max / k_c)^2 in μC²."""
    sc = load_scenario("keeping", ["duration_h=2"])  # R = 2 m, 40 kV, vacuum
    saved = drawn(reduced_run(sc))
    kc, radius = sc.physics.coulomb_constant, 2.0
    first, whole = saved["fig7_potentials.png"].axes
    craft2 = next(ln for ln in whole.lines if ln.get_label() == "craft 2")
    np.testing.assert_allclose(craft2.get_ydata(), kc * 2e-6 / radius / 1e3, rtol=1e-12)
    levels = {
        round(float(ln.get_ydata()[0]), 9) for ln in whole.lines if ln.get_linestyle() == "-."
    }
    assert levels == {40.0, -40.0}
    q2_uc2 = (radius * 40e3 / kc) ** 2 * 1e12
    fig5 = saved["fig5_charge_products.png"].axes[1]
    levels = sorted(float(ln.get_ydata()[0]) for ln in fig5.lines if ln.get_linestyle() == "-.")
    assert levels == pytest.approx([-q2_uc2, q2_uc2], rel=1e-12)
    # the paper has no limit: neither
    paper = drawn(reduced_run(load_scenario("paper", ["duration_h=2"])))
    assert "fig7_potentials.png" not in paper
    assert not [ln for ln in paper["fig5_charge_products.png"].axes[1].lines
                if ln.get_linestyle() == "-."]  # fmt: skip


def test_hill_frame_targets_about_the_centre_of_mass(drawn):
    """The truth run's Hill figure: along-track y against radial x, the target line about the
    craft's mean position; craft 1 drifts 1e-4 m/s along-track, so its distance from its
    target grows as 2/3 of its own drift (the mean moves with it by 1/3)."""
    sc = load_scenario("keeping", ["duration_h=2", "formation.model=cartesian"])
    ds = truth_run(sc)
    inplane, _, dist = drawn(ds)["fig9_hill_trajectories.png"].axes
    craft1 = next(ln for ln in inplane.lines if ln.get_label() == "craft 1")
    np.testing.assert_allclose(craft1.get_xdata(), 1e-4 * T)  # y horizontal
    np.testing.assert_allclose(craft1.get_ydata(), -40.0)  # x vertical
    d1 = next(ln for ln in dist.lines if ln.get_label() == "craft 1").get_ydata()
    np.testing.assert_allclose(d1 - d1[0], 2.0 / 3.0 * 1e-4 * T, atol=1e-9)
    assert dist.get_xlabel() == "time (h)"


def test_titles_name_the_scenario_and_what_set_changed():
    ds = reduced_run(load_scenario("paper"))
    assert figures.run_title(ds) == "paper"
    ds = reduced_run(load_scenario("paper", ["physics.debye_length_m=200", "duration_h=2"]))
    title = figures.run_title(ds)
    assert title.startswith("paper, modified:") and "physics.debye_length_m = 200" in title
    assert "duration_h = 2" in title
    many = [f"initial.{k}=0.05" for k in ("theta", "psi", "theta_dot", "psi_dot")]
    assert "modified (4 keys: " in figures.run_title(reduced_run(load_scenario("paper", many)))


def test_formats_and_atomic_writes(tmp_path):
    """png, pdf and svg by their magic bytes, no temporary file left; any other: UserError."""
    from matplotlib.figure import Figure

    from coulomb_formation.errors import UserError

    magic = {"png": b"\x89PNG\r\n\x1a\n", "pdf": b"%PDF-", "svg": b"<?xml"}
    for fmt, head in magic.items():
        fig = Figure(figsize=(2, 2))
        fig.subplots().plot([0, 1], [0, 1])
        path = figures._save(fig, tmp_path / f"f.{fmt}", dpi=50)
        assert path.read_bytes().startswith(head), fmt
    assert b"<svg" in (tmp_path / "f.svg").read_bytes()[:400]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.pdf", "f.png", "f.svg"]
    with pytest.raises(UserError, match="--format: one of png, pdf, svg"):
        figures.check_format("jpg")


def test_report_md_links_a_pdf_and_shows_the_others():
    """Markdown viewers show PNG and SVG inline but not PDF: report.md links a PDF figure."""
    from coulomb_formation.reporting.reproduce import _image

    assert _image("fig", "figures/a.png") == "![fig](figures/a.png)"
    assert _image("fig", "figures/a.svg") == "![fig](figures/a.svg)"
    assert _image("fig", "figures/a.pdf") == "[fig (PDF)](figures/a.pdf)"


@pytest.mark.slow
def test_run_writes_its_figures_in_the_asked_format(runner, tmp_path):
    """``coulomb run paper --format svg``: the figures are SVG, and only SVG."""
    from coulomb_formation.cli import app

    out = tmp_path / "svg"
    args = ["run", "paper", "--set", "duration_h=0.2", "--no-html", "--format", "svg"]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (out / "figures").iterdir())
    stems = ("fig3_lengths", "fig4_angles", "fig5_charge_products", "fig6_forces")
    assert names == [f"{n}.svg" for n in stems]
    text = (out / "figures" / "fig5_charge_products.svg").read_text()
    assert text.startswith("<?xml") and "<svg" in text


def test_bad_format_is_refused_before_running(runner, tmp_path):
    from coulomb_formation.cli import app

    for command in (["run", "paper"], ["reproduce"]):
        result = runner.invoke(app, [*command, "--format", "jpg", "--out", str(tmp_path / "o")])
        assert result.exit_code == 2 and "--format: one of png, pdf, svg" in result.output
        assert not (tmp_path / "o").exists()
