"""Open-loop laws: fixed charge products, for fault studies and references.

``constant-product``: u(t, x) = (Q12, Q13, Q23), the same products at every instant (C^2),
positive = repulsive (physics/coulomb.py). With all three zero the craft move under gravity
gradient alone; with Q12 < 0 craft 1 and 2 attract and, strong enough, collide.
"""

import jax.numpy as jnp
import pydantic

from coulomb_formation.control.registry import ControlContext, register_controller


class ConstantProducts(pydantic.BaseModel):
    """The fixed charge products, C^2 (finite)."""

    model_config = pydantic.ConfigDict(extra="forbid")

    Q12: float = pydantic.Field(default=0.0, allow_inf_nan=False, description="C^2")
    Q13: float = pydantic.Field(default=0.0, allow_inf_nan=False, description="C^2")
    Q23: float = pydantic.Field(default=0.0, allow_inf_nan=False, description="C^2")


@register_controller("constant-product", ConstantProducts, "fixed charge products (open loop)")
def constant_product(t, x, ctx: ControlContext):
    """u = (Q12, Q13, Q23) from the settings, whatever t and x."""
    s = ctx.settings
    return jnp.stack([s["Q12"], s["Q13"], s["Q23"]]) + 0.0 * x[0]
