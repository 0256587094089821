"""Waypoints to a timed path: corners up to the pivot angle blended (corners.py), sharper
ones and stops split the path into runs from rest to rest (profile.py), with a hold and a
pivot (pivot.py) between them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from daemon.core.path.corners import fit_blend, sample_blend
from daemon.core.path.mission import Mission, PathError, PathLimits, Waypoint, check_mission
from daemon.core.path.pivot import PivotProfile
from daemon.core.path.profile import grid_times, speed_profile
from daemon.core.path.segments import Hold, Pivot, Run, Segment
from drivers.ports.geometry import to_ground, wrap_angle

STRAIGHT_STEP_M = 0.1  # grid step on straight stretches (V² is exact between points)
BLEND_SAMPLES = 8  # grid intervals per clothoid
MIN_STRETCH_M = 1e-6  # shorter straight stretches between two blends are left out
COLLINEAR_RAD = 1e-6  # a smaller deflection is a straight line through the waypoint
MIN_PIVOT_RAD = math.radians(0.5)  # a smaller heading change at a stop is not turned


Point = tuple[float, float, float, float, float, float]  # s, x, y, θ, κ, cruise V


@dataclass(frozen=True, slots=True)
class _Vertex:
    index: int  # in the merged waypoint list
    point: np.ndarray
    deflection_rad: float
    stop: bool


def plan_path(mission: Mission) -> list[Segment]:
    """The segments of the mission, starting at t = 0 at rest on the first waypoint."""
    mission = check_mission(mission)
    pts = np.array([(w.x_m, w.y_m) for w in mission.waypoints])
    legs = np.diff(pts, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    headings = np.arctan2(legs[:, 1], legs[:, 0])
    vertices = _classify(mission, pts, headings)
    lengths, headings = lengths.tolist(), headings.tolist()  # plain floats: numpy scalars
    # make the per-point arithmetic below several times slower
    segments: list[Segment] = []
    t, theta = 0.0, float(headings[0])
    start = mission.start_heading_rad
    if mission.start_speed_mps > 0 and start is not None \
            and abs(wrap_angle(theta - start)) >= MIN_PIVOT_RAD:
        raise PathError("a moving start must head along the first leg: no pivot at speed")
    if start is not None and abs(wrap_angle(theta - start)) >= MIN_PIVOT_RAD:
        t = _pivot(segments, t, pts[0], start, wrap_angle(theta - start), mission)
    else:
        theta = start if start is not None else theta
    run_start = 0
    for v in vertices[1:]:
        if not v.stop:
            continue
        t = _run(segments, t, mission, pts, headings, lengths, vertices, run_start, v.index)
        theta = float(headings[v.index - 1])
        w = mission.waypoints[v.index]
        hold = w.hold_s or 0.0
        segments.append(Hold(t, t + hold, float(pts[v.index, 0]), float(pts[v.index, 1]),
                             _unwrapped(segments, theta)))
        t += hold
        if v.index < len(pts) - 1 and abs(v.deflection_rad) >= MIN_PIVOT_RAD:
            t = _pivot(segments, t, pts[v.index], segments[-1].at(t).theta_rad,
                       v.deflection_rad, mission)
        run_start = v.index
    end = mission.end_heading_rad
    if end is not None:
        last = segments[-1].at(segments[-1].end_s).theta_rad
        turn = wrap_angle(end - last)
        if abs(turn) >= MIN_PIVOT_RAD:
            _pivot(segments, t, pts[-1], last, turn, mission)
    return segments


def _classify(mission: Mission, pts: np.ndarray, headings: np.ndarray) -> list[_Vertex]:
    """Each waypoint's corner: blended, or a stop (asked for, the last, or sharper than the
    pivot angle)."""
    out = [_Vertex(0, pts[0], 0.0, True)]
    for i in range(1, len(pts) - 1):
        d = wrap_angle(float(headings[i] - headings[i - 1]))
        w = mission.waypoints[i]
        out.append(_Vertex(i, pts[i], d, w.stops or abs(d) > mission.limits.pivot_angle_rad))
    out.append(_Vertex(len(pts) - 1, pts[-1], 0.0, True))
    return out


def _unwrapped(segments: list[Segment], theta: float) -> float:
    """θ continuous with the previous segment's end (no 2π jumps in the desired heading)."""
    if not segments:
        return theta
    last = segments[-1].at(segments[-1].end_s).theta_rad
    return last + wrap_angle(theta - last)


def turn_in_place(x_m: float, y_m: float, start_rad: float, target_rad: float,
                  limits: PathLimits) -> list[Segment]:
    """A pivot about (x, y) from `start_rad` to `target_rad` the short way (a yaw-only GUIDED
    target), then at rest: one Pivot, or a Hold when the turn is below MIN_PIVOT_RAD."""
    turn = wrap_angle(target_rad - start_rad)
    if abs(turn) < MIN_PIVOT_RAD:
        return [Hold(0.0, 0.0, x_m, y_m, start_rad)]
    profile = PivotProfile.plan(start_rad, turn, limits.turn_rate_radps, limits.turn_accel_radps2)
    return [Pivot(0.0, profile.duration_s, x_m, y_m, profile)]


