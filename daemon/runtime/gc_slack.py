"""Python's cyclic garbage collector run in the loop's slack, never inside a cycle.

CPython collects when allocations pass a threshold, in whatever code allocates: inside a
cycle's work, or in the in-process simulated vehicle's thread while the loop waits for the
GIL. Measured in `crawlerd demo` (20 s): 438 young collections (p50 63 µs, p99 305 µs) and
39 middle ones (p50 0.58 ms, p99 1.7 ms), landing in random cycles: the long cycles and the
deadline misses. Here the automatic collector is off while the loop runs; after each cycle's
work, once CPython would have collected (its own thresholds), the loop collects the same
generation itself, in the time left before the next deadline. The full collection (the
oldest generation) runs at most every FULL_EVERY_S: what the loop keeps for a while (its
history buffers) is promoted there. (The start-up's objects are out of its sight: the
daemon freezes them before bring-up, Daemon.bring_up.)
"""

from __future__ import annotations

import gc
from types import TracebackType

FULL_EVERY_S = 60.0
"""Cyclic garbage that outlived two younger collections waits this long at most. A full
collection scans everything the run created and kept; once a minute it costs ≤ 1 cycle in
60,000."""


class SlackCollector:
    """`with SlackCollector(now) as gc_slack:` around the loop; `gc_slack.after_cycle(now)`
    once per cycle, after its work. Leaving the block turns the automatic collector back on
    if it was on."""

    def __init__(self, now_s: float) -> None:
        self.thresholds = gc.get_threshold()
        self.collections = [0, 0, 0]
        self._last_full_s = now_s
        self._was_enabled = gc.isenabled()

    def __enter__(self) -> SlackCollector:
        gc.disable()
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._was_enabled:
            gc.enable()

    def after_cycle(self, now_s: float) -> None:
        """Collect the generation CPython's thresholds call for, if any (counts from
        gc.get_count(): allocations, then collections of the next younger generation)."""
        young, middle, old = gc.get_count()
        t0, t1, t2 = self.thresholds
        if t0 == 0 or young < t0:  # a threshold of 0 turns collection off (gc.set_threshold)
            return
        generation = 1 if middle >= t1 else 0
        if generation and old >= t2 and now_s - self._last_full_s >= FULL_EVERY_S:
            generation = 2
            self._last_full_s = now_s
        gc.collect(generation)
        self.collections[generation] += 1
