"""Campaigns solved by several compute threads never hang (docs/errors.md#hung-campaign).

The deadlock of issue 10 (old 7): the formation-keeping batch programs called jaxlib's batched
LAPACK SVD (``jnp.linalg.pinv`` in `allocation.product_family`), whose kernel splits the batch
over XLA's intra-op thread pool and blocks the pool thread running it; two batches solved at once
on a 2-thread pool waited on each other forever. The campaigns below hung every time before the
fix (on this project's 2-core machine, a few seconds after compiling); they run in a subprocess
under a hard timeout, so a hang fails the test instead of stalling the suite.

The watchdog: a batch that never finishes stops the campaign with `CampaignStalled` (exit code 4),
the batches computed so far are in the store, and ``--resume`` completes it with the values of an
uninterrupted campaign.
"""

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr
from campaign_support import BATCH, DISPERSIONS, RUNS, SEED, SHORT

import coulomb_formation
import coulomb_formation.campaign.run as campaign_run
from coulomb_formation.campaign import (
    BatchProgram,
    executors,
    open_campaign,
    plan_for,
    run_campaign,
    sample,
)
from coulomb_formation.control import allocation
from coulomb_formation.errors import EXIT_CAMPAIGN_STALLED, CampaignStalled
from coulomb_formation.scenario import load_scenario

SRC = str(Path(coulomb_formation.__file__).parents[1])

#: Longest a hang-free campaign below may take (s), far above what one takes on a machine shared
#: with five other sessions; a hang is caught much sooner, as a process that uses no CPU for
#: `IDLE_S`.
HARD_TIMEOUT_S = 420
IDLE_S = 45


