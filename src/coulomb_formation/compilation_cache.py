"""A persistent cache of compiled XLA programs for the ``coulomb`` command.

Compiling a scenario's solve costs a few seconds (a 500-run campaign batch: ~5 s, against ~0.3 s
to run it); JAX can keep the compiled programs on disk and reuse them when the same program is
compiled again (same scenario structure, batch size, JAX version and machine). The command line
turns this on (`enable_compilation_cache`, called by `cli.main`); the library does not, so a
program that imports it keeps its own JAX settings.

``COULOMB_FORMATION_CACHE``: unset -> ``$XDG_CACHE_HOME/coulomb-formation/jax`` (default
``~/.cache/...``); ``off`` (or 0, no, false) -> no cache; anything else -> that folder.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ENV = "COULOMB_FORMATION_CACHE"

#: Programs that compiled faster than this (s) are not written (JAX's default: 1 s).
MIN_COMPILE_TIME_S = 0.1


def cache_dir(environ=os.environ) -> Path | None:
    """The cache folder the environment asks for, or None for no cache."""
    value = environ.get(ENV, "").strip()
    if value.lower() in ("off", "0", "no", "false"):
        return None
    if value:
        return Path(value).expanduser()
    base = environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "coulomb-formation" / "jax"


def enable_compilation_cache() -> Path | None:
    """Point JAX's persistent compilation cache at `cache_dir` through JAX's environment
    variables (read when JAX is imported, here or in spawned worker processes; JAX is not
    imported for it), and through its config when JAX is already imported; the folder used, or
    None."""
    path = cache_dir()
    if path is None:
        return None
    os.environ["JAX_COMPILATION_CACHE_DIR"] = str(path)
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = str(MIN_COMPILE_TIME_S)
    if "jax" not in sys.modules:
        return path
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    # Programs compiled at import time made JAX decide "no cache" once and for all: ask again.
    compilation_cache.reset_cache()
    return path
