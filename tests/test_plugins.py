"""Your own controller from the command line (control/plugins.py): ``--plugin FILE.py`` and the
``coulomb_formation.controllers`` entry points of installed packages; a bad plugin is one line
naming it, exit code 2, no traceback.

Only the run through a plugin compiles a closed loop (slow); the rest stops at scenario
validation, which is where an unknown controller name is caught.
"""

import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

from coulomb_formation.cli import app
from coulomb_formation.control import available_controllers, get_controller, plugins, registry
from coulomb_formation.control.registry import register_controller
from coulomb_formation.errors import EXIT_USER_ERROR, PluginError
from coulomb_formation.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

PLUGIN = """
import jax.numpy as jnp
import pydantic

from coulomb_formation import register_controller


class Hold(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")
    q: float = 1e-12


@register_controller("{name}", Hold, "fixed products from a plugin file")
def hold(t, x, ctx):
    return ctx.settings["q"] * jnp.ones(3)
"""


@pytest.fixture(autouse=True)
def registry_as_it_was(monkeypatch):
    """Each test's plugins are forgotten after it: the registry, the imported files and the
    entry points' state are restored (the other tests see the built-in controllers only)."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    monkeypatch.setattr(plugins, "_FILES", {})
    monkeypatch.setattr(plugins, "_ENTRY_POINTS_LOADED", plugins._ENTRY_POINTS_LOADED)
    before = set(sys.modules)
    yield
    for name in set(sys.modules) - before:
        if name.startswith(("coulomb_plugin_", "coulomb_length_damper")):
            del sys.modules[name]


def write_plugin(folder: Path, name: str, text: str | None = None) -> Path:
    path = folder / f"{name}.py"
    path.write_text(PLUGIN.format(name=name) if text is None else textwrap.dedent(text))
    return path


def one_line_error(result) -> str:
    """The CLI's error, checked to be one ``error:`` line and no traceback."""
    assert result.exit_code == EXIT_USER_ERROR, result.output
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    return lines[0]


def test_plugin_file_registers_a_controller_the_scenario_can_name(tmp_path):
    path = write_plugin(tmp_path, "plug-hold")
    with pytest.raises(Exception, match="unknown controller 'plug-hold'"):
        load_scenario("paper", ["controller={name='plug-hold'}"])
    module = plugins.load_plugin_file(path)
    assert plugins.load_plugin_file(path) is module  # imported once
    assert str(path.resolve()) in plugins.loaded_plugin_files()
    entry = get_controller("plug-hold")
    assert entry.description == "fixed products from a plugin file"
    sc = load_scenario("paper", ["controller={name='plug-hold', q=2e-12}"])
    assert sc.controller_settings().model_dump() == {"q": 2e-12}


@pytest.mark.parametrize(
    "text, expected",
    [
        (None, "plugin file not found: {path}"),
        ("def broken(:\n", "plugin file {path}: syntax error at line 1"),
        (
            "import math\n\nraise RuntimeError('no gains here')\n",
            "plugin file {path} raised RuntimeError: no gains here at line 3",
        ),  # fmt: skip
        (
            "import not_a_module_anywhere\n",
            "plugin file {path} raised ModuleNotFoundError: No module named",
        ),  # fmt: skip
    ],
)
def test_bad_plugin_file_is_one_line_naming_it(runner, tmp_path, text, expected):
    path = tmp_path / "bad.py"
    if text is not None:
        path.write_text(text)
    for command in (["run", "paper", "--out", str(tmp_path / "out")],
                    ["montecarlo", "paper", "--runs", "2", "--out", str(tmp_path / "mc.zarr")],
                    ["tune", "paper", "--out", str(tmp_path / "tune")]):  # fmt: skip
        line = one_line_error(runner.invoke(app, [*command, "--plugin", str(path)]))
        assert expected.format(path=path) in line
    assert not (tmp_path / "out").exists() and not (tmp_path / "mc.zarr").exists()
    assert not [m for m in sys.modules if m.startswith("coulomb_plugin_bad_")]  # no half module


def test_plugin_cannot_replace_a_registered_controller(runner, tmp_path):
    path = write_plugin(tmp_path, "paper-smc")  # the name of a built-in controller
    result = runner.invoke(app, ["run", "paper", "--plugin", str(path)])
    line = one_line_error(result)
    assert "controller 'paper-smc' is already registered" in line and str(path) in line
    assert get_controller("paper-smc").law.__module__ == "coulomb_formation.control.sliding_mode"


