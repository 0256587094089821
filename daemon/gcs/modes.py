"""ArduPilot Rover's mode numbers and the HEARTBEAT that announces them.

MAVSDK and QGroundControl know two numberings only, ArduPilot's and PX4's; with autopilot
MAV_AUTOPILOT_ARDUPILOTMEGA they read `custom_mode` as Rover's (ArduPilot `Rover/mode.h`,
../shared/reference/mavlink-vehicle.md "Identity"). crawlerd flies four of them.
"""

from __future__ import annotations

import math
from enum import IntEnum

from drivers.mavlink.wire import mavlink


class RoverMode(IntEnum):
    MANUAL = 0
    ACRO = 1
    STEERING = 3
    HOLD = 4
    LOITER = 5
    FOLLOW = 6
    SIMPLE = 7
    DOCK = 8
    CIRCLE = 9
    AUTO = 10
    RTL = 11
    SMART_RTL = 12
    GUIDED = 15
    INITIALISING = 16


FLOWN = frozenset({RoverMode.HOLD, RoverMode.AUTO, RoverMode.GUIDED, RoverMode.RTL})
"""The modes crawlerd drives; a request for another is answered MAV_RESULT_UNSUPPORTED."""

MOVING = frozenset({RoverMode.AUTO, RoverMode.GUIDED, RoverMode.RTL})
"""Modes in which the vehicle drives itself: the GCS failsafe watches them."""


def base_mode(armed: bool) -> int:
    """HEARTBEAT.base_mode: custom mode enabled, plus SAFETY_ARMED when armed."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return flags | mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else flags


def heartbeat(mode: RoverMode, armed: bool, system_status: int) -> object:
    """HEARTBEAT as ArduPilot Rover sends it: a ground rover, ArduPilot's autopilot type."""
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode(armed), int(mode), system_status, 3)


def requested_mode(base: float, custom: float) -> RoverMode | None:
    """The mode a DO_SET_MODE (param1 base_mode, param2 custom_mode) or SET_MODE asks for;
    None when it does not use the custom mode or names no Rover mode."""
    if not (math.isfinite(base) and math.isfinite(custom) and 0 <= base < 256):
        return None
    if not int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    try:
        return RoverMode(int(custom))
    except ValueError:
        return None
