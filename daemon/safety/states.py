"""The safety supervisor: the daemon's explicit state machine (README "Safety supervisor").

    INIT ──ready──▶ READY ──start / drives re-enabled──▶ TRACKING ◀──cleared──▶ DEGRADED
                      ▲                                   │  stop fault or stop request │
                      │ faults cleared for hold_s         ▼                             ▼
                    FAULT ◀──────────── tracks at zero ── STOPPING ◀── degraded too long

Pure: `update(t, detections, at_zero, drives_enabled)` is given the time and what the
detectors found, returns the state; the loop turns the state into setpoints and drive
commands. Every transition is logged on one line with its cause and kept in a bounded list
of `Transition`s (tests, the fault matrix, telemetry).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

from daemon.safety.detectors import (
    DRIVE_STATE,
    Detection,
    Fault,
    Reaction,
    SafetySettings,
    reaction,
)

log = logging.getLogger("crawlerd.supervisor")


class State(StrEnum):
    INIT = "init"
    READY = "ready"
    TRACKING = "tracking"
    DEGRADED = "degraded"
    STOPPING = "stopping"
    FAULT = "fault"


MOVING = frozenset({State.TRACKING, State.DEGRADED})
ENGAGED = frozenset({State.TRACKING, State.DEGRADED, State.STOPPING})
"""States in which the drives are meant to be enabled and following setpoints."""


@dataclass(frozen=True, slots=True)
class Transition:
    t_s: float
    source: State
    target: State
    cause: str
    faults: tuple[Fault, ...] = ()


class Supervisor:
    """INIT → READY → TRACKING ⇄ DEGRADED → STOPPING → FAULT (→ READY → TRACKING)."""

    def __init__(self, settings: SafetySettings, max_events: int = 256) -> None:
        self.s = settings
        self.state = State.INIT
        self.events: deque[Transition] = deque(maxlen=max_events)
        self.latched: set[Fault] = set()  # faults seen since the last recovery
        self.stop_requested = False
        self.recoveries = 0
        self._degraded_since = 0.0
        self._clear_since: float | None = None
        self._ready_since = 0.0

    # ---- what the shell tells it ---------------------------------------------------------

    def ready(self, t: float, cause: str = "drives enabled, sensors live") -> None:
        if self.state is State.INIT:
            self._go(t, State.READY, cause)

    def start(self, t: float) -> None:
        if self.state is State.READY:
            self._go(t, State.TRACKING, "tracking started")

    def request_stop(self, t: float, cause: str) -> None:
        """An orderly end (SIGTERM, trajectory end): stop, and stay stopped."""
        self.stop_requested = True
        if self.state in MOVING or self.state is State.READY:
            self._go(t, State.STOPPING, cause)

    @property
    def recoverable(self) -> bool:
        return not self.stop_requested and self.could_recover

    @property
    def could_recover(self) -> bool:
        """The faults since the last recovery allow another, a stop request aside."""
        return (self.recoveries < self.s.max_recoveries
                and all(self.s.recoverable(f) for f in self.latched))

    # ---- once per cycle ------------------------------------------------------------------

    def update(self, t: float, found: Sequence[Detection], at_zero: bool,
               drives_enabled: bool) -> State:
        """One cycle. A fault first seen while the state does not change (already stopping,
        stopped or degraded) is recorded too, as an event from the state to itself."""
        if not found:  # the usual cycle: no new fault to record, only the state's own step
            self._step(t, found, at_zero, drives_enabled)
            return self.state
        new = [d for d in found if d.fault not in self.latched
               and not (self.state is State.READY and d.fault in DRIVE_STATE)]
        events = len(self.events), self.events[-1] if self.events else None
        self._step(t, found, at_zero, drives_enabled)
        if new and (len(self.events), self.events[-1] if self.events else None) == events:
            self.latched.update(d.fault for d in new)
            self._go(t, self.state, "also: " + _cause(new), new)
        return self.state

    def _step(self, t: float, found: Sequence[Detection], at_zero: bool,
              drives_enabled: bool) -> None:
        state = self.state
        if state in MOVING:
            self._moving(t, found)
        elif state is State.STOPPING:
            self.latched.update(d.fault for d in found)
            if at_zero and not self.stop_requested:
                self._go(t, State.FAULT, "tracks at zero; drives quick-stopped")
                self._clear_since = None
        elif state is State.FAULT:
            self._fault(t, found)
        elif state is State.READY and self.recoveries:
            self._recovering(t, found, drives_enabled)

    def _moving(self, t: float, found: Sequence[Detection]) -> None:
        stops = [d for d in found if reaction(d.fault) is Reaction.STOP]
        degrades = [d for d in found if reaction(d.fault) is Reaction.DEGRADE]
        self.latched.update(d.fault for d in found)
        if stops:
            self._go(t, State.STOPPING, _cause(stops), stops)
        elif degrades and self.state is State.TRACKING:
            self._degraded_since = t
            self._go(t, State.DEGRADED, _cause(degrades), degrades)
        elif degrades and t - self._degraded_since > self.s.degraded_max_s:
            self._go(t, State.STOPPING, f"degraded for more than {self.s.degraded_max_s} s: "
                     + _cause(degrades), degrades)
        elif not degrades and self.state is State.DEGRADED:
            self._go(t, State.TRACKING, "cleared: " + ", ".join(
                sorted(f.value for f in self.latched)))
            self.latched.clear()

    def _fault(self, t: float, found: Sequence[Detection]) -> None:
        self.latched.update(d.fault for d in found)
        waiting = [d for d in found if d.fault not in DRIVE_STATE]
        if waiting:
            self._clear_since = None
            return
        if self._clear_since is None:
            self._clear_since = t
        if self.recoverable and t - self._clear_since >= self.s.recovery_hold_s:
            self.recoveries += 1
            self._ready_since = t
            self._go(t, State.READY, "faults cleared for "
                     f"{self.s.recovery_hold_s} s: " + ", ".join(
                         sorted(f.value for f in self.latched)) + "; re-enabling drives")

    def _recovering(self, t: float, found: Sequence[Detection], enabled: bool) -> None:
        waiting = [d for d in found if d.fault not in DRIVE_STATE]
        if waiting:
            self.latched.update(d.fault for d in waiting)
            self._clear_since = None
            self._go(t, State.FAULT, "during re-enable: " + _cause(waiting), waiting)
        elif enabled:
            self.latched.clear()
            self._go(t, State.TRACKING, "drives re-enabled; tracking resumed")
        elif t - self._ready_since > self.s.recovery_timeout_s:
            self._clear_since = None
            self._go(t, State.FAULT, f"drives not re-enabled within "
                     f"{self.s.recovery_timeout_s} s")

    def _go(self, t: float, target: State, cause: str,
            found: Sequence[Detection] = ()) -> None:
        event = Transition(t, self.state, target, cause, tuple(d.fault for d in found))
        self.events.append(event)
        requested = target is State.STOPPING and self.stop_requested and not found
        level = logging.WARNING if target in (State.STOPPING, State.FAULT, State.DEGRADED) \
            and not requested else logging.INFO  # an asked-for stop is no warning
        log.log(level, "state %s -> %s at %.3f s: %s", self.state, target, t, cause)
        self.state = target


def _cause(found: Sequence[Detection]) -> str:
    return "; ".join(f"{d.fault.value} ({d.detail})" for d in found)
