"""The ``coulomb`` command line: a thin layer over the library (no physics here).

Errors (docs/errors.md) print one line ``error: ...`` on stderr, without a traceback, and exit
with the code of their kind: 2 for bad input (scenario, ``--set``, arguments, usage, an output
folder that holds results), 3 for a run that stopped at a fault (its results up to the fault are
written), 4 for a campaign stopped by its watchdog (resumable), 130 for Ctrl-C. Every
subcommand gets this from `_ReportingGroup`.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text
from typer.core import TyperGroup

from coulomb_formation.compilation_cache import enable_compilation_cache
from coulomb_formation.errors import (
    EXIT_INTERRUPTED,
    EXIT_RUN_FAULT,
    EXIT_USER_ERROR,
    CoulombError,
    UserError,
)

console = Console()
err_console = Console(stderr=True)

__all__ = ["EXIT_RUN_FAULT", "EXIT_USER_ERROR", "UserError", "app", "main"]


def report_error(message: str) -> None:
    """Print ``error: MESSAGE`` on stderr, one line, no markup interpretation of the message."""
    err_console.print(Text("error: ", style="red") + Text(message), highlight=False, soft_wrap=True)


class _ReportingGroup(TyperGroup):
    """Runs every subcommand so that a `CoulombError` ends it with one line and its exit code."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except CoulombError as exc:
            report_error(str(exc))
            raise typer.Exit(exc.exit_code) from None


app = typer.Typer(
    name="coulomb",
    help="Model, control and simulate Coulomb spacecraft formations.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    cls=_ReportingGroup,
)


SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="override a scenario key: KEY=VALUE (dotted key, TOML value)"),
]


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="built-in scenario name or TOML file")] = "paper",
    out: Annotated[Path | None, typer.Option(help="output folder (default runs/NAME)")] = None,
    set_: SetOption = None,
    figures: Annotated[bool, typer.Option(help="write the figures (PNG)")] = True,
    html: Annotated[bool, typer.Option(help="write report.html (interactive, offline)")] = True,
    force: Annotated[
        bool, typer.Option("--force", help="overwrite the results already in the output folder")
    ] = False,
) -> None:
    """Simulate a scenario; write result.nc, summary.json, report.html and figures/.

    A run longer than a few seconds shows its simulated time, rate and ETA on a terminal (one
    line with the totals otherwise); for that it is solved in equal pieces of its output grid
    (docs/benchmarks.md, "Progress of a single run"). A run that stops at a fault (collision,
    escape, singularity, NaN, solver or controller failure) writes its results up to the fault
    and exits with code 3.
    """
    from coulomb_formation.errors import RunFault
    from coulomb_formation.reporting.figures import paper_figures
    from coulomb_formation.reporting.html import run_page
    from coulomb_formation.reporting.progress import RunProgress, run_segments
    from coulomb_formation.results import check_output_folder, write_run
    from coulomb_formation.scenario import load_scenario
    from coulomb_formation.simulation import simulate

    start = time.perf_counter()
    sc = load_scenario(scenario, set_ or [])
    folder = out if out is not None else Path("runs") / sc.name
    check_output_folder(folder, force=force)
    fault = None
    with RunProgress(sc.duration_h * 3600.0, sc.name, console=console) as progress:
        try:
            ds = simulate(sc, segments=run_segments(sc), on_segment=progress.update)
        except RunFault as exc:
            fault, ds = exc, exc.dataset
    ds.attrs["wall_time_s"] = time.perf_counter() - start
    info = write_run(
        ds,
        folder,
        figures=paper_figures if figures else None,
        report=(lambda d, s: run_page(d, summary=s)) if html else None,
        force=force,
    )
    _print_summary(info)
    console.print(f"results in [bold]{folder}[/bold]")
    if fault is not None:
        report_error(f"run stopped: {fault} (results up to t = {fault.fault.time_s:g} s written)")
        raise typer.Exit(EXIT_RUN_FAULT)


