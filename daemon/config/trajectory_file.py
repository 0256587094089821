"""The trajectory the daemon follows, read from a scenario file: its `trajectory:` block (a
timed spline) or its `path:` block (a mission of waypoints without times, planned by
daemon/core/path).

Scenario files (config/scenarios/*.yaml) also describe the simulated world: soil, vehicle
overrides, sensors. Those keys are the simulator's (sim/scenario/files.py validates them);
the daemon reads only the block it drives, so the vehicle's service never loads the soil
catalogue or the sensor presets.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

from pydantic import Discriminator, Field, Tag, field_validator

from daemon.config.settings import setting
from daemon.config.yamlconf import TAG_PREFIX, ConfigError, Strict, parse_yaml, validate
from daemon.core.path import Mission, PathError, PathLimits, PathTrajectory, Waypoint
from daemon.core.trajectory import SplineTrajectory, TrajectoryError

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class TrajectorySpec(Strict):
    """`trajectory.waypoints`: [t_s, x_m, y_m] points of the natural cubic spline (eq. 9)."""

    waypoints: list[tuple[float, float, float]]

    @field_validator("waypoints")
    @classmethod
    def _finite(cls, v: list[tuple[float, float, float]]) -> list[tuple[float, float, float]]:
        if not all(math.isfinite(c) for p in v for c in p):
            raise ValueError("every waypoint [t_s, x_m, y_m] must be finite")
        return v


class WaypointSpec(Strict):
    """A waypoint with options: `hold_s` stops there (0: stop, go on at once)."""

    x_m: float
    y_m: float
    hold_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    acceptance_radius_m: Positive = 0.25
    speed_mps: Positive | None = None

    def to_waypoint(self) -> Waypoint:
        return Waypoint(self.x_m, self.y_m, self.hold_s, self.acceptance_radius_m,
                        self.speed_mps)


_PLANNED = "a path keeps the limits it was planned with"


class PathLimitsSpec(Strict):
    """`path.limits`: what the ground and the vehicle allow along the path (a scenario's
    path, and the paths crawlerd plans for a ground station: config `gcs.path`)."""

    accel_mps2: Positive = setting(0.5, "along the path", locked=_PLANNED)
    decel_mps2: Positive = setting(
        0.5, "along the path (a GCS HOLD stops at safety.stop_decel_mps2)", locked=_PLANNED)
    lateral_accel_mps2: Positive = setting(0.3, "in blended corners", locked=_PLANNED)
    turn_rate_radps: Positive = setting(1.0, "in pivots and corners", locked=_PLANNED)
    turn_accel_radps2: Positive = setting(2.0, "in pivots and corners", locked=_PLANNED)
    pivot_angle_deg: Annotated[float, Field(gt=0, le=180, allow_inf_nan=False)] = setting(
        60.0, "sharper corners are stop, pivot, go (ArduPilot's WP_PIVOT_ANGLE)",
        locked=_PLANNED)

    def resolve(self) -> PathLimits:
        return PathLimits(self.accel_mps2, self.decel_mps2, self.lateral_accel_mps2,
                          self.turn_rate_radps, self.turn_accel_radps2,
                          math.radians(self.pivot_angle_deg))


PointOrOptions = Annotated[
    Annotated[tuple[float, float], Tag(f"{TAG_PREFIX}point")]
    | Annotated[WaypointSpec, Tag(f"{TAG_PREFIX}options")],
    Discriminator(lambda v: f"{TAG_PREFIX}options" if isinstance(v, dict)
                  else f"{TAG_PREFIX}point"),
]


class PathSpec(Strict):
    """`path:` a mission: waypoints [x_m, y_m] (or with options), planned at the cruise
    speed within the limits; the vehicle ends at rest on the last waypoint."""

    cruise_speed_mps: Positive
    start_heading_deg: Annotated[float, Field(allow_inf_nan=False)] | None = None
    limits: PathLimitsSpec = PathLimitsSpec()
    waypoints: list[PointOrOptions]

    def mission(self) -> Mission:
        points = tuple(Waypoint(*p) if isinstance(p, tuple) else p.to_waypoint()
                       for p in self.waypoints)
        heading = None if self.start_heading_deg is None else math.radians(
            self.start_heading_deg)
        return Mission(points, self.cruise_speed_mps, self.limits.resolve(), heading)


def build_path(spec: PathSpec, source: str, lines: dict) -> PathTrajectory:
    """The planned path; a mission the planner refuses is a ConfigError at the waypoint's
    line (or the block's)."""
    try:
        return PathTrajectory(spec.mission())
    except PathError as exc:
        loc = ("path",) if exc.waypoint is None else ("path", "waypoints", exc.waypoint)
        raise ConfigError(f"{source}:{lines.get(loc, '?')}: path: {exc}") from None


def build_trajectory(spec: TrajectorySpec, source: str, lines: dict) -> SplineTrajectory:
    """The spline through the waypoints; a path it refuses is a ConfigError at their line."""
    try:
        return SplineTrajectory(spec.waypoints)
    except TrajectoryError as exc:
        where = f"{source}:{lines.get(('trajectory', 'waypoints'), '?')}"
        raise ConfigError(f"{where}: trajectory.waypoints: {exc}") from None


def read_yaml(path: Path) -> tuple[object, dict]:
    """A YAML file's data and the line of each key; an unreadable file is a ConfigError."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from exc
    return parse_yaml(text, str(path))


def load_trajectory(path: Path) -> SplineTrajectory | PathTrajectory:
    """The trajectory (or path) of a scenario file; errors name the file, line and key."""
    data, lines = read_yaml(path)
    blocks = [k for k in ("trajectory", "path") if isinstance(data, dict) and k in data]
    if len(blocks) != 1:
        raise ConfigError(f"{path}: {'both' if blocks else 'neither'} trajectory: "
                          "and path: (a scenario file, config/scenarios/*.yaml, has one)")
    if blocks == ["path"]:
        spec = validate(PathSpec, data["path"], str(path), lines, ("path",))
        return build_path(spec, str(path), lines)
    spec = validate(TrajectorySpec, data["trajectory"], str(path), lines, ("trajectory",))
    return build_trajectory(spec, str(path), lines)
