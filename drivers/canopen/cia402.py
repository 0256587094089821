"""CiA 402 (profile velocity mode) as pure functions: states, commands, PDO payloads, units.

No I/O here: the CAN adapter (drivers/canopen/drives.py) and the drive emulator
(sim/hardware/drive_emulator.py) both build on it, and on the identifiers of
drivers/canopen/protocol.py. Decoders return None for a payload they reject, so the caller
can count it; nothing in here raises on data that came off the bus.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum

from drivers.canopen.protocol import Od


class State(StrEnum):
    """Power drive system states (CiA 402 §6.1), named as the standard names them."""

    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"
    UNKNOWN = "unknown"


# (mask, value, state): statusword bits 0..3, 5, 6 (reference/protocols.md).
_STATE_PATTERNS = (
    (0x4F, 0x00, State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State.SWITCHED_ON),
    (0x6F, 0x27, State.OPERATION_ENABLED),
    (0x6F, 0x07, State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, State.FAULT),
)


def _state_table() -> tuple[State, ...]:
    """All masks live in bits 0..6, so the state is a lookup on the statusword's low 7 bits."""
    table = []
    for low in range(128):
        matches = [state for mask, value, state in _STATE_PATTERNS if low & mask == value]
        table.append(matches[0] if matches else State.UNKNOWN)
    return tuple(table)


_STATE_OF_LOW_BITS = _state_table()

STATUSWORD_FAULT = 0x0008  # b3


def decode_statusword(statusword: int) -> State:
    """The 402 state a statusword reports; UNKNOWN for a bit pattern no state has."""
    return _STATE_OF_LOW_BITS[statusword & 0x7F]


MODE_PROFILE_VELOCITY = 3  # 0x6060 / 0x6061

# Controlword commands (CiA 402 §6.2; reference/protocols.md).
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080  # acts on the rising edge of bit 7


def next_enable_command(state: State, last_controlword: int) -> int | None:
    """The controlword that moves a drive one step towards operation enabled; None once there.

    Fault reset acts on a rising edge of bit 7, so after a reset that did not clear the fault
    the walk drops bit 7 once before raising it again. States the drive leaves by itself
    (not ready, fault reaction) and an unknown state get disable voltage, which no state
    turns into motion.
    """
    if state is State.OPERATION_ENABLED:
        return None
    if state is State.FAULT:
        return CW_DISABLE_VOLTAGE if last_controlword & CW_FAULT_RESET else CW_FAULT_RESET
    return _ENABLE_STEP.get(state, CW_DISABLE_VOLTAGE)


_ENABLE_STEP = {
    State.SWITCH_ON_DISABLED: CW_SHUTDOWN,
    State.READY_TO_SWITCH_ON: CW_SWITCH_ON,
    State.SWITCHED_ON: CW_ENABLE_OPERATION,
    State.QUICK_STOP_ACTIVE: CW_DISABLE_VOLTAGE,
}


# PDO payloads, little-endian as CANopen sends them.
RPDO1 = struct.Struct("<Hi")  # controlword 0x6040 u16, target velocity 0x60FF i32
TPDO1 = struct.Struct("<ii")  # velocity actual 0x606C i32, position actual 0x6064 i32
TPDO2 = struct.Struct("<H")  # statusword 0x6041 u16


def mapping_entry(index: int, subindex: int, bits: int) -> int:
    """A PDO mapping parameter (0x16xx / 0x1Axx sub 1..8): index << 16 | sub << 8 | length."""
    return index << 16 | subindex << 8 | bits


RPDO1_MAPPING = (mapping_entry(Od.CONTROLWORD, 0, 16), mapping_entry(Od.TARGET_VELOCITY, 0, 32))
TPDO1_MAPPING = (mapping_entry(Od.VELOCITY_ACTUAL, 0, 32),
                 mapping_entry(Od.POSITION_ACTUAL, 0, 32))
TPDO2_MAPPING = (mapping_entry(Od.STATUSWORD, 0, 16),)


