"""A scenario's complete TOML with a comment on every key: its meaning and unit (``coulomb show``).

The comments are the ``description`` of each key's pydantic ``Field`` (`schema`, and the
controller's registered settings model), so the schema is their one source; each table header
gets the first line of its model's docstring. The text is still a valid scenario file: only
``#`` comments are added to `Scenario.to_toml`'s output.
"""

from __future__ import annotations

import re
import textwrap
import types
import typing
from typing import Any

from pydantic import BaseModel

from coulomb_formation.scenario.schema import Scenario

_HEADER = re.compile(r"^\[\[?([^\]]+)\]\]?$")
_SENTENCE_END = re.compile(r"(?<=[^q]\.)\s+(?=[A-Z])")  # not after "Eq."
_KEY = re.compile(r"^([A-Za-z0-9_\"-][^=]*?)\s*=\s*(.*)$")


def _models(annotation: Any) -> list[type[BaseModel]]:
    """The pydantic models inside an annotation (X, X | None, list[X], Annotated[A | B, ...])."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    out: list[type[BaseModel]] = []
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _models(typing.get_args(annotation)[0])
    if origin is dict:  # user-named tables ([dispersions."initial.l12"]): the value's models
        return _models(typing.get_args(annotation)[1])
    if origin in (typing.Union, types.UnionType, list):
        for arg in typing.get_args(annotation):
            out += _models(arg)
    return out


def _table_models(root: type[BaseModel], path: list[str]) -> list[type[BaseModel]]:
    """The models a table at the dotted ``path`` below ``root`` may be (several for a tagged
    union, such as [disturbance])."""
    models = [root]
    for part in path:
        found: list[type[BaseModel]] = []
        for m in models:
            field = m.model_fields.get(part)
            if field is not None:
                found += _models(field.annotation)
        models = found
    return models


def _description(models: list[type[BaseModel]], key: str) -> str:
    for m in models:
        field = m.model_fields.get(key)
        if field is not None and field.description:
            return field.description
    return ""


def _title(models: list[type[BaseModel]]) -> str:
    for m in models:
        doc = (m.__doc__ or "").strip()
        if doc and not doc.startswith("Usage docs"):  # pydantic's BaseModel docstring
            first = " ".join(doc.split("\n\n")[0].split())
            return _SENTENCE_END.split(first, maxsplit=1)[0]
    return ""


def commented_toml(scenario: Scenario, width: int = 100) -> str:
    """`Scenario.to_toml` with ``# meaning, unit`` on each key (on the key's line where it
    fits in ``width`` columns, above it otherwise) and a comment above each table."""
    controller = type(scenario.controller_settings())
    lines: list[str] = []
    models: list[type[BaseModel]] = [Scenario]
    depth = 0  # open brackets of a value spread over several lines
    for line in scenario.to_toml().splitlines():
        header = _HEADER.match(line) if depth == 0 else None
        if header:
            path = [p.strip('"') for p in header.group(1).split(".")]
            if path[0] == "controller":
                models = [controller, type(scenario.controller)]
            elif path[0] == "dispersions":
                models = _table_models(Scenario, ["dispersions"])
            else:
                models = _table_models(Scenario, path)
            if lines and lines[-1]:
                lines.append("")
            title = _title(models)
            if path[0] == "dispersions" and len(path) > 1:
                title = f"dispersion of {'.'.join(path[1:])} over a campaign's runs"
            lines += _comment(title, width)
            lines.append(line)
            continue
        key = _KEY.match(line) if depth == 0 else None
        depth += line.count("[") + line.count("{") - line.count("]") - line.count("}")
        if key is None:
            lines.append(line)
            continue
        text = _description(models, key.group(1).strip().strip('"'))
        if not text:
            lines.append(line)
        elif depth == 0 and len(line) + len(text) + 4 <= width:
            lines.append(f"{line}  # {text}")
        else:
            lines += [*_comment(text, width), line]
    return "\n".join(lines) + "\n"


def _comment(text: str, width: int) -> list[str]:
    return textwrap.wrap(text, width, initial_indent="# ", subsequent_indent="# ") if text else []
