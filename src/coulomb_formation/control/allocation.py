"""From charge products to individual charges.

Three craft charges q1, q2, q3 give the products Q12 = q1 q2, Q13 = q1 q3, Q23 = q2 q3. Conversely a
product triple of non-zero members is realizable by real charges iff Q12 Q13 Q23 > 0
(physics.md), and then

    q1^2 = Q12 Q13 / Q23,  q2^2 = Q12 Q23 / Q13,  q3^2 = Q13 Q23 / Q12,

up to one overall sign (we take q1 >= 0, then sign(q2) = sign(Q12), sign(q3) = sign(Q13)).
"""

import jax.numpy as jnp


def is_realizable(u):
    """True where the products u = (Q12, Q13, Q23) (..., 3) come from real charges.

    Q12 Q13 Q23 >= 0 (physics.md); all three zero is realizable (no charge).
    """
    return u[..., 0] * u[..., 1] * u[..., 2] >= 0.0


def charges_from_products(u):
    """Charges (q1, q2, q3) in C from products (..., 3) in C^2; NaN where not realizable."""
    q12, q13, q23 = u[..., 0], u[..., 1], u[..., 2]
    with_nan = jnp.where(is_realizable(u), 1.0, jnp.nan)
    q1 = jnp.sqrt(jnp.abs(q12 * q13 / q23))
    q2 = jnp.sign(q12) * jnp.sqrt(jnp.abs(q12 * q23 / q13))
    q3 = jnp.sign(q13) * jnp.sqrt(jnp.abs(q13 * q23 / q12))
    return jnp.stack([q1, q2, q3], axis=-1) * with_nan[..., None]
