"""An installable controller for coulomb-formation: the ``length-damper`` law.

Importing the module registers the law (`register_controller`); the package's pyproject.toml
names this module in the entry-point group ``coulomb_formation.controllers``, so an installed
copy is found by its name in ``controller.name``. Only an example of the layout, not a design.
"""

import jax.numpy as jnp
import pydantic

from coulomb_formation import register_controller
from coulomb_formation.models.collinear import control_matrix, drift


class DamperGains(pydantic.BaseModel):
    """The settings of the scenario's [controller] table besides ``name``."""

    model_config = pydantic.ConfigDict(extra="forbid")
    kd: float = pydantic.Field(4e-2, gt=0, description="rate gain, 1/s")


@register_controller("length-damper", DamperGains, "damps every rate, cancels the drift")
def length_damper(t, x, ctx):
    """u = g^+ (-kd x_dot - f): the products (C^2) that damp the rates of (theta, psi, l12,
    l23) and cancel the model's drift f (paper Eq. 13-14), minimum norm; it holds the formation
    where it comes to rest, not at the target."""
    wanted = -ctx.settings["kd"] * x[4:] - drift(x, ctx.params)
    return jnp.linalg.pinv(control_matrix(x, ctx.params)) @ wanted
