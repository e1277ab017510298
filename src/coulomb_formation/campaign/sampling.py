"""Dispersed values of a campaign's runs: a pure function of (seed, key, run index).

The value of key k for run i is drawn from fold_in(fold_in(PRNGKey(seed), crc32(k)), i), so it
depends neither on the batch size, the number of workers, an interruption, nor on which other
keys are dispersed.
"""

from __future__ import annotations

import functools
import zlib

import jax
import jax.numpy as jnp
import numpy as np

from coulomb_formation.scenario import NormalDispersion, Scenario, UniformDispersion


def key_id(key: str) -> int:
    """The stream of a dispersed key: crc32 of its dotted path (31 bits)."""
    return zlib.crc32(key.encode()) & 0x7FFFFFFF


def sample(scenario: Scenario, seed: int, runs) -> dict[str, np.ndarray]:
    """Dispersed values for the run indices ``runs``: {dotted key: float64 array}.

    Value of key k for run i: fold_in(fold_in(PRNGKey(seed), crc32(k)), i), then
    low + (high - low) U[0, 1) (uniform) or mean + std N(0, 1) (normal).
    """
    dists = scenario.dispersions
    if not dists:
        return {}
    normal = tuple(isinstance(d, NormalDispersion) for d in dists.values())
    streams = np.asarray([key_id(k) for k in dists], dtype=np.uint32)
    unit = np.asarray(_unit_draws(seed, streams, np.asarray(runs, dtype=np.uint32), normal))
    out = {}
    for (key, dist), draws in zip(dists.items(), unit, strict=True):
        if isinstance(dist, UniformDispersion):
            out[key] = dist.low + (dist.high - dist.low) * draws
        else:
            assert isinstance(dist, NormalDispersion)
            out[key] = dist.mean + dist.std * draws
    return out


@functools.partial(jax.jit, static_argnames="normal")
def _unit_draws(seed, streams, runs, normal: tuple[bool, ...]):
    """(K, R) draws, N(0, 1) where ``normal[k]`` else U[0, 1), from the keys
    fold_in(fold_in(PRNGKey(seed), streams[k]), runs[r]); one compiled program for all keys
    (drawn op by op, the eager calls cost about 0.7 s of compilation in a fresh process)."""
    base = jax.random.PRNGKey(seed)
    rows = []
    for k, is_normal in enumerate(normal):
        stream = jax.random.fold_in(base, streams[k])
        keys = jax.vmap(lambda i, s=stream: jax.random.fold_in(s, i))(runs)
        draw = jax.random.normal if is_normal else jax.random.uniform
        rows.append(jax.vmap(lambda key, d=draw: d(key, dtype=jnp.float64))(keys))
    return jnp.stack(rows)
