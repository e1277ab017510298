"""The reproduction report: the seed paper's claims beside what this software finds.

`build_report` runs the paper's scenarios and this project's controllers (`report_runs`), derives
every number of the report from those runs (`metrics.run_metrics`), from the paper checks
(`analysis.paper_check`) and from the scenarios themselves (gains, targets, limits, durations),
and writes ``report.md`` with its figures beside it (for papers) and an interactive, self-contained
``report.html`` (`reporting.html`: each claim beside the software's number and the plot of the
run it comes from, the `keeping` comparison with the controllers toggled from the legend, the
tables). Both renderings share the claims and tables built here. The paper's printed values
(`paper_check.PAPER`) are quoted only as the paper's claims.

    >>> from coulomb_formation.reporting.reproduce import build_report
    >>> rep = build_report("runs/reproduce")              # full length (minutes)
    >>> rep = build_report("/tmp/r", duration_h=1.0)      # every run shortened, for tests
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from html import escape
from pathlib import Path
from typing import Any

import numpy as np
import plotly.graph_objects as go
import xarray as xr

from coulomb_formation import provenance
from coulomb_formation.analysis.paper_check import (
    PAPER,
    UC2,
    EtaComparison,
    ProductsCheck,
    StaticCheck,
    eta_comparison,
    eta_series,
    products_check,
    static_check,
)
from coulomb_formation.constants import GEO_MEAN_MOTION
from coulomb_formation.physics.coulomb import sphere_potential
from coulomb_formation.reporting import html as h
from coulomb_formation.reporting import units
from coulomb_formation.reporting.figures import check_format, overlay_figure, paper_figures
from coulomb_formation.reporting.html import write_page
from coulomb_formation.reporting.metrics import (
    ANGLE_BAND_RAD,
    LENGTH_BAND_M,
    WINDOW_H,
    RunMetrics,
    fmt,
    run_metrics,
)
from coulomb_formation.results import atomic_write
from coulomb_formation.scenario import Scenario, load_scenario
from coulomb_formation.simulation import simulate

CONTROLLERS = ("paper-smc", "smc-realizable", "formation-keeping")
MODELS = ("collinear", "cartesian")
#: The Debye length of the report's shielded `keeping` run, m.
DEBYE_VARIANT_M = 200.0


@dataclass(frozen=True)
class RunSpec:
    """One run of the report: a built-in scenario with --set overrides."""

    key: str
    label: str
    scenario: str
    overrides: tuple[str, ...] = ()


@dataclass
class RunOutcome:
    """A run's Dataset (None if it could not run), its wall time, metrics and error, if any."""

    spec: RunSpec
    scenario: Scenario | None
    ds: xr.Dataset | None
    wall_s: float
    error: str | None = None
    metrics: RunMetrics | None = None


@dataclass
class PaperAnalysis:
    """The paper checks of the report (`analysis.paper_check`)."""

    static: StaticCheck
    eta: EtaComparison | None = None
    paper_final_products: ProductsCheck | None = None


@dataclass
class Report:
    """What `build_report` made: the files and every run with its metrics."""

    folder: Path
    markdown: Path
    html: Path
    figures: list[Path]
    outcomes: dict[str, RunOutcome]
    analysis: PaperAnalysis


def report_runs() -> list[RunSpec]:
    """All runs of the report, in order."""
    runs = [
        RunSpec("paper", "paper (GEO rate), paper-smc", "paper"),
        RunSpec("paper-printed-omega", "paper, printed Omega, paper-smc", "paper-printed-omega"),
    ]
    for model in MODELS:
        for ctrl in CONTROLLERS:
            over = [f"controller.name={ctrl}"]
            if model != "collinear":
                over.append(f"formation.model={model}")
            runs.append(
                RunSpec(
                    f"keeping/{ctrl}/{model}", f"keeping, {ctrl}, {model}", "keeping", tuple(over)
                )
            )
    runs.append(
        RunSpec(
            f"keeping/formation-keeping/debye{DEBYE_VARIANT_M:g}",
            f"keeping, formation-keeping, lambda = {DEBYE_VARIANT_M:g} m",
            "keeping",
            (f"physics.debye_length_m={DEBYE_VARIANT_M:g}",),
        )
    )
    return runs


# ---------------------------------------------------------------------------------------------
# running