def _pivot(segments: list[Segment], t: float, point: np.ndarray, start_rad: float,
           turn_rad: float, mission: Mission) -> float:
    lim = mission.limits
    profile = PivotProfile.plan(start_rad, turn_rad, lim.turn_rate_radps, lim.turn_accel_radps2)
    segments.append(Pivot(t, t + profile.duration_s, float(point[0]), float(point[1]), profile))
    return t + profile.duration_s


def _run(segments: list[Segment], t0: float, mission: Mission, pts: np.ndarray,
         headings: np.ndarray, lengths: np.ndarray, vertices: list[_Vertex], first: int,
         last: int) -> float:
    """Grid from waypoint `first` to `last` (both stops), blended at the corners between,
    the speed profile over it, appended as one Run; returns its end time."""
    heading = _unwrapped(segments, float(headings[first]))
    cruise = _cruise_speeds(mission.waypoints, mission.cruise_speed_mps)
    grid: list[Point] = []
    cursor = (float(pts[first, 0]), float(pts[first, 1]))
    for i in range(first + 1, last):
        v = vertices[i]
        if abs(v.deflection_rad) <= COLLINEAR_RAD:
            continue
        room = min(lengths[i - 1], lengths[i]) / 2.0
        blend = fit_blend(v.deflection_rad, room, mission.waypoints[i].acceptance_radius_m)
        c, sn = math.cos(heading), math.sin(heading)
        entry = (float(pts[i, 0]) - blend.tangent_m * c, float(pts[i, 1]) - blend.tangent_m * sn)
        _line(grid, cursor, entry, heading, cruise[i - 1], mission.limits)
        cap = min(cruise[i - 1], cruise[i])
        s0 = grid[-1][0] if grid else 0.0
        for s, x, y, th, k in sample_blend(blend, BLEND_SAMPLES)[1:]:
            east, north = to_ground(x, y, heading, origin_east_m=entry[0],
                                    origin_north_m=entry[1])
            grid.append((s0 + s, east, north, heading + th, k, cap))
        heading += v.deflection_rad
        cursor = (float(pts[i, 0]) + blend.tangent_m * math.cos(heading),
                  float(pts[i, 1]) + blend.tangent_m * math.sin(heading))
    _line(grid, cursor, (float(pts[last, 0]), float(pts[last, 1])), heading,
          cruise[last - 1], mission.limits)
    s, x, y, th, k, cap = (list(col) for col in zip(*grid, strict=True))
    start = mission.start_speed_mps if first == 0 else 0.0
    speed = speed_profile(s, k, cap, mission.limits, start)
    times = grid_times(s, speed)
    if not all(math.isfinite(t) for t in times):
        raise PathError(f"waypoints {first}..{last}: no feasible speed profile")
    run = Run(t0, s, x, y, th, k, speed, times)
    segments.append(run)
    return run.end_s


def _cruise_speeds(waypoints: tuple[Waypoint, ...], cruise_mps: float) -> list[float]:
    """Cruise speed of each leg: the mission's, changed from a waypoint with `speed_mps` on."""
    out, speed = [], cruise_mps
    for w in waypoints[:-1]:
        speed = w.speed_mps if w.speed_mps is not None else speed
        out.append(speed)
    return out


def _line(grid: list[Point], a: tuple[float, float], b: tuple[float, float], theta: float,
          cruise: float, limits: PathLimits) -> None:
    """Append a straight stretch: fine steps within the longest speed change (cruise to
    rest) of either end, where the profile may accelerate or brake, one interval in the
    middle, where V is the cruise speed at both its ends and so throughout."""
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    if grid and length < MIN_STRETCH_M:
        return
    reach = cruise * cruise / (2.0 * min(limits.accel_mps2, limits.decel_mps2))
    if length <= 2.0 * reach + 2.0 * STRAIGHT_STEP_M:
        n = max(4, math.ceil(length / STRAIGHT_STEP_M))
        marks = [length * i / n for i in range(n + 1)]
    else:
        n = math.ceil(reach / STRAIGHT_STEP_M)
        near = [reach * i / n for i in range(n + 1)]
        marks = near + [length - d for d in reversed(near)]
    s0 = grid[-1][0] if grid else 0.0
    ux, uy = ((b[0] - a[0]) / length, (b[1] - a[1]) / length) if length > 0 else (0.0, 0.0)
    for d in marks[1:] if grid else marks:
        grid.append((s0 + d, a[0] + d * ux, a[1] + d * uy, theta, 0.0, cruise))
