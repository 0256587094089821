"""GPS/IMU over MAVLink: the I/O shell around drivers.mavlink.decode.

Opens a pymavlink connection string (``udpin:127.0.0.1:14550``, ``udpout:host:port``,
``tcp:host:port``, ``/dev/ttyACM0,921600``), reads it without blocking and hands the bytes,
stamped with one reading of the injected clock per poll, to the decoder. The bytes are read
straight from the link (``mavfile.recv``), not through ``recv_msg``: on UDP that returns at
most one message per datagram and leaves the rest in its buffer, and it would swallow the
parser's counters.
"""

from __future__ import annotations

import select
from collections.abc import Callable

from drivers.mavlink.decode import (
    AttitudeSample,
    DecoderConfig,
    GnssSource,
    Heartbeat,
    MavlinkDecoder,
    Sample,
)
from drivers.mavlink.geodesy import LocalTangentPlane
from drivers.mavlink.wire import mavutil

__all__ = ["AttitudeSample", "DecoderConfig", "Heartbeat", "MavlinkSensors", "Sample"]

_READ_SIZE = 4096
"""Bytes per stream read; a UDP read returns one whole datagram whatever its size."""


class MavlinkSensors:
    """A MAVLink GPS/IMU source: ``poll()`` drains the link and returns the new samples."""

    def __init__(self, connection: str, clock: Callable[[], float],
                 source: GnssSource = "gps_raw_int", config: DecoderConfig | None = None,
                 max_reads_per_poll: int = 64, max_bytes_per_poll: int = 16384) -> None:
        """The two bounds limit one poll's work so a flood cannot stall the control loop;
        what is left waits in the kernel buffer for the next poll. A link at 921600 baud
        carries about 92 bytes per millisecond, far inside them. Worst-case crafted garbage
        costs about 10 ms per KiB to parse (tests/bench_mavlink_decode.py)."""
        self.decoder = MavlinkDecoder(source, config)
        self._clock = clock
        self._max_reads = max_reads_per_poll
        self._max_bytes = max_bytes_per_poll
        self._conn = mavutil.mavlink_connection(connection)
        self._datagram = isinstance(self._conn, mavutil.mavudp)
        # UDP: asked first whether a datagram waits. pymavlink's recv on an empty socket
        # raises and catches EAGAIN, which every poll ended with: ~5 µs, against ~1.5 µs for
        # poll(0). Anything else than "nothing" (a datagram, an error, a closed socket) still
        # goes to recv, which reads or raises as before.
        self._pending: select.poll | None = None
        if self._datagram:
            self._pending = select.poll()
            self._pending.register(self._conn.port.fileno(), select.POLLIN)

    def poll(self) -> list[Sample]:
        """Samples decoded from what is pending on the link, up to the per-poll bounds;
        never blocks, never raises."""
        arrival_s = self._clock()
        out: list[Sample] = []
        budget = self._max_bytes
        pending = self._pending
        for _ in range(self._max_reads):
            if pending is not None and not pending.poll(0):
                break  # what recv would have said with "" (nothing pending)
            try:
                data = self._conn.recv(_READ_SIZE)
            except Exception:  # a dead port or socket error must not reach the loop
                self.decoder.stats["io_error"] += 1
                break
            if isinstance(data, str) or not (data or self._datagram):
                break  # pymavlink's UDP recv says "nothing pending" with "" (str), not b""
            out.extend(self.decoder.feed(data, arrival_s, self._datagram))
            budget -= len(data)
            if budget <= 0:
                break
        return out

    @property
    def stats(self) -> dict[str, int]:
        """Counters of frames, samples and rejections by reason (drivers.mavlink.decode)."""
        return self.decoder.stats

    @property
    def heartbeats(self) -> dict[int, Heartbeat]:
        """Last HEARTBEAT per system id, stamped with its arrival on our clock."""
        return self.decoder.heartbeats

    @property
    def last_heartbeat_s(self) -> float | None:
        """Arrival of the latest HEARTBEAT from any system (None before one): the max over
        `heartbeats`, kept as they come instead of taken per call (the safety step asks
        every cycle)."""
        return self.decoder.last_heartbeat_s

    @property
    def frame(self) -> LocalTangentPlane | None:
        """The ENU anchor: the configured origin or the first good fix (None before it)."""
        return self.decoder.frame

    def link_alive(self, now_s: float, timeout_s: float = 3.0,
                   system_id: int | None = None) -> bool:
        """True if ``system_id`` (default: the configured one, else any) sent a HEARTBEAT
        within ``timeout_s`` (MAVLink's convention: heartbeats at 1 Hz, lost after 3 s)."""
        system_id = self.decoder.config.system_id if system_id is None else system_id
        beats = self.heartbeats.values() if system_id is None else (
            [self.heartbeats[system_id]] if system_id in self.heartbeats else [])
        return any(now_s - beat.t_s <= timeout_s for beat in beats)

    def fileno(self) -> int | None:
        """The link's file descriptor, to wait on with select/poll."""
        return self._conn.fd

    @property
    def local_address(self) -> tuple[str, int] | None:
        """Bound UDP address (the port picked when the connection string asks for port 0)."""
        return self._conn.port.getsockname() if self._datagram else None

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> MavlinkSensors:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
