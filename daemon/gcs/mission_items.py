"""Mission items as crawlerd flies them: checked one by one at upload, kept as received (for
download), turned into local-frame steps when a mission starts.

Item 0 is home (ArduPilot's convention, what MAVProxy and QGroundControl send); it is kept
and sent back but not flown. Flown: NAV_WAYPOINT (param1 hold time s, param2 acceptance
radius m, 0 for the default), DO_CHANGE_SPEED (param2 m/s, −1 or −2 for no change/default),
NAV_RETURN_TO_LAUNCH, NAV_DELAY (param1 s). Any other command is refused at upload with
MAV_MISSION_UNSUPPORTED and a text naming it, where ArduPilot would skip it in the field
("Skipping invalid cmd"). Only the parameters an item uses are checked: QGroundControl sends
NaN for "unchanged" in the others (a waypoint's yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from drivers.mavlink.geodesy import LocalTangentPlane
from drivers.mavlink.wire import mavlink

MAX_ITEMS = 2000
"""Items a mission may hold, home included: 10,000 is refused MAV_MISSION_NO_SPACE."""
MAX_RANGE_M = 100_000.0
"""A waypoint this far from home is a unit or frame mistake for a crawler."""
MAX_HOLD_S = 3600.0
MAX_DELAY_S = 86_400.0
DEFAULT_ACCEPTANCE_M = 0.25

NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
NAV_RTL = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_DELAY = mavlink.MAV_CMD_NAV_DELAY
DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
FLOWN = frozenset({NAV_WAYPOINT, NAV_RTL, NAV_DELAY, DO_CHANGE_SPEED})

GLOBAL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT,
                           mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                           mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                           mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})


@dataclass(frozen=True, slots=True)
class Item:
    """One item as uploaded; lat/lon in degrees whichever message carried them."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float

    def as_item_int(self, target: tuple[int, int]) -> Any:
        return mavlink.MAVLink_mission_item_int_message(
            *target, self.seq, self.frame, self.command, self.current, self.autocontinue,
            *self.params, round(self.lat_deg * 1e7), round(self.lon_deg * 1e7), self.alt_m,
            mavlink.MAV_MISSION_TYPE_MISSION)

    def as_item(self, target: tuple[int, int]) -> Any:
        return mavlink.MAVLink_mission_item_message(
            *target, self.seq, self.frame, self.command, self.current, self.autocontinue,
            *self.params, self.lat_deg, self.lon_deg, self.alt_m,
            mavlink.MAV_MISSION_TYPE_MISSION)


def item_of(msg: Any) -> Item:
    """MISSION_ITEM_INT (degE7) or legacy MISSION_ITEM (degrees as float32: about 0.4 m
    steps at mid latitudes, the legacy message's own limit) → `Item`."""
    scale = 1e-7 if msg.get_type() == "MISSION_ITEM_INT" else 1.0
    params = tuple(_typed(p) for p in (msg.param1, msg.param2, msg.param3, msg.param4))
    return Item(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, params,
                msg.x * scale, msg.y * scale, msg.z)


def _typed(value: float) -> float:
    """A float32 parameter as the user typed it (0.3, not 0.30000001192092896)."""
    return float(f"{value:.7g}") if math.isfinite(value) else value


@dataclass(frozen=True, slots=True)
class ItemRefusal:
    """Why an item is refused: the MAV_MISSION_RESULT and a STATUSTEXT (≤ 50 chars)."""

    result: int
    text: str


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"


