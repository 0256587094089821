"""A mission as a list of places: waypoints with per-point options, a cruise speed and the
vehicle's limits; checked here so every planner error names the waypoint and the key."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

MAX_COORDINATE_M = 1.0e6  # a local frame wider than 1000 km is a unit or frame mistake
MERGE_DISTANCE_M = 1.0e-3  # consecutive waypoints closer than this are one place


class PathError(ValueError):
    """A mission the planner refuses; the message names the waypoint (or limit) and key,
    `waypoint` is the waypoint's index as given (None: the mission's own keys)."""

    def __init__(self, message: str, waypoint: int | None = None) -> None:
        super().__init__(message)
        self.waypoint = waypoint


@dataclass(frozen=True, slots=True)
class Waypoint:
    """A place to pass (or stop at): `hold_s` not None stops there and waits that long;
    `acceptance_radius_m` bounds how far a blended corner may pass from it; `speed_mps`, if
    given, is the cruise speed from this waypoint on."""

    x_m: float
    y_m: float
    hold_s: float | None = None
    acceptance_radius_m: float = 0.25
    speed_mps: float | None = None

    @property
    def stops(self) -> bool:
        return self.hold_s is not None


@dataclass(frozen=True, slots=True)
class PathLimits:
    """The vehicle's limits along a path. Corners that turn by more than `pivot_angle_rad`
    are driven as stop → pivot → go, the others are blended."""

    accel_mps2: float = 0.5
    decel_mps2: float = 0.5
    lateral_accel_mps2: float = 0.3
    turn_rate_radps: float = 1.0
    turn_accel_radps2: float = 2.0
    pivot_angle_rad: float = math.radians(60.0)


@dataclass(frozen=True, slots=True)
class Mission:
    waypoints: tuple[Waypoint, ...]
    cruise_speed_mps: float
    limits: PathLimits = PathLimits()
    start_heading_rad: float | None = None  # None: along the first leg (no initial pivot)
    start_speed_mps: float = 0.0
    """Speed at the first waypoint, along the first leg (a re-plan of a moving vehicle):
    the first run starts there instead of at rest, so no initial pivot is possible."""
    end_heading_rad: float | None = None  # a pivot to this heading after the last stop


def _positive(value: float, what: str, waypoint: int | None = None) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise PathError(f"{what} = {value!r}: must be a finite number > 0", waypoint)


def check_mission(mission: Mission) -> Mission:
    """The mission with repeated consecutive waypoints merged, or a PathError.

    Merging (not refusing) is what a mission tool's duplicate point asks for: the merged
    point stops if either did, holds for the longer time, keeps the smaller acceptance
    radius and the later speed change."""
    _positive(mission.cruise_speed_mps, "cruise_speed_mps")
    lim = mission.limits
    for key in ("accel_mps2", "decel_mps2", "lateral_accel_mps2", "turn_rate_radps",
                "turn_accel_radps2"):
        _positive(getattr(lim, key), f"limits.{key}")
    if not 0 < lim.pivot_angle_rad <= math.pi:
        raise PathError(f"limits.pivot_angle_deg = {math.degrees(lim.pivot_angle_rad)!r}: "
                        "must be in (0, 180]")
    for key in ("start_heading_rad", "end_heading_rad"):
        value = getattr(mission, key)
        if value is not None and not math.isfinite(value):
            raise PathError(f"{key.removesuffix('_rad')}_deg = {value!r}: must be finite")
    if not (math.isfinite(mission.start_speed_mps) and mission.start_speed_mps >= 0):
        raise PathError(f"start_speed_mps = {mission.start_speed_mps!r}: must be >= 0")
    points = [_check_waypoint(i, w) for i, w in enumerate(mission.waypoints)]
    merged = _merge(points)
    if len(merged) < 2:
        raise PathError(f"waypoints: {len(mission.waypoints)} given, {len(merged)} distinct "
                        "place(s): a path needs at least 2")
    return replace(mission, waypoints=tuple(merged))


def _check_waypoint(i: int, w: Waypoint) -> Waypoint:
    for key in ("x_m", "y_m"):
        v = getattr(w, key)
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise PathError(f"waypoint {i}: {key} = {v!r}: must be a finite number", i)
        if abs(v) > MAX_COORDINATE_M:
            raise PathError(f"waypoint {i}: {key} = {v!r}: beyond ±{MAX_COORDINATE_M:g} m "
                            "(local coordinates in metres expected)", i)
    if w.hold_s is not None and not (math.isfinite(w.hold_s) and w.hold_s >= 0):
        raise PathError(f"waypoint {i}: hold_s = {w.hold_s!r}: must be a finite number >= 0",
                        i)
    _positive(w.acceptance_radius_m, f"waypoint {i}: acceptance_radius_m", i)
    if w.speed_mps is not None:
        _positive(w.speed_mps, f"waypoint {i}: speed_mps", i)
    return w


def _merge(points: Sequence[Waypoint]) -> list[Waypoint]:
    out: list[Waypoint] = []
    for w in points:
        if out and math.hypot(w.x_m - out[-1].x_m, w.y_m - out[-1].y_m) < MERGE_DISTANCE_M:
            p = out[-1]
            holds = [h for h in (p.hold_s, w.hold_s) if h is not None]
            out[-1] = Waypoint(p.x_m, p.y_m, max(holds) if holds else None,
                               min(p.acceptance_radius_m, w.acceptance_radius_m),
                               w.speed_mps if w.speed_mps is not None else p.speed_mps)
        else:
            out.append(w)
    return out
