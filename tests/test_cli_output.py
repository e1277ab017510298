"""What the command line shows a person (issue 15): display units, commented `show`, help text,
provenance in every result, the run's final-window verdict, lazy imports."""

import datetime
import io
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import typer
from rich.console import Console

from coulomb_formation import cli, provenance
from coulomb_formation.cli import app
from coulomb_formation.scenario import builtin_scenarios, load_scenario

ROOT = Path(__file__).resolve().parents[1]


def _git_head() -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True
        )
    except OSError:
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def test_cli_import_does_not_import_jax():
    code = "import sys, coulomb_formation.cli; print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr


@pytest.mark.slow
def test_x64_without_importing_jax_first():
    """The package switches JAX to float64 before JAX is imported (JAX_ENABLE_X64)."""
    code = "import coulomb_formation, jax.numpy as jnp; print(jnp.asarray(1.0).dtype)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "float64"


def test_version(runner):
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.startswith(f"coulomb-formation {provenance.version()}")
    head = _git_head()
    if head is not None and (ROOT / "src" / "coulomb_formation" / "cli.py").samefile(cli.__file__):
        assert head in result.output


def test_commit_from_git_files(tmp_path):
    """HEAD read from a checkout's .git folder (loose ref, packed ref, detached) and from a
    worktree's .git file, without a git process."""
    a, b, c = "a" * 40, "b" * 40, "c" * 40
    git = tmp_path / "repo" / ".git"
    (git / "refs" / "heads").mkdir(parents=True)
    (git / "HEAD").write_text("ref: refs/heads/main\n")
    (git / "refs" / "heads" / "main").write_text(a + "\n")
    assert provenance._read_head(git) == a
    (git / "refs" / "heads" / "main").unlink()
    (git / "packed-refs").write_text(f"# pack-refs\n{b} refs/heads/main\n")
    assert provenance._read_head(git) == b
    wt = git / "worktrees" / "wt"
    wt.mkdir(parents=True)
    (wt / "HEAD").write_text("ref: refs/heads/main\n")
    (wt / "commondir").write_text("../..\n")
    dot_git_file = tmp_path / "wt" / ".git"
    dot_git_file.parent.mkdir()
    dot_git_file.write_text(f"gitdir: {wt}\n")
    assert provenance._read_head(dot_git_file) == b
    (wt / "HEAD").write_text(c + "\n")  # detached
    assert provenance._read_head(dot_git_file) == c
    assert provenance._read_head(tmp_path / "nowhere") is None


def _help_texts(runner) -> dict[str, str]:
    group = typer.main.get_command(app)
    names = ["", *group.list_commands(None)]  # type: ignore[arg-type]
    out = {}
    for name in names:
        args = [name, "--help"] if name else ["--help"]
        result = runner.invoke(app, args, env={"COLUMNS": "100"})
        assert result.exit_code == 0, result.output
        out[name] = result.output
    return out


def test_help_has_no_type_tags_and_fits_100_columns(runner):
    for name, text in _help_texts(runner).items():
        assert not re.search(r"<(bool|str|float|int|path|list\[\w+\])>", text), (name, text)
        assert max(len(line) for line in text.splitlines()) <= 100, name
    run_help = _help_texts(runner)["run"]
    assert "KEY=VALUE" in run_help


def test_help_paragraphs_are_not_hard_wrapped():
    """The docstrings' line breaks are gone: the terminal wraps the help."""
    group = typer.main.get_command(app)
    ctx = typer.Context(group)
    for name in group.list_commands(ctx):
        help_text = group.get_command(ctx, name).help or ""
        for paragraph in help_text.split("\n\n"):
            assert "\n" not in paragraph, (name, paragraph)


def test_show_is_commented_and_loads_back(runner, tmp_path):
    for name in builtin_scenarios():
        result = runner.invoke(app, ["show", name])
        assert result.exit_code == 0, result.output
        path = tmp_path / f"{name}-shown.toml"
        path.write_text(result.output)
        assert load_scenario(path).as_mapping() == load_scenario(name).as_mapping()
        lines = result.output.splitlines()
        for i, line in enumerate(lines):
            if re.match(r"^[A-Za-z_\"][^=]*=", line):  # every key says what it is
                assert "  # " in line or lines[i - 1].startswith("# "), (name, line)
    text = runner.invoke(app, ["show", "paper"]).output
    shown = {line.split("=")[0].strip(): line for line in text.splitlines() if "=" in line}
    assert "rad/s" in shown["mean_motion"]
    assert "0 = continuous" in shown["sample_s"]
    assert "m/s^2" in shown["a1"] and "rad/s" in shown["w1"]
    assert "rad/s^2" in text.split("\nxi =")[0].splitlines()[-1]  # the comment above xi
    assert "rad/s or m/s" in text.split("\ndelta =")[0].splitlines()[-1]