def _print_summary(info: dict) -> None:
    table = Table(title=f"{info['scenario']} — {info['controller']} on the {info['model']} model")
    table.add_column("quantity")
    ended = "final" if info.get("status", "completed") == "completed" else info["status"]
    table.add_column(f"{ended} (t = {info['duration_s'] / 3600:g} h)", justify="right")
    table.add_column("peak |.|", justify="right")
    units = {"theta": "rad", "psi": "rad", "l12": "m", "l23": "m"}
    for key, value in info["final"].items():
        unit = units.get(key, "C^2")
        peak = info["peak_abs"].get(key)
        table.add_row(f"{key} ({unit})", _fmt(value), _fmt(peak))
    for key in ("F12", "F13", "F23", "q1", "q2", "q3"):
        if key in info["peak_abs"]:
            table.add_row(
                f"{key} ({'N' if key[0] == 'F' else 'C'})", "", _fmt(info["peak_abs"][key])
            )
    console.print(table)
    frac = info.get("realizable_fraction")
    if frac is not None:
        console.print(f"charge products realizable at {100 * frac:.1f}% of the samples")
    console.print(
        f"wall time {info['wall_time_s']:.2f} s (compilation included), "
        f"{info.get('solver_steps')} solver steps"
    )


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.6g}"


@app.command()
def reproduce(
    out: Annotated[Path, typer.Option(help="output folder")] = Path("runs/reproduce"),
    duration_h: Annotated[
        float | None,
        typer.Option(help="shorten every run to this many hours (quick looks; the report says so)"),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="overwrite a report already in the output folder")
    ] = False,
) -> None:
    """Run the paper's scenarios and the project's controllers; write report.md and report.html."""
    from coulomb_formation.reporting.reproduce import RunOutcome, RunSpec, build_report
    from coulomb_formation.results import check_output_folder

    if duration_h is not None and not duration_h > 0:
        raise UserError("--duration-h must be positive")
    check_output_folder(out, force=force, names=("report.md", "report.html"))
    start = time.perf_counter()
    with console.status("starting...") as status:

        def progress(i: int, n: int, spec: RunSpec, outcome: RunOutcome | None) -> None:
            if outcome is None:
                status.update(f"[{i + 1}/{n}] running [bold]{spec.label}[/bold]...")
                return
            m = outcome.metrics
            if m is None:
                console.print(f"[{i + 1}/{n}] [yellow]{spec.label}[/yellow]: {outcome.error}")
                return
            w = m.window_max_abs
            peak_v = m.peak_abs_V
            console.print(
                f"[{i + 1}/{n}] [green]{spec.label}[/green] {outcome.wall_s:.1f} s: "
                f"last {m.window_h:g} h max |theta| {w['theta']:.3g}, |psi| {w['psi']:.3g} rad, "
                f"|dl12| {w['l12']:.3g}, |dl23| {w['l23']:.3g} m; realizable "
                f"{100 * m.realizable_fraction:.1f}%; peak |V| "
                f"{'n/a' if peak_v is None else f'{peak_v / 1e3:.3g} kV'}",
                highlight=False,
            )

        rep = build_report(out, duration_h=duration_h, progress=progress)
    console.print(
        f"report in [bold]{rep.markdown}[/bold] and [bold]{rep.html}[/bold] "
        f"({time.perf_counter() - start:.0f} s)"
    )


