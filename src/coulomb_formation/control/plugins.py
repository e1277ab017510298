"""Controllers from outside the package: plugin files and installed packages.

A plugin is Python code whose import registers controllers with `register_controller`, so that a
scenario can name them in ``controller.name`` (README, "Your own controller"):

- a file: ``coulomb run|montecarlo|tune SCENARIO --plugin FILE.py`` (repeatable) imports it
  first (`load_plugin_file`; examples/custom_controller.py);
- an installed package: an entry point in the group ``coulomb_formation.controllers`` whose
  value is the module that registers them (or an object in it)::

      [project.entry-points."coulomb_formation.controllers"]
      my-pd = "my_package.controllers"

  The group's entry points are imported, once, the first time a controller name is not
  registered (`load_entry_points`, called by `registry.get_controller` and
  `registry.available_controllers`), so an installed controller needs no option, also in the
  worker processes of a campaign and on a dask cluster (examples/plugin_package/).

A plugin that cannot be imported (a missing file, a syntax error, an exception while it runs) is
a `PluginError`: one line naming the file or entry point, exit code 2.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import sys
import traceback
from pathlib import Path
from types import ModuleType

from coulomb_formation.errors import PluginError

#: The entry-point group of installed controller packages.
ENTRY_POINT_GROUP = "coulomb_formation.controllers"

_FILES: dict[Path, ModuleType] = {}
_ENTRY_POINTS_LOADED = False


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__


def load_plugin_file(path: str | Path) -> ModuleType:
    """Import the Python file ``path`` as a module (once per file; again it is the same module).

    Raises `PluginError` naming the file for a missing file, one that is not ``.py``, a syntax
    error (with its line) or an exception raised while it runs (with the file's line).
    """
    path = Path(path)
    if not path.is_file():
        what = "is a folder, not a Python file" if path.is_dir() else "not found"
        raise PluginError(f"plugin file {what}: {path}")
    if path.suffix != ".py":
        raise PluginError(f"plugin file {path}: not a Python file (.py)")
    resolved = path.resolve()
    if resolved in _FILES:
        return _FILES[resolved]
    digest = hashlib.sha1(str(resolved).encode()).hexdigest()[:8]
    name = f"coulomb_plugin_{resolved.stem.replace('-', '_')}_{digest}"
    spec = importlib.util.spec_from_file_location(name, resolved)
    if spec is None or spec.loader is None:
        raise PluginError(f"plugin file {path}: cannot be imported")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except SyntaxError as exc:
        del sys.modules[name]
        at = f"line {exc.lineno}: {exc.msg}"
        raise PluginError(f"plugin file {path}: syntax error at {at}") from None
    except Exception as exc:
        del sys.modules[name]
        frames = traceback.extract_tb(exc.__traceback__)
        lines = [f.lineno for f in frames if f.filename == str(resolved)]
        at = f" at line {lines[-1]}" if lines else ""
        raise PluginError(f"plugin file {path} raised {_first_line(exc)}{at}") from None
    _FILES[resolved] = module
    return module


def loaded_plugin_files() -> tuple[str, ...]:
    """The plugin files imported so far (resolved paths): what a campaign's worker processes
    import before they compute (`campaign.executors.run_local_processes`)."""
    return tuple(str(p) for p in _FILES)


def load_plugin_files(paths) -> None:
    """`load_plugin_file` of each of ``paths``, in order."""
    for path in paths:
        load_plugin_file(path)


def load_entry_points() -> None:
    """Import every entry point of `ENTRY_POINT_GROUP` (installed packages), once per process.

    Raises `PluginError` naming the entry point and its package when one fails to import; the
    group is then tried again at the next call.
    """
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as exc:
            dist = getattr(ep.dist, "name", None)
            source = f" of package {dist!r}" if dist else ""
            raise PluginError(
                f"entry point {ep.name!r} = {ep.value!r}{source} (group {ENTRY_POINT_GROUP}) "
                f"failed to import: {_first_line(exc)}"
            ) from None
    _ENTRY_POINTS_LOADED = True