def run_one(
    spec: RunSpec, duration_h: float | None = None, *, at_h: tuple[float, ...] = ()
) -> RunOutcome:
    """Load and simulate one run; a scenario or run failure is recorded, never raised. The
    metrics hold the values at the times ``at_h`` (hours)."""
    overrides = list(spec.overrides)
    if duration_h is not None:
        overrides.append(f"duration_h={duration_h}")
    start = time.perf_counter()
    try:
        sc = load_scenario(spec.scenario, overrides)
    except Exception as exc:  # e.g. a model this version does not have
        return RunOutcome(spec, None, None, 0.0, f"not run: {_one_line(exc)}")
    try:
        ds = simulate(sc)
    except Exception as exc:
        return RunOutcome(spec, sc, None, time.perf_counter() - start, f"failed: {_one_line(exc)}")
    wall = time.perf_counter() - start
    ds.attrs["wall_time_s"] = wall
    return RunOutcome(spec, sc, ds, wall, metrics=run_metrics(ds, sc, at_h=at_h))


def _one_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"[:300]


# ---------------------------------------------------------------------------------------------
# formatting


def fmt_h(t_s: float | None) -> str:
    """A time in hours, or 'never (not in band at the end)'."""
    return "not within the band at the end" if t_s is None else f"{t_s / 3600.0:.2f} h"


def _sci(x: float) -> str:
    """A constant as written in the scenarios: 8.99e9, not 8.99e+09."""
    return f"{x:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def _triple(v, scale: float = 1.0, digits: int = 4) -> str:
    return ", ".join(fmt(float(x) / scale, digits) for x in v)


#: The display units (`reporting.units`) of the report's charge products and charges.
_UC2 = units.unit("product").symbol
_UC = units.unit("charge").symbol


def _kv(v) -> str:
    shown = ", ".join(fmt(units.to_display("potential", float(x)), 3) for x in v)
    return f"{shown} {units.unit('potential').symbol}"


def _row(*cells: Any) -> str:
    """One Markdown table row; '|' inside a cell is escaped as '\\|'."""
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


def _sep(n: int) -> str:
    return "|" + "---|" * n


def _markdown_table(table: Table) -> list[str]:
    header, rows = table
    return [_row(*header), _sep(len(header)), *(_row(*r) for r in rows)]


def _status(o: RunOutcome | None) -> str:
    if o is None:
        return "not run"
    return o.error or _run_status(o)


def _run_status(o: RunOutcome) -> str:
    m = o.metrics
    if m is None:
        return ""
    if m.failed_at_s is not None:
        return f"failed at t = {m.failed_at_s / 3600:.2f} h (non-finite state)"
    if m.solver_result:
        return f"solver stopped (diffrax result {m.solver_result})"
    return "ok"


def _ds(outcomes: dict[str, RunOutcome], key: str) -> xr.Dataset | None:
    o = outcomes.get(key)
    return None if o is None else o.ds


# ---------------------------------------------------------------------------------------------
# the report


ProgressHook = Callable[[int, int, RunSpec, RunOutcome | None], None]
#: A table of the report: its header and its rows (cells as text, shared by both renderings).
Table = tuple[tuple[str, ...], list[tuple[Any, ...]]]


@dataclass(frozen=True)
class _Nominal:
    """The report's scenarios as built in (their own durations), for the prose and the times."""

    paper: Scenario
    keeping: Scenario

    @property
    def at_h(self) -> tuple[float, float]:
        """Times (h) of the values the claims table quotes: the paper's settling claim and the
        end of the paper scenario."""
        return (PAPER["settling_h"], self.paper.duration_h)

    @property
    def radii_m(self) -> tuple[float, float]:
        """The sphere radii the potentials are stated on: the paper's and `keeping`'s."""
        return (self.paper.formation.radius_m, self.keeping.formation.radius_m)


@dataclass(frozen=True)
class Claim:
    """One row of the claims table: what the paper claims (quoted, without the 'paper:' label
    the Markdown adds), what the software finds, and which plot shows it (`_claim_figures`)."""

    number: str
    title: str
    claim: str
    finding: str


