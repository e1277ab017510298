"""The command's persistent compilation cache: where it goes, how it is turned off, and that a
second `coulomb` process reuses what the first compiled."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from coulomb_formation.compilation_cache import cache_dir


def test_cache_folder_from_the_environment(tmp_path):
    assert cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "coulomb-formation" / "jax"
    assert cache_dir({"COULOMB_FORMATION_CACHE": str(tmp_path / "c")}) == tmp_path / "c"
    for off in ("off", "0", "No", "false"):
        assert cache_dir({"COULOMB_FORMATION_CACHE": off}) is None
    assert cache_dir({}) == Path.home() / ".cache" / "coulomb-formation" / "jax"


@pytest.mark.slow
def test_second_campaign_process_reuses_the_compiled_batch(tmp_path):
    """`coulomb montecarlo` twice with one cache folder: the first writes the compiled batch
    program (jit_one-...), the second reads it and writes nothing (same names and times)."""
    env = dict(os.environ, COULOMB_FORMATION_CACHE=str(tmp_path / "cache"))
    cmd = [sys.executable, "-m", "coulomb_formation", "montecarlo", "paper", "--runs", "2",
           "--batch-size", "2", "--set", "duration_h=0.2",
           "--set", 'dispersions."initial.l12"={dist="uniform",low=40.5,high=41.5}']  # fmt: skip

    def batch_programs():
        return sorted(
            p.name for p in (tmp_path / "cache").iterdir() if p.name.startswith("jit_one")
        )

    first = subprocess.run([*cmd, "--out", str(tmp_path / "a.zarr")], env=env, capture_output=True)
    assert first.returncode == 0, first.stderr.decode()
    cached = batch_programs()
    assert len(cached) == 1, cached
    second = subprocess.run([*cmd, "--out", str(tmp_path / "b.zarr")], env=env, capture_output=True)
    assert second.returncode == 0, second.stderr.decode()
    assert batch_programs() == cached
