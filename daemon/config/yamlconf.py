"""Strict YAML loading: every error names the file, the line, the key, the value and what was
expected.

Files are parsed to a node tree first so each value keeps its line; pydantic models (with
unknown keys forbidden) do the checking, and their errors are mapped back onto lines.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Discriminator, Tag, ValidationError
from yaml.constructor import SafeConstructor

Loc = tuple[str | int, ...]
M = TypeVar("M", bound=BaseModel)


class ConfigError(ValueError):
    """A configuration the daemon refuses; str() is the full, user-facing explanation."""


TAG_PREFIX = "union:"  # pydantic puts a union member's tag in an error's location: not a key


def name_or_inline(model: type[BaseModel]) -> Any:
    """Field type for "a preset's name, or inline values": a string picks the name branch, a
    mapping the model, so a typo inside inline values is reported as that key alone."""
    return Annotated[
        Annotated[str, Tag(f"{TAG_PREFIX}name")] | Annotated[model, Tag(f"{TAG_PREFIX}inline")],
        Discriminator(lambda v: f"{TAG_PREFIX}name" if isinstance(v, str)
                      else f"{TAG_PREFIX}inline"),
    ]


class Strict(BaseModel):
    """Base of every config section: unknown keys are errors, values are not coerced silently."""

    model_config = ConfigDict(extra="forbid", frozen=True)


# libyaml's composer where PyYAML has it: the pure-Python one took 9 of a config's 27 ms, and
# a reload parses in a process that shares the machine with the loop.
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _construct(node: yaml.Node, loc: Loc, lines: dict[Loc, int], source: str,
               scalar: SafeConstructor) -> Any:
    """Plain data from a node tree, recording each key's line. Scalars and keys go through the
    safe constructor directly: a serialise and re-parse per node took two thirds of a
    config's parse time (and failed on an empty value, `key:`)."""
    lines.setdefault(loc, node.start_mark.line + 1)  # a key's own line wins over its value's
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise ConfigError(f"{source}:{key_node.start_mark.line + 1}: a key must be a "
                                  f"name, not a {key_node.id}")
            key = _scalar(key_node, loc, source, scalar)
            if key in out:
                raise ConfigError(
                    f"{source}:{key_node.start_mark.line + 1}: key '{key}' appears twice")
            lines[(*loc, key)] = key_node.start_mark.line + 1
            out[key] = _construct(value_node, (*loc, key), lines, source, scalar)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_construct(item, (*loc, i), lines, source, scalar)
                for i, item in enumerate(node.value)]
    return _scalar(node, loc, source, scalar)


def _scalar(node: yaml.Node, loc: Loc, source: str, scalar: SafeConstructor) -> Any:
    """A scalar's value, by the safe constructor on the node itself. PyYAML's constructors
    raise plain ValueError or TypeError on some values (a date like 2001-99-99, an integer of
    more than 4300 digits), a YAMLError on a tag or a merge key (<<) the safe loader does not
    take: all become the file's ConfigError."""
    try:
        return scalar.construct_object(node, deep=True)
    except (yaml.YAMLError, ValueError, TypeError) as exc:
        key = ".".join(str(p) for p in loc) or "(top level)"
        reason = str(exc).splitlines()[0]
        raise ConfigError(f"{source}:{node.start_mark.line + 1}: {key}: cannot read "
                          f"{str(node.value)[:40]!r}: {reason}") from None


def parse_yaml(text: str, source: str) -> tuple[Any, dict[Loc, int]]:
    """Parse YAML text into plain data plus a map from key path to line number."""
    try:
        node = yaml.compose(text, Loader=_LOADER)
        lines: dict[Loc, int] = {}
        if node is None:
            return {}, lines
        return _construct(node, (), lines, source, SafeConstructor()), lines
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: not valid YAML: {exc}") from exc
    except RecursionError:  # nesting thousands deep, or an alias inside its own anchor
        raise ConfigError(f"{source}: nested too deep (or a recursive alias)") from None


def _line_of(loc: Loc, lines: dict[Loc, int]) -> int | None:
    for n in range(len(loc), -1, -1):
        if loc[:n] in lines:
            return lines[loc[:n]]
    return None


def explain(exc: ValidationError, source: str, lines: dict[Loc, int],
            prefix: Loc = ()) -> ConfigError:
    """One line per problem: `file:line: key.path = value: what was expected`."""
    msgs = []
    for err in exc.errors(include_url=False):
        loc = (*prefix, *(p for p in err["loc"]
                          if not str(p).startswith(("function-", TAG_PREFIX))))
        key = ".".join(str(p) for p in loc) or "(top level)"
        line = _line_of(loc, lines)
        where = f"{source}:{line}" if line else source
        if err["type"] == "extra_forbidden":
            msgs.append(f"{where}: unknown key '{key}'")
        elif err["type"] == "missing":
            msgs.append(f"{where}: missing key '{key}'")
        else:
            value = err.get("input")
            msgs.append(f"{where}: {key} = {value!r}: {err['msg']}")
    return ConfigError("\n".join(msgs))


def validate(model: type[M], data: Any, source: str, lines: dict[Loc, int],
             prefix: Loc = ()) -> M:
    """Validate plain data against a model; raise ConfigError naming file, line and key."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise explain(exc, source, lines, prefix) from None


def load(model: type[M], path: Path) -> M:
    """Read, parse and validate one YAML file."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text: {exc.reason} at byte {exc.start}") from None
    data, lines = parse_yaml(text, str(path))
    return validate(model, data, str(path), lines)
