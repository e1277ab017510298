"""Write your own controller as a Python function, register it, run it on the paper scenario.

    python examples/custom_controller.py

The file is also a plugin for the command line: ``--plugin`` imports it first, which registers
``length-pd`` (the ``__main__`` block below does not run on import)::

    coulomb run paper --plugin examples/custom_controller.py --set "controller={name='length-pd'}"

(examples/plugin_package/ is the same for an installed package, through an entry point.)

The law below is a plain PD on the two lengths, allocated with the minimum-norm pseudo-inverse
like the paper's; it is only an example of the API, not a recommended design.
"""

import jax.numpy as jnp
import pydantic

from coulomb_formation import register_controller, simulate, validate_scenario
from coulomb_formation.models.collinear import control_matrix, drift
from coulomb_formation.scenario import read_scenario_data


class PDGains(pydantic.BaseModel):
    """Settings read from the scenario's [controller] table."""

    model_config = pydantic.ConfigDict(extra="forbid")
    kp: float = 4e-4  # 1/s^2
    kd: float = 4e-2  # 1/s


@register_controller("length-pd", PDGains, "PD on l12, l23 with minimum-norm products")
def length_pd(t, x, ctx):
    """u = g^+ (-kp e - kd e_dot - f): drives l12, l23 to the target; angles are left alone."""
    e = x[:4] - ctx.target
    wanted = -ctx.settings["kp"] * e - ctx.settings["kd"] * x[4:] - drift(x, ctx.params)
    return jnp.linalg.pinv(control_matrix(x, ctx.params)) @ wanted


if __name__ == "__main__":
    data = read_scenario_data("paper")
    data["controller"] = {"name": "length-pd", "kp": 4e-4, "kd": 4e-2}
    ds = simulate(validate_scenario(data))
    last = ds.isel(time=-1)
    print(
        f"after {float(last.time) / 3600:.0f} h: l12 = {float(last.l12):.6f} m, "
        f"l23 = {float(last.l23):.6f} m, theta = {float(last.theta):.4f} rad, "
        f"psi = {float(last.psi):.4f} rad"
    )