def _coulomb(args, timeout_s=HARD_TIMEOUT_S, idle_s=IDLE_S, script=None):
    """``coulomb ARGS`` in a fresh process (the one-line ``script`` run first): (rc, stdout,
    stderr). Fails the test if the process is still running after ``timeout_s`` or has used no
    CPU for ``idle_s`` (a deadlock: every thread waiting; Linux /proc only)."""
    env = dict(os.environ, COULOMB_FORMATION_CACHE="off")
    env["PYTHONPATH"] = os.pathsep.join([SRC, env.get("PYTHONPATH", "")])
    code = f"{script or ''}\nfrom coulomb_formation.cli import main\nmain()"
    proc = subprocess.Popen([sys.executable, "-c", code, *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    stat = Path(f"/proc/{proc.pid}/stat")
    start = last_busy = time.monotonic()
    cpu = -1.0
    try:
        while proc.poll() is None:
            time.sleep(1.0)
            now = time.monotonic()
            if now - start > timeout_s:
                pytest.fail(f"coulomb {' '.join(args)}: still running after {timeout_s} s")
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            used = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
            if used > cpu + 0.05:
                cpu, last_busy = used, now
            elif now - last_busy > idle_s:
                pytest.fail(f"coulomb {' '.join(args)}: hung (no CPU for {idle_s} s after "
                            f"{cpu:.0f} s of CPU)")  # fmt: skip
        out, err = proc.communicate()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err


def _set(overrides):
    return [arg for o in overrides for arg in ("--set", o)]


@pytest.mark.slow
def test_truth_model_keeping_campaign_with_two_threads_completes(tmp_path):
    """Two compute threads (the default on 2 cores), two batches solved at once from the start.

    With the SVD back in `product_family` (and the LAPACK guard off) this campaign hung 2 times
    in 2 (and 2 in 2 on the old layout); 1 h instead of 3 h completed. The reduced-model campaign
    of the same kind completed 4 times in 4 (500 runs in batches of 250 and 1 000 in 500, 3 h;
    1 000 in 250, 1 h): its hang is rare, so its batch program is checked for the SVD instead
    (`test_keeping_batch_programs_hold_no_lapack_call`).
    """
    store = tmp_path / "mc.zarr"
    # keeping's own [dispersions]: the campaign as it comes
    rc, out, err = _coulomb(
        ["montecarlo", "keeping", "--runs", "200", "--batch-size", "100", "--seed", "2",
         "--threads", "2", "--out", str(store), "--set", "duration_h=3",
         "--set", "output_dt_s=600", "--set", "formation.model=cartesian"]
    )  # fmt: skip
    assert rc == 0, err
    assert "200 runs (0 failed)" in out
    ds = open_campaign(store)
    assert list(ds["batch_done"].values) == [1, 1]
    assert set(ds["status"].values) == {"ok"}
    assert "LAPACK" not in err  # the batch program did not have to run one batch at a time


@pytest.mark.slow
def test_keeping_batch_programs_hold_no_lapack_call():
    """The reduced-model formation-keeping batch program, lowered as a campaign lowers it,
    calls no LAPACK kernel (with ``jnp.linalg.pinv`` in `product_family` it held three SVDs:
    two in the solver's loops, one in the outputs), so its batches run concurrently."""
    sc = load_scenario("keeping", ["duration_h=0.5", "output_dt_s=600", *DISPERSIONS])
    plan, program = plan_for(sc, 2)
    values = sample(plan.scenario, 2, np.arange(2))
    table = np.stack([values[k] for k in plan.keys], axis=1)
    # jax inserts the LAPACK custom calls when it lowers (on the CPU): no need to compile
    lowered = program._jitted.lower(plan.dispersed_inputs(table)).as_text()
    assert "@lapack_" not in lowered and "custom_call" not in lowered


@pytest.mark.slow
def test_charge_allocation_has_no_lapack_call_and_is_the_pseudo_inverse():
    """The minimum-norm products of `product_family` without an SVD: B^T (B B^T)^-1 b equals
    numpy's SVD pseudo-inverse, and the batched program holds no LAPACK custom call."""
    rng = np.random.default_rng(3)
    g = rng.normal(size=(50, 2, 3))
    b = rng.normal(size=(50, 2))
    u_p, n = jax.vmap(allocation.product_family)(jnp.asarray(g), jnp.asarray(b))
    want = np.einsum("kij,kj->ki", np.linalg.pinv(g), b)
    np.testing.assert_allclose(np.asarray(u_p), want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", g, np.asarray(n)), 0.0, atol=1e-12)
    text = jax.jit(jax.vmap(allocation.product_family)).lower(g, b).compile().as_text()
    assert "custom_call_target" not in text


@pytest.mark.slow
def test_a_program_calling_lapack_runs_one_batch_at_a_time():
    """The guard for controllers of users: a batch program with a batched LAPACK kernel (here an
    SVD) is found and its executions are serialized; one without runs freely."""
    with_svd = BatchProgram(jax.jit(jax.vmap(lambda g: jnp.linalg.pinv(g[0]).sum())))
    without = BatchProgram(jax.jit(jax.vmap(lambda g: (g[0] * g[0]).sum())))
    inputs = [np.random.default_rng(0).normal(size=(50, 2, 3))]
    with pytest.warns(RuntimeWarning, match="one at a time"):
        with_svd(inputs)
    assert with_svd.lapack_calls == ("lapack_dgesdd_ffi",)
    assert with_svd._one_at_a_time is not None
    assert isinstance(without(inputs), np.ndarray)  # results come back on the host
    assert without.lapack_calls == () and without._one_at_a_time is None


@pytest.mark.slow
def test_the_batch_program_is_compiled_once_for_all_threads():
    """Threads asking for the first batch at once wait for one compilation."""

    class Counting:
        def __init__(self, jitted):
            self.jitted, self.calls = jitted, 0

        def lower(self, *args):
            self.calls += 1
            time.sleep(0.2)  # the other threads arrive while this one compiles
            return self.jitted.lower(*args)

    counting = Counting(jax.jit(jax.vmap(lambda x: 2.0 * x[0])))
    program = BatchProgram(counting)
    inputs = [np.arange(4.0)]
    out: list = []
    threads = [threading.Thread(target=lambda: out.append(program(inputs))) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert counting.calls == 1
    assert len(out) == 3 and all(np.array_equal(o, 2.0 * np.arange(4.0)) for o in out)


# --- the watchdog ---------------------------------------------------------------------------------

# campaign_support: RUNS, BATCH = 10, 4: batches 0, 1, 2; batch 1 stalls
#: A quick watchdog for the tests: 2 x the median batch time, at least 3 s.
QUICK = {"STALL_MULTIPLE": 2.0, "STALL_FLOOR_S": 3.0}

#: For the `coulomb` process: batch 1 never finishes, the quick watchdog.
STALL_SCRIPT = f"""
import threading
import coulomb_formation.campaign.executors as executors
import coulomb_formation.campaign.run as campaign_run
real = campaign_run.compute_batch
def compute_batch(toml, seed, batch_size, batch):
    if batch == 1:
        threading.Event().wait()
    return real(toml, seed, batch_size, batch)
campaign_run.compute_batch = compute_batch
executors.STALL_MULTIPLE = {QUICK["STALL_MULTIPLE"]}
executors.STALL_FLOOR_S = {QUICK["STALL_FLOOR_S"]}
"""


@pytest.fixture(scope="module")
def scenario(campaign_scenario):
    return campaign_scenario


@pytest.fixture(scope="module")
def uninterrupted(campaign_store):
    """The session's uninterrupted campaign of the same scenario, runs and batches (conftest.py)."""
    return campaign_store[1]


def _assert_same_store(ds, ref):
    assert set(ds.data_vars) == set(ref.data_vars)
    for name in ref.data_vars:
        a, b = ds[name].values, ref[name].values
        if a.dtype.kind == "f":
            np.testing.assert_array_equal(a, b, err_msg=name)  # NaN == NaN here
        else:
            assert np.array_equal(a, b), name


@pytest.mark.slow
def test_a_stalled_batch_stops_the_campaign_and_resume_completes_it(
    tmp_path, monkeypatch, scenario, uninterrupted
):
    release = threading.Event()
    real = campaign_run.compute_batch

    def compute_batch(toml, seed, batch_size, batch):
        if batch == 1:
            release.wait()
            raise RuntimeError("released by the test")  # thrown away: the campaign has stopped
        return real(toml, seed, batch_size, batch)

    monkeypatch.setattr(campaign_run, "compute_batch", compute_batch)
    for name, value in QUICK.items():
        monkeypatch.setattr(executors, name, value)
    path = tmp_path / "stalled.zarr"
    start = time.monotonic()
    try:
        with pytest.raises(CampaignStalled) as info:
            run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH, threads=2)
    finally:
        release.set()
    assert time.monotonic() - start < 60
    exc = info.value
    assert exc.exit_code == EXIT_CAMPAIGN_STALLED == 4
    assert exc.batch == 1 and exc.waited_s >= exc.limit_s >= QUICK["STALL_FLOOR_S"]
    message = str(exc)
    assert "batch 1 (runs 4-7) has been running" in message and "--resume" in message
    assert "2 of 3 batches" in message  # batch 2, computed after batch 1 stalled, is written too
    assert list(xr.open_zarr(path, consolidated=False)["batch_done"].values) == [1, 0, 1]
    monkeypatch.undo()
    resumed = []
    run_campaign(scenario, RUNS, path, seed=SEED, batch_size=BATCH, resume=True,
                 on_batch=lambda p: resumed.append(p.batch))  # fmt: skip
    assert resumed == [1]
    _assert_same_store(open_campaign(path).load(), uninterrupted)


@pytest.mark.slow
def test_cli_stalled_campaign_exits_4_naming_the_batch_and_resume_completes(
    tmp_path, runner, uninterrupted
):
    """The command: one ``error:`` line naming the batch and the wait, exit code 4, and the
    process ends although a compute thread is stuck; the same command with --resume completes."""
    from coulomb_formation.cli import app

    store = tmp_path / "mc.zarr"
    args = ["montecarlo", "paper", "--runs", str(RUNS), "--batch-size", str(BATCH),
            "--seed", str(SEED), "--threads", "2", "--out", str(store),
            *_set(SHORT + DISPERSIONS)]  # fmt: skip
    rc, _, err = _coulomb(args, timeout_s=240, script=STALL_SCRIPT)
    assert rc == EXIT_CAMPAIGN_STALLED, err
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "campaign stalled" in lines[0] and "batch 1 (runs 4-7) has been running" in lines[0]
    assert "--resume" in lines[0]
    resumed = runner.invoke(app, [*args, "--resume"])
    assert resumed.exit_code == 0, resumed.output
    _assert_same_store(open_campaign(store).load(), uninterrupted)


@pytest.mark.slow
def test_stall_timeout_must_be_positive(tmp_path, runner):
    from coulomb_formation.cli import app

    args = ["montecarlo", "paper", "--runs", "2", "--stall-timeout", "0",
            "--out", str(tmp_path / "x.zarr"), *_set(DISPERSIONS)]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert "--stall-timeout" in str(result.exception) + result.output
    assert not (tmp_path / "x.zarr").exists()


def test_watchdog_limit_follows_the_batches():
    """Before any batch finished: the first-batch limit; then 10 x the median batch time (at
    least the floor); a fixed --stall-timeout wins; the message names the batch waiting longest."""
    clock = [100.0]
    dog = executors.Watchdog(batch_size=50, runs=220, clock=lambda: clock[0])
    assert dog.limit_s()[0] == executors.STALL_FIRST_S
    for b, duration in ((0, 40.0), (1, 50.0), (2, 60.0)):
        dog.started(b)
        clock[0] += duration
        dog.finished(b)
    assert dog.limit_s()[0] == 500.0  # 10 x median(40, 50, 60) s
    dog.started(3)
    clock[0] += 1.0
    dog.started(4)
    clock[0] += 498.0
    dog.check()  # 499 s without a finished batch: not yet
    clock[0] += 2.0
    with pytest.raises(CampaignStalled, match=r"batch 3 \(runs 150-199\) has been running for 501"):
        dog.check()
    dog.started(5)
    clock[0] += 10.0
    dog.finished(5)  # 10 s: median of (40, 50, 60, 10) = 45 s -> 450 s, above the 300 s floor
    assert dog.limit_s()[0] == 450.0
    for b in (3, 4):
        dog.finished(b)
    for b in range(6, 12):  # short batches: the floor holds
        dog.started(b)
        clock[0] += 1.0
        dog.finished(b)
    assert dog.limit_s()[0] == executors.STALL_FLOOR_S
    assert executors.Watchdog(50, 220, timeout_s=7.0).limit_s()[0] == 7.0
