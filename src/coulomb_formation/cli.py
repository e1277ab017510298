"""The ``coulomb`` command line: a thin layer over the library (no physics here).

Errors (docs/errors.md) print one line ``error: ...`` on stderr, without a traceback, and exit
with the code of their kind: 2 for bad input (scenario, ``--set``, arguments, usage, an output
folder that holds results), 3 for a run that stopped at a fault (its results up to the fault are
written), 4 for a campaign stopped by its watchdog (resumable), 130 for Ctrl-C. Every
subcommand gets this from `_ReportingGroup`.

Everything a person reads here shows the display units of `reporting.units` (μC², μC, kV, h);
files hold SI. JAX, numpy and the models are imported inside the commands that use them, so
``coulomb list``, ``show`` of a file's keys, and ``--help`` start fast.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Annotated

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
from coulomb_formation.reporting import units

console = Console()
err_console = Console(stderr=True)

__all__ = ["EXIT_RUN_FAULT", "EXIT_USER_ERROR", "UserError", "app", "main"]


def report_error(message: str) -> None:
    """Print ``error: MESSAGE`` on stderr, one line, no markup interpretation of the message."""
    err_console.print(Text("error: ", style="red") + Text(message), highlight=False, soft_wrap=True)


class _ReportingGroup(TyperGroup):
    """Runs every subcommand so that a `CoulombError` ends it with one line and its exit code;
    gives every command's help its plain form (`_plain_help`)."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except CoulombError as exc:
            report_error(str(exc))
            raise typer.Exit(exc.exit_code) from None

    def get_command(self, ctx, cmd_name):
        command = super().get_command(ctx, cmd_name)
        if command is not None:
            _plain_help(command, ctx)
        return command

    def get_params(self, ctx):
        params = super().get_params(ctx)
        for param in params:
            _plain_type(param)
        return params


#: Typer's type tags (<float>, <list[str]>, ...) as the words the help shows.
_TYPE_WORDS = {"float": "NUMBER", "int": "INTEGER", "str": "TEXT", "path": "PATH"}


def _plain_type(param) -> None:
    """The help's type column without raw tags: nothing for a flag, the option's metavar, else
    NUMBER, INTEGER, TEXT or PATH (typer prints ``<bool>``, ``<list[str]>``)."""
    if getattr(param, "_plain", False) or not hasattr(param, "display_type_rich"):
        return
    tagged = param.display_type_rich

    def display_type_rich(ctx):
        if getattr(param, "is_flag", False):
            return None
        text = tagged(ctx)
        if not text or not text.startswith("<"):
            return text
        word = text.strip("<>").removeprefix("list[").rstrip("]")
        return _TYPE_WORDS.get(word, word.upper())

    param.display_type_rich = display_type_rich
    param._plain = True


def _plain_help(command, ctx) -> None:
    """A command's help as paragraphs that the terminal wraps (the docstring's line breaks
    removed) and its parameters' types in words (`_plain_type`)."""
    if command.help and not getattr(command, "_plain", False):
        paragraphs = inspect.cleandoc(command.help).split("\n\n")
        command.help = "\n\n".join(" ".join(p.split()) for p in paragraphs)
        command._plain = True
    for param in command.get_params(ctx):
        _plain_type(param)


app = typer.Typer(
    name="coulomb",
    help="Model, control and simulate Coulomb spacecraft formations.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    cls=_ReportingGroup,
)


def _version(value: bool) -> None:
    if value:
        from coulomb_formation import provenance

        commit = provenance.git_commit()
        typer.echo(
            f"coulomb-formation {provenance.version()}" + (f" (commit {commit})" if commit else "")
        )
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="print the version and exit"
        ),
    ] = False,
) -> None:
    """Model, control and simulate Coulomb spacecraft formations."""


FormatOption = Annotated[
    str,
    typer.Option("--format", metavar="png|pdf|svg", help="file format of the figures"),
]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="override a scenario key: dotted KEY, TOML VALUE (repeatable)",
    ),
]
PluginOption = Annotated[
    list[Path] | None,
    typer.Option(
        "--plugin",
        help="a Python file imported first, whose register_controller calls add controllers "
        "for controller.name (repeatable)",
    ),
]


