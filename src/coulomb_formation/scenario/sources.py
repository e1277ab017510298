"""Where scenarios come from: TOML files, the built-in scenarios, ``--set`` overrides.

    >>> from coulomb_formation.scenario import load_scenario
    >>> sc = load_scenario("paper", overrides=["controller.disturbance_known=false"])

A source that ends in ``.toml``, contains a path separator or exists is a file; anything else is
the name of a built-in scenario (``coulomb list``). Overrides ``KEY=VALUE`` set a dotted key
(`keys.set_key`) to a TOML value before validation, so they are checked like the file.
"""

from __future__ import annotations

import copy
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from coulomb_formation.errors import unknown_name
from coulomb_formation.scenario.keys import KeyPathError, set_key
from coulomb_formation.scenario.messages import ScenarioError
from coulomb_formation.scenario.schema import Scenario, validate_scenario


def _builtin_dir():
    return resources.files("coulomb_formation") / "scenarios"


def builtin_scenarios() -> dict[str, str]:
    """Built-in scenario names and their one-line descriptions."""
    out = {}
    for entry in sorted(_builtin_dir().iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            data = tomllib.loads(entry.read_text())
            out[entry.name.removesuffix(".toml")] = data.get("description", "")
    return out


def read_scenario_data(source: str | Path) -> dict[str, Any]:
    """The raw mapping of a built-in scenario name or a TOML file path.

    A source that ends in ``.toml``, contains a path separator or exists is a file; anything else
    a built-in name. ScenarioError: a missing or unreadable file (not UTF-8, a folder), invalid
    TOML (with its line and column), an unknown built-in name (with the closest one). A file
    without ``name`` gets its file name without ``.toml``.
    """
    path = Path(source)
    text_source = str(source)
    if path.suffix == ".toml" or path.exists() or "/" in text_source or "\\" in text_source:
        if not path.exists():
            raise ScenarioError(f"scenario file not found: {path}")
        if not path.is_file():
            raise ScenarioError(f"scenario file {path} is not a file")
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError(f"{path}: not a UTF-8 text file (byte {exc.start})") from None
        except OSError as exc:
            raise ScenarioError(f"{path}: cannot be read: {exc.strerror}") from None
    else:
        name = text_source
        entry = _builtin_dir() / f"{name}.toml"
        if not name or not entry.is_file():
            raise ScenarioError(unknown_name("scenario", name, builtin_scenarios()))
        text = entry.read_text()
        path = Path(f"{name}.toml")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        where = "" if "line" in str(exc) else f" (line {text.count(chr(10)) + 1}, the last)"
        raise ScenarioError(f"{path}: invalid TOML: {exc}{where}") from None
    data.setdefault("name", path.stem)  # a file without ``name`` is named after itself
    return data


# --- overrides ---------------------------------------------------------------------------------


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with KEY a dotted path and VALUE a TOML value (bare words are strings)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ScenarioError(f"override {text!r}: expected KEY=VALUE with a dotted KEY")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


#: Keys that say the same thing another way: overriding one drops the other.
ALTERNATIVE_KEYS = {"orbit.radius_m": "orbit.mean_motion", "orbit.mean_motion": "orbit.radius_m"}


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """A copy of ``data`` with each ``KEY=VALUE`` override set at its dotted path.

    Overriding one of a pair of `ALTERNATIVE_KEYS` (orbit.radius_m / orbit.mean_motion) removes
    the other, so ``--set orbit.radius_m=...`` works on a file that gives the mean motion.
    """
    out = copy.deepcopy(data)
    for text in overrides:
        key, value = parse_override(text)
        if key in ALTERNATIVE_KEYS:
            section, _, other = ALTERNATIVE_KEYS[key].rpartition(".")
            if isinstance(out.get(section), dict):
                out[section].pop(other, None)
        try:
            set_key(out, key, value, create_tables=True)
        except KeyPathError as exc:
            raise ScenarioError(f"override {key}: {exc.prefix} is a value, not a table") from None
    return out


def load_scenario(source: str | Path = "paper", overrides: list[str] | None = None) -> Scenario:
    """Load a built-in scenario by name or a TOML file, apply overrides, validate."""
    data = apply_overrides(read_scenario_data(source), overrides or [])
    return validate_scenario(data)
