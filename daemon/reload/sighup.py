"""SIGHUP → re-read the config file, validate and plan it off the loop's interpreter, hand the
plan to the loop, which applies it at the next cycle boundary (daemon/reload/rules.py decides
what may change).

Three parties:
- a child process (daemon/reload/checker.py) reads, validates and plans the file against
  the settings running, on request: the YAML parse, pydantic and the diff run there, never
  holding this process's GIL, which the loop needs every period. It runs at low priority
  (its module doc), so on a busy machine it does not take CPU from the loop either;
- the reload thread of this process waits for SIGHUP, asks the child, and loads its
  answer (a pickle of the plan, ~25 µs) just after a cycle ended
  (TuningSlot.wait_for_boundary), while the loop sleeps; it offers the plan in the
  single-slot TuningSlot, and once the loop took it, tells the child that its settings run
  and writes the log lines;
- the loop thread calls `TuningSlot.apply` between cycles: a check of an empty deque, or the
  plan's retunes, O(1). The log line (one per reload, every changed key old → new) comes
  from the reload thread, once the loop has taken the plan.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from daemon.config.schema import CrawlerdConfig
from daemon.reload.checker import ConfigChecker
from daemon.reload.rules import Plan, Refused

if TYPE_CHECKING:
    from daemon.runtime.loop import ControlLoop

log = logging.getLogger("crawlerd")


@dataclass(eq=False)
class Pending:
    """A plan offered to the loop; `done` is set, and `applied_s` given, when it applied."""

    plan: Plan
    done: threading.Event = field(default_factory=threading.Event)
    applied_s: float | None = None


class TuningSlot:
    """The single-slot handoff from the reload thread to the loop; a newer offer replaces
    one not yet taken. deque(maxlen=1): append and popleft are atomic in CPython, so the
    loop takes no lock, and whoever pops a plan owns it (the loop, or a withdrawing thread).
    """

    def __init__(self) -> None:
        self._slot: deque[Pending] = deque(maxlen=1)
        self.applied = 0
        self.apply_cpu_max_us = 0.0  # the loop thread's CPU time in one plan's swaps, at most
        self.boundary = threading.Event()
        self.boundary_wanted = False

    def wait_for_boundary(self, timeout_s: float) -> None:
        """Return just after the loop ended a cycle (or after timeout_s, if it does not run):
        work that needs the GIL, started then, runs while the loop sleeps to its next
        deadline instead of taking the GIL from it mid-cycle."""
        self.boundary.clear()
        self.boundary_wanted = True
        self.boundary.wait(timeout_s)
        self.boundary_wanted = False

    def offer(self, pending: Pending) -> None:
        self._slot.append(pending)

    def withdraw(self) -> Pending | None:
        try:
            return self._slot.popleft()
        except IndexError:
            return None

    def apply(self, loop: ControlLoop, now_s: float) -> None:
        """Loop thread, between two cycles: the offered plan's retunes, if one waits."""
        if self.boundary_wanted:
            self.boundary_wanted = False
            self.boundary.set()
        if not self._slot:
            return
        pending = self.withdraw()
        if pending is None:
            return
        cpu = time.thread_time()
        pending.plan.apply(loop)
        self.apply_cpu_max_us = max(self.apply_cpu_max_us, (time.thread_time() - cpu) * 1e6)
        pending.applied_s = now_s
        self.applied += 1
        pending.done.set()


class Reloader:
    """Re-reads `path` on `request()` (SIGHUP's handler: it only sets an event).

    `started`: the config the daemon started from, as the file gave it (the demo changes
    the bus and the UDP port of the one it runs, not of this one). The plan is applied
    through `slot` by the loop (Daemon.run); until the loop runs, it waits there.
    """

    def __init__(self, path: Path, started: CrawlerdConfig, slot: TuningSlot) -> None:
        self.path = path
        self.slot = slot
        self.checker = ConfigChecker(started.model_dump_json(),
                                     idle_only=started.loop.realtime_priority == 0)
        self.accepted = self.refused = self.unchanged = 0
        self.last_applied_s: float | None = None
        # (answer from the checker, applied by the loop, logged) of the last accepted
        # reload, on time.monotonic: when this process worked on it (tests/reload_load.py)
        self.last_times: tuple[float, float, float] | None = None
        self._wake = threading.Event()
        self._done = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._serve, name="crawlerd-reload",
                                        daemon=True)

    def start(self) -> None:
        self.checker.start()
        self._thread.start()

    def request(self) -> None:
        """Signal-handler safe: wakes the reload thread, nothing more. Requests that come
        while a reload is under way make one more reload."""
        self._wake.set()

    @property
    def running(self) -> CrawlerdConfig:
        """The settings running (validated on each call: for tests and tools; the reload
        path keeps them as the checker's JSON text)."""
        return CrawlerdConfig.model_validate_json(self.checker.running)

    @property
    def completed(self) -> int:
        return self.accepted + self.refused + self.unchanged

    def wait_completed(self, count: int, timeout_s: float) -> bool:
        """Until `completed` reaches `count` (tests, the demo's drivers)."""
        with self._done:
            return self._done.wait_for(lambda: self.completed >= count, timeout_s)

    def reload(self) -> Plan | Refused:
        """One reload: load, plan, offer, wait for the loop to apply, log."""
        def boundary() -> None:
            self.slot.wait_for_boundary(0.05)

        boundary()
        outcome = self.checker.plan(self.path, pace=boundary)
        answered = time.monotonic()
        if isinstance(outcome, Refused):
            for line in outcome.lines():
                log.warning("%s", line)
            self._count("refused")
            return outcome
        if not outcome.changes:
            log.info("reload: %s unchanged", self.path)
            self._count("unchanged")
            return outcome
        pending = Pending(outcome)
        self.slot.offer(pending)
        while not pending.done.wait(0.5):
            if self._closed and self.slot.withdraw() is pending:
                return Refused(("stopped before the loop took the new settings",))
        self.checker.commit()
        self.last_applied_s = pending.applied_s
        log.info("%s", outcome.line())
        self.last_times = (answered, pending.applied_s or answered, time.monotonic())
        self._count("accepted")
        return outcome

    def _count(self, name: str) -> None:
        with self._done:
            setattr(self, name, getattr(self, name) + 1)
            self._done.notify_all()

    def _serve(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            if self._closed:
                return
            self.reload()

    def close(self) -> None:
        self._closed = True
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)
        self.checker.close()