def test_register_controller_checks_its_arguments():
    with pytest.raises(TypeError, match="pydantic.BaseModel subclass"):
        register_controller("test-bad-settings", dict)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="non-empty string"):
        register_controller("")


def test_plugin_option_comes_before_validation_and_is_repeatable(runner, tmp_path):
    """Two plugin files, then a controller of the second named with a bad setting: the
    scenario's own error (naming the key), so both files were imported before validation."""
    first, second = write_plugin(tmp_path, "plug-one"), write_plugin(tmp_path, "plug-two")
    args = ["run", "paper", "--plugin", str(first), "--plugin", str(second), "--set",
            "controller={name='plug-two', gain=1}", "--out", str(tmp_path / "o")]  # fmt: skip
    line = one_line_error(runner.invoke(app, args))
    assert "controller.gain" in line
    assert {"plug-one", "plug-two"} <= set(available_controllers())


@pytest.fixture
def installed_example(tmp_path, monkeypatch):
    """examples/plugin_package installed as a distribution would be: its source on sys.path and
    a dist-info folder holding the entry points of its pyproject.toml."""
    package = EXAMPLES / "plugin_package"
    project = tomllib.loads((package / "pyproject.toml").read_text())["project"]
    group = project["entry-points"][plugins.ENTRY_POINT_GROUP]
    info = tmp_path / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n"
    )
    lines = [f"[{plugins.ENTRY_POINT_GROUP}]", *(f"{k} = {v}" for k, v in group.items())]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    monkeypatch.syspath_prepend(str(package / "src"))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(plugins, "_ENTRY_POINTS_LOADED", False)
    return group


def test_installed_package_is_found_by_its_entry_point(installed_example):
    assert list(installed_example) == ["length-damper"]
    sc = load_scenario("paper", ["controller={name='length-damper', kd=0.05}"])
    assert sc.controller_settings().model_dump() == {"kd": 0.05}
    entry = get_controller("length-damper")
    assert entry.law.__module__ == "coulomb_length_damper"
    with pytest.raises(Exception, match="controller.kd"):  # its own settings model validates
        load_scenario("paper", ["controller={name='length-damper', kd=-1}"])


def test_broken_entry_point_names_itself(runner, tmp_path, monkeypatch):
    import importlib.metadata

    broken = importlib.metadata.EntryPoint(
        "my-law", "not_installed_anywhere.controllers", plugins.ENTRY_POINT_GROUP
    )

    def entry_points(group=None):
        assert group == plugins.ENTRY_POINT_GROUP
        return [broken]

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    monkeypatch.setattr(plugins, "_ENTRY_POINTS_LOADED", False)
    get_controller("paper-smc")  # a registered name does not look at the entry points
    with pytest.raises(PluginError, match="entry point 'my-law' = 'not_installed_anywhere"):
        get_controller("my-law")
    args = ["run", "paper", "--set", "controller={name='my-law'}", "--out", str(tmp_path / "o")]
    line = one_line_error(runner.invoke(app, args))
    assert "entry point 'my-law'" in line and "ModuleNotFoundError" in line


@pytest.mark.slow
def test_run_with_a_plugin_file(runner, tmp_path):
    """``coulomb run --plugin examples/custom_controller.py``: the example's law flies (the
    reduced model, 0.5 h) and summary.json names it."""
    import json

    out = tmp_path / "run"
    args = ["run", "paper", "--plugin", str(EXAMPLES / "custom_controller.py"),
            "--set", "controller={name='length-pd'}", "--set", "duration_h=0.5",
            "--out", str(out), "--no-figures", "--no-html"]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    info = json.loads((out / "summary.json").read_text())
    assert info["controller"] == "length-pd" and info["status"] == "completed"
    assert abs(info["final"]["l12_m"] - 40.0) < abs(41.0 - 40.0)  # the PD pulls l12 in


def _description(name: str) -> str:
    return get_controller(name).description


@pytest.mark.slow
def test_campaign_worker_processes_import_the_plugin_files(tmp_path):
    """The spawned processes of ``coulomb montecarlo --workers N`` know a --plugin controller."""
    from coulomb_formation.campaign.executors import worker_pool

    plugins.load_plugin_file(write_plugin(tmp_path, "plug-worker"))
    with worker_pool(1) as pool:
        described = pool.submit(_description, "plug-worker").result(timeout=300)
    assert described == "fixed products from a plugin file"
