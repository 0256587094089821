"""The trajectory the daemon follows, read from the `trajectory:` block of a scenario file.

Scenario files (config/scenarios/*.yaml) also describe the simulated world: soil, vehicle
overrides, sensors. Those keys are the simulator's (sim/scenario/files.py validates them);
the daemon reads only the block it drives, so the vehicle's service never loads the soil
catalogue or the sensor presets.
"""

from __future__ import annotations

import math
from pathlib import Path

from pydantic import field_validator

from daemon.config.yamlconf import ConfigError, Strict, parse_yaml, validate
from daemon.core.trajectory import SplineTrajectory, TrajectoryError


class TrajectorySpec(Strict):
    """`trajectory.waypoints`: [t_s, x_m, y_m] points of the natural cubic spline (eq. 9)."""

    waypoints: list[tuple[float, float, float]]

    @field_validator("waypoints")
    @classmethod
    def _finite(cls, v: list[tuple[float, float, float]]) -> list[tuple[float, float, float]]:
        if not all(math.isfinite(c) for p in v for c in p):
            raise ValueError("every waypoint [t_s, x_m, y_m] must be finite")
        return v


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


def load_trajectory(path: Path) -> SplineTrajectory:
    """The trajectory of a scenario file; errors name the file, the line and the key."""
    data, lines = read_yaml(path)
    if not isinstance(data, dict) or "trajectory" not in data:
        raise ConfigError(f"{path}: no trajectory: block (a scenario file, "
                          "config/scenarios/*.yaml)")
    spec = validate(TrajectorySpec, data["trajectory"], str(path), lines, ("trajectory",))
    return build_trajectory(spec, str(path), lines)
