"""Dotted keys: the one walker of a scenario's nested mapping.

A dotted key names a value the way TOML does: ``initial.l12``, ``controller.c``, and a quoted part
may hold dots (``dispersions."initial.l12"`` has two parts). ``--set`` overrides
(`sources.apply_overrides`), dispersed keys (`schema.Scenario`), a campaign's probes of the
compiled program (`campaign.plan`) and the command line's defaults read and write values through
`get_key` and `set_key`.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, MutableMapping
from typing import Any


class KeyPathError(LookupError):
    """A dotted key that does not lead to a value: ``prefix`` is the part of it that failed,
    ``is_value`` tells a prefix that names a value (not a table) from one that is missing."""

    def __init__(self, key: str, prefix: str, *, is_value: bool):
        what = "is a value, not a table" if is_value else "no such key"
        super().__init__(f"{key}: {prefix} {what}" if is_value else f"{key}: {what}")
        self.key, self.prefix, self.is_value = key, prefix, is_value


def split_key(key: str) -> list[str]:
    """The parts of a dotted key, TOML-style: ``dispersions."initial.l12"`` has two parts."""
    try:
        node: Any = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        return key.split(".")
    parts = []
    while isinstance(node, dict) and len(node) == 1:
        part, node = next(iter(node.items()))
        parts.append(part)
    return parts


def get_key(data: Mapping[str, Any], key: str) -> Any:
    """The value at the dotted ``key`` of the nested mapping ``data``; `KeyPathError` where a
    part is missing or a value stands where a table should."""
    node: Any = data
    parts = split_key(key)
    for i, part in enumerate(parts):
        if not isinstance(node, Mapping):
            raise KeyPathError(key, ".".join(parts[:i]), is_value=True)
        if part not in node:
            raise KeyPathError(key, ".".join(parts[: i + 1]), is_value=False)
        node = node[part]
    return node


def dotted_keys(data: Mapping[str, Any], prefix: str = "") -> list[str]:
    """The dotted keys of every value (not table) of the nested mapping ``data``, in order:
    ``["name", "orbit.mean_motion", ...]``; a part holding a dot is quoted (`split_key`)."""
    out = []
    for part, node in data.items():
        name = f'"{part}"' if "." in str(part) else str(part)
        key = f"{prefix}.{name}" if prefix else name
        if isinstance(node, Mapping):
            out += dotted_keys(node, key)
        else:
            out.append(key)
    return out


def set_key(
    data: MutableMapping[str, Any], key: str, value: Any, *, create_tables: bool = False
) -> None:
    """Set the dotted ``key`` of ``data`` to ``value`` in place. Missing tables on the way are
    created with ``create_tables``, else `KeyPathError`; so is a value where a table should be."""
    node: Any = data
    parts = split_key(key)
    for i, part in enumerate(parts[:-1]):
        if part not in node:
            if not create_tables:
                raise KeyPathError(key, ".".join(parts[: i + 1]), is_value=False)
            node[part] = {}
        node = node[part]
        if not isinstance(node, MutableMapping):
            raise KeyPathError(key, ".".join(parts[: i + 1]), is_value=True)
    node[parts[-1]] = value
