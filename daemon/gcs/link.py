"""The GCS link's I/O shell: a pymavlink connection polled without blocking, around the pure
core (daemon/gcs/vehicle.py) and codec (drivers/mavlink/codec.py).

`poll(snap)` reads what is pending (at most `max_reads` datagrams or stream reads, so a flood
waits in the kernel buffer for the next poll), answers each message, sends what is due and
returns; it never waits and never raises. Sockets from pymavlink are non-blocking; on a
`udpin:` link replies go to every client heard (pymavlink's `mavudp.clients`), each reply
addressed to its requester by its target fields.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from daemon.gcs.snapshot import VehicleSnapshot
from daemon.gcs.vehicle import GcsVehicle
from drivers.mavlink.codec import MavlinkCodec
from drivers.mavlink.wire import mavutil

_READ_SIZE = 4096

STAT_KEYS = ("polls", "received", "sent", "io_error", "handler_error")


class GcsLink:
    """One GCS connection serving one `GcsVehicle`."""

    def __init__(self, connection: str, vehicle: GcsVehicle, codec: MavlinkCodec,
                 max_reads: int = 16, cpu_clock: Callable[[], float] = time.thread_time
                 ) -> None:
        self.vehicle = vehicle
        self.codec = codec
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        self.poll_cpu_max_us = 0.0
        self.poll_cpu_total_s = 0.0
        self._max_reads = max_reads
        self._cpu = cpu_clock
        self._conn = mavutil.mavlink_connection(connection, source_system=vehicle.s.system_id,
                                                source_component=vehicle.s.component_id)
        self._datagram = isinstance(self._conn, mavutil.mavudp)

    def poll(self, snap: VehicleSnapshot) -> int:
        """Answer what arrived, send what is due at `snap.t_s`; bounded work, no waiting.
        Returns how many messages came."""
        start = self._cpu()
        received = self.stats["received"]
        self.stats["polls"] += 1
        for _ in range(self._max_reads):
            data = self._read()
            if not data:
                break
            for msg in self.codec.decode(data):
                self.stats["received"] += 1
                self._send(self._guarded(lambda m=msg: self.vehicle.handle(m, snap)))
        self._send(self._guarded(lambda: self.vehicle.tick(snap)))
        spent = self._cpu() - start
        self.poll_cpu_total_s += spent
        self.poll_cpu_max_us = max(self.poll_cpu_max_us, spent * 1e6)
        return self.stats["received"] - received

    def counters(self) -> dict[str, float | int]:
        """For the run's summary: the link's traffic and its thread's CPU per poll."""
        polls = max(self.stats["polls"], 1)
        return {"gcs_polls": self.stats["polls"], "gcs_received": self.stats["received"],
                "gcs_sent": self.stats["sent"], "gcs_handler_errors": self.stats["handler_error"],
                "gcs_unsigned_refused": self.codec.stats["unsigned_refused"],
                "gcs_poll_cpu_mean_us": round(self.poll_cpu_total_s / polls * 1e6, 1),
                "gcs_poll_cpu_max_us": round(self.poll_cpu_max_us, 1)}

    def _read(self) -> bytes:
        try:
            data = self._conn.recv(_READ_SIZE)
        except Exception:  # a dead port must not reach the loop
            self.stats["io_error"] += 1
            return b""
        if isinstance(data, str):
            return b""  # pymavlink's UDP recv says "nothing pending" with ""
        return bytes(data)

    def _guarded(self, step: Callable[[], list[Any]]) -> list[Any]:
        try:
            return step()
        except Exception:  # a message the core mishandles is dropped and counted, the loop runs
            self.stats["handler_error"] += 1
            self.vehicle.outbox.clear()
            return []

    def _send(self, messages: list[Any]) -> None:
        for msg in messages:
            try:
                self._conn.write(self.codec.encode(msg))
                self.stats["sent"] += 1
            except Exception:
                self.stats["io_error"] += 1

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Bound UDP address (the port picked when the connection string asks for port 0)."""
        return self._conn.port.getsockname() if self._datagram else None

    def close(self) -> None:
        self._conn.close()
