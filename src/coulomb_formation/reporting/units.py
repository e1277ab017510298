"""The project's one unit convention for everything a person reads.

Files (NetCDF, zarr, JSON, TOML) hold SI values with the unit in the name (``potential_V``,
``products_C2``). Screens, tables and figures show each kind of quantity in one display unit,
chosen so that the values a Coulomb formation at GEO produces read as plain numbers: charge
products of ~1e-12 C² as μC², charges as μC, potentials as kV, emitter currents as mA, times as
hours. Every label names its unit; nothing converts by hand outside this module.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class DisplayUnit(NamedTuple):
    """A display unit: its symbol and the factor that turns an SI value into it."""

    symbol: str
    per_si: float


DISPLAY: dict[str, DisplayUnit] = {
    "product": DisplayUnit("μC²", 1e12),  # SI: C²
    "charge": DisplayUnit("μC", 1e6),  # SI: C
    "potential": DisplayUnit("kV", 1e-3),  # SI: V
    "current": DisplayUnit("mA", 1e3),  # SI: A
    "power": DisplayUnit("W", 1.0),
    "force": DisplayUnit("N", 1.0),
    "torque": DisplayUnit("N m", 1.0),
    "length": DisplayUnit("m", 1.0),
    "rate": DisplayUnit("m/s", 1.0),
    "angle": DisplayUnit("rad", 1.0),
    "angle_rate": DisplayUnit("rad/s", 1.0),
    "time": DisplayUnit("h", 1.0 / 3600.0),  # SI: s
    "time_short": DisplayUnit("min", 1.0 / 60.0),  # SI: s; the first minutes of a run
}


#: The kind of quantity of each SI unit string the result files use (``units`` attributes).
SI_KIND: dict[str, str] = {
    "C^2": "product", "C": "charge", "V": "potential", "A": "current", "W": "power",
    "N": "force", "N m": "torque", "m": "length", "m/s": "rate", "rad": "angle",
    "rad/s": "angle_rate", "s": "time",
}  # fmt: skip


#: How an SI unit is written at the end of a JSON key (``Q12_C2``, ``torque_Nm``); others as is.
KEY_SUFFIX: dict[str, str] = {"C^2": "C2", "N m": "Nm", "m/s": "mps", "rad/s": "radps"}


def kind_of(si_unit: str) -> str | None:
    """The kind of quantity measured in ``si_unit`` (None for a unit without a display unit)."""
    return SI_KIND.get(si_unit)


def key_suffix(si_unit: str) -> str:
    """``si_unit`` as the suffix of a JSON key (`KEY_SUFFIX`)."""
    return KEY_SUFFIX.get(si_unit, si_unit)


def kind_of_key(key: str) -> str | None:
    """The kind of quantity of a JSON key ending in its SI unit (``Q12_C2`` -> product), None
    for a key without one."""
    name, _, suffix = key.rpartition("_")
    if not name:
        return None
    si = {v: k for k, v in KEY_SUFFIX.items()}.get(suffix, suffix)
    return SI_KIND.get(si)


def unit(kind: str) -> DisplayUnit:
    """The display unit of a kind of quantity (a key of ``DISPLAY``)."""
    try:
        return DISPLAY[kind]
    except KeyError:
        raise KeyError(f"no display unit for {kind!r}; known: {', '.join(DISPLAY)}") from None


def to_display(kind: str, value_si):
    """An SI value (scalar or array) in the display unit of ``kind``."""
    scale = unit(kind).per_si
    if isinstance(value_si, (int, float)):
        return float(value_si) * scale
    return np.asarray(value_si, dtype=float) * scale


def from_display(kind: str, value):
    """A value given in the display unit of ``kind``, in SI."""
    return float(value) / unit(kind).per_si


def label(name: str, kind: str) -> str:
    """An axis or column label with its unit: ``label("Q12", "product") == "Q12 (μC²)"``."""
    return f"{name} ({unit(kind).symbol})"
