"""Registry of named controllers.

A controller is a pure JAX function ``law(t, x, ctx) -> u`` of the time t (s), the reduced state
x (8,) = (theta, psi, l12, l23, and rates) and a `ControlContext`; it returns the charge products
u = (Q12, Q13, Q23) in C^2. It is registered under a name together with a pydantic model of its
settings (the keys of the scenario's ``[controller]`` table besides ``name``)::

    class MyGains(pydantic.BaseModel):
        model_config = pydantic.ConfigDict(extra="forbid")
        kp: float = 1e-6

    @register_controller("my-pd", MyGains)
    def my_pd(t, x, ctx):
        ...  # ctx.settings["kp"], ctx.params, ctx.target, ctx.disturbance(t)

``register_controller(name, SettingsModel, description)`` may also be called directly,
``register_controller("my-pd", MyGains, "PD on the lengths")(my_pd)``. A plugin file
(``coulomb run SCENARIO --plugin FILE.py``) or an installed package (entry point group
``coulomb_formation.controllers``) registers its controllers this way (`control.plugins`).

The law is traced by JAX (use jax.numpy, no Python branching on values), so the whole closed loop
compiles to one XLA program and batches with vmap.

A law registered with ``output="charges"`` returns the craft charges q (N,) in C instead of the
products; the simulation converts between the two as the model needs (products q_i q_j for the
reduced model, `control.allocation.charges_from_products` for a products law on the Cartesian
truth model).
"""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import pydantic

from coulomb_formation.control.allocation import PotentialLimit
from coulomb_formation.errors import unknown_name
from coulomb_formation.models.collinear import CollinearParams


class ControlContext(eqx.Module):
    """What a control law may use besides (t, x).

    params: the model parameters the controller believes; target: X_d = (theta, psi, l12, l23)
    (rad, rad, m, m); settings: the controller's numeric settings from the scenario (a dict of
    arrays); disturbance: the disturbance model d(t) -> (4,) accelerations (use it only if the law
    is meant to know the disturbance); charge_limit_C: the largest |q_i| (C) each craft can hold
    (3,), inf when unlimited; middle_offset: on the truth model with three craft, craft 2's offset
    from the line through craft 1 and 3 and its rate, (r_perp, r_perp') (6,) in m and m/s in the
    Hill frame (`conversions.middle_craft_offset_state`), which the reduced state does not
    contain; None on the reduced model, where craft 2 is on the line by construction;
    potential_limit: on the truth model with ``actuation.kind = "potential"``, the potential
    limit on the formation's potentials V = E q (`allocation.PotentialLimit`; E from the
    capacitance of the whole formation at the current positions), with charge_limit_C the
    charges that reach it alone, V_max_i / E_ii; None otherwise (docs/actuation.md, "What the
    law is told").
    """

    params: CollinearParams
    target: jax.Array
    settings: dict
    disturbance: Callable = eqx.field(static=False)
    charge_limit_C: jax.Array = eqx.field(default_factory=lambda: jnp.full(3, jnp.inf))
    middle_offset: jax.Array | None = None
    potential_limit: PotentialLimit | None = None


Law = Callable[[Any, jax.Array, ControlContext], jax.Array]


@dataclass(frozen=True)
class ControllerEntry:
    name: str
    law: Law
    settings_model: type[pydantic.BaseModel]
    description: str
    output: str = "products"


class _NoSettings(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid")


_REGISTRY: dict[str, ControllerEntry] = {}


def register_controller(
    name: str,
    settings_model: type[pydantic.BaseModel] | None = None,
    description: str = "",
    output: Literal["products", "charges"] = "products",
) -> Callable[[Law], Law]:
    """Decorator: register ``law`` under ``name`` with the pydantic model of its settings
    (None: no settings) and a one-line ``description`` (default: the first line of the law's
    docstring).

    ``output`` says what the law returns: the charge products (Q12, Q13, Q23) in C^2, or the
    craft charges (q1, q2, q3) in C (needed to fly it on the Cartesian truth model). A name
    already registered by another function is a ValueError (a plugin never replaces a built-in
    controller silently); registering the same function again (a module imported twice) is not.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"a controller's name must be a non-empty string, not {name!r}")
    if settings_model is not None and not (
        isinstance(settings_model, type) and issubclass(settings_model, pydantic.BaseModel)
    ):
        raise TypeError(
            f"controller {name!r}: the settings model must be a pydantic.BaseModel subclass, "
            f"not {settings_model!r}"
        )

    def decorate(law: Law) -> Law:
        old = _REGISTRY.get(name)
        if old is not None and _origin(old.law) != _origin(law):
            module, qualname = _origin(old.law)
            raise ValueError(
                f"controller {name!r} is already registered (by {module}.{qualname}); "
                "choose another name"
            )
        doc = (law.__doc__ or "").strip().splitlines()
        _REGISTRY[name] = ControllerEntry(
            name=name,
            law=law,
            settings_model=settings_model or _NoSettings,
            description=description or (doc[0] if doc else ""),
            output=output,
        )
        return law

    return decorate


def _origin(law) -> tuple[str, str]:
    return getattr(law, "__module__", "?"), getattr(law, "__qualname__", repr(law))


def get_controller(name: str) -> ControllerEntry:
    """The registered controller ``name``, looked for also among the installed plugins (entry
    points, `plugins.load_entry_points`); KeyError naming the closest and the known ones."""
    if name not in _REGISTRY:
        from coulomb_formation.control.plugins import load_entry_points

        load_entry_points()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(unknown_name("controller", name, _REGISTRY)) from None


def available_controllers() -> list[str]:
    """The registered controllers' names, the installed plugins' included."""
    from coulomb_formation.control.plugins import load_entry_points

    load_entry_points()
    return sorted(_REGISTRY)