def decode_tpdo1(data: bytes | bytearray, velocity_limit_counts: float) -> tuple[int, int] | None:
    """(velocity counts/s, position counts), or None for a wrong DLC or an implausible speed."""
    if len(data) != TPDO1.size:
        return None
    velocity, position = TPDO1.unpack(data)
    if not -velocity_limit_counts <= velocity <= velocity_limit_counts:
        return None
    return velocity, position


def decode_tpdo2(data: bytes | bytearray) -> int | None:
    """Statusword, or None for a wrong DLC."""
    if len(data) != TPDO2.size:
        return None
    return TPDO2.unpack(data)[0]


_I32_SPAN = 1 << 32


def wrap_i32(value: int) -> int:
    """An integer folded into INT32 range, as a drive's position counter wraps."""
    return (value + (1 << 31)) % _I32_SPAN - (1 << 31)


def delta_i32(new: int, old: int) -> int:
    """Signed step between two INT32 counter readings, across a wrap."""
    return wrap_i32(new - old)


@dataclass(frozen=True, slots=True)
class DriveUnits:
    """How one drive's encoder counts map to its track's belt, in the vehicle's sense.

    counts_per_m = counts_per_rev · gear_ratio / (2π · sprocket_radius_m), negated when the
    motor is mounted mirrored (`invert`), so a positive belt speed moves the vehicle forward
    on either track. Drive velocity units are encoder counts/s at the motor.
    """

    counts_per_rev: float  # encoder counts per motor revolution (after quadrature)
    gear_ratio: float  # motor revolutions per sprocket revolution
    sprocket_radius_m: float
    invert: bool = False
    max_speed_mps: float = 2.0  # setpoint limit: |target| never exceeds this
    feedback_limit_mps: float = 5.0  # a reported |speed| above this is rejected as implausible
    counts_per_m: float = field(init=False)
    feedback_limit_counts: float = field(init=False)

    def __post_init__(self) -> None:
        for name in ("counts_per_rev", "gear_ratio", "sprocket_radius_m", "max_speed_mps",
                     "feedback_limit_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"DriveUnits.{name} must be finite and > 0, got {value!r}")
        scale = self.counts_per_rev * self.gear_ratio / (2.0 * math.pi * self.sprocket_radius_m)
        if max(self.max_speed_mps, self.feedback_limit_mps) * scale >= 2**31:
            raise ValueError("speed limits do not fit INT32 drive velocity units")
        object.__setattr__(self, "counts_per_m", -scale if self.invert else scale)
        object.__setattr__(self, "feedback_limit_counts", self.feedback_limit_mps * scale)


class Verdict(IntEnum):
    """What limit_speed did to a setpoint, for the caller's counters."""

    OK = 0
    CLAMPED = 1
    REJECTED = 2


def limit_speed(speed_mps: float, limit_mps: float) -> tuple[float, Verdict]:
    """The setpoint inside ±limit; a non-finite one becomes 0 (stop), never a wire value."""
    if -limit_mps <= speed_mps <= limit_mps:  # False for NaN
        return speed_mps, Verdict.OK
    if not math.isfinite(speed_mps):
        return 0.0, Verdict.REJECTED
    return math.copysign(limit_mps, speed_mps), Verdict.CLAMPED


def speed_to_counts(speed_mps: float, units: DriveUnits) -> int:
    """Belt speed (m/s, vehicle sense) → drive velocity (counts/s), rounded to the count."""
    return round(speed_mps * units.counts_per_m)


def counts_to_m(counts: float, units: DriveUnits) -> float:
    """Drive counts (or counts/s) → belt metres (or m/s), vehicle sense."""
    return counts / units.counts_per_m


def accel_to_counts(accel_mps2: float, units: DriveUnits) -> int:
    """Ramp magnitude (m/s²) → drive units (counts/s², UNSIGNED32), at least 1."""
    return max(1, min(round(accel_mps2 * abs(units.counts_per_m)), 0xFFFFFFFF))
