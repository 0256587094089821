"""The machine's timing floor: the loop's own Ticker alone, at the loop's rate and priority.

Absolute jitter and miss figures move from machine to machine and with what else runs; the
same ticker with no work (or with a fixed busy work as long as the loop's median cycle), in
the same process set-up and minutes apart, shows what the platform gives any loop. A loop
figure divided by its floor says whether the machine or crawlerd is the limit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from daemon.runtime.scheduling import realtime
from daemon.runtime.stats import Histogram
from daemon.runtime.ticker import Ticker


@dataclass(frozen=True, slots=True)
class Floor:
    """The ticker alone for `cycles` periods: start lateness p99 and missed deadlines."""

    work_us: float
    cycles: int
    jitter_p99_us: float
    misses: int

    @property
    def miss_ratio(self) -> float:
        """Missed deadlines per cycle run, as the loop's deadline_misses / cycles."""
        return self.misses / max(1, self.cycles)

    def beside(self, loop_jitter_p99_us: float, loop_miss_ratio: float, key: str
               ) -> dict[str, float]:
        """`key`_floor_jitter_p99_us, _jitter_ratio, _floor_miss_ratio, _miss_excess."""
        return {f"{key}_floor_jitter_p99_us": self.jitter_p99_us,
                f"{key}_jitter_ratio": round(loop_jitter_p99_us / max(self.jitter_p99_us, 1.0),
                                             3),
                f"{key}_floor_miss_ratio": round(self.miss_ratio, 6),
                f"{key}_miss_excess": round(loop_miss_ratio - self.miss_ratio, 6)}


def busy(work_s: float, clock: Callable[[], float] = time.perf_counter) -> None:
    """Hold the CPU (and the GIL) for `work_s`, as a cycle's work would."""
    end = clock() + work_s
    while clock() < end:
        pass


def measure_floor(period_s: float, duration_s: float, priority: int = 0,
                  work_us: float = 0.0) -> Floor:
    """Run the Ticker for `duration_s` at `period_s`, each cycle busy for `work_us`, at the
    loop thread's SCHED_FIFO `priority` (0: normal), from the calling thread."""
    jitter = Histogram()
    cycles = misses = 0
    with realtime(priority, lock_memory=False):
        ticker = Ticker(period_s)
        end = time.monotonic() + duration_s
        while True:
            now, late, missed = ticker.wait()
            if now >= end:
                break
            jitter.add(late * 1e6)
            cycles += 1
            misses += missed
            if work_us:
                busy(work_us * 1e-6)
    return Floor(work_us, cycles, jitter.percentile(0.99), misses)
