"""The ``coulomb`` command line: a thin layer over the library (no physics here).

User errors (bad scenario, bad argument) print one line ``error: ...`` and exit with code 2.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from coulomb_formation.scenario import ScenarioError

app = typer.Typer(
    name="coulomb",
    help="Model, control and simulate Coulomb spacecraft formations.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
console = Console()
err_console = Console(stderr=True)

EXIT_USER_ERROR = 2


class UserError(Exception):
    """An error in the user's input: reported in one line, exit code 2."""


SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="override a scenario key: KEY=VALUE (dotted key, TOML value)"),
]


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="built-in scenario name or TOML file")] = "paper",
    out: Annotated[Path | None, typer.Option(help="output folder (default runs/NAME)")] = None,
    set_: SetOption = None,
    figures: Annotated[bool, typer.Option(help="write the figures")] = True,
) -> None:
    """Simulate a scenario; write result.nc, summary.json and figures/."""
    from coulomb_formation.results import write_run
    from coulomb_formation.scenario import load_scenario
    from coulomb_formation.simulate import simulate

    start = time.perf_counter()
    sc = load_scenario(scenario, set_ or [])
    folder = out if out is not None else Path("runs") / sc.name
    with console.status(f"simulating {sc.name} ({sc.duration_h:g} h)..."):
        ds = simulate(sc)
    ds.attrs["wall_time_s"] = time.perf_counter() - start
    info = write_run(ds, folder, figures=figures)
    _print_summary(info)
    console.print(f"results in [bold]{folder}[/bold]")


def _print_summary(info: dict) -> None:
    table = Table(title=f"{info['scenario']} — {info['controller']} on the {info['model']} model")
    table.add_column("quantity")
    table.add_column(f"final (t = {info['duration_s'] / 3600:g} h)", justify="right")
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
) -> None:
    """Run the paper's scenarios and the project's controllers; write report.md and report.html."""
    from coulomb_formation.report import RunOutcome, RunSpec, build_report

    if duration_h is not None and not duration_h > 0:
        raise UserError("--duration-h must be positive")
    start = time.perf_counter()
    with console.status("starting...") as status:

        def progress(i: int, n: int, spec: RunSpec, outcome: RunOutcome | None) -> None:
            if outcome is None:
                status.update(f"[{i + 1}/{n}] running [bold]{spec.label}[/bold]...")
                return
            if outcome.ds is None:
                console.print(f"[{i + 1}/{n}] [yellow]{spec.label}[/yellow]: {outcome.error}")
                return
            m = outcome.metrics
            w = m["window_max_abs"]
            peak_v = m["peak_abs_V"]
            console.print(
                f"[{i + 1}/{n}] [green]{spec.label}[/green] {outcome.wall_s:.1f} s: "
                f"last {m['window_h']:g} h max |theta| {w['theta']:.3g}, |psi| {w['psi']:.3g} rad, "
                f"|dl12| {w['l12']:.3g}, |dl23| {w['l23']:.3g} m; realizable "
                f"{100 * m['realizable_fraction']:.1f}%; peak |V| "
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
    set_: SetOption = None,
) -> None:
    """Run a Monte Carlo campaign of the scenario's [dispersions] into a zarr store."""
    from coulomb_formation.campaign import CampaignError, run_campaign
    from coulomb_formation.scenario import load_scenario

    sc = load_scenario(scenario, set_ or [])
    if not sc.dispersions:
        raise UserError(f"scenario {sc.name!r} has no [dispersions] table")
    store = out if out is not None else Path("runs") / f"{sc.name}-mc.zarr"
    start = time.perf_counter()
    try:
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
            )
    except CampaignError as exc:
        raise UserError(str(exc)) from None
    from coulomb_formation.campaign import open_campaign

    status = open_campaign(store)["status"].values
    failed = int((status == "failed").sum())
    wall = time.perf_counter() - start
    typer.echo(f"{runs} runs ({failed} failed) in {store} ({wall:.1f} s, {runs / wall:.1f} runs/s)")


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


def main() -> None:
    """Entry point of the ``coulomb`` console script."""
    try:
        app(standalone_mode=False)
    except (ScenarioError, UserError) as exc:
        err_console.print(f"[red]error:[/red] {exc}", highlight=False)
        sys.exit(EXIT_USER_ERROR)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        err_console.print("aborted")
        sys.exit(130)
    except Exception as exc:  # click usage errors
        import click

        if isinstance(exc, click.ClickException):
            exc.show()
            sys.exit(EXIT_USER_ERROR)
        raise
