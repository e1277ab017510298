"""`coulomb tune`: tune a scenario's controller gains and write DIR/tuned.toml, tuning.json and
tuning.png (`cli_tune` is what the command runs; `run_tune` is the library entry).

By default both models are tuned at once, with one set of gains: the cost is the sum of the
reduced model's and the truth model's (``models=("collinear", "cartesian")``), each over ``runs``
initial states.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from coulomb_formation.results import check_output_folder
from coulomb_formation.scenario import Scenario, load_scenario
from coulomb_formation.tuning.cost import KeepingCost, TuningError, TuningProblem
from coulomb_formation.tuning.optimise import (
    Iteration,
    TuneResult,
    progress_line,
    tune,
    write_outputs,
)
from coulomb_formation.tuning.search import Generation, search, search_line

MODELS = ("collinear", "cartesian")

#: Default bound on a whole `coulomb tune` (s): the issue's 20 minutes, less a margin.
TIME_LIMIT_S = 19 * 60.0

#: Time kept for writing the outputs (s).
WRITE_S = 20.0

#: Output sampling of the cost (s): the quadrature of the cost, not the integration step.
COST_OUTPUT_DT_S = 600.0

#: Default generations and population of the search stage (`search.search`).
GENERATIONS = 32
POPULATION = 64

#: Largest share of the time limit (after the setup) that the search stage may take.
SEARCH_SHARE = 0.75


def problems_for(
    scenario: Scenario,
    params: Sequence[str] | None = None,
    runs: int = 1,
    seed: int = 0,
    models: Sequence[str] = MODELS,
    cost: KeepingCost | None = None,
    law=None,
) -> list[TuningProblem]:
    """One `TuningProblem` per model of ``models``, the scenario otherwise as given."""
    for model in models:
        if model not in MODELS:
            raise TuningError(f"models: {model!r} is not one of {', '.join(MODELS)}")
    out = []
    for model in models:
        formation = scenario.formation.model_copy(update={"model": model})
        sc = scenario.model_copy(update={"formation": formation})
        out.append(
            TuningProblem(sc, params, runs, seed, law=law, cost=cost, output_dt_s=COST_OUTPUT_DT_S)
        )
    return out


def run_tune(
    scenario: Scenario,
    out: Path,
    params: Sequence[str] | None = None,
    iterations: int = 30,
    runs: int = 1,
    seed: int = 0,
    models: Sequence[str] = MODELS,
    cost: KeepingCost | None = None,
    time_limit_s: float | None = None,
    progress: Callable[[Iteration], None] | None = None,
    generations: int = GENERATIONS,
    population: int = POPULATION,
    search_progress: Callable[[Generation], None] | None = None,
) -> TuneResult:
    """Tune, then write DIR/tuned.toml, tuning.json, tuning.png (`optimise.write_outputs`).

    Two stages (docs/tuning.md, "Two stages"): ``generations`` of the cross-entropy search
    (`search.search`, ``population`` gain sets per generation, vmapped; 0 skips it), then
    L-BFGS (`optimise.tune`, ``iterations`` steps) from the best set it found. The result's
    initial gains and cost are the scenario's (those the search starts from).
    ``time_limit_s`` bounds the whole call (setup and compilation included): the search gets
    at most `SEARCH_SHARE` of what the setup leaves, L-BFGS the rest, less `WRITE_S` for the
    output files."""
    start = time.perf_counter()
    problems = problems_for(scenario, params, runs, seed, models, cost)
    setup_s = time.perf_counter() - start
    left = None if time_limit_s is None else max(time_limit_s - setup_s - WRITE_S, 0.0)
    found = None
    if generations > 0:
        found = search(
            problems,
            generations,
            population,
            seed=seed,
            progress=search_progress,
            time_limit_s=None if left is None else SEARCH_SHARE * left,
        )
        if left is not None:
            left = max(left - found.elapsed_s, 0.0)
    result = tune(
        problems,
        iterations,
        progress=progress,
        time_limit_s=left,
        z0=None if found is None else found.z,
    )
    if found is not None:  # report from the scenario's gains, where the search began
        result.initial_gains = dict(
            zip(problems[0].keys, problems[0].initial_gains.tolist(), strict=True)
        )
        result.initial_cost = found.start_cost
    info = {
        "scenario": scenario.name,
        "models": list(models),
        "runs": runs,
        "seed": seed,
        "cost_spec": problems[0].cost_spec.__dict__,
        "grid_dt_s": problems[0].dt_s,
        "gradient_mode": problems[0].mode,
        "search": None
        if found is None
        else {
            "generations": [dataclasses.asdict(g) for g in found.history],
            "population": population,
            "best_cost": found.cost,
            "best_gains": found.gains,
            "stopped": found.stopped,
            "elapsed_s": found.elapsed_s,
        },
        "setup_s": setup_s,
        "total_s": time.perf_counter() - start,
        "load_average": os.getloadavg(),
    }
    write_outputs(Path(out), scenario, result, info)
    return result


#: What `coulomb tune` writes into its folder (`results.check_output_folder`).
TUNE_NAMES = ("tuned.toml", "tuning.json", "tuning.png")


def split_list(text: str | None) -> list[str]:
    """``"a, b,c"`` -> ``["a", "b", "c"]`` (empty items dropped)."""
    return [k.strip() for k in (text or "").split(",") if k.strip()]


def cli_tune(
    scenario: str,
    out: Path,
    params: str | None = None,
    iterations: int = 30,
    runs: int = 1,
    seed: int = 0,
    models: str = ",".join(MODELS),
    set_: list[str] | None = None,
    time_limit_s: float = TIME_LIMIT_S,
    force: bool = False,
    echo: Callable[[str], None] = print,
    generations: int = GENERATIONS,
    population: int = POPULATION,
) -> TuneResult:
    """What `coulomb tune SCENARIO --out DIR [--params K,..] [--iterations N] [--runs N]
    [--seed S] [--models collinear,cartesian] [--time-limit-s T] [--set KEY=VALUE] [--force]`
    does (cli.py wraps it in typer options; errors are `UserError`s, reported in one line with
    exit code 2). The output folder is checked before anything is compiled."""
    sc = load_scenario(scenario, set_ or [])
    check_output_folder(out, force=force, names=TUNE_NAMES)
    if iterations < 0:
        raise TuningError(f"iterations: at least 0, not {iterations}")
    if generations < 0:
        raise TuningError(f"generations: at least 0, not {generations}")
    if population < 4:
        raise TuningError(f"population: at least 4, not {population}")
    if not time_limit_s > 0:
        raise TuningError(f"time-limit-s: positive, not {time_limit_s}")
    names = split_list(models)
    if not names:
        raise TuningError(f"models: one or more of {', '.join(MODELS)}")
    result = run_tune(
        sc,
        out,
        split_list(params) or None,
        iterations,
        runs,
        seed,
        names,
        time_limit_s=time_limit_s,
        progress=lambda it: echo(progress_line(it)),
        generations=generations,
        population=population,
        search_progress=lambda g: echo(search_line(g)),
    )
    echo(f"stopped: {result.stopped}; cost {result.initial_cost:.6g} -> {result.final_cost:.6g}")
    for key in result.keys:
        echo(f"  {key} = {result.final_gains[key]:.6g}  (was {result.initial_gains[key]:.6g})")
    echo(f"tuned scenario in {Path(out) / 'tuned.toml'}")
    return result
