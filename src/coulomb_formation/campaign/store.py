"""The campaign store: a zarr v3 store written batch by batch, resumable.

Dimensions ``run`` and ``time``; the variables of a single run's result.nc with a leading
``run`` axis (`simulation.to_dataset`), one ``(run,)`` variable per dispersed key named by its
dotted path, ``status`` ("ok", "failed", "pending"), ``failure_reason``, ``solver_steps``,
``integrator`` (which produced the run), ``resolved`` and ``error_estimate`` (`batch`);
the attributes hold the seed, the number of runs and the `Plan.fingerprint` (the scenario's
TOML, batch size, integrator, step). `create_store` writes the metadata (consolidated, so that
``xr.open_zarr(STORE)`` reads it in one go, without a warning) and fill values;
`write_batch` writes one batch's region and then its ``batch_done`` flag, so a resumed campaign
(`check_store`) recomputes exactly the batches whose flag is unset.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import jax
import numpy as np
import xarray as xr

from coulomb_formation import provenance
from coulomb_formation.campaign.batch import (
    STATUS_FAILED,
    STATUS_OK,
    STATUS_PENDING,
    Batch,
    BatchSolution,
)
from coulomb_formation.campaign.plan import Plan
from coulomb_formation.errors import CampaignError
from coulomb_formation.simulation import Outputs, to_dataset

__all__ = [
    "STATUS_FAILED",
    "STATUS_OK",
    "STATUS_PENDING",
    "batch_dataset",
    "check_store",
    "create_store",
    "open_campaign",
    "run_statuses",
    "write_batch",
]


def batch_dataset(plan: Plan, res: Batch, n_runs: int) -> xr.Dataset:
    """The runs of batch ``res`` below ``n_runs`` as a Dataset of the store's variables."""
    keep = res.runs < n_runs
    sol = res.solution
    outputs = Outputs(*jax.tree.map(lambda v: v[keep], tuple(sol.outputs)))
    ds = to_dataset(plan.scenario, plan.ts, sol.states[keep], outputs)
    ds.attrs = {}
    for key, values in res.values.items():
        ds[key] = ("run", values[keep], {"long_name": f"dispersed value of {key}"})
    ds["status"] = (
        "run",
        res.status[keep].astype(object),
        {"long_name": "ok, failed or pending"},
    )
    ds["failure_reason"] = ("run", res.failure_reason[keep].astype(object))
    ds["solver_steps"] = ("run", sol.steps[keep])
    ds["integrator"] = (
        "run",
        res.integrator[keep].astype(object),
        {
            "long_name": "the integrator that produced the run (safe-dopri8: the safe "
            "integrator; adaptive-*: the scenario's [solver], not checked against the guarantee)"
        },
    )
    ds["resolved"] = (
        "run",
        res.resolved[keep],
        {"long_name": "the fast integrator's run was re-solved (its error estimate too large)"},
    )
    ds["error_estimate"] = (
        "run",
        np.asarray(sol.error, dtype=float)[keep],
        {
            "long_name": "the fast integrator's largest global error estimate over the stored "
            "samples, in units of campaign.error_angle_rad / error_length_m (NaN: adaptive)",
            "units": "1",
        },
    )
    return ds.assign_coords(run=("run", res.runs[keep]))


def _prototype(plan: Plan) -> Batch:
    """A batch of one run with every variable of the store (zeros): names, dtypes and
    attributes without a solve (the shapes of the loop's `Outputs`, by `jax.eval_shape`)."""
    import equinox as eqx

    n_t = len(plan.ts)
    loop, _ = eqx.combine(jax.tree_util.tree_unflatten(plan.treedef, plan.leaves), plan.static)
    n = plan.scenario.n_craft
    states = np.zeros((1, n_t, n, 6)) if plan.cartesian else np.zeros((1, n_t, 8))
    shapes = jax.eval_shape(loop.outputs, np.asarray(plan.ts), states[0])
    outputs = jax.tree.map(lambda v: np.zeros((1, *v.shape), dtype=v.dtype), shapes)
    one = np.zeros(1)
    return Batch(
        runs=np.arange(1),
        values={k: np.zeros(1) for k in plan.keys},
        solution=BatchSolution(
            states, outputs, one, np.zeros(1, dtype=np.int64), one, one, one, np.ones(1, bool)
        ),
        status=np.array([STATUS_PENDING], dtype=object),
        failure_reason=np.array([""], dtype=object),
        integrator=np.array([""], dtype=object),
        resolved=np.zeros(1, dtype=bool),
    )


