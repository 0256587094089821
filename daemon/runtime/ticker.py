"""Fixed-rate scheduling on absolute deadlines, with an injected clock and sleep.

Deadlines are k·period + phase on the clock, so the rate does not drift with the work's
length, and two loops of one process (the in-process demo: daemon and simulated vehicle)
can be put half a period apart so that neither waits for the other's hold on the GIL.
A cycle that starts after its successor's deadline is late by more than a period: the
deadlines it overran are skipped and counted as misses rather than run back to back.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

#: Sleep until this close to the deadline, then spin: the kernel's sleep overshoots by tens of
#: µs, which would be all of the jitter budget. The spin yields (sleep(0)) on every turn, so it
#: releases the GIL to another thread of the process (the in-process simulated vehicle).
SPIN_S = 150e-6


def first_deadline(now_s: float, period_s: float, phase_s: float = 0.0) -> float:
    """The first instant k·period + phase after now (at least a tenth of a period ahead)."""
    k = math.floor((now_s - phase_s) / period_s) + 1
    deadline = k * period_s + phase_s
    return deadline if deadline - now_s >= 0.1 * period_s else deadline + period_s


class Ticker:
    def __init__(self, period_s: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, spin_s: float = SPIN_S,
                 phase_s: float = 0.0) -> None:
        self.period_s = period_s
        self.clock = clock
        self.sleep = sleep
        self.spin_s = spin_s
        self.next_s = first_deadline(clock(), period_s, phase_s)

    def wait(self) -> tuple[float, float, int]:
        """Block until the next deadline. Returns (now, lateness, deadlines missed)."""
        deadline = self.next_s
        remaining = deadline - self.clock()
        if remaining > self.spin_s:
            self.sleep(remaining - self.spin_s)
        now = self.clock()
        while now < deadline:
            self.sleep(0)
            now = self.clock()
        late = now - deadline
        missed = int(late // self.period_s)
        self.next_s = deadline + (missed + 1) * self.period_s
        return now, late, missed
