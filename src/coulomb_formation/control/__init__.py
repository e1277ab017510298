"""Controllers and charge allocation. Controllers are looked up by name in `registry`."""

from coulomb_formation.control import constant_charge as _constant_charge  # noqa: F401
from coulomb_formation.control import formation_keeping as _formation_keeping  # noqa: F401
from coulomb_formation.control import open_loop as _open_loop  # noqa: F401  (registers)
from coulomb_formation.control import sliding_mode as _sliding_mode  # noqa: F401  (registers)
from coulomb_formation.control.registry import (
    ControlContext,
    available_controllers,
    get_controller,
    register_controller,
)

__all__ = ["ControlContext", "available_controllers", "get_controller", "register_controller"]