def test_scenario_file_without_name_is_named_after_the_file(tmp_path):
    data = tomllib.loads(load_scenario("paper").to_toml())
    del data["name"]
    path = tmp_path / "my-formation.toml"
    path.write_text("\n".join(f"{k} = {json.dumps(v)}" for k, v in data.items()
                              if not isinstance(v, dict)) + "\n")  # fmt: skip
    assert load_scenario(path).name == "my-formation"


def test_equilibrium_takes_and_shows_micro_coulomb_squared(runner):
    result = runner.invoke(app, ["equilibrium", "--Q13", "33.24", "--json"])
    assert result.exit_code == 0, result.output
    d = json.loads(result.output)  # the JSON stays SI
    assert d["Q13"] == pytest.approx(33.24e-12, rel=1e-12)
    text = runner.invoke(app, ["equilibrium", "--Q13", "33.24"]).output
    assert "μC²" in text and "uC" not in text
    row = next(line for line in text.splitlines() if line.strip("│ ").startswith("13 "))
    assert "33.24" in row
    for bad, word in (("33.24e-12", "μC²"), ("nan", "finite")):
        result = runner.invoke(app, ["equilibrium", "--Q13", bad])
        assert result.exit_code == 2 and "--Q13" in result.output and word in result.output


def _wide_console(monkeypatch) -> io.StringIO:
    """cli's console replaced by one 300 columns wide: a table is printed at its own width."""
    buf = io.StringIO()
    monkeypatch.setattr(cli, "console", Console(file=buf, width=300, color_system=None))
    return buf


def _table_width(text: str) -> int:
    return max((len(line) for line in text.splitlines() if re.search("[│┃┏┗┡└]", line)), default=0)


@pytest.mark.slow
def test_analysis_tables_fit_100_columns(runner, monkeypatch):
    buf = _wide_console(monkeypatch)
    for args in (["equilibrium", "--min-max-charge"], ["modes", "paper", "--min-max-charge"]):
        buf.seek(0)
        buf.truncate()
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
        assert 0 < _table_width(buf.getvalue()) <= 100, buf.getvalue()


@pytest.mark.slow
def test_run_summary_units_window_potential_provenance(paper_run, monkeypatch):
    """summary.json: SI, unit in the key names; the peak potential from an independent
    formula; the final 6 h check recomputed; provenance in result.nc and summary.json; the
    printed table in display units, at most 100 columns."""
    out, ds, info, result = paper_run
    q = np.stack([ds[f"q{i}"].values for i in (1, 2, 3)])
    assert info["peak_abs_potential_V"] == pytest.approx(8.99e9 * np.nanmax(np.abs(q)) / 1.0)
    t = ds["time"].values
    last = t >= t[-1] - 6 * 3600
    window = info["final_window"]
    assert window["window_h"] == 6.0
    for name, target in (("theta", 0.0), ("psi", 0.0), ("l12", 40.0), ("l23", 30.0)):
        unit = "rad" if name in ("theta", "psi") else "m"
        worst = np.max(np.abs(ds[name].values[last] - target))
        assert window["max_abs_error"][f"{name}_{unit}"] == pytest.approx(worst)
        assert window["tolerance"][f"{name}_{unit}"] == 0.01
    assert window["within"] == all(
        window["max_abs_error"][k] <= window["tolerance"][k] for k in window["tolerance"]
    )
    assert info["overrides"] == []
    head = _git_head()
    for rec in (info["provenance"], provenance.from_attributes(ds.attrs)):
        assert rec["version"] == provenance.version()
        datetime.datetime.fromisoformat(rec["created_utc"])
        if head is not None and provenance.git_commit() is not None:
            assert rec["commit"] == head
    assert "μC²" in result.output and "kV" in result.output
    assert "tolerances over the last 6 h" in result.output
    buf = _wide_console(monkeypatch)
    cli._print_summary(info)
    text = buf.getvalue()
    assert 0 < _table_width(text) <= 100, text
    q12 = next(line for line in text.splitlines() if "Q12 (μC²)" in line)
    assert f"{info['final']['Q12_C2'] * 1e12:.6g}" in q12
    potential = next(line for line in text.splitlines() if "craft potential (kV)" in line)
    assert f"{info['peak_abs_potential_V'] / 1e3:.6g}" in potential