def _load_plugins(files: list[Path] | None) -> None:
    """Import the ``--plugin`` files, in order (`control.plugins`; a bad one: exit 2)."""
    if files:
        from coulomb_formation.control.plugins import load_plugin_files

        load_plugin_files(files)


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="built-in scenario name or TOML file")] = "paper",
    out: Annotated[Path | None, typer.Option(help="output folder (default runs/NAME)")] = None,
    set_: SetOption = None,
    figures: Annotated[bool, typer.Option(help="write the figures")] = True,
    html: Annotated[bool, typer.Option(help="write report.html (interactive, offline)")] = True,
    force: Annotated[
        bool, typer.Option("--force", help="overwrite the results already in the output folder")
    ] = False,
    fmt: FormatOption = "png",
    plugin: PluginOption = None,
) -> None:
    """Simulate a scenario; write result.nc, summary.json, report.html and figures/.

    A run longer than a few seconds shows its simulated time, rate and ETA on a terminal (one
    line with the totals otherwise); for that it is solved in equal pieces of its output grid
    (docs/benchmarks.md, "Progress of a single run"). A run that stops at a fault (collision,
    escape, singularity, NaN, solver or controller failure) writes its results up to the fault
    and exits with code 3.
    """
    from coulomb_formation.errors import RunFault
    from coulomb_formation.reporting.figures import check_format, paper_figures
    from coulomb_formation.reporting.html import run_page
    from coulomb_formation.reporting.progress import RunProgress, run_segments
    from coulomb_formation.results import check_output_folder, write_run
    from coulomb_formation.scenario import load_scenario
    from coulomb_formation.simulation import simulate

    start = time.perf_counter()
    check_format(fmt)
    _load_plugins(plugin)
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
    ds.attrs["scenario_overrides"] = json.dumps(list(set_ or []))  # for summary.json
    info = write_run(
        ds,
        folder,
        figures=(lambda d, p: paper_figures(d, p, fmt)) if figures else None,
        report=(lambda d, s: run_page(d, summary=s)) if html else None,
        force=force,
        scenario=sc,
    )
    _print_summary(info)
    console.print(f"results in [bold]{folder}[/bold]")
    if fault is not None:
        report_error(f"run stopped: {fault} (results up to t = {fault.fault.time_s:g} s written)")
        raise typer.Exit(EXIT_RUN_FAULT)


def _label(key: str, name: str | None = None) -> str:
    """A summary.json key as a label in display units: ``Q12_C2`` -> ``Q12 (μC²)``."""
    kind = units.kind_of_key(key)
    return key if kind is None else units.label(name or key.rpartition("_")[0], kind)


def _value(key: str, value) -> str:
    """A summary.json value (SI) in the display unit of its key."""
    kind = units.kind_of_key(key)
    return _fmt(value if value is None or kind is None else units.to_display(kind, value))


