"""MAVLink messages ↔ bytes for one endpoint of a link (functional core: no sockets).

`MavlinkCodec` frames what we send with our system/component id and sequence number, and
parses what comes in (robust mode: garbage and CRC failures become counted drops, never an
exception). With a signing key (MAVLink 2 signing, devguide `guide/message_signing.md`)
every frame we send is signed, and an incoming frame without a valid signature is dropped
and counted in `stats["unsigned_refused"]` unless `require_signing` is off.
"""

from __future__ import annotations

import time
from typing import Any

from drivers.mavlink.wire import mavlink

SIGNING_EPOCH_UNIX_S = 1420070400
"""2015-01-01 00:00 UTC: MAVLink signing timestamps count 10 µs units from it."""
KEY_BYTES = 32

STAT_KEYS = ("bytes", "messages", "bad_data", "unsigned_refused", "decode_error")


def signing_timestamp(unix_s: float) -> int:
    """The 48-bit signing timestamp (10 µs units since 2015) for a UNIX time."""
    return int(max(unix_s - SIGNING_EPOCH_UNIX_S, 0.0) * 100_000)


class MavlinkCodec:
    """Encodes messages from (system_id, component_id) and decodes a link's bytes."""

    def __init__(self, system_id: int, component_id: int, key: bytes | None = None,
                 require_signing: bool = True, link_id: int = 0,
                 unix_s: float | None = None) -> None:
        """`key`: 32 bytes to sign with; `unix_s` seeds the signing timestamp (injected
        clock; default the system's)."""
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        if key is not None:
            self._sign(key, require_signing, link_id, time.time() if unix_s is None else unix_s)

    def _sign(self, key: bytes, require: bool, link_id: int, unix_s: float) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"a MAVLink signing key is {KEY_BYTES} bytes, not {len(key)}")
        signing = self.mav.signing
        signing.secret_key = key
        signing.sign_outgoing = True
        signing.link_id = link_id
        signing.timestamp = signing_timestamp(unix_s)
        signing.allow_unsigned_callback = self._allow_unsigned(require)

    def _allow_unsigned(self, require: bool) -> Any:
        def allow(_mav: object, _msg_id: int) -> bool:
            if require:
                self.stats["unsigned_refused"] += 1
            return not require
        return allow

    @property
    def signing(self) -> bool:
        return self.mav.signing.secret_key is not None

    def encode(self, msg: Any) -> bytes:
        """One frame: our ids, the next sequence number, signed when a key is set."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def decode(self, data: bytes) -> list[Any]:
        """The good messages in `data` (whole frames; a stream's partial frame waits for the
        next call); never raises."""
        self.stats["bytes"] += len(data)
        try:
            found = self.mav.parse_buffer(data) or []
        except Exception:  # a fault inside pymavlink's parser must not reach the caller
            self.stats["decode_error"] += 1
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            return []
        good = [m for m in found if m.get_type() != "BAD_DATA"]
        self.stats["bad_data"] += len(found) - len(good)
        self.stats["messages"] += len(good)
        return good
