"""Missions as a vehicle drives them: paths from waypoints, speed profiles, stops, pivots."""

from daemon.core.path.mission import Mission, PathError, PathLimits, Waypoint
from daemon.core.path.trajectory import PathTrajectory

__all__ = ["Mission", "PathError", "PathLimits", "PathTrajectory", "Waypoint"]
