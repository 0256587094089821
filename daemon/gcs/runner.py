"""The GCS link's thread: polls the link every `period_s` with a fresh snapshot of the loop.

The link's work (a PARAM_SET's validation and plan, 0.6-1.2 ms; a mission item's checks) is
too long for a 1 ms cycle, so it runs here, never on the loop thread. Each poll starts just
after a cycle ended (`Boundary`, as the reload thread does with its TuningSlot), so its
Python (70-150 µs a poll with telemetry at 10 Hz) runs while the loop sleeps instead of
taking the GIL from it mid-cycle.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from daemon.gcs.link import GcsLink
from daemon.gcs.observe import LoopView, Observer
from daemon.gcs.pilot import Pilot

View = Callable[[], LoopView]


class Boundary:
    """The loop's cycle ends, as the GCS thread waits for them: `notify()` on the loop thread
    costs an attribute test unless a wait is pending; `wait(timeout_s)` returns just after a
    cycle ended (or after the timeout when the loop does not run)."""

    def __init__(self) -> None:
        self.wanted = False
        self._event = threading.Event()

    def notify(self) -> None:
        if self.wanted:
            self.wanted = False
            self._event.set()

    def wait(self, timeout_s: float) -> None:
        self._event.clear()
        self.wanted = True
        self._event.wait(timeout_s)
        self.wanted = False


class GcsRunner:
    def __init__(self, link: GcsLink, view: View, clock: Callable[[], float],
                 period_s: float = 0.01, boundary: Boundary | None = None,
                 pilot: Pilot | None = None) -> None:
        """`pilot`: the loop obeys the ground station (gcs.autostart false): after each poll
        it orders what the link's vehicle was asked for (daemon/gcs/pilot.py)."""
        self.link = link
        self.pilot = pilot
        self.pilot_errors = 0
        self.observer = Observer(clock())
        self._view = view
        self._clock = clock
        self._period_s = period_s
        self._boundary = boundary
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="crawlerd-gcs", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _serve(self) -> None:
        """Every `period_s`; at the next cycle's end instead while messages keep coming (a
        mission upload is one round trip per item: 1,000 items took 10 s at 10 ms)."""
        pause = self._period_s
        while not self._stop.wait(pause):
            if self._boundary is not None:
                self._boundary.wait(self._period_s)
            now = self._clock()
            view = self._view()
            snap = self.observer.snapshot(now, view)
            busy = self.link.poll(snap)
            if self.pilot is not None:
                try:
                    self.pilot.step(view, snap)
                except Exception:  # a planning bug must not end the link: counted, stopped
                    self.pilot_errors += 1
                    self.pilot.abandon()
            pause = 0.0 if busy and self._boundary is not None else self._period_s

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)
        self.link.close()
