"""The reproduction report on shortened runs (the session's `reproduce_report`, conftest.py):
files, the interactive self-contained page, numbers from the runs."""

import html
import re

import numpy as np
import pytest
from conftest import REPRODUCE_KEYS as KEYS
from html_support import assert_self_contained
from typer.testing import CliRunner

from coulomb_formation.analysis.paper_check import PAPER
from coulomb_formation.cli import app
from coulomb_formation.physics.coulomb import coulomb_force
from coulomb_formation.reporting.metrics import settling_time_in_band_s
from coulomb_formation.reporting.reproduce import CONTROLLERS, build_report, fmt


@pytest.fixture(scope="module")
def report(reproduce_report):
    return reproduce_report


def test_files_and_progress(report):
    rep, calls = report
    assert rep.markdown.is_file() and rep.html.is_file()
    assert rep.figures and all(p.is_file() and p.suffix == ".png" for p in rep.figures)
    text = rep.markdown.read_text()
    for m in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (rep.folder / m).is_file(), m
    # one call before and one after each run
    assert [c[2] for c in calls] == [k for k in KEYS for _ in (0, 1)]
    assert all(c[3] is None for c in calls[::2]) and all(c[3] is not None for c in calls[1::2])
    assert "Shortened report" in text


def test_html_is_interactive_and_self_contained(report):
    rep, _ = report
    page = rep.html.read_text()
    assert_self_contained(page)
    assert page.count("Plotly.newPlot(") >= 8  # a plot per claim, the keeping comparison
    assert page.count("<table>") >= 4  # facts, static family, side by side, runs
    assert "Shortened report: every run lasts 1 h" in page
    # the three controllers of the side-by-side comparison, each one legend group
    side = page[page.index('id="side-by-side"') :]
    for controller in CONTROLLERS:
        assert f'"legendgroup":"{controller}"' in side, controller


def claims_of(markdown: str) -> dict[str, str]:
    """{number: what the software finds} from the claims table of report.md."""
    table = markdown[markdown.index("## Claim by claim") :].split("\n## ")[0]
    rows = [r for r in table.splitlines() if r.startswith("| ") and not r.startswith("| #")]
    cells = [re.split(r"(?<!\\)\|", r)[1:-1] for r in rows]
    return {c[0].strip(): c[2].strip().replace("\\|", "|") for c in cells}


def test_each_claim_has_its_section_beside_the_same_numbers(report):
    rep, _ = report
    page = rep.html.read_text()
    claims = claims_of(rep.markdown.read_text())
    assert set(claims) == {"1", "2", "3", "3b", "4", "5", "6", "7", "8"}
    for number, finding in claims.items():
        start = page.index(f'<section id="claim-{number}">')
        section = page[start : page.index("</section>", start)]
        assert html.escape(finding, quote=False).replace("`", "") in re.sub(
            r"</?code>", "", section
        ), number
        # the plot beside the claim, except the static check (its table follows)
        assert ("Plotly.newPlot(" in section) == (number != "3b"), number


def test_numbers_come_from_the_runs(report):
    rep, _ = report
    text = rep.markdown.read_text()
    ds = rep.outcomes["paper"].ds
    # last-window max |theta| (window clipped to the 1 h run), recomputed here
    assert fmt(np.max(np.abs(ds["theta"].values))) in text
    # settling time of l12 to 0.01 m, recomputed independently
    t, e = ds["time"].values, ds["l12"].values - 40.0
    last_out = np.nonzero(np.abs(e) >= 0.01)[0][-1]
    assert settling_time_in_band_s(t, e, 0.01) == t[last_out + 1]
    assert f"l12 at {t[last_out + 1] / 3600:.2f} h" in text
    # realizable fraction of paper-smc on `keeping`
    k = rep.outcomes["keeping/paper-smc/collinear"].ds
    assert f"{100 * np.mean(k['realizable'].values):.1f}%" in text
    # the run's final products in μC²
    final = ", ".join(fmt(k * 1e12) for k in (ds[n].values[-1] for n in ("Q12", "Q13", "Q23")))
    assert final in text


def test_paper_values_labelled_and_forces(report):
    rep, _ = report
    text = rep.markdown.read_text()
    assert "Q12 = -21.13, Q13 = +33.24, Q23 = -18.72 μC²" in text
    assert "paper: F12 = F13 = F23 -> 6.098e-05 N" in text
    assert "paper: Omega = 2.6617e-06 rad/s" in text
    row = next(line for line in text.splitlines() if "6.098e-05" in line)
    u = np.asarray(PAPER["Q_uC2"]) * 1e-12
    f = np.asarray(coulomb_force(u, np.array([40.0, 70.0, 30.0]), 8.99e9, np.inf))
    assert ", ".join(fmt(v) for v in f) in row
    assert abs(f[1] - 6.098e-5) < 1e-7 and abs(f[0]) > 1.5 * 6.098e-5  # only F13 matches


def test_missing_model_reported_not_raised(tmp_path):
    rep = build_report(tmp_path, duration_h=0.1, keys=["keeping/paper-smc/nonexistent"])
    assert rep.outcomes == {}  # unknown keys select nothing; the static check still renders
    assert "Static radial equilibrium family" in rep.markdown.read_text()
    page = rep.html.read_text()
    assert "Static radial equilibrium family" in page and 'id="claim-3b"' in page
    assert "run `paper` not run" in rep.markdown.read_text()


def test_cli_rejects_bad_duration():
    result = CliRunner().invoke(app, ["reproduce", "--duration-h", "-1"])
    assert result.exit_code != 0