def build_report(
    out: str | Path = "runs/reproduce",
    *,
    duration_h: float | None = None,
    keys: list[str] | None = None,
    progress: ProgressHook | None = None,
    fmt: str = "png",
) -> Report:
    """Run everything, write report.md, figures/*.FMT (``fmt``: png, pdf or svg) and
    report.html in ``out``.

    duration_h shortens every run (tests, quick looks; the report says so); keys selects a subset
    of `report_runs` (sections without their run say 'not run'). ``progress(i, n, spec, outcome)``
    is called before (outcome None) and after each run.
    """
    check_format(fmt)
    folder = Path(out)
    figdir = folder / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    nominal = _Nominal(load_scenario("paper"), load_scenario("keeping"))
    specs = [s for s in report_runs() if keys is None or s.key in keys]
    outcomes: dict[str, RunOutcome] = {}
    for i, spec in enumerate(specs):
        if progress:
            progress(i, len(specs), spec, None)
        outcomes[spec.key] = run_one(spec, duration_h, at_h=nominal.at_h)
        if progress:
            progress(i, len(specs), spec, outcomes[spec.key])

    figures: list[Path] = []
    for key in ("paper", "paper-printed-omega"):
        ds = _ds(outcomes, key)
        if ds is not None:
            figures += paper_figures(ds, figdir / key, fmt)
    for model in MODELS:
        keeping = _keeping_runs(outcomes, model, debye=False)
        runs = [(k, ds) for k, ds in keeping.items() if ds is not None]
        title = f"keeping ({nominal.keeping.duration_h:g} h scenario), {model} model"
        p = overlay_figure(runs, figdir / f"keeping_{model}.{fmt}", title)
        if p is not None:
            figures.append(p)

    paper = outcomes.get("paper")
    paper_sc = paper.scenario if paper is not None and paper.scenario is not None else nominal.paper
    analysis = PaperAnalysis(static=static_check(paper_sc, nominal.radii_m))
    if paper is not None and paper.ds is not None and paper.metrics is not None:
        analysis.eta = eta_comparison(paper.ds)
        analysis.paper_final_products = products_check(
            paper.metrics.final_products, paper_sc, nominal.radii_m
        )

    claims = _claims(outcomes, analysis, nominal)
    text = _markdown(outcomes, analysis, duration_h, folder, nominal, claims, fmt)
    md = folder / "report.md"
    atomic_write(md, lambda tmp: tmp.write_text(text))
    page = write_page(
        folder / "report.html", _html(outcomes, analysis, duration_h, nominal, claims)
    )
    return Report(folder, md, page, figures, outcomes, analysis)


def _keeping_runs(
    outcomes: dict[str, RunOutcome], model: str, *, debye: bool
) -> dict[str, xr.Dataset | None]:
    """The `keeping` runs of ``model`` by controller, None for one that did not run; with
    ``debye`` (reduced model) the shielded formation-keeping run too."""
    runs = {c: _ds(outcomes, f"keeping/{c}/{model}") for c in CONTROLLERS}
    if debye and model == "collinear":
        shielded = _ds(outcomes, f"keeping/formation-keeping/debye{DEBYE_VARIANT_M:g}")
        runs[f"formation-keeping, λ = {DEBYE_VARIANT_M:g} m"] = shielded
    return runs


def _markdown(
    outcomes: dict[str, RunOutcome],
    analysis: PaperAnalysis,
    duration_h: float | None,
    folder: Path,
    nominal: _Nominal,
    claims: list[Claim],
    fmt: str = "png",
) -> str:
    lines = _introduction(duration_h)
    lines += ["## Claim by claim", "", _scenario_line(_paper_scenario(outcomes, nominal)), ""]
    lines += [_row("#", "paper's claim", "software finds"), _sep(3)]
    lines += [_row(c.number, f"paper: {c.claim}", c.finding) for c in claims]
    lines += ["", f"## {_static_title()}", "", _static_intro(analysis), ""]
    lines += [*_markdown_table(_static_table(outcomes, analysis, nominal)), ""]
    lines += _paper_figures(outcomes, fmt)
    lines += [f"## {_side_title(nominal)}", "", _side_intro(), ""]
    lines += [*_markdown_table(_side_table(outcomes, nominal)), ""]
    for model in MODELS:
        if (folder / "figures" / f"keeping_{model}.{fmt}").exists():
            image = f"figures/keeping_{model}.{fmt}"
            lines += [_image(f"keeping, three controllers, {model} model", image), ""]
    lines += ["## Runs", "", *_markdown_table(_runs_table(outcomes)), ""]
    return "\n".join(lines) + "\n"


INTRODUCTION = (
    "Generated by `coulomb reproduce`. Every number in the column *software finds* comes from "
    "the runs made by that command (listed at the end, with wall times) or from the project's "
    "analysis functions; the column *paper's claim* quotes the values printed in the paper "
    "(abstract and Section 3)."
)
HTML_INTRODUCTION = (
    "Generated by `coulomb reproduce`. Every number under 'this software finds' comes from the "
    "runs made by that command (listed at the end, with wall times) or from the project's "
    "analysis functions; 'the paper claims' quotes the values printed in the paper (abstract "
    "and Section 3). The same report as Markdown with figures (PNG, PDF or SVG): report.md, "
    "figures/."
)