@app.command()
def montecarlo(
    scenario: Annotated[str, typer.Argument(help="built-in scenario name or TOML file")],
    runs: Annotated[int, typer.Option("--runs", help="number of runs N", min=1)],
    seed: Annotated[int, typer.Option(help="random seed of the dispersions")] = 0,
    out: Annotated[Path | None, typer.Option(help="zarr store (default runs/NAME-mc.zarr)")] = None,
    batch_size: Annotated[
        int | None, typer.Option(help="runs per compiled batch (default: campaign.batch_size)")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="dask.distributed scheduler address, e.g. tcp://host:8786")
    ] = None,
    resume: Annotated[bool, typer.Option(help="continue an interrupted campaign in --out")] = False,
    workers: Annotated[
        int | None,
        typer.Option(help="local worker processes (default 1: this process)", min=1),
    ] = None,
    threads: Annotated[
        int | None,
        typer.Option(help="batches solved at once in this process (default: CPU cores)", min=1),
    ] = None,
    stall_timeout: Annotated[
        float | None,
        typer.Option(
            "--stall-timeout",
            help="stop (exit 4, resumable) when no batch finishes for this many seconds "
            "(default: 10 x a batch's time, at least 300 s; 1800 s for the first batch)",
        ),
    ] = None,
    set_: SetOption = None,
) -> None:
    """Run a Monte Carlo campaign of the scenario's dispersions into a zarr store.

    A campaign whose batches stop finishing is stopped (exit code 4, docs/errors.md): the
    batches computed so far are in the store and the same command with --resume completes it.
    """
    from coulomb_formation.campaign import run_campaign, run_statuses
    from coulomb_formation.scenario import load_scenario

    sc = load_scenario(scenario, set_ or [])
    if not sc.dispersions:
        raise UserError(f"scenario {sc.name!r} has no [dispersions] table")
    store = out if out is not None else Path("runs") / f"{sc.name}-mc.zarr"
    start = time.perf_counter()
    with _campaign_progress(runs) as on_batch:
        run_campaign(
            sc,
            runs,
            store,
            seed=seed,
            batch_size=batch_size,
            resume=resume,
            scheduler=scheduler,
            on_batch=on_batch,
            workers=workers,
            threads=threads,
            stall_timeout_s=stall_timeout,
        )
    status = run_statuses(store)
    failed = int((status == "failed").sum())
    wall = time.perf_counter() - start
    typer.echo(f"{runs} runs ({failed} failed) in {store} ({wall:.1f} s, {runs / wall:.1f} runs/s)")


@app.command()
def tune(
    scenario: Annotated[str, typer.Argument(help="built-in scenario name or TOML file")],
    out: Annotated[Path, typer.Option(help="output folder: tuned.toml, tuning.json, tuning.png")],
    params: Annotated[
        str | None,
        typer.Option(help="comma-separated controller keys to tune (default: all its gains)"),
    ] = None,
    iterations: Annotated[int, typer.Option(help="L-BFGS iterations at most", min=0)] = 30,
    generations: Annotated[
        int, typer.Option(help="generations of the search stage before L-BFGS (0: none)", min=0)
    ] = 32,
    population: Annotated[
        int, typer.Option(help="gain sets per generation of the search stage", min=4)
    ] = 64,
    runs: Annotated[
        int, typer.Option(help="initial states: 1 (nominal) or N dispersed ones", min=1)
    ] = 1,
    seed: Annotated[int, typer.Option(help="random seed of the dispersed initial states")] = 0,
    models: Annotated[
        str, typer.Option(help="models whose costs are summed: collinear, cartesian or both")
    ] = "collinear,cartesian",
    time_limit_s: Annotated[
        float,
        typer.Option("--time-limit-s", help="bound on the whole tune, s (default 19 min)"),
    ] = 19 * 60.0,
    set_: SetOption = None,
    force: Annotated[
        bool, typer.Option("--force", help="overwrite the tuning results already in --out")
    ] = False,
) -> None:
    """Tune the controller's gains by gradient through the closed loop (docs/tuning.md).

    Minimises the documented cost (every target inside its tolerance from 0.75 x the default
    settle time, a small theta at the end, charge effort, grid stability) over the named
    continuous settings, on the reduced and the truth model at once: a cross-entropy search
    over vmapped gain sets, then L-BFGS with the exact forward-mode gradient from its best;
    one progress line per generation and per iteration. Writes DIR/tuned.toml (a complete
    scenario for `coulomb run`), DIR/tuning.json and DIR/tuning.png.
    """
    from coulomb_formation.tuning.run import cli_tune

    cli_tune(
        scenario,
        out,
        params,
        iterations,
        runs,
        seed,
        models,
        set_,
        time_limit_s,
        force=force,
        echo=typer.echo,
        generations=generations,
        population=population,
    )