def check_item(item: Item, home: Item | None, max_speed_mps: float) -> ItemRefusal | None:
    """None when crawlerd can fly `item` (home: item 0, already accepted)."""
    where = f"Mission item {item.seq}"
    if item.seq == 0 or item.command == NAV_WAYPOINT:
        return _check_place(item, home, where)
    if item.command not in FLOWN:
        return ItemRefusal(mavlink.MAV_MISSION_UNSUPPORTED,
                           f"{where}: {command_name(item.command)} unsupported")
    p1, p2 = item.params[0], item.params[1]
    if item.command == DO_CHANGE_SPEED and not (p2 in (-1.0, -2.0) or 0 < p2 <= max_speed_mps):
        return ItemRefusal(mavlink.MAV_MISSION_INVALID_PARAM2,
                           f"{where}: speed must be in (0, {max_speed_mps:g}] m/s")
    if item.command == NAV_DELAY and not 0 <= p1 <= MAX_DELAY_S:
        return ItemRefusal(mavlink.MAV_MISSION_INVALID_PARAM1,
                           f"{where}: delay must be 0-{MAX_DELAY_S:g} s")
    return None


def _check_place(item: Item, home: Item | None, where: str) -> ItemRefusal | None:
    if item.command != NAV_WAYPOINT:
        return ItemRefusal(mavlink.MAV_MISSION_UNSUPPORTED,
                           f"{where}: home must be a NAV_WAYPOINT")
    if item.frame not in GLOBAL_FRAMES:
        return ItemRefusal(mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                           f"{where}: frame {item.frame} unsupported, use a global one")
    if not (math.isfinite(item.lat_deg) and abs(item.lat_deg) <= 90):
        return ItemRefusal(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"{where}: bad latitude")
    if not (math.isfinite(item.lon_deg) and abs(item.lon_deg) <= 180):
        return ItemRefusal(mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"{where}: bad longitude")
    hold, radius = item.params[0], item.params[1]
    if not 0 <= hold <= MAX_HOLD_S:
        return ItemRefusal(mavlink.MAV_MISSION_INVALID_PARAM1,
                           f"{where}: hold must be 0-{MAX_HOLD_S:g} s")
    if not 0 <= radius <= MAX_RANGE_M:
        return ItemRefusal(mavlink.MAV_MISSION_INVALID_PARAM2,
                           f"{where}: bad acceptance radius")
    if home is not None and (home.lat_deg, home.lon_deg) != (0.0, 0.0):  # 0, 0: unknown
        east, north, _ = LocalTangentPlane.at(home.lat_deg, home.lon_deg).to_enu(
            item.lat_deg, item.lon_deg, 0.0)
        if math.hypot(east, north) > MAX_RANGE_M:
            return ItemRefusal(mavlink.MAV_MISSION_INVALID_PARAM5_X,
                               f"{where}: over {MAX_RANGE_M / 1000:g} km from home")
    return None


@dataclass(frozen=True, slots=True)
class WaypointStep:
    """Drive to (x, y) in the local frame (ENU, m), stop and wait `hold_s` when not None."""

    seq: int
    x_m: float
    y_m: float
    hold_s: float | None
    acceptance_radius_m: float
    speed_mps: float | None


@dataclass(frozen=True, slots=True)
class DelayStep:
    seq: int
    delay_s: float


@dataclass(frozen=True, slots=True)
class ReturnStep:
    """Back to home, then stop: the mission ends there."""

    seq: int


Step = WaypointStep | DelayStep | ReturnStep


def steps(items: tuple[Item, ...], frame: LocalTangentPlane) -> list[Step]:
    """The flown items (home skipped) in `frame`, each waypoint carrying the speed a
    DO_CHANGE_SPEED before it set (None: the cruise speed)."""
    out: list[Step] = []
    speed: float | None = None
    for item in items[1:]:
        if item.command == DO_CHANGE_SPEED:
            p2 = item.params[1]
            speed = None if p2 == -2.0 else (speed if p2 == -1.0 else p2)
        elif item.command == NAV_DELAY:
            out.append(DelayStep(item.seq, item.params[0]))
        elif item.command == NAV_RTL:
            out.append(ReturnStep(item.seq))
            break
        else:
            east, north, _ = frame.to_enu(item.lat_deg, item.lon_deg, frame.alt0_m)
            hold, radius = item.params[0], item.params[1]
            out.append(WaypointStep(item.seq, east, north, hold if hold > 0 else None,
                                    radius if radius > 0 else DEFAULT_ACCEPTANCE_M, speed))
    return out