def create_store(path: Path, plan: Plan, seed: int, n_runs: int) -> None:
    """Write the metadata of a new store for ``n_runs`` runs: every variable filled with its
    pending value (NaN, False, -1, "pending", ""), ``batch_done`` zero."""
    import dask.array as da

    b = plan.batch_size
    n_batches = math.ceil(n_runs / b)
    ds1 = batch_dataset(plan, _prototype(plan), 1)
    variables: dict[Any, Any] = {}
    encoding: dict[Any, Any] = {}
    for name, var in ds1.data_vars.items():
        shape = (n_runs, *var.shape[1:])
        chunks = (b, *var.shape[1:])
        if var.dtype == object:
            fill = STATUS_PENDING if name == "status" else ""
            data: Any = np.full(shape, fill, dtype=object)
        else:
            fill_value = False if var.dtype == bool else (-1 if var.dtype.kind == "i" else np.nan)
            data = da.full(shape, fill_value, dtype=var.dtype, chunks=chunks)
        variables[name] = (var.dims, data, var.attrs)
        encoding[name] = {"chunks": chunks}
    variables["batch_done"] = (
        "batch",
        da.zeros(n_batches, dtype="i1", chunks=1),
        {"long_name": "1 once the batch's runs are written (written after them)"},
    )
    encoding["batch_done"] = {"chunks": (1,)}
    # the sphere coordinates of multi-sphere craft (no run axis): written once, here
    spheres = {k: c.variable for k, c in ds1.coords.items() if c.dims == ("sphere",)}
    ds = xr.Dataset(
        variables,
        coords={
            "run": ("run", np.arange(n_runs)),
            "time": ("time", plan.ts, {"units": "s"}),
            **spheres,
        },
    )
    ds.attrs.update(
        scenario=plan.scenario.name,
        model=plan.scenario.formation.model,
        controller=plan.scenario.controller.name,
        **provenance.attributes(),
        seed=int(seed),
        runs=int(n_runs),
        dispersed_keys=list(plan.keys),
        **plan.fingerprint(),
    )
    # Consolidated metadata (the batches write data only, so it stays true): xarray opens the
    # store without its "failed to open with consolidated metadata" warning. zarr warns that
    # consolidated metadata is not in the v3 specification; zarr-python and xarray read it.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part")
        ds.to_zarr(path, mode="w-", compute=False, consolidated=True, encoding=encoding)


def check_store(path: Path, plan: Plan, seed: int, n_runs: int) -> np.ndarray:
    """The ``batch_done`` flags of the store at ``path``; `CampaignError` if it was made by
    another campaign (seed, runs, scenario, batch size, integrator or step)."""
    ds = xr.open_zarr(path, consolidated=False)
    want = {"seed": int(seed), "runs": int(n_runs), **plan.fingerprint()}
    for key, value in want.items():
        have = ds.attrs.get(key)
        if have != value:
            what = "scenario" if key == "scenario_toml" else key
            raise CampaignError(
                f"{path}: cannot resume: the store was made with a different {what}"
                + ("" if key == "scenario_toml" else f" ({have} != {value})")
            )
    return np.asarray(ds["batch_done"].values)


def write_batch(path: Path, plan: Plan, res: Batch, n_runs: int, batch: int) -> None:
    """Write batch ``batch``'s runs (those below ``n_runs``) into their region of the store,
    then its ``batch_done`` flag."""
    ds = batch_dataset(plan, res, n_runs)
    start = batch * plan.batch_size
    region = {"run": slice(start, start + ds.sizes["run"])}
    fixed = [c for c in ds.coords if "run" not in ds[c].dims]  # written at creation
    ds.drop_vars(fixed).to_zarr(path, region=region, consolidated=False)
    flag = xr.Dataset({"batch_done": ("batch", np.ones(1, dtype="i1"))})
    flag.to_zarr(path, region={"batch": slice(batch, batch + 1)}, consolidated=False)


def open_campaign(store: str | Path) -> xr.Dataset:
    """The campaign store as a lazy xarray Dataset."""
    path = Path(store)
    if not path.exists():
        raise CampaignError(f"campaign store not found: {path}")
    return xr.open_zarr(path, consolidated=False)


def run_statuses(store: str | Path) -> np.ndarray:
    """Per-run status ("ok", "failed", "pending") of a store, read without dask (0.1 s instead
    of 0.9 s: the command's summary line)."""
    return xr.open_zarr(Path(store), consolidated=False, chunks=None)["status"].values