@app.command("campaign-report")
def campaign_report(
    store: Annotated[Path, typer.Argument(help="zarr store written by coulomb montecarlo")],
    out: Annotated[Path | None, typer.Option(help="output folder (default STORE-report)")] = None,
    radius_m: Annotated[
        float | None,
        typer.Option(help="sphere radius for potentials, m (default: formation.radius_m)"),
    ] = None,
    length_tol_m: Annotated[
        float | None, typer.Option(help="success tolerance on l12, l23 (default campaign.)")
    ] = None,
    angle_tol_rad: Annotated[
        float | None, typer.Option(help="success tolerance on theta, psi (default campaign.)")
    ] = None,
) -> None:
    """Success rate, settling times, peak charges/potentials, final errors and percentile
    envelopes of a campaign: summary.md, summary.csv, runs.csv, PNG figures and report.html
    (interactive: envelopes, histograms, a run picker)."""
    from coulomb_formation.reporting.campaign_report import campaign_report as report

    folder = (
        out if out is not None else store.with_name(store.name.removesuffix(".zarr") + "-report")
    )
    rep = report(
        store, folder, radius_m=radius_m, length_tol_m=length_tol_m, angle_tol_rad=angle_tol_rad
    )
    used = ", ".join(f"{k} {v}" for k, v in rep.integrators.items())
    table = Table(
        title=f"{store}: {rep.n_ok} ok, {rep.n_failed} failed, {rep.n_pending} pending"
        + (f"; integrators: {used}, {rep.n_resolved} re-solved" if used else "")
    )
    for col in ("statistic", "unit", "p5", "median", "p95", "max"):
        table.add_column(col, justify="left" if col in ("statistic", "unit") else "right")
    for name, unit, *values in rep.summary:
        table.add_row(name, unit, *(f"{v:.4g}" for v in values))
    console.print(table)
    console.print(f"success rate {100 * rep.success_rate:.1f} %; report in [bold]{folder}[/bold]")