def _shortened(duration_h: float) -> str:
    return (
        f"Shortened report: every run lasts {duration_h:g} h instead of its scenario's "
        "duration. Numbers at later times read n/a."
    )


def _introduction(duration_h: float | None) -> list[str]:
    lines = ["# Reproducing Shi et al. (2017) with coulomb-formation", "", INTRODUCTION]
    lines += ["", f"Made by {provenance.line()}."]
    if duration_h is not None:
        lines += ["", f"**{_shortened(duration_h)}**"]
    return [*lines, ""]


def _paper_scenario(outcomes: dict[str, RunOutcome], nominal: _Nominal) -> Scenario:
    paper = outcomes.get("paper")
    return paper.scenario if paper is not None and paper.scenario is not None else nominal.paper


def _scenario_line(sc: Scenario) -> str:
    """The paper scenario's parameters, as the claims table states them."""
    w = sc.orbit.mean_motion
    rate = "GEO rate" if w == GEO_MEAN_MOTION else f"mean motion {w:g} rad/s"
    known = sc.controller_settings().model_dump().get("disturbance_known")
    disturbance = (
        "no disturbance"
        if sc.disturbance.kind == "none"
        else f"the disturbance {'known' if known else 'unknown'}"
    )
    return (
        f"Scenario `{sc.name}`: {rate}, k_c = {_sci(sc.physics.coulomb_constant)} N m^2/C^2, "
        f"m = {sc.formation.mass_kg:g} kg, {sc.controller.name} with {disturbance}, sphere "
        f"radius formation.radius_m = {sc.formation.radius_m:g} m."
    )


