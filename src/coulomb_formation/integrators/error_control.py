"""What a campaign run stored ``ok`` guarantees, and how the estimates are measured against it.

Each fast batch integrator carries a global error estimate eps along every run
(docs/physics.md#error-estimates): ETDRK4 by step doubling at every pair of steps, propagated by
the variational equation (`etdrk4.etdrk4_guarded_solve`); an explicit Runge-Kutta method on the
fixed grid by summing the moduli of its embedded estimates (`fixed.fixed_grid_solve`). The
campaign measures eps at every output sample in units of the scenario's guarantee
(``campaign.error_angle_rad``, ``campaign.error_length_m``, `error_measure`) and stores a run
from the fast integrator only if the largest measure over its kept samples is at most
`ACCEPT` of its integrator; any other run is re-solved by the safe adaptive integrator
(`campaign.batch`, `campaign.plan.safe_solver`). The fixed grid's estimate fails on the truth
model (it grows without bound there): ``auto`` runs truth-model campaigns on the safe integrator
from the start (docs/physics.md#error-estimates).

ACCEPT comes from measured ratios actual error / estimate: ETDRK4's step doubling bounds the
pair's error (docs/physics.md#error-estimates), and its estimate was about 14x the actual error
at every sample of a paper run (1 s and 0.5 s start steps), at most 0.27x on 255 widely dispersed
paper runs (the prototype on branch ``integrators``), so 1; Bosh3's summed embedded estimates
were up to 1.05x below the actual error where a step crosses a kink of the law (a charge reaching
its limit: that step's error is of lower order than the estimate assumes; same prototype), so 0.5
(with the propagation across output intervals the estimate of the nominal 96 h `keeping` run was
0.36 at its largest, the actual error 3.4e-3 of the guarantee).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from coulomb_formation.models.conversions import cartesian_to_reduced

#: The largest accepted error measure (1 = the guarantee) per fast integrator.
ACCEPT = {"exponential": 1.0, "fixed": 0.5}

#: Weight (s) of a rate error against its angle or length: the closed loops' time constant
#: (1 / c of the sliding surfaces, ~100 s), the time over which a rate error becomes an angle or
#: length error before the loop corrects it.
RATE_WEIGHT_S = 100.0


def reduced_weights(angle_rad: float, length_m: float, rate_s: float = RATE_WEIGHT_S):
    """(8,) weights of the reduced state (theta, psi, l12, l23, their rates): 1 / angle_rad,
    1 / length_m, and rate_s times those for the rates."""
    unit = jnp.asarray([1 / angle_rad, 1 / angle_rad, 1 / length_m, 1 / length_m])
    return jnp.concatenate([unit, rate_s * unit])


def cartesian_weights(length_m: float, n_craft: int = 3, rate_s: float = RATE_WEIGHT_S):
    """(n_craft * 6,) weights of the flattened truth-model state: 1 / length_m for positions,
    rate_s / length_m for velocities."""
    return jnp.tile(jnp.asarray([1.0, 1, 1, rate_s, rate_s, rate_s]) / length_m, n_craft)


def error_measure(ys, eps, angle_rad: float, length_m: float, *, cartesian: bool):
    """(T,) the estimate eps at each sample in units of the guarantee: max over the reduced
    state's components of |eps_i| times `reduced_weights`; on the truth model also over the craft
    positions and velocities (`cartesian_weights`), with the reduced state's error taken as eps
    mapped by d(cartesian_to_reduced)/dy at the sample. NaN or inf counts as inf."""
    w_red = reduced_weights(angle_rad, length_m)
    if cartesian:
        flat = eps.reshape(eps.shape[0], -1)
        measure = jnp.max(jnp.abs(flat) * cartesian_weights(length_m, ys.shape[1]), axis=-1)
        reduced = jax.vmap(lambda y, e: jax.jvp(cartesian_to_reduced, (y,), (e,))[1])(
            ys, eps.reshape(ys.shape)
        )
        measure = jnp.maximum(measure, jnp.max(jnp.abs(reduced) * w_red, axis=-1))
    else:
        measure = jnp.max(jnp.abs(eps) * w_red, axis=-1)
    return jnp.where(jnp.isfinite(measure), measure, jnp.inf)
