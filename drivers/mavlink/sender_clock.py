"""Map a remote sender's timestamps onto our monotonic clock.

A flight controller stamps its messages on its own clock (time since its boot, or UNIX time).
For every message we know the sender time s and our arrival time a; a − s = offset + latency,
with latency ≥ 0 and jittery. The smallest a − s seen over a sliding window is the best
estimate of the offset (the message that was delayed least), so

    t_local = s + min_window(a − s)  ≤  a

never lies in the future of its arrival, and a GNSS fix stamped with its time of validity
keeps the receiver latency between that time and its arrival. The window (two half-window
buckets, O(1) per sample) lets the minimum follow clock drift between the two crystals.

A sender timestamp is rejected when it goes backwards on its stream, repeats, jumps ahead of
the clock model (a − s below the minimum by more than ``max_jump_s``), or arrives more than
``max_latency_s`` late. Clock faults that persist (a reboot restarts time_boot_ms at zero) end
in a resync: after ``resync_after`` consecutive backward or jump rejections, the model starts
over. During ``warmup_s`` after a (re)start no jump or latency check is made, because the first
samples may come from a backlog in the socket buffer and set too high a minimum.
Pure: no I/O, no clock of its own.
"""

from __future__ import annotations

import math
from collections.abc import Hashable


class Rejected(Exception):
    """An input rejected for ``reason``, the name of the counter it is tallied under."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


_CLOCK_FAULTS = frozenset({"time_backwards", "time_jump"})


class SenderClock:
    """One sender clock (one system, component and time base) mapped onto ours."""

    def __init__(self, window_s: float = 10.0, max_jump_s: float = 0.1,
                 max_latency_s: float = 1.0, warmup_s: float = 1.0,
                 resync_after: int = 20) -> None:
        self.window_s = window_s
        self.max_jump_s = max_jump_s
        self.max_latency_s = max_latency_s
        self.warmup_s = warmup_s
        self.resync_after = resync_after
        self.resyncs = 0
        self._reset()

    def _reset(self) -> None:
        self._cur_min = math.inf
        self._prev_min = math.inf
        self._bucket_start: float | None = None
        self._first_arrival: float | None = None
        self._last_sender: dict[Hashable, float] = {}
        self._fault_run = 0

    @property
    def offset_s(self) -> float | None:
        """Current estimate of (our clock − sender clock), or None before the first sample."""
        best = min(self._cur_min, self._prev_min)
        return None if best == math.inf else best

    def to_local(self, stream: Hashable, sender_s: float, arrival_s: float) -> float:
        """Our-clock time of a sender timestamp on ``stream``; raises Rejected if implausible."""
        try:
            self._check(stream, sender_s, arrival_s)
        except Rejected as rejection:
            if rejection.reason not in _CLOCK_FAULTS:
                raise
            self._fault_run += 1
            if self._fault_run < self.resync_after:
                raise
            self._reset()
            self.resyncs += 1
        self._fault_run = 0
        self._admit(stream, sender_s, arrival_s)
        return sender_s + min(self._cur_min, self._prev_min)

    def _check(self, stream: Hashable, sender_s: float, arrival_s: float) -> None:
        last = self._last_sender.get(stream)
        if last is not None:
            if sender_s == last:
                raise Rejected("time_repeated")
            if sender_s < last:
                raise Rejected("time_backwards")
        offset = self.offset_s
        if offset is None or arrival_s - self._first_arrival < self.warmup_s:
            return
        deviation = (arrival_s - sender_s) - offset
        if deviation < -self.max_jump_s:
            raise Rejected("time_jump")
        if deviation > self.max_latency_s:
            raise Rejected("stale")

    def _admit(self, stream: Hashable, sender_s: float, arrival_s: float) -> None:
        if self._bucket_start is None:
            self._bucket_start = self._first_arrival = arrival_s
        elif arrival_s - self._bucket_start >= self.window_s / 2:
            recent = arrival_s - self._bucket_start < self.window_s
            self._prev_min = self._cur_min if recent else math.inf
            self._cur_min = math.inf
            self._bucket_start = arrival_s
        self._cur_min = min(self._cur_min, arrival_s - sender_s)
        self._last_sender[stream] = sender_s