def _claims(
    outcomes: dict[str, RunOutcome], analysis: PaperAnalysis, nominal: _Nominal
) -> list[Claim]:
    claims: list[Claim] = []
    add = claims.append
    paper = outcomes.get("paper")
    pm = paper.metrics if paper is not None and paper.ds is not None else None
    st = analysis.static
    r_paper, r_alt = nominal.radii_m
    q_paper = PAPER["Q_uC2"]
    t_claim, t_end = nominal.at_h
    l12, l23 = PAPER["l12_m"], PAPER["l23_m"]

    if pm is not None:
        s, w = pm.settling_s, pm.window_max_abs
        a_claim, a_end = pm.at[t_claim], pm.at[t_end]
        add(
            Claim(
                "1",
                "Lengths",
                f"l12 -> {l12:g} m, l23 -> {l23:g} m after about {t_claim:g} h",
                f"settling to |e| < {LENGTH_BAND_M:g} m: l12 at {fmt_h(s['l12'])}, l23 at "
                f"{fmt_h(s['l23'])}; at {t_claim:g} h l12 = {fmt(a_claim['l12'], 7)} m, l23 = "
                f"{fmt(a_claim['l23'], 7)} m; at {t_end:g} h l12 = {fmt(a_end['l12'], 7)} m, "
                f"l23 = {fmt(a_end['l23'], 7)} m",
            )
        )
        add(
            Claim(
                "2",
                "Angles",
                f"theta -> 0 and psi -> 0 rad after about {t_claim:g} h",
                f"max |theta| over the last {pm.window_h:g} h = {fmt(w['theta'])} rad, "
                f"max |psi| = {fmt(w['psi'])} rad; at {t_claim:g} h theta = "
                f"{fmt(a_claim['theta'])} rad, psi = {fmt(a_claim['psi'])} rad; settling to "
                f"|.| < {ANGLE_BAND_RAD:g} rad: theta {fmt_h(s['theta'])}, psi "
                f"{fmt_h(s['psi'])}. paper-smc's pseudo-inverse acts only on the length rows: "
                "the angles are not controlled and keep librating",
            )
        )
        fp = pm.final_products
        pfp = analysis.paper_final_products
        assert pfp is not None
        add(
            Claim(
                "3",
                "Final charge products",
                f"final products Q12 = {q_paper[0]}, Q13 = +{q_paper[1]}, "
                f"Q23 = {q_paper[2]} {_UC2}",
                f"run's final (t = {pm.duration_h:g} h): ({_triple(fp, UC2)}) {_UC2}; "
                + (
                    f"realizable; charges ({_triple(pfp.charges_C, 1e-6)}) {_UC}; potentials at "
                    f"R = {r_paper:g} m: {_kv(pfp.potentials_V[r_paper])}, at R = {r_alt:g} m: "
                    f"{_kv(pfp.potentials_V[r_alt])}"
                    if pfp.realizable
                    else "not realizable (Q12 Q13 Q23 < 0): no real charges give them"
                )
                + f". Static family at {l12:g}/{l23:g} m: minimum-norm member "
                f"({_triple(st.min_norm_products, UC2)}) {_UC2}, min-max-charge member "
                f"({_triple(st.min_max.products, UC2)}) {_UC2} (table below)",
            )
        )
    else:
        add(Claim("1-3", "Convergence, products", "convergence, products",
                  f"run `paper` {_status(paper)}"))  # fmt: skip
    add(
        Claim(
            "3b",
            "The paper's final triple at rest",
            f"its final triple holds the {l12:g} m / {l23:g} m line",
            f"static equations at {l12:g}/{l23:g} m with the paper's triple leave length "
            f"accelerations ({_triple(st.residual_m_s2, 1, 3)}) m/s^2, against a "
            f"gravity-gradient demand of ({_triple(st.gravity_gradient_m_s2, 1, 3)}) m/s^2; "
            f"realizable: {st.paper_realizable}; charges ({_triple(st.paper_charges_C, 1e-6)}) "
            f"{_UC}; potentials {_kv(st.paper_potentials_V[r_paper])} at R = {r_paper:g} m, "
            f"{_kv(st.paper_potentials_V[r_alt])} at R = {r_alt:g} m (table below)",
        )
    )
    if pm is not None:
        q_pk, v_pk = pm.peak_abs_q_C, pm.peak_abs_V
        add(
            Claim(
                "4",
                "Peak charges",
                "(peak charges not stated)",
                f"peak |Q| = {fmt(None if pm.peak_abs_Q_C2 is None else pm.peak_abs_Q_C2 / UC2)} "
                f"{_UC2}; peak |q| over realizable samples = "
                f"{fmt(None if q_pk is None else q_pk / 1e-6)} {_UC}, i.e. "
                f"{fmt(None if v_pk is None else v_pk / 1e3)} kV on the R = {r_paper:g} m "
                "sphere (realistic potentials: tens of kV)",
            )
        )
    pf = st.paper_forces_kc_paper_N
    finding5 = (
        f"the paper's own products at {l12:g}, {l12 + l23:g}, {l23:g} m with k_c = "
        f"{_sci(PAPER['coulomb_constant'])} give F12, F13, F23 = ({_triple(pf, 1, 4)}) N "
        "(+ repulsive): only F13 is near the printed value"
    )
    if pm is not None:
        finding5 += f"; run's final forces ({_triple(pm.final_forces, 1, 4)}) N"
    add(Claim("5", "Forces", f"F12 = F13 = F23 -> {PAPER['force_N']:g} N", finding5))
    om = outcomes.get("paper-printed-omega")
    claim6 = f"Omega = {PAPER['mean_motion']:g} rad/s (Section 3)"
    if om is not None and om.metrics is not None and pm is not None:
        mo = om.metrics
        ratio = GEO_MEAN_MOTION / PAPER["mean_motion"]
        finding6 = (
            f"that is the Moon's mean motion; GEO is {GEO_MEAN_MOTION:g} rad/s (ratio "
            f"{ratio:.2f}). With the printed Omega (`paper-printed-omega`): final products "
            f"({_triple(mo.final_products, UC2)}) {_UC2} (GEO: "
            f"({_triple(pm.final_products, UC2)})); max |theta|, |psi| over the last "
            f"{mo.window_h:g} h = {fmt(mo.window_max_abs['theta'])}, "
            f"{fmt(mo.window_max_abs['psi'])} rad; length settling l12 "
            f"{fmt_h(mo.settling_s['l12'])}, l23 {fmt_h(mo.settling_s['l23'])}"
        )
    else:
        finding6 = f"run `paper-printed-omega` {_status(om)}"
    add(Claim("6", "The orbit rate", claim6, finding6))
    if analysis.eta is not None:
        e = analysis.eta
        add(
            Claim(
                "7",
                "The coupling term eta",
                "eta = 2(l12 l12' + l12' l23 + l12 l23' + l23 l23')/L2 (printed)",
                "Lagrangian eta = (2 l12 l12' + l12' l23 + l12 l23' + 2 l23 l23')/L2. Along the "
                f"paper run: max |difference| = {fmt(e.max_abs_diff, 3)} 1/s at t = "
                f"{e.t_max_diff_s / 3600:.2f} h (initial transient), "
                f"{fmt(100 * e.rel_diff_at_max, 3)}% of the Lagrangian value there; max |eta| "
                f"Lagrangian {fmt(e.max_abs_eta_lagrangian, 3)}, printed "
                f"{fmt(e.max_abs_eta_printed, 3)} 1/s; at the end |difference| = "
                f"{fmt(e.final_abs_diff, 3)} 1/s: they agree at constant lengths",
            )
        )
    if pm is not None:
        first = pm.first_unrealizable_s
        add(
            Claim(
                "8",
                "Realizability",
                "(realizability not discussed)",
                f"paper-smc products realizable at {100 * pm.realizable_fraction:.1f}% of "
                f"the samples; first unrealizable at {'never' if first is None else fmt_h(first)}",
            )
        )
    return claims


