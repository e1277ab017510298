"""``constant-charge``: open loop, every craft holds a fixed charge (C).

    q_i(t) = charges_C[i]

On the Cartesian truth model the charges act directly (any number of craft); on the reduced
model (three craft) they act through the products (Q12, Q13, Q23) = (q1 q2, q1 q3, q2 q3).
"""

import jax.numpy as jnp
import pydantic

from coulomb_formation.control.registry import ControlContext, register_controller


class ConstantChargeSettings(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")

    charges_C: list[float] = pydantic.Field(
        default=[0.0, 0.0, 0.0], description="charge of each craft, C", min_length=1
    )

    @pydantic.field_validator("charges_C")
    @classmethod
    def _finite(cls, v: list[float]) -> list[float]:
        if any(not abs(q) < float("inf") for q in v):
            raise ValueError("charges must be finite numbers")
        return v


@register_controller(
    "constant-charge",
    ConstantChargeSettings,
    "open loop: constant craft charges charges_C (C)",
    output="charges",
)
def constant_charge(t, x, ctx: ControlContext):
    """The scenario's charges_C, whatever the state."""
    return jnp.asarray(ctx.settings["charges_C"], dtype=float)
