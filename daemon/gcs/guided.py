"""GUIDED targets: DO_REPOSITION and SET_POSITION_TARGET_* into a local-frame goal (pure).

A target with a position is "drive there and stop"; with the position ignored and a yaw
given, it is a pivot to that heading at zero speed (what ArduPilot Rover does with a
heading target at zero speed). Velocity and acceleration targets are not flown.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from drivers.mavlink.geodesy import LocalTangentPlane
from drivers.mavlink.wire import mavlink

IGNORE_POSITION = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
                   | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE)
IGNORE_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
MAX_GOTO_M = 100_000.0


@dataclass(frozen=True, slots=True)
class GuidedTarget:
    """Local ENU goal: a point (then `heading_rad` None or the heading to end with), or a
    heading alone (a pivot where the vehicle stands)."""

    x_m: float | None
    y_m: float | None
    heading_rad: float | None
    speed_mps: float | None = None


def _heading_enu(yaw_ned_rad: float) -> float:
    return math.atan2(math.cos(yaw_ned_rad), math.sin(yaw_ned_rad))


def _point(frame: LocalTangentPlane, lat_deg: float, lon_deg: float) -> tuple[float, float] | None:
    if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)
            and abs(lat_deg) <= 90 and abs(lon_deg) <= 180):
        return None
    east, north, _ = frame.to_enu(lat_deg, lon_deg, frame.alt0_m)
    return (east, north) if math.hypot(east, north) <= MAX_GOTO_M else None


def reposition(frame: LocalTangentPlane, lat_deg: float, lon_deg: float, speed_mps: float,
               yaw_ned_rad: float) -> GuidedTarget | None:
    """MAV_CMD_DO_REPOSITION: param1 speed (−1 default), param4 yaw (NaN: unchanged)."""
    point = _point(frame, lat_deg, lon_deg)
    if point is None:
        return None
    heading = _heading_enu(yaw_ned_rad) if math.isfinite(yaw_ned_rad) else None
    speed = speed_mps if math.isfinite(speed_mps) and speed_mps > 0 else None
    return GuidedTarget(*point, heading, speed)


def position_target(msg: Any, frame: LocalTangentPlane | None) -> GuidedTarget | None:
    """SET_POSITION_TARGET_GLOBAL_INT / _LOCAL_NED → target; None if it is not flyable."""
    mask = msg.type_mask
    yaw = _heading_enu(msg.yaw) if not mask & IGNORE_YAW and math.isfinite(msg.yaw) else None
    if mask & IGNORE_POSITION == IGNORE_POSITION:
        return None if yaw is None else GuidedTarget(None, None, yaw)
    if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
        point = None if frame is None else _point(frame, msg.lat_int * 1e-7, msg.lon_int * 1e-7)
    elif msg.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED and math.isfinite(msg.x) \
            and math.isfinite(msg.y) and math.hypot(msg.x, msg.y) <= MAX_GOTO_M:
        point = (msg.y, msg.x)  # NED north, east → ENU east, north
    else:
        point = None
    return None if point is None else GuidedTarget(*point, yaw)
