"""Scenario error messages: pydantic's validation errors as one line naming each key at fault.

Each error becomes ``KEY: RULE (got VALUE)`` with the dotted key path a user wrote (the tags of
tagged unions dropped, list indices as ``[i]``), "did you mean" and the known keys for an unknown
key, the known values for a wrong choice; the errors of one validation are joined by "; "
(docs/errors.md).
"""

from __future__ import annotations

import re
import types
import typing
from typing import Any

import pydantic
from pydantic import BaseModel

from coulomb_formation.errors import UserError, did_you_mean, unknown_name


class ScenarioError(UserError, ValueError):
    """A scenario (file, built-in name or override) that cannot be used; the message says why."""


def _union_members(annotation: Any) -> list[Any]:
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return list(typing.get_args(annotation))
    return [annotation]


def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _resolve_loc(root: type[BaseModel] | None, loc: tuple) -> tuple[list[str], Any]:
    """The key path a user wrote for a pydantic error location, and the model of its table.

    pydantic puts the tag of a union member into the location (``disturbance.paper.a1``,
    ``controller.c.list[float].1``); users never wrote it, so it is dropped (``disturbance.a1``,
    ``controller.c[1]``). The model returned is that of the last table on the path (None if the
    path leaves the schema).
    """
    shown: list[str] = []
    table: Any = root  # a model class, a list of union members, ("dict", value type) or None
    for part in loc:
        if isinstance(part, int):
            if shown:
                shown[-1] += f"[{part}]"
            table = table[1] if isinstance(table, tuple) and table[0] == "list" else None
        elif isinstance(table, list):  # a union: `part` names the member
            table = next((m for m in table if _is_model(m) and part in _tags_of(m)), None)
        elif isinstance(table, tuple) and table[0] == "dict":  # user-named entries: the name
            shown.append(str(part))
            table = _table_of(table[1])
        elif _is_model(table) and part in table.model_fields:
            shown.append(part)
            table = _table_of(table.model_fields[part].annotation)
        else:
            shown.append(str(part))
            table = None
    return shown, table


def _table_of(annotation: Any) -> Any:
    if typing.get_origin(annotation) is dict:
        return ("dict", typing.get_args(annotation)[1])
    if typing.get_origin(annotation) is list:  # an array of tables: the index comes next
        return ("list", _table_of(typing.get_args(annotation)[0]))
    if typing.get_origin(annotation) is typing.Annotated:
        return _table_of(typing.get_args(annotation)[0])
    members = [m for m in _union_members(annotation) if m is not type(None)]  # Optional[...]
    if len(members) > 1:
        return [_table_of(m) if typing.get_origin(m) is typing.Annotated else m for m in members]
    if _is_model(members[0]):
        return members[0]
    return _table_of(members[0]) if members[0] is not annotation else None


def _tags_of(model: type[BaseModel]) -> set[Any]:
    """The values of the model's one-value Literal fields (a tagged union member's tag)."""
    tags = set()
    for field in model.model_fields.values():
        if typing.get_origin(field.annotation) is typing.Literal:
            args = typing.get_args(field.annotation)
            if len(args) == 1:
                tags.add(args[0])
    return tags


def format_errors(
    exc: pydantic.ValidationError,
    root: type[BaseModel],
    prefix: str = "",
    extra_known: tuple[str, ...] = (),
) -> str:
    """One line naming each key at fault and the rule: ``key: rule (got VALUE)``; joined by "; ".

    ``root`` is the model validated, used to name the known keys of a table for an unknown key
    ("did you mean"), ``prefix`` the path of that model in the scenario, ``extra_known`` keys
    of the top table that ``root`` does not have (a controller's ``name``, ``sample_s``).
    """
    by_key: dict[str, tuple[list[str], str]] = {}
    for err in exc.errors():
        shown, table = _resolve_loc(root, tuple(err["loc"]))
        kind, msg, ctx = err["type"], err["msg"], err.get("ctx") or {}
        got = f" (got {_short(err.get('input'))})" if err["loc"] else ""
        if kind == "extra_forbidden":
            parent = _resolve_loc(root, tuple(err["loc"])[:-1])[1]
            known = list(parent.model_fields) if _is_model(parent) else []
            extra = extra_known if len(shown) == 1 else ()
            msg = "unknown key" + did_you_mean(shown[-1], [*known, *extra])
            if known:
                msg += f" (known: {', '.join([*extra, *known])})"
            got = ""
        elif kind == "missing":
            msg, got = "missing required key", ""
        elif kind == "literal_error":
            msg = unknown_name("value", err["input"], re.findall(r"'([^']*)'", ctx["expected"]))
            got = ""
        elif kind in ("union_tag_invalid", "union_tag_not_found"):
            tag_key = str(ctx.get("discriminator", "kind")).strip("'")
            shown = [*shown, tag_key]
            expected = re.findall(r"'([^']*)'", str(ctx.get("expected_tags", "")))
            tag = str(ctx.get("tag"))
            msg = (
                unknown_name(f"{shown[0]} {tag_key}", tag, expected)
                if kind == "union_tag_invalid"
                else f"missing required key (one of: {', '.join(expected)})"
            )
            got = ""
        elif kind == "value_error":
            msg = msg.removeprefix("Value error, ")
        key = ".".join(p for p in (prefix, ".".join(shown)) if p)
        msgs, _ = by_key.setdefault(key, ([], got))
        if msg not in msgs:
            msgs.append(msg)
    # the members of a plain union (a number or a list) fail separately: one entry per key
    return "; ".join(
        f"{k}: {' or '.join(v)}{got}" if k else " or ".join(v) + got
        for k, (v, got) in by_key.items()
    )


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