def _print_summary(info: dict) -> None:
    table = Table(title=f"{info['scenario']} — {info['controller']} on the {info['model']} model")
    table.add_column("quantity")
    ended = "final" if info.get("status", "completed") == "completed" else info["status"]
    hours = units.to_display("time", info["duration_s"])
    table.add_column(f"{ended} (t = {hours:g} h)", justify="right")
    table.add_column("peak |.|", justify="right")
    final, peak = info["final"], info["peak_abs"]
    for key in dict.fromkeys([*final, *peak]):
        table.add_row(
            _label(key),
            _value(key, final[key]) if key in final else "",
            _value(key, peak[key]) if key in peak else "",
        )
    potential = info.get("peak_abs_potential_V")
    if potential is not None:
        key = "peak_abs_potential_V"
        table.add_row(_label(key, "craft potential"), "", _value(key, potential))
    console.print(table)
    window = info.get("final_window")
    if window is not None:
        worst, tol = window["max_abs_error"], window["tolerance"]
        errors = ", ".join(
            f"|{k.rpartition('_')[0]} error| {_fmt(worst[k])} (tolerance {tol[k]:g} "
            f"{k.rpartition('_')[2]})"
            for k in tol
        )
        verdict = "hold" if window["within"] else "[red]do not hold[/red]"
        console.print(
            f"tolerances over the last {window['window_h']:g} h {verdict}: max {errors}",
            highlight=False,
        )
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
    fmt: FormatOption = "png",
) -> None:
    """Run the paper's scenarios and the project's controllers; write report.md and report.html."""
    from coulomb_formation.reporting.figures import check_format
    from coulomb_formation.reporting.reproduce import RunOutcome, RunSpec, build_report
    from coulomb_formation.results import check_output_folder

    if duration_h is not None and not duration_h > 0:
        raise UserError("--duration-h must be positive")
    check_format(fmt)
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
            kv = units.unit("potential").symbol
            shown_v = "n/a" if peak_v is None else f"{units.to_display('potential', peak_v):.3g}"
            console.print(
                f"[{i + 1}/{n}] [green]{spec.label}[/green] {outcome.wall_s:.1f} s: "
                f"last {m.window_h:g} h max |theta| {w['theta']:.3g}, |psi| {w['psi']:.3g} rad, "
                f"|dl12| {w['l12']:.3g}, |dl23| {w['l23']:.3g} m; realizable "
                f"{100 * m.realizable_fraction:.1f}%; peak |V| "
                f"{shown_v} {kv}",
                highlight=False,
            )

        rep = build_report(out, duration_h=duration_h, progress=progress, fmt=fmt)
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
        int | None,
        typer.Option(
            help="runs per compiled batch (default: campaign.batch_size, else 500, 250 or 100: "
            "at least 4 batches when it can)"
        ),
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
    plugin: PluginOption = None,
) -> None:
    """Run a Monte Carlo campaign of the scenario's dispersions into a zarr store.

    A campaign whose batches stop finishing is stopped (exit code 4, docs/errors.md): the
    batches computed so far are in the store and the same command with --resume completes it.
    """
    from coulomb_formation.campaign import run_campaign, run_statuses
    from coulomb_formation.reporting.progress import CampaignProgress
    from coulomb_formation.scenario import load_scenario

    _load_plugins(plugin)
    sc = load_scenario(scenario, set_ or [])
    if not sc.dispersions:
        l12 = sc.initial.l12
        raise UserError(
            f"scenario {sc.name!r} has no [dispersions] table: add one to the file, or give "
            f'each dispersed key with --set, e.g. --set \'dispersions."initial.l12"='
            f'{{dist="uniform",low={l12 - 0.5:g},high={l12 + 0.5:g}}}\' (docs/monte-carlo.md)'
        )
    store = out if out is not None else Path("runs") / f"{sc.name}-mc.zarr"
    start = time.perf_counter()
    with CampaignProgress(runs, console) as progress:
        run_campaign(
            sc,
            runs,
            store,
            seed=seed,
            batch_size=batch_size,
            resume=resume,
            scheduler=scheduler,
            on_batch=progress.update,
            workers=workers,
            threads=threads,
            stall_timeout_s=stall_timeout,
        )
    status = run_statuses(store)
    failed = int((status == "failed").sum())
    wall = time.perf_counter() - start
    typer.echo(f"{runs} runs ({failed} failed) in {store} ({wall:.1f} s, {runs / wall:.3g} runs/s)")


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
    plugin: PluginOption = None,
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

    _load_plugins(plugin)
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
    force: Annotated[
        bool, typer.Option("--force", help="overwrite a report already in --out")
    ] = False,
) -> None:
    """Success rate, settling times, peak charges/potentials, final errors and percentile
    envelopes of a campaign: summary.md, summary.csv, runs.csv, PNG figures and report.html
    (interactive: envelopes, histograms, a run picker)."""
    from coulomb_formation.reporting.campaign_report import campaign_report as report
    from coulomb_formation.reporting.campaign_report import display_rows, unchecked_runs

    folder = (
        out if out is not None else store.with_name(store.name.removesuffix(".zarr") + "-report")
    )
    rep = report(
        store,
        folder,
        radius_m=radius_m,
        length_tol_m=length_tol_m,
        angle_tol_rad=angle_tol_rad,
        force=force,
    )
    used = ", ".join(f"{k} {v}" for k, v in rep.integrators.items())
    if unchecked := unchecked_runs(rep.integrators):
        used += f" ({unchecked} unchecked: the scenario's own solver)"
    table = Table(
        title=f"{store}: {rep.n_ok} ok, {rep.n_failed} failed, {rep.n_pending} pending"
        + (f"; integrators: {used}, {rep.n_resolved} re-solved" if used else "")
    )
    for col in ("statistic", "unit", "p5", "median", "p95", "max"):
        left = col in ("statistic", "unit")
        table.add_column(col, justify="left" if left else "right", no_wrap=col == "statistic")
    for name, unit, *values in display_rows(rep.summary):
        table.add_row(name, unit, *(f"{v:.4g}" for v in values))
    console.print(table)
    console.print(f"success rate {100 * rep.success_rate:.1f} %; report in [bold]{folder}[/bold]")


