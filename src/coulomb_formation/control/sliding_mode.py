"""The seed paper's boundary-layer sliding-mode law, ``paper-smc`` (Shi et al. 2017, Eq. 16-19).

    e = X - X_d,   s = c e + e_dot                                   (Eq. 16, 17)
    u = g(x)^+ (X_d'' - c e_dot - xi s / (|s| + delta) - f(x) - d_hat)   (Eq. 19)

with the products element-wise over the four coordinates (theta, psi, l12, l23) and X_d'' = 0 for
the paper's static target. The printed "alpha_dot" of Eq. 19 is c e_dot and g^-1 cannot be an
inverse (g is 4x3 of rank 2): g^+ is the Moore-Penrose pseudo-inverse, which gives the
minimum-norm products and acts on the two length rows only, so theta and psi get no direct control
(docs/physics.md#e7, docs/physics.md#e8). d_hat = d(t) when ``disturbance_known`` (as in
Eq. 19), else 0.
"""

import jax.numpy as jnp
import pydantic

from coulomb_formation.control.allocation import min_norm_products
from coulomb_formation.control.registry import ControlContext, register_controller
from coulomb_formation.models.collinear import control_matrix, drift

Gain4 = float | list[float]


class PaperSMCSettings(pydantic.BaseModel):
    """Gains of Eq. 17-19: one value for all four coordinates or four values."""

    model_config = pydantic.ConfigDict(extra="forbid")

    c: Gain4 = pydantic.Field(default=0.01, description="sliding-surface slope, 1/s")
    xi: Gain4 = pydantic.Field(
        default=[0.002, 0.002, 0.001, 0.001], description="switching gain, rad/s^2 or m/s^2"
    )
    delta: Gain4 = pydantic.Field(
        default=0.005, description="boundary-layer thickness on s = e' + c e, rad/s or m/s"
    )
    disturbance_known: bool = pydantic.Field(
        default=True, description="d_hat = d (paper Eq. 19) if true, else d_hat = 0"
    )

    @pydantic.field_validator("c", "xi", "delta")
    @classmethod
    def _four_or_one(cls, v: Gain4) -> Gain4:
        values = v if isinstance(v, list) else [v]
        if len(values) not in (1, 4):
            raise ValueError("give one value or four (theta, psi, l12, l23)")
        if any(not (g > 0) or g == float("inf") for g in values):
            raise ValueError("gains must be positive and finite")
        return v


def sliding_surface(x, target, c):
    """s = c e + e_dot (Eq. 17) with e = X - X_d and a static target."""
    e = x[:4] - target
    return c * e + x[4:]


@register_controller("paper-smc", PaperSMCSettings, "the seed paper's sliding-mode law (Eq. 19)")
def paper_smc(t, x, ctx: ControlContext):
    """Minimum-norm charge products of the paper's boundary-layer sliding-mode law (Eq. 19)."""
    c, xi, delta = ctx.settings["c"], ctx.settings["xi"], ctx.settings["delta"]
    s = sliding_surface(x, ctx.target, c)
    d_hat = jnp.where(ctx.settings["disturbance_known"], ctx.disturbance(t), 0.0)
    desired = -c * x[4:] - xi * s / (jnp.abs(s) + delta) - drift(x, ctx.params) - d_hat
    return min_norm_products(control_matrix(x, ctx.params), desired)
