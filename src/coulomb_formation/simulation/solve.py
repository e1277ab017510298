"""Integrating a closed loop: the compiled solves, and a run on the host with its faults.

`solve` integrates a loop (`loops`) with diffrax's adaptive step control, `solve_sampled` with
the controller sampled and held (zero-order hold), `integrate` picks one by the scenario's
settings; all three are traced JAX, stop at the first fault instead of raising (the events of
`coulomb_formation.faults`) and vmap over a batch of loops (campaigns). `integrate_on_host`
runs an `Assembly` to its end or its fault, turning exceptions of the user's controller into a
fault that keeps the results before it; `host_outputs` evaluates the loop's `Outputs` at the
samples reached.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from coulomb_formation.errors import ControllerError
from coulomb_formation.faults import (
    FaultKind,
    event_kind,
    fault_event,
    fault_margins,
    status_code,
    vector_field_finite,
)
from coulomb_formation.scenario import Solver
from coulomb_formation.simulation.assemble import Assembly
from coulomb_formation.simulation.loops import CartesianLoop, CollinearLoop, Outputs

SOLVERS = {
    "tsit5": diffrax.Tsit5,
    "dopri5": diffrax.Dopri5,
    "dopri8": diffrax.Dopri8,
    "kvaerno5": diffrax.Kvaerno5,
}


class SolveOutput(NamedTuple):
    """What `solve` returns (arrays; under vmap each gains a leading batch axis).

    ys: (len(ts), 8) states at ts, NaN after the run's end; result: diffrax result code; steps:
    solver steps taken; status: `FaultKind` code (0 = completed); t_end: end time, s (the event
    time for a collision, escape or singularity, ts[-1] when completed); y_end: state at t_end.
    """

    ys: jax.Array
    result: jax.Array
    steps: jax.Array
    status: jax.Array
    t_end: jax.Array
    y_end: jax.Array


@eqx.filter_jit
def solve(
    loop: CollinearLoop | CartesianLoop,
    x0,
    ts,
    method: str,
    rtol,
    atol,
    max_steps: int,
    min_step_s=1e-6,
) -> SolveOutput:
    """Integrate the closed loop from x0 at ts[0] to ts[-1], stopping at the first fault.

    Faults (`coulomb_formation.faults`): the events of ``loop.limits`` end the solve at their
    root; a step size below ``min_step_s`` (s), ``max_steps`` or another diffrax failure ends it
    at the last accepted step (``throw=False``: never an exception, so a vmapped batch goes on).
    A state that starts outside the limits ends at ts[0]. A failed solve whose end state is
    finite gets max_steps, dt_min or solver_error; `refine_status` (not compiled in here, to
    keep compilation short) tells which of those came from a NaN just ahead. Pass rtol, atol,
    min_step_s as arrays to share one compilation between values (Python floats are
    compile-time constants).
    """
    solver = SOLVERS[method]()
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(loop),
        solver,
        t0=ts[0],
        t1=ts[-1],
        dt0=None,
        y0=x0,
        saveat=diffrax.SaveAt(ts=ts, t1=True),
        stepsize_controller=diffrax.PIDController(
            rtol=rtol, atol=atol, dtmin=min_step_s, force_dtmin=False
        ),
        max_steps=max_steps,
        throw=False,
        event=fault_event(loop),
    )
    # ts and t1 share one buffer: the saved ts first, then the final state, then inf
    n = ts.shape[0]
    saved = jnp.sum(jnp.isfinite(sol.ts))
    t_end, y_end = sol.ts[saved - 1], sol.ys[saved - 1]
    status = status_code(sol, event_kind(loop, y_end), jnp.all(jnp.isfinite(y_end)))
    # a start outside the limits (possible in a dispersed batch) is a fault at ts[0]
    started_bad = jnp.min(fault_margins(loop, x0)) <= 0
    status = jnp.where(started_bad, event_kind(loop, x0), status).astype(jnp.int32)
    t_end = jnp.where(started_bad, ts[0], t_end)
    y_end = jnp.where(started_bad, x0, y_end)
    kept = jnp.where(started_bad, 1, saved - 1)
    valid = (jnp.arange(n) < kept).reshape((n,) + (1,) * (x0.ndim))
    ys = jnp.where(valid, sol.ys[:n], jnp.nan)
    return SolveOutput(ys, sol.result._value, sol.stats["num_steps"], status, t_end, y_end)


@eqx.filter_jit
def solve_sampled(
    loop,
    x0,
    t0,
    sample_s,
    n_samples: int,
    method: str,
    rtol,
    atol,
    max_steps: int,
    min_step_s=1e-6,
) -> SolveOutput:
    """Integrate with the controller sampled every ``sample_s`` and held (zero-order hold).

    At t_k = t0 + k T the command u_k = loop.command(t_k, x_k) is computed and held constant
    over [t_k, t_k+1]; ``ys`` are the states at t_0 ... t_n (n = n_samples). Faults as in `solve`:
    each period's solve watches the same events; after the first fault the remaining periods
    change nothing (their samples are NaN) and ``status``, ``t_end``, ``y_end`` are the fault's.
    ``result`` is the worst diffrax result code, ``steps`` the total.
    """
    solver = SOLVERS[method]()
    controller = diffrax.PIDController(rtol=rtol, atol=atol, dtmin=min_step_s, force_dtmin=False)

    def segment(carry, k):
        x, worst, steps, status, t_end = carry
        t_k = t0 + k * sample_s
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(loop),
            solver,
            t0=t_k,
            t1=t_k + sample_s,
            dt0=None,
            y0=x,
            args=loop.command(t_k, x),
            saveat=diffrax.SaveAt(t1=True),
            stepsize_controller=controller,
            max_steps=max_steps,
            throw=False,
            event=fault_event(loop),
        )
        x_seg = sol.ys[-1]
        seg_status = status_code(sol, event_kind(loop, x_seg), jnp.all(jnp.isfinite(x_seg)))
        done = status != FaultKind.COMPLETED
        x_next = jnp.where(done, x, x_seg)
        carry = (
            x_next,
            jnp.where(done, worst, jnp.maximum(worst, sol.result._value)),
            steps + jnp.where(done, 0, sol.stats["num_steps"]),
            jnp.where(done, status, seg_status).astype(jnp.int32),
            jnp.where(done, t_end, sol.ts[-1]),
        )
        reached = ~done & (seg_status == FaultKind.COMPLETED)
        return carry, jnp.where(reached, x_next, jnp.nan)

    started_bad = jnp.min(fault_margins(loop, x0)) <= 0
    init = (
        x0,
        jnp.asarray(0, dtype=jnp.int32),
        jnp.asarray(0),
        jnp.where(started_bad, event_kind(loop, x0), FaultKind.COMPLETED).astype(jnp.int32),
        jnp.asarray(t0, dtype=float),
    )
    (y_end, worst, steps, status, t_end), xs = jax.lax.scan(segment, init, jnp.arange(n_samples))
    return SolveOutput(jnp.concatenate([x0[None], xs]), worst, steps, status, t_end, y_end)


def integrate(loop, x0, ts, solver: Solver, sample_s: float = 0.0) -> SolveOutput:
    """`solve` (continuous) or `solve_sampled` (``sample_s`` > 0, s) from x0 over ts, with the
    ``solver`` settings of a scenario; ``ys`` at ts either way."""
    rtol, atol, dtmin = (jnp.asarray(v) for v in (solver.rtol, solver.atol, solver.min_step_s))
    if not sample_s:
        return solve(loop, x0, ts, solver.method, rtol, atol, solver.max_steps, dtmin)
    n = int(round(float(ts[-1] - ts[0]) / sample_s))
    out = solve_sampled(
        loop, x0, ts[0], sample_s, n, solver.method, rtol, atol, solver.max_steps, dtmin
    )
    index = np.rint((np.asarray(ts) - float(ts[0])) / sample_s).astype(int)
    return out._replace(ys=out.ys[index])


def _callback_error(exc: Exception) -> str | None:
    """The user's exception inside a JAX callback, from the runtime error's text; else None.

    JAX reports it as a JaxRuntimeError (or, re-raised, as the callback's exception type) whose
    text holds "CpuCallback error" (or the device's) and the callback's traceback.
    """
    text = str(exc)
    if "callback error" not in text.lower():
        return None
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    return f"a callback raised {lines[-1]}" if lines else "a callback raised an exception"


@eqx.filter_jit
def refine_status(loop: CollinearLoop | CartesianLoop, out: SolveOutput, min_step_s) -> jax.Array:
    """`SolveOutput.status`, with a failure whose vector field is NaN or inf at (or just ahead
    of) the end state relabelled nonfinite (`faults.vector_field_finite`). Vmaps over a batch."""
    failed = (out.status == FaultKind.MAX_STEPS) | (out.status == FaultKind.DT_MIN)
    failed = failed | (out.status == FaultKind.SOLVER_ERROR)
    finite = vector_field_finite(loop, out.t_end, out.y_end, min_step_s)
    return jnp.where(failed & ~finite, FaultKind.NONFINITE, out.status).astype(jnp.int32)


class HostRun(NamedTuple):
    """A finished integration on the host: samples up to the end, the end, the status."""

    ts: np.ndarray  # output times reached, then t_end if it is not one of them
    ys: np.ndarray
    status: FaultKind
    steps: int
    result: int
    detail: str = ""


def _host_run(out: SolveOutput, ts: np.ndarray) -> HostRun:
    ys = np.asarray(out.ys)
    keep = int(np.sum(np.isfinite(ys.reshape(len(ys), -1)).all(axis=1)))
    t_end, y_end = float(out.t_end), np.asarray(out.y_end)
    run_ts, run_ys = ts[:keep], ys[:keep]
    if keep == 0 or t_end > run_ts[-1]:
        run_ts, run_ys = np.append(run_ts, t_end), np.concatenate([run_ys, y_end[None]])
    return HostRun(run_ts, run_ys, FaultKind(int(out.status)), int(out.steps), int(out.result))


def integrate_on_host(
    assembly: Assembly,
    *,
    segments: int = 1,
    on_segment: Callable[[float], None] | None = None,
) -> HostRun:
    """`integrate` the assembled loop from its x0 over its output times, on the host, in
    ``segments`` pieces; exceptions of the controller become a run with status
    controller_error holding what was integrated before them.

    The pieces split the output samples as evenly as possible (equal pieces, one compilation,
    when ``segments`` divides the number of output intervals: `reporting.progress.
    equal_segments`); each restarts the step-size control at its first sample, so results agree
    with the one-piece solve to the solver's tolerance, not bit for bit (with a sampled
    controller the solver restarts at every sampling instant anyway, and an output interval is
    a whole number of sampling periods). ``solver.max_steps`` applies to each piece.
    ``on_segment(t_s)`` is called after each completed piece with the simulated time reached
    (s): a progress display.

    A JAX callback that raises aborts the whole compiled solve, so after one the run is repeated
    in 16 pieces to keep the results of the pieces before the failing one.
    """
    loop, x0, ts = assembly.loop, assembly.x0, assembly.ts
    dtmin = jnp.asarray(assembly.solver.min_step_s)
    bounds = np.unique(np.linspace(0, len(ts) - 1, segments + 1).round().astype(int))
    if len(bounds) < 2:
        bounds = np.array([0, len(ts) - 1])
    parts_t, parts_y, steps, y = [ts[:1]], [np.asarray(x0)[None]], 0, jnp.asarray(x0)
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        seg = ts[a : b + 1]
        detail = None
        try:
            out = integrate(loop, y, jnp.asarray(seg), assembly.solver, assembly.sample_s)
            jax.block_until_ready(out)
        except ControllerError as exc:
            return HostRun(parts_t[0], parts_y[0], FaultKind.CONTROLLER_ERROR, 0, -1, str(exc))
        except Exception as exc:
            detail = _callback_error(exc)
            if detail is None:
                raise
        if detail is not None:
            if segments == 1:
                return integrate_on_host(assembly, segments=16)
            return HostRun(
                np.concatenate(parts_t),
                np.concatenate(parts_y),
                FaultKind.CONTROLLER_ERROR,
                steps,
                -1,
                detail,
            )
        if int(out.status) != FaultKind.COMPLETED:
            out = out._replace(status=refine_status(loop, out, dtmin))
        run = _host_run(out, seg)
        steps += run.steps
        parts_t.append(run.ts[1:])
        parts_y.append(run.ys[1:])
        if run.status != FaultKind.COMPLETED:
            return run._replace(ts=np.concatenate(parts_t), ys=np.concatenate(parts_y), steps=steps)
        y = out.y_end
        if on_segment is not None:
            on_segment(float(seg[-1]))
    return HostRun(np.concatenate(parts_t), np.concatenate(parts_y), FaultKind.COMPLETED, steps, 0)


def host_outputs(loop: CollinearLoop | CartesianLoop, ts: np.ndarray, ys: np.ndarray) -> Outputs:
    """The loop's `Outputs` at the samples (ts, ys), as numpy arrays; where the controller
    cannot be evaluated (a run stopped by its exception) its `nan_outputs`."""
    ts_, ys_ = jnp.asarray(ts), jnp.asarray(ys)
    try:
        out = loop.outputs(ts_, ys_)
    except (ControllerError, jax.errors.JaxRuntimeError):
        out = loop.nan_outputs(ts_, ys_)
    return Outputs(*jax.tree.map(np.asarray, tuple(out)))
