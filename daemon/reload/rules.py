"""Live tuning: the mechanics of a reload (diff, plan, start-time bounds).

Whether a key is live or locked, and why, is defined with the key (daemon/config/schema.py,
`setting(...)`); RULES is derived from those markers. A reload compares the file as loaded
now with the settings running. Each changed key (dotted path, e.g. `controller.gains.kx`)
takes the marker of the longest key in RULES that it lies under; a key no marker covers is
locked. One locked change refuses the whole file: the old settings stay. Otherwise every
top-level section with a live change is converted here, off the loop thread, by its
`resolve()` (gains from dynamics, the filter's χ² quantiles) into what `ControlLoop.retune`
takes under the section's name; the loop retunes its components at a cycle boundary, each
through its own `retune`: a few assignments.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pydantic import BaseModel

from daemon.config.schema import CrawlerdConfig
from daemon.config.settings import markers

if TYPE_CHECKING:
    from daemon.runtime.loop import ControlLoop

Check = Callable[[CrawlerdConfig, CrawlerdConfig], "str | None"]


class _Absent:
    """A key one side does not have (gains given directly on one side, as dynamics on the other)."""

    def __repr__(self) -> str:
        return "(absent)"

    def __reduce__(self) -> str:
        """Unpickled as the one ABSENT (plans come pickled from daemon/reload/checker.py)."""
        return "ABSENT"


ABSENT = _Absent()


@dataclass(frozen=True, slots=True)
class Rule:
    """The key `key` and everything under it: live or locked, and why."""

    key: str
    live: bool
    reason: str


UNDECLARED = "no live/locked marker (daemon/config/schema.py setting(...))"

RULES: dict[str, Rule] = {key: Rule(key, m.live, m.reason)
                          for key, m, _ in markers(CrawlerdConfig) if m is not None}


@dataclass(frozen=True, slots=True)
class Change:
    key: str
    old: object
    new: object

    def text(self) -> str:
        """`controller.gains.kx 1.0 → 1.5`"""
        return f"{self.key} {self.old!r} → {self.new!r}"


@dataclass(frozen=True, slots=True)
class Refused:
    """Why a reload was refused, one line per problem; the old settings stay."""

    reasons: tuple[str, ...]

    @staticmethod
    def of(error: Exception) -> Refused:
        """A file's validation error (ConfigError: file, line, key), one reason per line."""
        return Refused(tuple(str(error).splitlines()))

    def lines(self) -> tuple[str, ...]:
        return tuple(f"reload refused, old settings kept: {r}" for r in self.reasons)


@dataclass(frozen=True, slots=True)
class Plan:
    """The accepted changes and, per top-level section with a live change, its converted
    values: `ControlLoop.retune`'s keywords (controller, estimator, limits)."""

    changes: tuple[Change, ...]
    tuning: dict[str, object]

    def apply(self, loop: ControlLoop) -> None:
        """On the loop thread, between two cycles: each component's retune, O(1)."""
        loop.retune(**self.tuning)

    def line(self) -> str:
        """The journald line of an applied reload, every changed key old → new:
        `reload: controller.gains.kx 1.0 → 1.5, controller.gains.ky 1.0 → 1.4`. One line per
        reload, not per key: each record is a handler's write, and on the reload thread the
        GIL taken back after each write delayed the loop (lateness p99 of the reloading
        blocks 1.4–2.6 × the quiet ones' with three lines, 1.0–1.2 × with one;
        `python -m tests.reload_load`)."""
        return "reload: " + ", ".join(c.text() for c in self.changes)


def _within_drive_guard(started: CrawlerdConfig, new: CrawlerdConfig) -> str | None:
    """The drives' own setpoint clamp (drivers/canopen/drives.py) is set from max_speed_mps at
    start: above it a raised limit would be clamped there, silently."""
    guard, wanted = started.limits.max_speed_mps, new.limits.max_speed_mps
    if wanted <= guard:
        return None
    return (f"limits.max_speed_mps {wanted!r} is above {guard!r}, the drives' own setpoint "
            "clamp set at start: lower it live, raise it with a restart")


BOUNDS: dict[str, Check] = {"limits.max_speed_mps": _within_drive_guard}
"""Live keys whose new value is bounded by the one the daemon started with."""


def rule_for(key: str, rules: dict[str, Rule] | None = None) -> Rule:
    """The rule of the longest key in `rules` (RULES) that `key` lies under; locked when none."""
    table = RULES if rules is None else rules
    probe = key
    while probe not in table:
        if "." not in probe:
            return Rule(key, False, UNDECLARED)
        probe = probe.rpartition(".")[0]
    return table[probe]


def live_keys(config: CrawlerdConfig) -> list[str]:
    """The config's live keys, one line per section and reason: `section: key, key: why`
    (crawlerd check-config)."""
    groups: dict[tuple[str, str], list[str]] = {}
    for key, _ in flatten(config.model_dump()):
        rule = rule_for(key)
        if rule.live:
            section, _, name = key.rpartition(".")
            groups.setdefault((section, rule.reason), []).append(name)
    return [f"{section}: {', '.join(names)}: {reason}"
            for (section, reason), names in groups.items()]


def flatten(data: dict, prefix: str = "") -> Iterator[tuple[str, object]]:
    """(dotted key, leaf value) of a nested dump; a None section is a leaf."""
    for k, v in data.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from flatten(v, key + ".")
        else:
            yield key, v


def changes(running: CrawlerdConfig, new: CrawlerdConfig) -> tuple[Change, ...]:
    """Every leaf key whose value differs, in the schema's order. Equal sections are skipped
    before any dump: the reload thread holds the GIL the loop needs while it diffs."""
    found: list[Change] = []
    for name in type(running).model_fields:
        a, b = getattr(running, name), getattr(new, name)
        if a == b:
            continue
        old = dict(flatten({name: a.model_dump() if isinstance(a, BaseModel) else a}))
        now = dict(flatten({name: b.model_dump() if isinstance(b, BaseModel) else b}))
        found += [Change(k, old.get(k, ABSENT), now.get(k, ABSENT))
                  for k in [*old, *(k for k in now if k not in old)]
                  if old.get(k, ABSENT) != now.get(k, ABSENT)]
    return tuple(found)


def plan_reload(running: CrawlerdConfig, new: CrawlerdConfig,
                started: CrawlerdConfig | None = None,
                rules: dict[str, Rule] | None = None) -> Plan | Refused:
    """Refused when a changed key is locked or a live key leaves its start-time bound;
    otherwise the plan. `started`: the config the daemon started with (default: running)."""
    found = changes(running, new)
    by_rule = [(c, rule_for(c.key, rules)) for c in found]
    locked = tuple(f"{c.key} {c.old!r} → {c.new!r} is locked: {r.reason}; restart crawlerd "
                   "to change it" for c, r in by_rule if not r.live)
    bounds = tuple(reason for c in found if (check := BOUNDS.get(c.key)) is not None
                   if (reason := check(started or running, new)) is not None)
    if locked or bounds:
        return Refused(locked + bounds)
    sections = dict.fromkeys(c.key.partition(".")[0] for c, r in by_rule if r.live)
    return Plan(found, {name: getattr(new, name).resolve() for name in sections})
