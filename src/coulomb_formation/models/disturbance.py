"""Disturbance accelerations d(t) of X'' = f + g u + d (paper Eq. 15), shape (4,).

``paper``: d = [0, 0, a1 sin(w1 t), a2 sin(w2 t)] (Section 3; a1 = 1.76e-6, a2 = 2.33e-6 m/s^2,
w1 = 1.3905e-5, w2 = 3.4327e-5 rad/s), acting along the line on the two lengths.
``none``: d = 0.
"""

import equinox as eqx
import jax.numpy as jnp
from jax.typing import ArrayLike


class PaperDisturbance(eqx.Module):
    a1: ArrayLike = 1.76e-6  # m/s^2, on l12
    w1: ArrayLike = 1.3905e-5  # rad/s
    a2: ArrayLike = 2.33e-6  # m/s^2, on l23
    w2: ArrayLike = 3.4327e-5  # rad/s

    def __call__(self, t):
        zero = jnp.zeros_like(jnp.asarray(t, dtype=float))
        return jnp.stack(
            [zero, zero, self.a1 * jnp.sin(self.w1 * t), self.a2 * jnp.sin(self.w2 * t)]
        )


class NoDisturbance(eqx.Module):
    def __call__(self, t):
        return jnp.zeros(4) * jnp.asarray(t, dtype=float)
