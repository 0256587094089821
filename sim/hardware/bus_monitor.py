"""A listening bus node that measures the traffic the others make: load and the time from a
drive's feedback frame (TPDO1) to the daemon's next setpoint frame (RPDO1), on the wire."""

from __future__ import annotations

import can

from daemon.runtime.stats import Histogram
from drivers.can.load import frame_bits
from drivers.canopen.protocol import COB_RPDO1, COB_TPDO1, cob_id


class BusMonitor(can.Listener):
    """Feed it every frame (a can.Notifier on its own bus handle); frames carry the sender's
    send time as their timestamp (python-can virtual and SocketCAN both do)."""

    def __init__(self, node_ids: tuple[int, int]) -> None:
        self.tpdo1 = {cob_id(COB_TPDO1, n) for n in node_ids}
        self.rpdo1 = {cob_id(COB_RPDO1, n) for n in node_ids}
        self.bits = 0
        self.frames = 0
        self.first_s: float | None = None
        self.last_s = 0.0
        self.last_feedback_s: float | None = None
        self.latency = Histogram()

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        self.bits += frame_bits(msg.dlc)
        if self.first_s is None:
            self.first_s = msg.timestamp
        self.last_s = msg.timestamp
        if msg.arbitration_id in self.tpdo1:
            self.last_feedback_s = msg.timestamp
        elif msg.arbitration_id in self.rpdo1 and self.last_feedback_s is not None:
            self.latency.add((msg.timestamp - self.last_feedback_s) * 1e6)
            self.last_feedback_s = None

    def summary(self, bitrate: int) -> dict[str, float]:
        span = self.last_s - (self.first_s or self.last_s)
        return {
            "can_bus_load_pct": round(100.0 * self.bits / (span * bitrate), 2) if span else 0.0,
            "can_frames_seen": self.frames,
            "encoder_to_setpoint_p99_us": self.latency.percentile(0.99),
            "encoder_to_setpoint_max_us": round(self.latency.max_us, 1),
        }
