"""python-can's `virtual` bus without its per-frame deep copy, for the in-process demo.

python-can's VirtualBus.send deep-copies every frame once for each other handle on the
channel (copy.deepcopy of a Message: ~14 µs here) and each handle receives through a
queue.Queue (a lock and a condition per put and per get, ~3 µs even when empty). In the
in-process demo that is 6 copies per millisecond, paid on the sender's thread: the daemon's
loop pays for the RPDO1s, SYNC and heartbeat it sends to the simulated vehicle, and the
vehicle for its TPDOs, both under the one GIL.

InProcessBus is a VirtualBus (a real python-can BusABC on the same channel registry, so a
plain `virtual` handle on its channel — the CAN log, a bus monitor, a test's listener —
still sends to it and hears it) that differs in two places: a frame is copied with the
Message constructor (its fields and a new bytearray: every receiver still gets a frame of
its own, as from VirtualBus, for ~1 µs), and its receive queue is a queue.SimpleQueue (C,
no Python-level lock). recv() without filters takes the frame straight off that queue,
skipping BusABC.recv's filter loop and its level-9 "Received" log call; with filters set it
is BusABC.recv as usual.
"""

from __future__ import annotations

import queue
import time
from typing import Any

import can
from can.interfaces.virtual import VirtualBus, channels_lock


class InProcessBus(VirtualBus):
    """A VirtualBus handle that copies frames cheaply (see the module doc)."""

    def __init__(self, channel: Any = "channel-0", receive_own_messages: bool = False,
                 rx_queue_size: int = 0, preserve_timestamps: bool = False,
                 **kwargs: Any) -> None:
        if rx_queue_size:
            raise ValueError("InProcessBus has no bounded receive queue (rx_queue_size=0)")
        super().__init__(channel=channel, receive_own_messages=receive_own_messages,
                         preserve_timestamps=preserve_timestamps, **kwargs)
        fast: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        with channels_lock:  # swap the queue VirtualBus registered for the C one, in place
            slot = next(i for i, q in enumerate(self.channel) if q is self.queue)
            self.channel[slot] = fast  # type: ignore[call-overload]
            self.queue = fast  # type: ignore[assignment]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """As VirtualBus.send, one frame per receiving handle, built by the constructor."""
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        own, echo, channel = self.queue, self.receive_own_messages, self.channel_id
        data = msg.data
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is own and not echo:
                continue
            copy = can.Message(timestamp, msg.arbitration_id, msg.is_extended_id,
                               msg.is_remote_frame, msg.is_error_frame, channel, msg.dlc,
                               bytearray(data), msg.is_fd, bus_queue is not own,
                               msg.bitrate_switch, msg.error_state_indicator)
            try:
                bus_queue.put(copy, True, timeout)
            except queue.Full:  # a plain VirtualBus handle with a bounded queue
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_if_open()
        try:
            return self.queue.get(timeout is None or timeout > 0, timeout), False
        except queue.Empty:
            return None, False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self._filters is not None:
            return super().recv(timeout)
        return self._recv_internal(timeout)[0]
