"""A python-can bus handle with fault levers, for fault injection on either side of the bus.

Wraps a real bus (the `virtual` one in tests): frames still go through python-can, only the
levers decide whether they leave. `failing`: every send raises can.CanOperationError, as
python-can does when the interface is down or bus-off (ENOBUFS / ENETDOWN on SocketCAN).
`dead`: every send is dropped silently, as from a process that was killed. `blocked`: the
identifiers that are dropped (a node that stopped its TPDOs or its heartbeat).
"""

from __future__ import annotations

import can


class FaultBus:
    """Forwards everything to `bus`; `send` obeys the levers."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.failing = False
        self.dead = False
        self.blocked: set[int] = set()
        self.dropped = 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.failing:
            raise can.CanOperationError("injected: transmit failed (bus-off)")
        if self.dead or msg.arbitration_id in self.blocked:
            self.dropped += 1
            return
        self.bus.send(msg, timeout)

    def send_error_frame(self) -> None:
        """An error frame on the bus, as a controller reports a bit or stuff error."""
        self.bus.send(can.Message(is_error_frame=True, arbitration_id=0, data=b""))

    def __getattr__(self, name: str) -> object:
        return getattr(self.bus, name)

    def __iter__(self):
        return iter(self.bus)