def _static_title() -> str:
    return (
        f"Static radial equilibrium family at {PAPER['l12_m']:g} m / {PAPER['l23_m']:g} m "
        "(paper parameters)"
    )


def _static_intro(analysis: PaperAnalysis) -> str:
    st = analysis.static
    return (
        "At rest (theta = psi = 0, all rates zero) the two length equations fix the products up "
        "to one free parameter (Q13): u(Q13) = base + Q13 direction, base = "
        f"({_triple(st.family_base, UC2)}) {_UC2}, direction = ({_triple(st.family_direction)})."
    )


def _static_table(
    outcomes: dict[str, RunOutcome], analysis: PaperAnalysis, nominal: _Nominal
) -> Table:
    st = analysis.static
    r_paper, r_alt = nominal.radii_m
    sc = _paper_scenario(outcomes, nominal)
    lam, kc = sc.physics.debye_length_m, sc.physics.coulomb_constant
    header = ("member", f"Q12, Q13, Q23 ({_UC2})", "realizable", f"charges ({_UC})",
              f"potentials (R = {r_paper:g} m)", f"potentials (R = {r_alt:g} m)",
              "forces (N)")  # fmt: skip
    rows: list[tuple[Any, ...]] = [
        (
            "paper's printed triple (paper's claim)",
            _triple(np.asarray(PAPER["Q_uC2"]) * UC2, UC2),
            st.paper_realizable,
            _triple(st.paper_charges_C, 1e-6),
            _kv(st.paper_potentials_V[r_paper]),
            _kv(st.paper_potentials_V[r_alt]),
            _triple(st.paper_forces_N),
        )
    ]
    for label, eq in (
        ("family member with the paper's Q13", st.same_Q13),
        ("min-max-charge member", st.min_max),
    ):
        rows.append(
            (
                label,
                _triple(eq.products, UC2),
                eq.realizable,
                _triple(eq.charges, 1e-6),
                _kv(eq.potential_shielded_V),
                _kv(np.asarray(sphere_potential(eq.charges, r_alt, lam, kc))),
                _triple(eq.forces),
            )
        )
    rows.append(
        (
            "minimum-norm member (the pseudo-inverse's choice)",
            _triple(st.min_norm_products, UC2),
            st.min_norm_realizable,
            "",
            "",
            "",
            "",
        )
    )
    return header, rows


def _image(text: str, path: str) -> str:
    """A Markdown image (PNG, SVG) or, for a PDF (which Markdown viewers do not show inline),
    a link."""
    return f"[{text} (PDF)]({path})" if path.endswith(".pdf") else f"![{text}]({path})"


def _paper_figures(outcomes: dict[str, RunOutcome], fmt: str = "png") -> list[str]:
    lines = []
    for key, what in (("paper", "GEO rate"), ("paper-printed-omega", "printed Omega")):
        if _ds(outcomes, key) is None:
            continue
        lines += [f"## Figures: scenario `{key}` ({what}), paper-smc", ""]
        names = ("fig3_lengths", "fig4_angles", "fig5_charge_products")
        for n in names if key == "paper" else names[1:2]:
            lines += [_image(f"{key} {n}", f"figures/{key}/{n}.{fmt}"), ""]
    return lines


def _side_title(nominal: _Nominal) -> str:
    kp = nominal.keeping
    known = kp.controller_settings().model_dump().get("disturbance_known")
    disturbance = (
        "no disturbance"
        if kp.disturbance.kind == "none"
        else f"{'known' if known else 'unknown'} disturbance"
    )
    v_max = kp.formation.max_potential_V
    limit = f"|V| <= {v_max / 1e3:g} kV" if math.isfinite(v_max) else "no potential limit"
    return (
        f"Side by side: scenario `{kp.name}` ({kp.formation.radius_m:g} m spheres, {limit}, "
        f"{disturbance})"
    )


