"""Live tuning: which config keys may change while the vehicle drives, and the plan of a reload.

A reload compares the file as loaded now with the settings running. Each changed key (dotted
path, e.g. `controller.gains.kx`) is looked up in RULES, where the longest matching prefix
decides; a key that no rule names is locked. One locked change refuses the whole file: the
old settings stay. Otherwise every live rule that saw a change prepares its swap from the new
config here, off the loop thread (resolving gains from dynamics, the filter's χ² quantiles),
and the loop runs the swaps at a cycle boundary: each is a few attribute assignments.

A new section extends the table with `RULES.append(Rule(...))`: locked with its reason, or
live with a `prepare(config) -> swap(loop)`; until then its keys are locked.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pydantic import BaseModel

from daemon.config.schema import CrawlerdConfig
from daemon.core.controllers import PurePursuitController, VirtualRobotController
from daemon.estimation.direct_pose import DirectStateEstimator
from daemon.estimation.ekf import FilterTuning, VirtualModelFilter

if TYPE_CHECKING:
    from daemon.runtime.loop import ControlLoop

Swap = Callable[["ControlLoop"], None]
Prepare = Callable[[CrawlerdConfig], Swap]
Check = Callable[[CrawlerdConfig, CrawlerdConfig], "str | None"]


class _Absent:
    """A key one side does not have (gains given directly on one side, as dynamics on the other)."""

    def __repr__(self) -> str:
        return "(absent)"


ABSENT = _Absent()


@dataclass(frozen=True, slots=True)
class Rule:
    """Keys under `prefix`: live when `prepare` is given, else locked; `reason` says why.

    `check(started, new)`: a live key's bound fixed at start; a text refuses the reload.
    """

    prefix: str
    reason: str
    prepare: Prepare | None = None
    check: Check | None = None

    @property
    def live(self) -> bool:
        return self.prepare is not None

    def covers(self, key: str) -> bool:
        return key == self.prefix or key.startswith(self.prefix + ".")


@dataclass(frozen=True, slots=True)
class Change:
    key: str
    old: object
    new: object

    def line(self) -> str:
        """One journald line per applied key: `reload: controller.gains.kx 1.0 → 1.5`."""
        return f"reload: {self.key} {self.old!r} → {self.new!r}"


@dataclass(frozen=True, slots=True)
class Refused:
    """Why a reload was refused, one line per problem; the old settings stay."""

    reasons: tuple[str, ...]

    def lines(self) -> tuple[str, ...]:
        return tuple(f"reload refused, old settings kept: {r}" for r in self.reasons)


@dataclass(frozen=True, slots=True)
class Plan:
    """The accepted changes and the prepared swaps that make them, for the loop to run."""

    changes: tuple[Change, ...]
    swaps: tuple[Swap, ...]

    def apply(self, loop: ControlLoop) -> None:
        """On the loop thread, between two cycles: O(1) per swap."""
        for swap in self.swaps:
            swap(loop)


# -- what the swaps do -----------------------------------------------------------------------
def _gains(config: CrawlerdConfig) -> Swap:
    gains = config.controller.gains.resolve()

    def swap(loop: ControlLoop) -> None:
        if isinstance(loop.controller, VirtualRobotController):
            loop.controller.law.gains = gains
    return swap


def _pure_pursuit(config: CrawlerdConfig) -> Swap:
    settings = config.controller.pure_pursuit.resolve()

    def swap(loop: ControlLoop) -> None:
        if isinstance(loop.controller, PurePursuitController):
            loop.controller.settings = settings
    return swap


def _limits(config: CrawlerdConfig) -> Swap:
    limits = config.limits.resolve()

    def swap(loop: ControlLoop) -> None:
        loop.limiter.retune(limits)
    return swap


def _filter(config: CrawlerdConfig) -> Swap:
    tuning = FilterTuning.of(config.estimator.filter.resolve(), config.estimator.imu.resolve())

    def swap(loop: ControlLoop) -> None:
        if isinstance(loop.estimator, VirtualModelFilter):
            loop.estimator.retune(tuning)
    return swap


def _direct(config: CrawlerdConfig) -> Swap:
    gains = config.estimator.direct.resolve()

    def swap(loop: ControlLoop) -> None:
        if isinstance(loop.estimator, DirectStateEstimator):
            loop.estimator.gains = gains
    return swap


def _within_drive_guard(started: CrawlerdConfig, new: CrawlerdConfig) -> str | None:
    """The drives' own setpoint clamp (drivers/canopen/drives.py) is set from max_speed_mps at
    start: above it a raised limit would be clamped there, silently."""
    guard, wanted = started.limits.max_speed_mps, new.limits.max_speed_mps
    if wanted <= guard:
        return None
    return (f"limits.max_speed_mps {wanted!r} is above {guard!r}, the drives' own setpoint "
            "clamp set at start: lower it live, raise it with a restart")


_START_ONLY = "a prior of the start pose: spent once the filter runs"

RULES: list[Rule] = [
    Rule("vehicle", "the geometry bounds the estimator's model (§4.3 limits) and is the "
         "conventional and pure-pursuit controllers' ideal model, both built at start"),
    Rule("loop", "the period is the ticker's, the limiter's per-cycle step and the filter's "
         "time base, all built at start"),
    # loop.realtime_priority and loop.lock_memory (on main since this branch began):
    Rule("loop.realtime_priority", "the loop thread's scheduling is set once, as it starts"),
    Rule("loop.lock_memory", "the memory is locked once, at start"),
    Rule("controller.kind", "another controller mid-track would jump the command: stop, "
         "then start with it"),
    Rule("controller.gains", "eq. 15's gains: the law reads them every cycle", _gains),
    Rule("controller.pure_pursuit", "the pure-pursuit lookahead and along-track gain: read "
         "every cycle", _pure_pursuit),
    Rule("controller.fixed_icr", "the fixed-icr baseline's model, identified offline, is "
         "part of the controller built at start"),
    Rule("controller.filter_cutoff_hz", "the direct method's low-pass is built for its "
         "cut-off at start (crawlerd evaluate)"),
    Rule("controller.hold_min_omega_radps", "the direct method's hold threshold, built into "
         "its observer at start (crawlerd evaluate)"),
    Rule("controller.hold_min_curvature_per_m", "the direct method's hold threshold, built "
         "into its observer at start (crawlerd evaluate)"),
    Rule("limits", "the limiter's saturation and per-cycle step", _limits, _within_drive_guard),
    Rule("can", "the bus is opened at start"),
    Rule("drives", "node ids, units, heartbeats and ramps are set up in the drives over SDO "
         "at bring-up"),
    Rule("mavlink", "the sensor link is opened, and its local frame anchored, at start"),
    Rule("trajectory", "the vehicle is partway along the loaded trajectory: another would "
         "jump the desired pose"),
    Rule("estimator.kind", "another estimator would start from scratch mid-track"),
    Rule("estimator.filter", "the EKF's noise densities, gates and parameter variance caps",
         _filter),
    Rule("estimator.filter.history_s", "it sizes the filter's history buffers at start"),
    Rule("estimator.filter.initial_position_sigma_m", _START_ONLY),
    Rule("estimator.filter.initial_heading_sigma_rad", _START_ONLY),
    Rule("estimator.imu", "the gyro's noise and bias figures the EKF assumes", _filter),
    Rule("estimator.direct", "the direct method's per-fix gains", _direct),
    Rule("telemetry", "the log files and the writer's buffer are set up at start, the CAN "
         "log's listener attached to the bus then"),
    Rule("safety", "the fault detectors are armed with their deadlines and windows at start "
         "(and checked against the loop period): a deadline changed under a running detector "
         "could miss a fault or invent one"),
]

UNDECLARED = "not declared live (daemon/reload/rules.py RULES)"


def rule_for(key: str, rules: list[Rule] | None = None) -> Rule:
    """The longest rule prefix covering `key`; a locked rule when none does."""
    matches = [r for r in (RULES if rules is None else rules) if r.covers(key)]
    return max(matches, key=lambda r: len(r.prefix)) if matches else Rule(key, UNDECLARED)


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
                rules: list[Rule] | None = None) -> Plan | Refused:
    """Refused when a changed key is locked or a live key leaves its start-time bound;
    otherwise the plan. `started`: the config the daemon started with (default: running)."""
    found = changes(running, new)
    by_rule = [(c, rule_for(c.key, rules)) for c in found]
    locked = tuple(f"{c.key} {c.old!r} → {c.new!r} is locked: {r.reason}; restart crawlerd "
                   "to change it" for c, r in by_rule if not r.live)
    live = list(dict.fromkeys(r for _, r in by_rule if r.live))
    bounds = tuple(reason for r in live if r.check is not None
                   if (reason := r.check(started or running, new)) is not None)
    if locked or bounds:
        return Refused(locked + bounds)
    prepares = dict.fromkeys(r.prepare for r in live if r.prepare is not None)
    return Plan(found, tuple(prepare(new) for prepare in prepares))
