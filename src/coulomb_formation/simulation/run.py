"""One run of a scenario: assemble -> integrate -> outputs -> Dataset.

    >>> from coulomb_formation import load_scenario, simulate
    >>> ds = simulate(load_scenario("paper"))

A run that meets a fault (collision, escape, the tan theta singularity, NaN, an integrator that
gives up, an exception in the controller; `coulomb_formation.faults`) stops there: `simulate`
raises `RunFault` carrying the Dataset up to the fault, the fault's own sample included.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Literal

import jax.numpy as jnp
import numpy as np
import xarray as xr

from coulomb_formation.errors import RunFault
from coulomb_formation.faults import FaultKind, describe, unrealizable_command
from coulomb_formation.scenario import Scenario
from coulomb_formation.simulation.assemble import assemble
from coulomb_formation.simulation.dataset import record_fault, to_dataset
from coulomb_formation.simulation.solve import host_outputs, integrate_on_host


def simulate(
    scenario: Scenario,
    law=None,
    *,
    on_fault: Literal["raise", "return"] = "raise",
    segments: int = 1,
    on_segment: Callable[[float], None] | None = None,
) -> xr.Dataset:
    """Run ``scenario`` and return its results as an xarray Dataset (`dataset.to_dataset`);
    ``law`` (a products law ``law(t, x, ctx)``) replaces the registered controller's.

    ``segments`` > 1 solves the run in that many pieces of its output grid and calls
    ``on_segment(t_s)`` after each with the simulated time reached, s (a progress display:
    `reporting.progress.RunProgress`; the pieces: `integrate_on_host`). The default, one
    piece, is the run without progress.

    A run that stops at a fault raises `RunFault` (``.fault``, ``.dataset``: the results up to
    and including the fault's sample) when ``on_fault="raise"``; with ``on_fault="return"`` the
    truncated Dataset is returned. Either way ``ds.attrs["status"]`` is the `FaultKind` label
    and a fault is described by the ``fault_*`` attributes.
    """
    if on_fault not in ("raise", "return"):
        raise ValueError(f"on_fault must be 'raise' or 'return', not {on_fault!r}")
    assembly = assemble(scenario, law)
    start = time.perf_counter()
    run = integrate_on_host(assembly, segments=segments, on_segment=on_segment)
    outputs = host_outputs(assembly.loop, run.ts, run.ys)
    wall = time.perf_counter() - start
    ds = to_dataset(scenario, run.ts, run.ys, outputs)
    ds.attrs["solver_steps"] = run.steps
    ds.attrs["solver_result"] = run.result
    ds.attrs["wall_time_s"] = wall
    ds.attrs["status"] = run.status.label
    if run.status == FaultKind.COMPLETED:
        return ds
    loop, last = assembly.loop, run.ys[-1]
    unrealizable = None
    if run.status == FaultKind.NONFINITE:
        unrealizable = unrealizable_command(
            loop, float(run.ts[-1]), last, assembly.solver.min_step_s
        )
    fault = describe(
        run.status,
        float(run.ts[-1]),
        np.asarray(loop.pair_distances(jnp.asarray(last))),
        loop.limits,
        theta_rad=float(loop.singular_angle(last)),
        max_steps=assembly.solver.max_steps,
        min_step_s=assembly.solver.min_step_s,
        detail=run.detail,
        unrealizable=unrealizable,
        controller=getattr(law, "__name__", "") if law is not None else scenario.controller.name,
    )
    record_fault(ds, fault)
    if on_fault == "raise":
        raise RunFault(fault, ds)
    return ds
