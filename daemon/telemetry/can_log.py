"""The CAN traffic to a candump-format file (`candump -l`'s: `(1797184556.348780) can0
181#00000000`; canplayer, `candump -r`-style tools and python-can's can.LogReader read it).

A second python-can handle on the daemon's bus hears both directions (SocketCAN delivers a
socket's sends to the host's other sockets; python-can's virtual bus delivers every send to
every other handle), and a can.Notifier thread writes what it hears with python-can's
CanutilsLogWriter, rotated by can.SizedRotatingLogger into numbered parts
(daemon/telemetry/rotation.py).
The loop's own receive path is untouched: on SocketCAN the copy costs the kernel, on the
virtual bus one queue put per frame per extra handle (make bench: can_log_send_cost_us_p99).
A slow disk slows the notifier only; frames wait in the second handle's receive queue.
"""

from __future__ import annotations

import logging
from pathlib import Path

import can

from daemon.telemetry.rotation import shift_parts

log = logging.getLogger("crawlerd.telemetry")


class CanLog:
    def __init__(self, bus_kwargs: dict[str, object], path: Path, max_bytes: int,
                 files_kept: int) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists() and path.stat().st_size > 0:
            shift_parts(path, files_kept)  # keep the previous run's traffic
        self.path = path
        self.bus = can.Bus(**bus_kwargs)
        self.writer = can.SizedRotatingLogger(path, max_bytes,
                                              channel=str(bus_kwargs.get("channel", "can0")))
        self.writer.rotator = lambda _source, _dest: shift_parts(path, files_kept)
        self.notifier = can.Notifier(self.bus, [self.writer], timeout=0.1)
        log.info("CAN traffic to %s", path)

    def close(self) -> None:
        self.notifier.stop()
        self.writer.stop()
        self.bus.shutdown()