def _side_intro() -> str:
    return (
        "paper-smc ignores the charge limits (its demanded charges are reported as they are); "
        "smc-realizable and formation-keeping allocate realizable charges within the limits. "
        f"Maxima over the last {WINDOW_H:g} h of each run (clipped to the run)."
    )


def _side_table(outcomes: dict[str, RunOutcome], nominal: _Nominal) -> Table:
    tgt = nominal.keeping.target
    header = ("run", "status", "max |theta| (rad)", "max |psi| (rad)",
              f"max |l12-{tgt.l12:g}| (m)", f"max |l23-{tgt.l23:g}| (m)", "peak |V| (kV)",
              "realizable", "within limits", "wall time (s)")  # fmt: skip
    rows: list[tuple[Any, ...]] = []
    for key, o in outcomes.items():
        if not key.startswith("keeping/"):
            continue
        m = o.metrics
        if o.ds is None or m is None:
            rows.append((o.spec.label, o.error, *[""] * 8))
            continue
        w = m.window_max_abs
        rows.append(
            (
                o.spec.label,
                _run_status(o),
                fmt(w["theta"]),
                fmt(w["psi"]),
                fmt(w["l12"]),
                fmt(w["l23"]),
                fmt(None if m.peak_abs_V is None else m.peak_abs_V / 1e3),
                f"{100 * m.realizable_fraction:.1f}%",
                f"{100 * m.within_limits_fraction:.1f}%",
                f"{m.wall_s:.1f}",
            )
        )
    return header, rows


def _runs_table(outcomes: dict[str, RunOutcome]) -> Table:
    header = ("run", "scenario", "--set", "duration (h)", "solver steps", "wall time (s)",
              "status")  # fmt: skip
    rows: list[tuple[Any, ...]] = []
    for o in outcomes.values():
        sets = " ".join(f"`{s}`" for s in o.spec.overrides)
        if o.ds is None or o.metrics is None:
            rows.append((o.spec.label, o.spec.scenario, sets, "", "", f"{o.wall_s:.1f}", o.error))
        else:
            rows.append(
                (
                    o.spec.label,
                    o.spec.scenario,
                    sets,
                    f"{o.metrics.duration_h:g}",
                    o.ds.attrs.get("solver_steps"),
                    f"{o.wall_s:.1f}",
                    _run_status(o),
                )
            )
    return header, rows


# ---------------------------------------------------------------------------------------------
# the interactive page


def _html(
    outcomes: dict[str, RunOutcome],
    analysis: PaperAnalysis,
    duration_h: float | None,
    nominal: _Nominal,
    claims: list[Claim],
) -> str:
    """report.html: each claim beside the software's number and its interactive plot, the
    keeping comparison with the controllers toggled from the legend, the tables."""
    figures = _claim_figures(outcomes, nominal)
    lead = h.paragraph(HTML_INTRODUCTION) + h.paragraph(f"Made by {provenance.line()}.")
    if duration_h is not None:
        lead += f"<p><strong>{escape(_shortened(duration_h))}</strong></p>"
    sections = [
        h.Section(
            "Claim by claim",
            [
                h.paragraph(_scenario_line(_paper_scenario(outcomes, nominal))),
                h.paragraph(
                    "Each claim of the paper (its abstract and Section 3) stands beside what "
                    "this software finds; the plot under it is the run the number comes from. "
                    "Dashed lines: targets and the paper's printed values."
                ),
            ],
        )
    ]
    sections += [
        h.claim_section(f"{c.number}. {c.title}", c.claim, c.finding, figures.get(c.number),
                        anchor=f"claim-{c.number}")
        for c in claims
    ]  # fmt: skip
    sections.append(
        h.Section(
            _static_title(),
            [
                h.paragraph(_static_intro(analysis)),
                h.table(*_static_table(outcomes, analysis, nominal)),
            ],
        )
    )
    side: list[str | go.Figure] = [h.paragraph(_side_intro())]
    side.append(h.table(*_side_table(outcomes, nominal)))
    offset = ("middle_offset", "craft 2 from line 1-3 (m)", "m")  # the truth model's
    for model in MODELS:
        runs = _keeping_runs(outcomes, model, debye=True)
        if any(ds is not None for ds in runs.values()):
            side.append(
                h.keeping_comparison(
                    runs,
                    f"keeping, {'reduced' if model == 'collinear' else 'truth'} ({model}) "
                    "model: click a run in the legend to hide or show it in every panel",
                    quantities=(*h.KEEPING_QUANTITIES, offset),
                )
            )
    sections.append(h.Section(_side_title(nominal), side, anchor="side-by-side"))
    sections.append(h.Section("Runs", [h.table(*_runs_table(outcomes))]))
    length = "each scenario's own" if duration_h is None else f"shortened to {duration_h:g} h"
    facts = [
        ("runs", len(outcomes)),
        ("failed or not run", sum(o.ds is None for o in outcomes.values())),
        ("run length", length),
    ]
    return h.page(
        "Reproducing Shi et al. (2017) with coulomb-formation",
        sections,
        h.table(("report", ""), facts),
        lead=lead,
    )


