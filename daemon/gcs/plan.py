"""Paths for what a ground station asks (pure): the remaining mission, home, a GUIDED point
or heading, each planned by daemon/core/path from the vehicle's estimated pose.

A vehicle at rest starts the path there, heading as it stands (the planner pivots first when
the first leg points elsewhere). A moving one cannot pivot at once: its path runs on along
its heading for the braking distance v²/(2 a_decel) (at most half the way to the first
target), starting at its speed, and turns from there, blended or, sharper than the pivot
angle, stop → pivot → go. Each flown item carries the seq it reports: its reach time is
where the desired path passes its waypoint (the run's end for a stop, the closest point of a
blended corner), so MISSION_ITEM_REACHED goes out as the vehicle is meant to be there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from daemon.core.path import Mission, PathError, PathLimits, PathTrajectory, Waypoint
from daemon.core.path.plan import turn_in_place
from daemon.gcs.mission_items import DelayStep, ReturnStep, Step, WaypointStep
from daemon.gcs.snapshot import Pose

MOVING_MPS = 0.05
"""Slower than this the vehicle counts as at rest: its path starts with a pivot if needed."""
REACHED_AT_START_M = 0.05
"""A leading waypoint this close to a vehicle at rest is reached before the path starts."""


@dataclass(frozen=True, slots=True)
class Target:
    """A place to drive to and the mission items that report when it is reached."""

    x_m: float
    y_m: float
    seqs: tuple[int, ...] = ()
    hold_s: float | None = None
    acceptance_radius_m: float = 0.25
    speed_mps: float | None = None  # on the leg into this target (a DO_CHANGE_SPEED before it)


@dataclass(frozen=True, slots=True)
class Planned:
    """A path (None: nothing to drive, stay at rest) and the items it reports, in order, as
    (seq, trajectory time)."""

    trajectory: PathTrajectory | None
    reaches: tuple[tuple[int, float], ...]


def mission_targets(steps: list[Step], from_seq: int, home_xy: tuple[float, float] | None
                    ) -> list[Target]:
    """The mission's places from item `from_seq` on: a NAV_DELAY is a hold at the place
    before it, a NAV_RETURN_TO_LAUNCH the way home."""
    out: list[Target] = []
    for step in steps:
        if step.seq < from_seq:
            continue
        if isinstance(step, WaypointStep):
            out.append(Target(step.x_m, step.y_m, (step.seq,), step.hold_s,
                              step.acceptance_radius_m, step.speed_mps))
        elif isinstance(step, DelayStep) and out:
            last = out[-1]
            out[-1] = replace(last, seqs=(*last.seqs, step.seq),
                              hold_s=(last.hold_s or 0.0) + step.delay_s)
        elif isinstance(step, ReturnStep) and home_xy is not None:
            out.append(Target(*home_xy, (step.seq,)))
        elif isinstance(step, DelayStep):
            out.append(Target(math.nan, math.nan, (step.seq,)))  # at the start: reached there
    return out


def plan_to(pose: Pose, targets: list[Target], cruise_mps: float, limits: PathLimits,
            end_heading_rad: float | None = None) -> Planned:
    """The path from `pose` through `targets`; PathError if the planner refuses it."""
    speed = max(pose.vx_mps, 0.0)
    moving = speed > MOVING_MPS
    done: list[tuple[int, float]] = []
    targets = list(targets)
    while targets and (math.isnan(targets[0].x_m) or (not moving and math.hypot(
            targets[0].x_m - pose.x_m, targets[0].y_m - pose.y_m) < REACHED_AT_START_M)):
        done.extend((seq, 0.0) for seq in targets.pop(0).seqs)
    if not targets:
        if end_heading_rad is None or moving:
            return Planned(None, tuple(done))
        segments = turn_in_place(pose.x_m, pose.y_m, pose.theta_rad, end_heading_rad, limits)
        mission = Mission((Waypoint(pose.x_m, pose.y_m),), cruise_mps, limits)
        return Planned(PathTrajectory(mission, segments), tuple(done))
    first = targets[0].speed_mps
    points = [Waypoint(pose.x_m, pose.y_m, speed_mps=first)]
    if moving:
        ahead = min(speed * speed / (2.0 * limits.decel_mps2),
                    0.5 * math.hypot(targets[0].x_m - pose.x_m, targets[0].y_m - pose.y_m))
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        points.append(Waypoint(pose.x_m + ahead * c, pose.y_m + ahead * s, speed_mps=first))
    for i, t in enumerate(targets):
        after = targets[i + 1].speed_mps if i + 1 < len(targets) else None
        points.append(Waypoint(t.x_m, t.y_m, t.hold_s, t.acceptance_radius_m, after))
    mission = Mission(tuple(points), cruise_mps, limits, pose.theta_rad,
                      speed if moving else 0.0, end_heading_rad)
    trajectory = PathTrajectory(mission)
    return Planned(trajectory, (*done, *reach_times(trajectory, targets)))


def reach_times(trajectory: PathTrajectory, targets: list[Target]) -> list[tuple[int, float]]:
    """When the desired path passes each target, in order: at the grid point closest to it
    in the first stretch, after where the previous target was passed, that comes within its
    acceptance radius (the planner's blends do, and a stop is a run's last point); at the
    closest grid point after the previous one if no stretch does. Vectorised per run: 200
    targets on one 3,000-point run take a few ms (Run.nearest on each would take 100)."""
    runs = trajectory.runs
    out: list[tuple[int, float]] = []
    run, first = 0, 0  # where the previous target was passed: run index, grid index
    for target in targets:
        best: tuple[float, int, int] | None = None  # distance, run, grid index
        for i in range(run, len(runs)):
            xy = runs[i].xy[first if i == run else 0:]
            d = np.hypot(xy[:, 0] - target.x_m, xy[:, 1] - target.y_m)
            offset = first if i == run else 0
            inside = np.flatnonzero(d <= target.acceptance_radius_m + 1e-3)
            if inside.size:
                gaps = np.flatnonzero(np.diff(inside) > 1)
                stretch = inside[: gaps[0] + 1] if gaps.size else inside
                j = int(stretch[np.argmin(d[stretch])])
                best = (float(d[j]), i, j + offset)
                break
            j = int(np.argmin(d))
            if best is None or d[j] < best[0]:
                best = (float(d[j]), i, j + offset)
        if best is None:
            out.extend((seq, trajectory.end_s) for seq in target.seqs)
            continue
        _, run, first = best
        out.extend((seq, runs[run].times_s[first]) for seq in target.seqs)
    return out


def safe_plan(pose: Pose, targets: list[Target], cruise_mps: float, limits: PathLimits,
              end_heading_rad: float | None = None) -> Planned | str:
    """`plan_to`, or why it could not plan (the text for a STATUSTEXT)."""
    try:
        return plan_to(pose, targets, cruise_mps, limits, end_heading_rad)
    except (PathError, ValueError) as exc:
        return f"no path: {exc}"[:50]
