"""COMMAND_LONG / COMMAND_INT as one `Command`, and the ACK cache that answers resends.

Every command is answered by a COMMAND_ACK addressed to its sender's system and component
(MAVSDK is 245/190, MAVProxy 255/230: a reply to the wrong one made MAVSDK time out).
MAVSDK resends after 0.5, 1.0 and 1.5 s without an ACK: a resend (the same command with the
same parameters from the same sender within `RESEND_WINDOW_S`, its `confirmation` counting
up or not) gets the first ACK again and is not executed twice (devguide `services/command.md`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from drivers.mavlink.wire import mavlink

RESEND_WINDOW_S = 3.0
"""Longer than MAVSDK's last resend (1.5 s) and MAVProxy's (none): a later identical command
is a new one."""


@dataclass(frozen=True, slots=True)
class Command:
    """One command, whichever message carried it. COMMAND_INT's x/y (degE7 in global frames)
    arrive as param5/param6 in degrees, its z as param7, so handlers read one form."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    sender: tuple[int, int]
    frame: int = mavlink.MAV_FRAME_GLOBAL
    is_int: bool = False

    @property
    def key(self) -> tuple[object, ...]:
        return (self.command, self.frame, self.is_int, *map(repr, self.params))


_GLOBAL_INT_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT,
                                mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                                mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})


def command_of(msg: Any) -> Command:
    """The `Command` of a COMMAND_LONG or COMMAND_INT message."""
    sender = (msg.get_srcSystem(), msg.get_srcComponent())
    if msg.get_type() == "COMMAND_INT":
        scale = 1e-7 if msg.frame in _GLOBAL_INT_FRAMES else 1e-4
        return Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                     msg.x * scale, msg.y * scale, msg.z),
                       sender, msg.frame, True)
    return Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                 msg.param5, msg.param6, msg.param7), sender)


def ack(cmd: Command, result: int) -> Any:
    """COMMAND_ACK to the command's sender."""
    return mavlink.MAVLink_command_ack_message(cmd.command, result, 0, 0, *cmd.sender)


class AckCache:
    """The last answer per (sender, command id), so a resend gets the same ACK."""

    def __init__(self, window_s: float = RESEND_WINDOW_S) -> None:
        self.window_s = window_s
        self._last: dict[tuple[int, int, int], tuple[tuple[object, ...], float, int]] = {}
        self.resends = 0

    def answered(self, cmd: Command, now_s: float) -> int | None:
        """The result already given to this very command, if it is a resend."""
        hit = self._last.get((*cmd.sender, cmd.command))
        if hit is None or hit[0] != cmd.key or now_s - hit[1] > self.window_s:
            return None
        self.resends += 1
        return hit[2]

    def remember(self, cmd: Command, now_s: float, result: int) -> None:
        if len(self._last) > 1024:  # senders are few; a flood of spoofed ids must not grow it
            self._last.clear()
        self._last[(*cmd.sender, cmd.command)] = (cmd.key, now_s, result)
