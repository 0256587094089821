"""One definition per setting: `setting(...)` gives a config key its default, its bounds,
what it is, and whether a reload may change it while the vehicle drives (live) or only a
restart may (locked), with the reason. The key's name carries its unit (`_s`, `_mps`).

The schema (daemon/config/schema.py) is the only place a setting is defined; the runtime
reads it through one converter per section (`resolve()`), and the reload rules
(daemon/reload/rules.py) are derived from the markers by `markers(...)`.
"""

from __future__ import annotations

import types
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel, Field
from pydantic.fields import FieldInfo

_LIVE = "live"
_REASON = "reason"


@dataclass(frozen=True, slots=True)
class Marker:
    """Live (a reload applies the key between two cycles) or locked (restart), and why."""

    live: bool
    reason: str


def setting(default: Any, description: str, *, live: str | None = None,
            locked: str | None = None, **bounds: Any) -> Any:
    """A config key: `default` (`...` for a required key), a one-line `description`, pydantic's
    `bounds` (gt, ge, lt, le, ...), and exactly one of `live=why` or `locked=why`."""
    if (live is None) == (locked is None):
        raise TypeError(f"setting {description!r}: give live=<why> or locked=<why>")
    return Field(default, description=description,
                 json_schema_extra={_LIVE: live is not None, _REASON: live or locked},
                 **bounds)


def marker(field: FieldInfo) -> Marker | None:
    """The field's live/locked marker, if it was defined by `setting`."""
    extra = field.json_schema_extra
    if isinstance(extra, dict) and _LIVE in extra:
        return Marker(bool(extra[_LIVE]), str(extra[_REASON]))
    return None


def sections_of(annotation: Any) -> list[type[BaseModel]]:
    """The config sections a field's type admits (through Annotated, unions and Optional)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    origin = get_origin(annotation)
    if origin is Annotated:
        return sections_of(get_args(annotation)[0])
    if origin is Union or origin is types.UnionType:
        return [m for arg in get_args(annotation) for m in sections_of(arg)]
    return []


def markers(model: type[BaseModel], prefix: str = ""
            ) -> Iterator[tuple[str, Marker | None, bool]]:
    """(dotted key, its marker, whether it can hold a value itself) for every key of `model`,
    sections first, then their keys. A key "holds a value" unless it is only a section: a
    leaf, or a section that may be null (`controller.fixed_icr.model`)."""
    for name, field in model.model_fields.items():
        key = f"{prefix}{name}"
        sections = sections_of(field.annotation)
        holds_value = not sections or _admits_none(field.annotation)
        yield key, marker(field), holds_value
        for section in dict.fromkeys(sections):
            yield from markers(section, key + ".")


def _admits_none(annotation: Any) -> bool:
    if annotation is None or annotation is type(None):
        return True
    origin = get_origin(annotation)
    if origin is Annotated:
        return _admits_none(get_args(annotation)[0])
    if origin is Union or origin is types.UnionType:
        return any(_admits_none(arg) for arg in get_args(annotation))
    return False
