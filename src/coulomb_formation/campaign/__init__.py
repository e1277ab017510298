"""Monte Carlo campaigns: dispersions, batched solves, a resumable zarr store, dask.

    >>> from coulomb_formation import load_scenario, open_campaign, run_campaign
    >>> run_campaign(load_scenario("my.toml"), 10_000, "runs/mc.zarr", seed=1)
    >>> ds = open_campaign("runs/mc.zarr")

Modules: `sampling` (dispersed values), `plan` (what a campaign compiles: leaves, grid, step),
`batch` (one compiled batch, its `Batch` record), `store` (the zarr store), `executors` (threads,
processes, a dask cluster; the watchdog), `run` (`run_campaign`).

A campaign runs ``N`` dispersed copies of a scenario. Each ``[dispersions]`` entry of the scenario
names a numeric key by its dotted path and a distribution::

    [dispersions]
    "initial.l12"   = { dist = "uniform", low = 40.5, high = 41.5 }
    "initial.theta" = { dist = "normal", mean = 0.1, std = 0.01 }

Sampling is a pure function of (seed, run index, key): the value of key ``k`` for run ``i`` is
drawn from ``fold_in(fold_in(PRNGKey(seed), crc32(k)), i)``, so it does not depend on the batch
size, the number of workers, an interruption, or which other keys are dispersed.

Runs are solved in batches of fixed size ``B`` (the last one padded): the dispersed values replace
leaves of the closed loop's pytree (`simulation.assemble`) and of x0, and one
``jax.jit(jax.vmap(...))`` compiled once per campaign solves the batch. Keys whose value
changes the program (solver, controller.name, ...) cannot be dispersed. Four integrators
(scenario ``[campaign]``):

* ``fixed`` (default): an explicit Runge-Kutta method of diffrax stepped on one time grid shared
  by all runs: ``start_dt_s`` (1 s) steps for the first ``start_s`` (1200 s: the boundary-layer
  transient), then ``dt_s`` (default: 90 % of the method's real-axis stability limit divided by
  the largest closed-loop Jacobian eigenvalue magnitude at the nominal and extreme dispersed
  scenarios). Every lane does the same work, so vmap wastes nothing.
* ``exponential`` (the `paper` scenario's choice): ETDRK4 (`integrators.etdrk4`) on the
  same kind of grid: the closed-loop Jacobian L at the target at rest (on the sliding surface,
  where the boundary layer makes the loop stiff) is integrated exactly, the rest by four explicit
  stages; ``start_dt_s`` (0.5 s) steps for the first ``start_s`` (300 s: where the law saturates
  and L does not hold), then ``dt_s`` (300 s). Accurate while dF/dx stays close to L.
* ``adaptive``: the scenario's ``[solver]`` (diffrax PID step control, `simulation.solve`) under
  vmap; lanes step in lockstep until the slowest finishes (its runs are as accurate as that
  solver's tolerances: not checked against the guarantee below).
* ``safe`` (the truth model's choice): adaptive Dopri8 under vmap at rtol 1e-9 per 1e-6 of the
  guarantee below (`plan.safe_solver`), the integrator that also re-solves flagged runs. On the
  truth model a fixed grid's carried error estimate exceeds the guarantee over 96 h (1.5 times it
  at 96 h), so that no fixed grid at its stability limit can certify it there
  (docs/monte-carlo.md#truth-model-integrator).

``auto`` (the default) picks one per scenario (`plan.choose_integrator`). Every ``fixed`` and
``exponential`` run carries a global error estimate (`integrators.error_control`,
docs/physics.md#error-estimates); a run above the guarantee (``campaign.error_angle_rad``,
``error_length_m``) at a stored sample, or non-finite, is re-solved by the safe integrator in the
same batch, and the store records which integrator produced each run (``integrator``, ``resolved``,
``error_estimate``).

The truth model (``formation.model = "cartesian"``) is batched the same way, its three craft
placed from the dispersed ``[initial]`` state inside the batch.

benchmarks/montecarlo.py measures all three (docs/benchmarks.md, "Monte Carlo: the batch
integrators").

The store (zarr v3, written with xarray) has dimensions ``run`` and ``time``, the variables of a
single run's result.nc with a leading ``run`` axis, one ``(run,)`` variable per dispersed key
named by its dotted path, ``status`` ("ok", "failed", "pending"), ``failure_reason``,
``solver_steps``, ``integrator``, ``resolved`` and ``error_estimate``. It is written batch by
batch (region writes); ``batch_done[b] = 1`` is written after batch ``b``'s data, so an
interrupted campaign resumes (`run_campaign(..., resume=True)`) with no duplicate or missing
runs: batches whose flag is unset are recomputed, and recomputing a batch gives the same values.
A campaign whose batches stop finishing is stopped the same way by a watchdog
(`executors.Watchdog`: `CampaignStalled`, exit code 4, docs/errors.md#hung-campaign).
"""

from coulomb_formation.campaign.batch import (
    Batch,
    BatchProgram,
    BatchSolution,
    compute_batch,
    plan_for,
)
from coulomb_formation.campaign.plan import Plan
from coulomb_formation.campaign.run import Progress, run_campaign
from coulomb_formation.campaign.sampling import sample
from coulomb_formation.campaign.store import (
    STATUS_FAILED,
    STATUS_OK,
    STATUS_PENDING,
    open_campaign,
    run_statuses,
)
from coulomb_formation.errors import CampaignError, CampaignStalled

__all__ = [
    "STATUS_FAILED",
    "STATUS_OK",
    "STATUS_PENDING",
    "Batch",
    "BatchProgram",
    "BatchSolution",
    "CampaignError",
    "CampaignStalled",
    "Plan",
    "Progress",
    "compute_batch",
    "open_campaign",
    "plan_for",
    "run_campaign",
    "run_statuses",
    "sample",
]