@app.command("list")
def list_() -> None:
    """List the built-in scenarios."""
    from coulomb_formation.scenario import builtin_scenarios

    for name, description in builtin_scenarios().items():
        typer.echo(f"{name:24s} {description}")


@app.command()
def show(name: Annotated[str, typer.Argument(help="built-in scenario name or TOML file")]) -> None:
    """Print a scenario's complete TOML (defaults filled in), each key commented with its
    meaning and unit; valid as a scenario file."""
    from coulomb_formation.scenario import load_scenario
    from coulomb_formation.scenario.commented import commented_toml

    sys.stdout.write(commented_toml(load_scenario(name)))


def _paper_default(key: str) -> float:
    """The value at the dotted ``key`` of the built-in ``paper`` scenario (the defaults of the
    analysis commands)."""
    from coulomb_formation.scenario import load_scenario

    return float(load_scenario("paper").value(key))


#: Below this |Q13| (μC²) a value was most likely given in C² (1e-6 μC²: charges of ~1 nC).
_SMALLEST_Q13 = 1e-6


def _member_choice(q13: float | None, min_max: bool, *, required: bool) -> float | None:
    """The family member asked for: Q13 in SI (C²) from --Q13 in the display unit (μC²), or
    None for --min-max-charge; UserError for both, neither (when ``required``) or a bad value."""
    product = units.unit("product").symbol
    if q13 is not None and min_max:
        raise UserError("give --Q13 VALUE or --min-max-charge, not both")
    if required and q13 is None and not min_max:
        raise UserError(f"give --Q13 VALUE ({product}) or --min-max-charge")
    if q13 is None:
        return None
    if q13 != q13 or q13 in (float("inf"), float("-inf")):
        raise UserError(f"--Q13: must be a finite number of {product}, got {q13}")
    if 0 < abs(q13) < _SMALLEST_Q13:
        raise UserError(
            f"--Q13: {q13:g} {product} is tiny; the value is in {product} "
            f"(e.g. --Q13 33.24 for 33.24e-12 C²)"
        )
    return units.from_display("product", q13)


Q13Option = Annotated[
    float | None,
    typer.Option(
        "--Q13",
        metavar=units.unit("product").symbol,
        help=f"the family member with this Q13, in {units.unit('product').symbol}",
    ),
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
    coulomb_constant: Annotated[float | None, typer.Option(help="N m²/C²")] = None,
    radius_m: Annotated[float | None, typer.Option(help="sphere radius, m")] = None,
    configuration: Annotated[
        str, typer.Option(help="radial, along-track or orbit-normal")
    ] = "radial",
    q13: Q13Option = None,
    min_max_charge: MinMaxOption = False,
    json_: JsonOption = False,
) -> None:
    """Charges that hold a static collinear line (defaults: the paper scenario)."""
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
    shown = {k: (v if math.isfinite(v) else "inf") for k, v in values.items()}  # strict JSON
    out = eq.as_dict() | {"parameters": shown, "member": "Q13" if choice is not None else "min-max"}
    if json_:
        typer.echo(json.dumps(out, allow_nan=False))
        return
    _print_equilibrium(out)


