"""What a ground station has the loop do (`gcs.autostart: false`), handed to the loop thread
at a cycle boundary.

The GCS thread turns a mode, a mission or a target into an `Order` (planning its path takes
up to tens of ms for hundreds of waypoints: that runs there, never on the loop thread) and
offers it in the single-slot `OrderSlot`; the loop takes it between two cycles in O(1):
a check of an empty deque, or a few attribute stores. A newer offer replaces one the loop
has not taken yet, as a reload's plan does (daemon/reload/sighup.py TuningSlot).

An order with a trajectory is followed from its start; after its end the vehicle is held
at rest at its last point (a path's `at` stays there). An order without one stops: the
tracks ramp to zero at safety.stop_decel_mps2 (the supervisor's own stop, `ramp_down`) and
stay at zero with the drives enabled. The supervisor keeps the last word either way: it
runs as without a GCS, and only while it lets the vehicle move is an order followed.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Protocol

from daemon.core.path import PathTrajectory

CATCH_UP_MAX_S = 0.2
"""A plan starts at the pose of the cycle it was made from; the loop takes it a few cycles
later, so its clock starts that much in, up to this."""


@dataclass(frozen=True, slots=True, eq=False)
class Order:
    """Follow `trajectory` from its start (None: stop and stay at zero). `planned_at_s`: the
    loop time of the pose it was planned from."""

    trajectory: PathTrajectory | None
    planned_at_s: float
    serial: int


class Follower(Protocol):
    """The loop as an order sees it (daemon/runtime/loop.py ControlLoop.follow)."""

    def follow(self, order: Order, elapsed_s: float) -> None: ...


class OrderSlot:
    """The single-slot handoff GCS thread → loop thread: deque(maxlen=1), whose append and
    popleft are atomic in CPython, so neither side takes a lock."""

    def __init__(self) -> None:
        self._slot: deque[Order] = deque(maxlen=1)
        self.applied = 0

    def offer(self, order: Order) -> None:
        self._slot.append(order)

    def apply(self, loop: Follower, now_s: float) -> None:
        """Loop thread, between two cycles: the waiting order, if any, becomes the loop's."""
        if not self._slot:
            return
        try:
            order = self._slot.popleft()
        except IndexError:
            return
        loop.follow(order, min(max(now_s - order.planned_at_s, 0.0), CATCH_UP_MAX_S))
        self.applied += 1
