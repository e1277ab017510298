"""A run's results as an xarray Dataset: states and outputs with units, the scenario as TOML.

`to_dataset` is the one writer of the results of `simulate` (one run: a leading ``time`` axis)
and of campaign batches (a leading ``run`` axis as well). The reduced model gives theta, psi,
l12, l23 and their rates, the products Q12, Q13, Q23, the forces F12, F13, F23, ``realizable``
and the charges q1, q2, q3; the truth model adds position, velocity (time, craft, axis) and
charge (time, craft), and for three craft the reduced variables computed from them and
``middle_offset``. Every run's attributes hold the scenario's complete TOML (`run_attributes`)
and, after a fault, its record (`record_fault`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from coulomb_formation import provenance
from coulomb_formation.faults import Fault
from coulomb_formation.models import cartesian, collinear
from coulomb_formation.scenario import Scenario
from coulomb_formation.simulation.loops import Outputs

_UNITS = {
    "theta": "rad",
    "psi": "rad",
    "l12": "m",
    "l23": "m",
    "theta_dot": "rad/s",
    "psi_dot": "rad/s",
    "l12_dot": "m/s",
    "l23_dot": "m/s",
}
_LONG = {
    "theta": "out-of-plane angle of the line",
    "psi": "in-plane angle of the line from radial",
    "l12": "distance craft 1-2",
    "l23": "distance craft 2-3",
}


def to_dataset(scenario: Scenario, ts, ys, outputs: Outputs) -> xr.Dataset:
    """The results of ``scenario``'s model: states ``ys`` and `Outputs` at the times ``ts`` (s).

    ``ys`` are the model's states: (T, 8) reduced, or (T, N, 6) Cartesian; a batch of runs has
    a leading run axis on every array (campaigns), kept as the dimension ``run``.
    """
    if scenario.formation.model != "cartesian":
        return _reduced_dataset(scenario, ts, outputs)
    lead: tuple[str, ...] = ("run", "time") if np.ndim(ys) == 4 else ("time",)
    if outputs.reduced is not None:
        ds = _reduced_dataset(scenario, ts, outputs)
        ds["middle_offset"] = (
            lead,
            np.asarray(outputs.middle_offset),
            {"units": "m", "long_name": "distance of craft 2 from the line through craft 1 and 3"},
        )
    else:
        ds = xr.Dataset(coords={"time": ("time", ts, {"units": "s"})})
        ds.attrs.update(run_attributes(scenario))
    ds = ds.assign_coords(craft=np.arange(1, ys.shape[-2] + 1), axis=list(cartesian.AXIS_NAMES))
    frame = "Hill frame (x radial, y along-track, z orbit normal)"
    ds["position"] = (
        (*lead, "craft", "axis"),
        ys[..., :3],
        {"units": "m", "long_name": f"craft position, {frame}"},
    )
    ds["velocity"] = (
        (*lead, "craft", "axis"),
        ys[..., 3:],
        {"units": "m/s", "long_name": f"craft velocity relative to the rotating {frame}"},
    )
    charges = np.asarray(outputs.charges)
    ds["charge"] = ((*lead, "craft"), charges, {"units": "C", "long_name": "craft charge"})
    ds.attrs["gravity"] = scenario.formation.gravity
    if outputs.actuation is not None:
        _actuation_variables(ds, scenario, lead, outputs.actuation)
    return ds


#: result.nc variables of the truth model's actuation (`CartesianLoop.actuation_outputs`):
#: name -> (trailing dims, units, long name).
ACTUATION_VARIABLES = {
    "charge": (("craft",), "C", "craft charge (achieved)"),
    "law_charge": (("craft",), "C", "craft charge the control law asked for"),
    "potential": (("craft",), "V", "craft potential relative to the plasma"),
    "commanded_potential": (
        ("craft",),
        "V",
        "potential command C^-1 Q_law, clipped to formation.max_potential_V",
    ),
    "emitter_current": (("craft",), "A", "emitter current, + = positive charge gained"),
    "environment_current": (
        ("craft",),
        "A",
        "plasma current (electrons, ions, photoelectrons), + = positive charge gained",
    ),
    "power": (("craft",), "W", "emitter power |V I_emit|"),
    "saturated": (("craft",), None, "emitter at its current limit"),
    "sunlit": (("craft",), "1", "1 sunlit, 0 in the Earth's shadow"),
    "sphere_charge": (("sphere",), "C", "charge of each sphere"),
    "torque": (
        ("craft", "axis"),
        "N m",
        "electrostatic torque about the craft's centre of mass, Hill axes (attitude not modelled)",
    ),
    "quasi_static_lag": (
        ("craft",),
        "V",
        "quasi-static model's lag estimate tau_eff |(C dV/dt)_c| / C_cc",
    ),
    "emitter_headroom": (
        ("craft",),
        "A",
        "I_max - |I_env| - |(C dV/dt)_c| (< 0: the emitter cannot follow the potentials)",
    ),
}


def _actuation_variables(ds: xr.Dataset, scenario: Scenario, lead, values: dict) -> None:
    """The actuation outputs as variables (docs/actuation.md), with the sphere coordinates."""
    from coulomb_formation.scenario.schema import craft_spheres

    for name, (dims, unit, long_name) in ACTUATION_VARIABLES.items():
        if name not in values:
            continue
        attrs: dict[str, Any] = {"long_name": long_name} | ({"units": unit} if unit else {})
        if name == "emitter_current":
            attrs["max_current_A"] = scenario.actuation.max_current(scenario.n_craft)
        if name == "commanded_potential":
            attrs["max_potential_V"] = scenario.formation.max_potential_V
        ds[name] = ((*lead, *dims), np.asarray(values[name]), attrs)
    if "sphere_charge" in values:
        layouts = craft_spheres(scenario)
        owner = [c + 1 for c, (_, spheres) in enumerate(layouts) for _ in spheres]
        ds.coords["sphere"] = np.arange(1, len(owner) + 1)
        ds.coords["sphere_craft"] = (
            "sphere", np.asarray(owner), {"long_name": "craft of each sphere"}
        )  # fmt: skip
    ds.attrs["actuation"] = scenario.actuation.kind


def _reduced_dataset(scenario: Scenario, ts, outputs: Outputs) -> xr.Dataset:
    """The reduced variables: states, products, forces, realizable, charges of three craft."""
    xs, u, forces, q = (
        np.asarray(v) for v in (outputs.reduced, outputs.products, outputs.forces, outputs.charges)
    )
    realizable = np.asarray(outputs.realizable)
    data = {}
    dims: tuple[str, ...] = ("time",) if np.ndim(realizable) == 1 else ("run", "time")
    for i, name in enumerate(collinear.STATE_NAMES):
        attrs = {"units": _UNITS[name]}
        if name in _LONG:
            attrs["long_name"] = _LONG[name]
        data[name] = (dims, xs[..., i], attrs)
    for i, name in enumerate(collinear.CONTROL_NAMES):
        data[name] = (dims, u[..., i], {"units": "C^2", "long_name": f"charge product {name}"})
    for i, pair in enumerate(("12", "13", "23")):
        data[f"F{pair}"] = (
            dims,
            forces[..., i],
            {"units": "N", "long_name": f"Coulomb force {pair}, positive = repulsive"},
        )
    data["realizable"] = (
        dims,
        realizable,
        {"long_name": "products realizable by real charges (Q12 Q13 Q23 >= 0)"},
    )
    for i in range(3):
        data[f"q{i + 1}"] = (
            dims,
            q[..., i],
            {"units": "C", "long_name": f"charge of craft {i + 1}, NaN if not realizable"},
        )
    ds = xr.Dataset(data, coords={"time": ("time", ts, {"units": "s"})})
    ds.attrs.update(run_attributes(scenario))
    return ds


def run_attributes(scenario: Scenario) -> dict[str, str]:
    """Dataset attributes of every run: scenario name and complete TOML, model, controller,
    and where it came from (`provenance.attributes`: version, commit, created_utc)."""
    return dict(
        scenario=scenario.name,
        scenario_toml=scenario.to_toml(),
        model=scenario.formation.model,
        controller=scenario.controller.name,
        **provenance.attributes(),
    )


def record_fault(ds: xr.Dataset, fault: Fault) -> None:
    """Write ``fault`` into ``ds.attrs`` (status and fault_*; NetCDF attributes, no None)."""
    ds.attrs["status"] = fault.kind
    for key, value in fault.as_dict().items():
        if value is not None:
            ds.attrs[f"fault_{key}"] = value