def _print_equilibrium(d: dict) -> None:
    p = d["parameters"]
    product, charge, potential = (units.unit(k).symbol for k in ("product", "charge", "potential"))

    def uc2(v) -> str:
        return str(v) if isinstance(v, str) else f"{units.to_display('product', v):.6g}"

    console.print(
        f"[bold]{d['configuration']}[/bold] static line, l12 = {d['l12']:g} m, "
        f"l23 = {d['l23']:g} m (m = {p['mass_kg']:g} kg, W = {p['mean_motion']:.8g} rad/s, "
        f"k_c = {p['coulomb_constant']:g} N m²/C², lambda = {p['debye_length_m']} m, "
        f"R = {p['radius_m']:g} m)"
    )
    fam = d["family"]
    b, v = fam["base"], fam["direction"]
    console.print(
        f"family ({product}): (Q12, Q13, Q23) = ({uc2(b[0])}, 0, {uc2(b[2])}) "
        f"+ Q13 ({v[0]:.6g}, 1, {v[2]:.6g})"
    )
    intervals = " U ".join(f"[{uc2(lo)}, {uc2(hi)}]" for lo, hi in fam["realizable_Q13"])
    console.print(f"realizable for Q13 ({product}) in {intervals or 'no interval'}")
    label = "min-max-charge member" if d["member"] == "min-max" else "member with the given Q13"
    table = Table(title=f"{label}: realizable = {d['realizable']}")
    for col in ("pair", units.label("product", "product"), "force (N, + repulsive)"):
        table.add_column(col, justify="right")
    for pair in ("12", "13", "23"):
        table.add_row(pair, uc2(d["Q" + pair]), f"{d['F' + pair]:.6g}")
    console.print(table)
    craft = Table()
    for col in ("craft", f"charge ({charge})", f"potential ({potential})",
                f"shielded potential ({potential})"):  # fmt: skip
        craft.add_column(col, justify="right")
    for i in range(3):
        craft.add_row(
            str(i + 1),
            f"{units.to_display('charge', d[f'q{i + 1}']):.6g}",
            f"{units.to_display('potential', d['potential_V'][i]):.6g}",
            f"{units.to_display('potential', d['potential_shielded_V'][i]):.6g}",
        )
    console.print(craft)


@app.command()
def modes(
    scenario: Annotated[str, typer.Argument(help="built-in scenario name or TOML file")] = "paper",
    set_: SetOption = None,
    q13: Q13Option = None,
    min_max_charge: MinMaxOption = False,
    json_: JsonOption = False,
) -> None:
    """Linear modes of both models at the scenario's target, equilibrium charges held."""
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
        f"charges ({units.unit('charge').symbol}) "
        f"{', '.join(f'{q:.4g}' for q in units.to_display('charge', eq.charges))} held constant; "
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
        period = f"{m.period_h:.3f}" if math.isfinite(m.period_h) else "-"
        table.add_row(
            text, period, m.name, f"{m.share:.2f}", "[red]unstable[/red]" if m.unstable else ""
        )
    console.print(table)


def _parse_voltages(text: str, n_craft: int) -> list[float]:
    """``V1,V2,...`` in kV (the display unit of potentials, `reporting.units`) -> volts, one
    per craft; UserError naming --voltages otherwise."""
    from coulomb_formation.reporting.units import from_display

    parts = [p.strip() for p in text.split(",")]
    values = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise UserError(f"--voltages: {p!r} is not a number (give V1,V2,... in kV)") from None
        if not math.isfinite(v):
            raise UserError(f"--voltages: {p!r} is not a finite number")
        values.append(from_display("potential", v))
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
        str, typer.Option("--voltages", help="craft potentials V1,V2,... in kV (one per craft)")
    ],
    set_: SetOption = None,
    json_: JsonOption = False,
) -> None:
    """Sphere charges, forces and torques of the craft at the scenario's initial positions, held
    at the given potentials (multi-sphere method, docs/physics.md#electrostatics; Hill axes)."""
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
    import numpy as np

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
        f"{float(p.coulomb_constant):.10g} N m²/C²"
    )
    table = Table()
    columns = (
        "craft",
        units.label("V", "potential"),
        units.label("sphere charges", "charge"),
        units.label("Q", "charge"),
        units.label("force", "force"),
        units.label("torque", "torque"),
    )
    for col in columns:
        table.add_column(col, justify="right")
    for c in range(sc.n_craft):
        table.add_row(
            str(c + 1),
            f"{units.to_display('potential', v[c]):.6g}",
            ", ".join(f"{x:.6g}" for x in units.to_display("charge", result["charges_C"][c])),
            f"{units.to_display('charge', sum(result['charges_C'][c])):.6g}",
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
