"""One bus handle for several emulated nodes, so that they all see a frame in the same step.

On a real bus every node receives a frame at the same instant; a CiA 402 drive latches its
encoder at SYNC, so the two tracks' TPDO1 answers to one SYNC are samples of one instant.
Emulated drives that each read their own handle (sim/hardware/drive_emulator.py) see a SYNC at the
moment their process() reads it. SimulatedVehicle serves its drives one after the other,
so a SYNC that arrives between the left drive's read and the right drive's is answered by
the right drive in this step and by the left one in the next, with belt positions one
simulator step apart: the daemon then sees the tracks' position difference jump by
speed × step (2 mm at 0.4 m/s and a 200 Hz simulator), and its yaw-rate innovations with it.

split_bus(bus, n) gives n views of one handle. The first view reads the handle: whenever its
queue is empty it drains what the handle holds into every view's queue; the others only
read their queue. Served first to last in each step, as SimulatedVehicle serves its drives,
all views get the same frames in the same step. Sends go to the handle as they are.
"""

from __future__ import annotations

from collections import deque

import can


class SharedBusView(can.BusABC):
    """One node's view of a shared handle (see the module doc)."""

    def __init__(self, bus: can.BusABC, peers: list[SharedBusView], reads: bool) -> None:
        super().__init__(channel=bus.channel_info)
        self._bus = bus
        self._peers = peers
        self._reads = reads
        self._queue: deque[can.Message] = deque()
        self.channel_info = bus.channel_info

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._reads and not self._queue:
            self._pump()
        return (self._queue.popleft() if self._queue else None), False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Never blocks (the views are read by process() at recv(0.0)); without filters,
        straight off the queue, skipping BusABC.recv's filter loop and its log call."""
        if self._filters is not None:
            return super().recv(timeout)
        if self._reads and not self._queue:
            self._pump()
        return self._queue.popleft() if self._queue else None

    def _pump(self) -> None:
        while (msg := self._bus.recv(0.0)) is not None:
            for peer in self._peers:
                peer._queue.append(msg)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._bus.send(msg, timeout)


def split_bus(bus: can.BusABC, n: int) -> tuple[SharedBusView, ...]:
    """n views of `bus`; the first reads it. Shut the views down, then `bus` itself."""
    if n < 1:
        raise ValueError("need at least one view")
    peers: list[SharedBusView] = []
    peers.extend(SharedBusView(bus, peers, reads=i == 0) for i in range(n))
    return tuple(peers)
