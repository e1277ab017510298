"""From charge products to individual charges.

Three craft charges q1, q2, q3 give the products Q12 = q1 q2, Q13 = q1 q3, Q23 = q2 q3. Conversely a
product triple of non-zero members is realizable by real charges iff Q12 Q13 Q23 > 0
(physics.md), and then

    q1^2 = Q12 Q13 / Q23,  q2^2 = Q12 Q23 / Q13,  q3^2 = Q13 Q23 / Q12,

up to one overall sign (we take q1 >= 0, then sign(q2) = sign(Q12), sign(q3) = sign(Q13)).
"""

import jax
import jax.numpy as jnp


@jax.jit
def is_realizable(u):
    """True where the products u = (Q12, Q13, Q23) (..., 3) in C^2 come from real charges.

    Q12 Q13 Q23 >= 0 (physics.md), made exact at the boundary: all three non-zero with a positive
    product, or at least two of them zero (all zero: no charge). Exactly one zero product is not
    realizable: q_i q_j = 0 forces a zero charge, which zeroes a second product.
    """
    u = jnp.asarray(u, dtype=float)
    p = u[..., 0] * u[..., 1] * u[..., 2]
    zeros = jnp.sum(u == 0.0, axis=-1)
    return (p > 0.0) | (zeros >= 2)


@jax.jit
def charges_from_products(u):
    """Charges (q1, q2, q3) in C from products u (..., 3) in C^2; NaN where not realizable.

    The first non-zero charge is returned positive. With two products zero the third, Q_ij, is
    split balanced: |q_i| = |q_j| = sqrt|Q_ij|, the remaining charge zero.
    """
    u = jnp.asarray(u, dtype=float)
    q12, q13, q23 = u[..., 0], u[..., 1], u[..., 2]
    generic = q12 * q13 * q23 > 0.0
    safe = jnp.where(generic[..., None], u, 1.0)
    q1 = jnp.sqrt(safe[..., 0] * safe[..., 1] / safe[..., 2])
    q_generic = jnp.stack([q1, safe[..., 0] / q1, safe[..., 1] / q1], axis=-1)
    # two (or three) zeros: the non-zero product Q_ij (if any) split as sqrt|Q|, sign(Q) sqrt|Q|
    r12, r13, r23 = (jnp.sqrt(jnp.abs(v)) for v in (q12, q13, q23))
    s12, s13, s23 = (jnp.sign(v) for v in (q12, q13, q23))
    q_sparse = jnp.stack([r12 + r13, s12 * r12 + r23, s13 * r13 + s23 * r23], axis=-1)
    out = jnp.where(generic[..., None], q_generic, q_sparse)
    return jnp.where(is_realizable(u)[..., None], out, jnp.nan)
