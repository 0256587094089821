"""MAVLink 2 frames of one message type packed with one struct, for the sensor stream.

pymavlink's `mav.<message>_send(...)` builds a message object, a header object and a
bytearray, and packs them field by field (~20 µs a HIGHRES_IMU here, before the socket's
~10 µs); the simulated vehicle sends one per IMU sample, up to the IMU's rate, from the
thread that shares the GIL with the daemon's loop in the in-process demo. PackedMessage
reads what pymavlink's generated class knows (wire order, struct, CRC extra, extension
defaults) once, then packs a frame as pymavlink's MAVLink_message._pack does — payload in
wire order, trailing zero bytes trimmed (MAVLink 2, at least one byte kept), header, CRC
with pymavlink's own x25crc — and writes it and counts it as MAVLink.send does (sequence,
packet and byte counters). Where pymavlink would do more (signing, a send callback, the
MAVLink 1 wire) it hands over to pymavlink itself.
"""

from __future__ import annotations

import inspect
import struct
from typing import Any

from drivers.mavlink.wire import mavlink

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_MAGIC_V2 = 0xFD


class PackedMessage:
    """Sends one MAVLink message type on `mav` (pymavlink's MAVLink object)."""

    def __init__(self, mav: Any, message_class: type) -> None:
        if any(n != 1 for n in message_class.lengths):
            raise ValueError(f"{message_class.msgname}: array fields are not packed here")
        self._mav = mav
        self._class = message_class
        self._codec: struct.Struct = message_class.unpacker
        names = message_class.fieldnames
        self._order = tuple(names.index(name) for name in message_class.ordered_fieldnames)
        params = list(inspect.signature(message_class.__init__).parameters.values())[1:]
        self._defaults = tuple(p.default for p in params)  # extensions have them
        self._required = sum(p.default is inspect.Parameter.empty for p in params)
        self._crc_extra = bytes([message_class.crc_extra])
        self._msgid = message_class.id

    def send(self, *values: Any) -> None:
        """Send the message with `values` in pymavlink's argument order (its _send's)."""
        mav = self._mav
        if len(values) < self._required:
            raise TypeError(f"{self._class.msgname} needs {self._required} values")
        if (mav.signing.sign_outgoing or mav.send_callback is not None
                or mavlink.WIRE_PROTOCOL_VERSION != "2.0"):
            mav.send(self._class(*values))
            return
        full = values + self._defaults[len(values):]
        payload = self._codec.pack(*[full[i] for i in self._order]).rstrip(b"\0") or b"\0"
        header = _HEADER.pack(_MAGIC_V2, len(payload), 0, 0, mav.seq, mav.srcSystem,
                              mav.srcComponent, self._msgid & 0xFFFF, self._msgid >> 16)
        crc = mavlink.x25crc(header[1:] + payload + self._crc_extra).crc
        frame = header + payload + _CRC.pack(crc)
        mav.file.write(frame)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(frame)