def _campaign_progress(total: int):
    """A rich progress bar (runs, runs/s, ETA) on a terminal; nothing otherwise."""
    import contextlib

    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    @contextlib.contextmanager
    def bar():
        if not console.is_terminal:
            yield None
            return
        columns = (
            TextColumn("runs"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
        )
        with Progress(*columns, console=console) as progress:
            task = progress.add_task("runs", total=total, rate="")

            def update(p):
                rate = f"{p.runs_done / p.elapsed_s:.1f} runs/s" if p.elapsed_s > 0 else ""
                progress.update(task, completed=p.runs_done, rate=rate)

            yield update

    return bar()


@app.command("list")
def list_() -> None:
    """List the built-in scenarios."""
    from coulomb_formation.scenario import builtin_scenarios

    for name, description in builtin_scenarios().items():
        typer.echo(f"{name:24s} {description}")


@app.command()
def show(name: Annotated[str, typer.Argument(help="built-in scenario name or TOML file")]) -> None:
    """Print a scenario's complete TOML (defaults filled in), valid as a scenario file."""
    from coulomb_formation.scenario import load_scenario

    sys.stdout.write(load_scenario(name).to_toml())


def _paper_default(key: str) -> float:
    """The value at the dotted ``key`` of the built-in ``paper`` scenario (the defaults of the
    analysis commands)."""
    from coulomb_formation.scenario import load_scenario

    return float(load_scenario("paper").value(key))


def _member_choice(q13: float | None, min_max: bool, *, required: bool) -> float | None:
    if q13 is not None and min_max:
        raise UserError("give --Q13 VALUE or --min-max-charge, not both")
    if required and q13 is None and not min_max:
        raise UserError("give --Q13 VALUE (C^2) or --min-max-charge")
    return q13


Q13Option = Annotated[
    float | None, typer.Option("--Q13", help="the family member with this Q13, C^2")
]
MinMaxOption = Annotated[
    bool,
    typer.Option("--min-max-charge", help="the realizable member with the smallest max |q_i|"),
]
JsonOption = Annotated[bool, typer.Option("--json", help="print one JSON object")]


@app.command()
def equilibrium(
    l12: Annotated[float | None, typer.Option("--l12", help="m (default: paper target)")] = None,
    l23: Annotated[float | None, typer.Option("--l23", help="m (default: paper target)")] = None,
    mass_kg: Annotated[float | None, typer.Option(help="kg per craft")] = None,
    mean_motion: Annotated[float | None, typer.Option(help="rad/s")] = None,
    debye_length_m: Annotated[float | None, typer.Option(help="m; inf = vacuum")] = None,
    coulomb_constant: Annotated[float | None, typer.Option(help="N m^2/C^2")] = None,
    radius_m: Annotated[float | None, typer.Option(help="sphere radius, m")] = None,
    configuration: Annotated[
        str, typer.Option(help="radial, along-track or orbit-normal")
    ] = "radial",
    q13: Q13Option = None,
    min_max_charge: MinMaxOption = False,
    json_: JsonOption = False,
) -> None:
    """Charges that hold a static collinear line (defaults: the paper scenario)."""
    import json

    from coulomb_formation.analysis import equilibrium as eqm
    from coulomb_formation.models.collinear import CollinearParams

    choice = _member_choice(q13, min_max_charge, required=True)
    if configuration not in eqm.CONFIGURATIONS:
        raise UserError(f"--configuration: one of {', '.join(eqm.CONFIGURATIONS)}")

    def pick(value, path):
        return _paper_default(path) if value is None else value

    values = {
        "l12": pick(l12, "target.l12"),
        "l23": pick(l23, "target.l23"),
        "mass_kg": pick(mass_kg, "formation.mass_kg"),
        "mean_motion": pick(mean_motion, "orbit.mean_motion"),
        "debye_length_m": pick(debye_length_m, "physics.debye_length_m"),
        "coulomb_constant": pick(coulomb_constant, "physics.coulomb_constant"),
        "radius_m": pick(radius_m, "formation.radius_m"),
    }
    for key, value in values.items():
        if not value > 0:
            raise UserError(f"--{key.replace('_', '-')}: must be positive, got {value}")
    params = CollinearParams(
        mean_motion=values["mean_motion"],
        mass_kg=values["mass_kg"],
        coulomb_constant=values["coulomb_constant"],
        debye_length_m=values["debye_length_m"],
    )
    try:
        eq = eqm.equilibrium(
            values["l12"],
            values["l23"],
            params,
            configuration=configuration,  # type: ignore[arg-type]
            Q13=choice,
            radius_m=values["radius_m"],
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None
    shown = {k: (v if np.isfinite(v) else "inf") for k, v in values.items()}  # strict JSON
    out = eq.as_dict() | {"parameters": shown, "member": "Q13" if choice is not None else "min-max"}
    if json_:
        typer.echo(json.dumps(out, allow_nan=False))
        return
    _print_equilibrium(out)


def _print_equilibrium(d: dict) -> None:
    p = d["parameters"]
    uc2 = 1e12
    console.print(
        f"[bold]{d['configuration']}[/bold] static line, l12 = {d['l12']:g} m, "
        f"l23 = {d['l23']:g} m (m = {p['mass_kg']:g} kg, W = {p['mean_motion']:.8g} rad/s, "
        f"k_c = {p['coulomb_constant']:g}, lambda = {p['debye_length_m']} m, "
        f"R = {p['radius_m']:g} m)"
    )
    fam = d["family"]
    b, v = fam["base"], fam["direction"]
    console.print(
        f"family (uC^2): (Q12, Q13, Q23) = ({b[0] * uc2:.6g}, 0, {b[2] * uc2:.6g}) "
        f"+ Q13 ({v[0]:.6g}, 1, {v[2]:.6g})"
    )
    intervals = " U ".join(f"[{_uc2(lo)}, {_uc2(hi)}]" for lo, hi in fam["realizable_Q13"])
    console.print(f"realizable for Q13 (uC^2) in {intervals or 'no interval'}")
    label = "min-max-charge member" if d["member"] == "min-max" else "member with the given Q13"
    table = Table(title=f"{label}: realizable = {d['realizable']}")
    for col in ("pair", "product (uC^2)", "force (N, + repulsive)"):
        table.add_column(col, justify="right")
    for pair in ("12", "13", "23"):
        table.add_row(pair, f"{d['Q' + pair] * uc2:.6g}", f"{d['F' + pair]:.6g}")
    console.print(table)
    craft = Table()
    for col in ("craft", "charge (uC)", "potential (kV)", "shielded potential (kV)"):
        craft.add_column(col, justify="right")
    for i in range(3):
        craft.add_row(
            str(i + 1),
            f"{d[f'q{i + 1}'] * 1e6:.6g}",
            f"{d['potential_V'][i] / 1e3:.6g}",
            f"{d['potential_shielded_V'][i] / 1e3:.6g}",
        )
    console.print(craft)


def _uc2(v) -> str:
    return str(v) if isinstance(v, str) else f"{v * 1e12:.6g}"


@app.command()
def modes(
    scenario: Annotated[str, typer.Argument(help="built-in scenario name or TOML file")] = "paper",
    set_: SetOption = None,
    q13: Q13Option = None,
    min_max_charge: MinMaxOption = False,
    json_: JsonOption = False,
) -> None:
    """Linear modes of both models at the scenario's target, equilibrium charges held."""
    import json

    from coulomb_formation.analysis.linear import scenario_modes
    from coulomb_formation.scenario import load_scenario

    choice = _member_choice(q13, min_max_charge, required=False)
    sc = load_scenario(scenario, set_ or [])
    try:
        result = scenario_modes(sc, Q13=choice)
    except ValueError as exc:
        raise UserError(f"target: {exc}") from None
    if json_:
        typer.echo(json.dumps(result.as_dict(), allow_nan=False))
        return
    eq = result.equilibrium
    console.print(
        f"{sc.name}: {eq.configuration} line l12 = {eq.state[2]:g} m, l23 = {eq.state[3]:g} m, "
        f"charges (uC) {', '.join(f'{q * 1e6:.4g}' for q in eq.charges)} held constant; "
        f"W = {sc.orbit.mean_motion:.8g} rad/s"
    )
    _print_modes("reduced (paper) model", result.reduced)
    if result.cartesian:
        _print_modes(f"Cartesian truth model ({result.gravity} gravity)", result.cartesian)
    else:
        console.print("the products are not realizable: no charges, no truth-model modes")


def _print_modes(title: str, modes) -> None:
    table = Table(title=title)
    for col in ("eigenvalue / W", "period (h)", "mode", "share", ""):
        table.add_column(col, justify="right" if col != "mode" else "left")
    for m in modes:
        lam = m.in_units_of_W
        if lam.imag < 0:
            continue  # conjugate pairs shown once
        text = f"{lam.real:+.4f} ± {lam.imag:.4f}i" if lam.imag > 0 else f"{lam.real:+.4f}"
        period = f"{m.period_h:.3f}" if np.isfinite(m.period_h) else "-"
        table.add_row(
            text, period, m.name, f"{m.share:.2f}", "[red]unstable[/red]" if m.unstable else ""
        )
    console.print(table)


def _parse_voltages(text: str, n_craft: int) -> list[float]:
    """``V1,V2,...`` -> floats, one per craft; UserError naming --voltages otherwise."""
    parts = [p.strip() for p in text.split(",")]
    values = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise UserError(
                f"--voltages: {p!r} is not a number (give V1,V2,... in volts)"
            ) from None
        if not np.isfinite(v):
            raise UserError(f"--voltages: {p!r} is not a finite number")
        values.append(v)
    if len(values) != n_craft:
        raise UserError(
            f"--voltages: the scenario has {n_craft} craft, got {len(values)} potential"
            f"{'s' if len(values) != 1 else ''} ({text!r})"
        )
    return values


@app.command()
def electrostatics(
    scenario: Annotated[str, typer.Argument(help="built-in scenario name or TOML file")],
    voltages: Annotated[
        str, typer.Option("--voltages", help="craft potentials V1,V2,... in V (one per craft)")
    ],
    set_: SetOption = None,
    json_: JsonOption = False,
) -> None:
    """Sphere charges, forces and torques of the craft at the scenario's initial positions, held
    at the given potentials (multi-sphere method, docs/physics.md#electrostatics; Hill axes)."""
    import json

    from coulomb_formation.physics.electrostatics import solve_electrostatics
    from coulomb_formation.scenario import load_scenario
    from coulomb_formation.simulation import assemble

    sc = load_scenario(scenario, set_ or [])
    if sc.formation.model != "cartesian":
        sc = load_scenario(scenario, [*(set_ or []), "formation.model=cartesian"])
    v = _parse_voltages(voltages, sc.n_craft)
    a = assemble(sc)
    loop = a.loop
    assert loop.layout is not None
    p = loop.plant_params()
    import jax.numpy as jnp

    out = solve_electrostatics(
        jnp.asarray(a.x0)[:, :3],
        jnp.asarray(v, dtype=float),
        loop.layout,
        p.coulomb_constant,
        p.debye_length_m,
    )
    owner = np.argmax(np.asarray(loop.layout.membership), axis=1)
    q = np.asarray(out.sphere_charges_C)
    result = {
        "charges_C": [q[owner == c].tolist() for c in range(sc.n_craft)],
        "forces_N": np.asarray(out.forces_N).tolist(),
        "torques_Nm": np.asarray(out.torques_Nm).tolist(),
    }
    if not all(np.isfinite(np.asarray(x)).all() for x in result.values()):
        raise UserError(
            f"{sc.name}: the electrostatics have no solution at these positions (spheres of "
            "different craft overlap)"
        )
    if json_:
        typer.echo(json.dumps(result, allow_nan=False))
        return
    lam = float(p.debye_length_m)
    console.print(
        f"{sc.name}: {sc.n_craft} craft at their initial positions, Hill axes (x radial, y "
        f"along-track, z orbit normal); Debye length {lam:g} m, k_c = "
        f"{float(p.coulomb_constant):.10g} N m^2/C^2"
    )
    table = Table()
    for col in ("craft", "V (kV)", "sphere charges (μC)", "Q (μC)", "force (N)", "torque (N m)"):
        table.add_column(col, justify="right")
    for c in range(sc.n_craft):
        table.add_row(
            str(c + 1),
            f"{v[c] / 1e3:.6g}",
            ", ".join(f"{x * 1e6:.6g}" for x in result["charges_C"][c]),
            f"{sum(result['charges_C'][c]) * 1e6:.6g}",
            "(" + ", ".join(f"{x:.4g}" for x in result["forces_N"][c]) + ")",
            "(" + ", ".join(f"{x:.4g}" for x in result["torques_Nm"][c]) + ")",
        )
    console.print(table)


def main() -> None:
    """Entry point of the ``coulomb`` console script: exit codes as in docs/errors.md."""
    enable_compilation_cache()
    try:
        code = app(standalone_mode=False)
    except CoulombError as exc:  # raised outside a subcommand (the group catches the rest)
        report_error(str(exc))
        sys.exit(exc.exit_code)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        report_error("interrupted")
        sys.exit(EXIT_INTERRUPTED)
    except typer.TyperException as exc:  # click's usage errors (bad option, missing argument)
        report_error(_usage_message(exc))
        sys.exit(getattr(exc, "exit_code", EXIT_USER_ERROR) or EXIT_USER_ERROR)
    if code == EXIT_INTERRUPTED:
        report_error("interrupted")
    _exit_now(code if isinstance(code, int) else 0)


def _exit_now(code: int) -> None:
    """Exit without the interpreter's teardown of the XLA runtime and the imported libraries
    (~1.1 s measured after a campaign): everything the command writes is written and closed by
    now (results are moved into place, stores written batch by batch, pools joined), so only
    the standard streams need a flush."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _usage_message(exc: Exception) -> str:
    """Click's message for a usage error, with the command to ask for help (one line)."""
    message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
    ctx = getattr(exc, "ctx", None)
    hint = f" (try '{ctx.command_path} --help')" if ctx is not None else ""
    return " ".join(message.split()) + hint
