"""Pace the simulated vehicle in real time: a fixed-rate loop calling `step(now)`.

It may share the interpreter with the daemon (the in-process demo), so it never spins while
it waits: the whole wait is one time.sleep, which releases the GIL. Its cost is lateness (the
kernel wakes a sleeper tens of µs late, more on a busy machine), which the returned
LoopStats measure: `jitter` holds how late each cycle started, `compute` how long its step
took, `deadline_misses` the cycles skipped because a step started a period or more late.
Lateness does not change the physics: each step advances the plant to the clock's reading.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol

from daemon.runtime.stats import LoopStats
from daemon.runtime.ticker import first_deadline

HALF_PERIOD = 0.5


class Steppable(Protocol):
    def step(self, now_s: float) -> None: ...


def run_realtime(vehicle: Steppable, stop_event: threading.Event, rate_hz: float = 1000.0,
                 clock: Callable[[], float] = time.monotonic, *,
                 stats: LoopStats | None = None,
                 sleep: Callable[[float], None] = time.sleep,
                 phase: float = HALF_PERIOD) -> LoopStats:
    """Call vehicle.step(clock()) every 1/rate_hz s on absolute deadlines until stop_event
    is set; returns the timing statistics (also filled in place when `stats` is given, so
    another thread can read them while this runs).

    Deadlines are at (k + phase)/rate_hz on the clock: half a period after the daemon's
    (daemon.runtime.ticker, phase 0), so in one interpreter the vehicle steps while the daemon's
    loop sleeps, and the drives' feedback is on the bus half a period before the daemon
    reads it."""
    if not rate_hz > 0:
        raise ValueError("rate_hz must be > 0")
    period_s = 1.0 / rate_hz
    stats = stats if stats is not None else LoopStats(period_s)
    deadline = first_deadline(clock(), period_s, phase * period_s)
    while not stop_event.is_set():
        while (remaining := deadline - clock()) > 0:  # sleeps again if woken early: no spin
            sleep(remaining)
        now = clock()
        late = now - deadline
        missed = int(late // period_s)  # as daemon.runtime.ticker: overrun deadlines are skipped
        deadline += (missed + 1) * period_s
        vehicle.step(now)
        stats.record_cycle(late, clock() - now, missed)
    return stats