def _claim_figures(outcomes: dict[str, RunOutcome], nominal: _Nominal) -> dict[str, go.Figure]:
    """The interactive plot beside each claim, by claim number (from the runs that ran)."""
    paper = _ds(outcomes, "paper")
    figures: dict[str, go.Figure] = {}
    if paper is None:
        return figures
    t_claim = nominal.at_h[0]
    shape = {p.series[0].name: p for p in h.shape_panels(paper)}

    def at_claim(fig: go.Figure) -> go.Figure:
        if float(paper["time"].values[-1]) >= t_claim * 3600.0:
            fig.add_vline(
                x=t_claim,
                line=dict(color="#b8860b", dash="dot", width=1),
                annotation_text=f"paper: about {t_claim:g} h",
                row="all",
                col=1,
            )
        return fig

    figures["1"] = at_claim(h.history_figure([shape["l12"], shape["l23"]], "the paper run"))
    figures["2"] = at_claim(h.history_figure([shape["θ"], shape["ψ"]], "the paper run"))
    zoomed = "zoomed to the second half of the run: double-click to see the initial transient"
    products = h.product_panels(paper)
    if products:
        products[0].references += [
            (f"paper: {name} {q:g} μC²", q)
            for name, q in zip(("Q12", "Q13", "Q23"), PAPER["Q_uC2"], strict=True)
        ]
        figures["3"] = _steady(
            h.history_figure(products, f"the paper run: charge products ({zoomed})"), products[0]
        )
        figures["8"] = h.history_figure(products[1:], "the paper run: realizable products")
    charges = h.charge_panels(paper)
    if charges:
        figures["4"] = h.history_figure(charges, "the paper run: charges and sphere potentials")
    forces = h.force_panels(paper)
    if forces:
        forces[0].references.append((f"paper: {PAPER['force_N']:g} N", PAPER["force_N"]))
        figures["5"] = _steady(
            h.history_figure(forces, f"the paper run: Coulomb forces ({zoomed})"), forces[0]
        )
    printed = _ds(outcomes, "paper-printed-omega")
    if printed is not None:
        figures["6"] = h.keeping_comparison(
            {"GEO rate (paper)": paper, "printed Omega (paper-printed-omega)": printed},
            "the paper scenario at GEO's rate and at the printed Omega",
        )
    lagrangian, printed_eta = eta_series(paper)
    t = paper["time"].values
    figures["7"] = h.history_figure(
        [
            h.Panel("η (1/s)", [h.Series("Lagrangian η", t, lagrangian),
                                h.Series("printed η (paper)", t, printed_eta, dash="dash")],
                    unit="1/s"),
            h.Panel("printed − Lagrangian (1/s)", [h.Series("difference", t,
                                                              printed_eta - lagrangian)],
                    unit="1/s"),
        ],
        "the paper run: the printed and the Lagrangian η",
    )  # fmt: skip
    return figures


def _steady(fig: go.Figure, panel: h.Panel) -> go.Figure:
    """``fig`` with the y axis of its first row (``panel``) zoomed to the panel's values over
    the second half of the run and its reference lines: the first minutes' transient is about
    1000 times the steady values (the PNG figures give them a panel of their own)."""
    values = [np.asarray(s.values, dtype=float) for s in panel.series]
    tail = np.concatenate([v[len(v) // 2 :] for v in values] + [[r for _, r in panel.references]])
    tail = tail[np.isfinite(tail)]
    if tail.size:
        lo, hi = float(tail.min()), float(tail.max())
        pad = 0.15 * (hi - lo) if hi > lo else 0.1 * abs(hi) or 1.0
        fig.update_yaxes(range=[lo - pad, hi + pad], row=1, col=1)
    return fig
