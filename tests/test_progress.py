"""The progress display of long single runs: equal segments (one compilation), the segmented
run against the one-solve run, and what the display says on a terminal and in a log."""

import io

import numpy as np
import pytest
from rich.console import Console

from coulomb_formation.reporting.progress import RunProgress, equal_segments, run_segments


@pytest.mark.parametrize("n", [5760, 1440, 345_600, 481, 9973, 480, 100])
def test_equal_segments_divide_the_grid(n):
    k = equal_segments(n)
    assert n % k == 0
    assert k == 1 or 24 <= k <= 96


def test_equal_segments_cases():
    assert equal_segments(5760) == 48  # keeping: 96 h at 60 s, 2 h pieces
    assert equal_segments(9973) == 1  # prime: no equal pieces, one solve
    assert equal_segments(100) == 1  # short run: one solve
    assert equal_segments(5760, sample_intervals=7) == 1  # 5760/k never a multiple of 7
    assert (5760 // equal_segments(5760, sample_intervals=10)) % 10 == 0


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_log_gets_one_line_with_the_totals():
    out, clock = io.StringIO(), Clock()
    console = Console(file=out, force_terminal=False, width=200)
    with RunProgress(96 * 3600.0, "keeping", console, delay_s=3.0, clock=clock) as p:
        clock.t = 20.0
        p.update(2 * 3600.0)  # the first segment: compilation
        assert p.describe().endswith("compiling and solving the first segment...")
        clock.t = 21.0
        p.update(4 * 3600.0)
        assert p.rate_h_per_s() == pytest.approx(2.0)
        assert p.eta_s() == pytest.approx(46.0)
        clock.t = 67.0
        p.update(96 * 3600.0)
    lines = out.getvalue().strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("keeping: simulated 96.0 h in 67.0 s")


def test_short_run_prints_nothing():
    out, clock = io.StringIO(), Clock()
    console = Console(file=out, force_terminal=False)
    with RunProgress(3600.0, "paper", console, clock=clock) as p:
        clock.t = 1.0
        p.update(3600.0)
    assert out.getvalue() == ""


def test_terminal_shows_simulated_time_rate_and_eta():
    out, clock = io.StringIO(), Clock()
    console = Console(file=out, force_terminal=True, width=160)
    with RunProgress(96 * 3600.0, "keeping", console, delay_s=0.0, clock=clock) as p:
        assert p._timer is not None
        p._timer.join()  # the display starts from the timer's thread
        clock.t = 10.0
        p.update(2 * 3600.0)
        clock.t = 12.0
        p.update(10 * 3600.0)
        assert p._progress is not None
        p._progress.refresh()
        shown = out.getvalue()
        assert "simulated 10.0 / 96.0 h, 4 h/s, ETA 22 s" in shown
        clock.t = 40.0
    assert "keeping: simulated 10.0 h in 40.0 s" in out.getvalue()


def test_run_segments_of_scenarios():
    from coulomb_formation.scenario import load_scenario

    assert run_segments(load_scenario("keeping")) == 48  # 96 h at 60 s: 5760 intervals
    assert run_segments(load_scenario("paper", ["duration_h=1"])) == 1  # 60 intervals
    sampled = load_scenario("keeping", ["controller.sample_s=30", "duration_h=10"])
    assert 600 % run_segments(sampled) == 0 and run_segments(sampled) > 1


@pytest.mark.slow
def test_segmented_run_matches_one_solve_and_reports_each_segment():
    """What ``coulomb run`` solves (equal pieces, the display told after each) against the
    Python API's default (one solve): the same run to the solver's tolerance (rtol 1e-9), and
    an update at the end of every piece."""
    from coulomb_formation.scenario import load_scenario
    from coulomb_formation.simulation import simulate

    # the session's `coulomb run paper` and the paper runs of other tests compile the same
    sc = load_scenario("paper")  # 24 h, 1440 intervals: 48 pieces of 30 minutes
    n = run_segments(sc)
    calls: list[float] = []
    pieces = simulate(sc, segments=n, on_segment=calls.append)
    whole = simulate(sc)
    assert n == 48 and calls == pytest.approx(np.arange(1, n + 1) * 1800.0)
    assert pieces.attrs["solver_steps"] != whole.attrs["solver_steps"]  # it did restart
    for name, tol in (("theta", 1e-7), ("psi", 1e-7), ("l12", 1e-6), ("l23", 1e-6)):
        np.testing.assert_allclose(pieces[name], whole[name], rtol=0, atol=tol, err_msg=name)
    np.testing.assert_allclose(pieces["Q12"], whole["Q12"], rtol=1e-5, atol=1e-18)


@pytest.mark.slow
def test_cli_run_prints_one_progress_line_when_not_a_terminal(runner, tmp_path, monkeypatch):
    from coulomb_formation.cli import app
    from coulomb_formation.reporting import progress

    monkeypatch.setattr(progress, "DELAY_S", 0.0)  # every run counts as a long one
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", "paper", "--out", str(out), "--no-figures", "--no-html"])
    assert result.exit_code == 0, result.output
    lines = [ln for ln in result.output.splitlines() if "simulated" in ln]
    assert len(lines) == 1, result.output  # no bar, no ETA updates: one line for a log
    assert lines[0].startswith("paper: simulated 24.0 h in ")
    assert "h/s overall; first segment" in lines[0] and "compilation included)" in lines[0]
    assert sorted(p.name for p in out.iterdir()) == ["result.nc", "summary.json"]
