"""A planned path as the controllers take a trajectory (the interface of
daemon/core/trajectory.py's SplineTrajectory: `at(t)`, `start_s`, `end_s`, `nearest`), plus
what a path has and a spline has not: its segments, stops and pivots."""

from __future__ import annotations

import bisect
import math

import numpy as np

from daemon.core.path.mission import Mission
from daemon.core.path.plan import plan_path
from daemon.core.path.segments import Hold, Pivot, Run, Segment
from daemon.core.trajectory import DesiredState


class PathTrajectory:
    """Desired state along a mission: runs with V_od ≥ 0 (zero only at their ends), holds and
    pivots with V_od = 0. Before the start and after the end: at rest there."""

    def __init__(self, mission: Mission, segments: list[Segment] | None = None) -> None:
        """The mission planned (daemon/core/path/plan.py), or `segments` already planned for
        it (a turn in place: plan.turn_in_place)."""
        self.mission = mission
        self.segments: list[Segment] = segments or plan_path(mission)
        self.start_s = 0.0
        self.end_s = self.segments[-1].end_s
        self._starts = [seg.start_s for seg in self.segments]

    def segment(self, t: float) -> Segment:
        """The segment that holds time t (the first or the last outside the plan)."""
        i = bisect.bisect_right(self._starts, t) - 1
        return self.segments[min(max(i, 0), len(self.segments) - 1)]

    def segment_span(self, t: float) -> tuple[float, float]:
        seg = self.segment(t)
        return seg.start_s, seg.end_s

    def at(self, t: float) -> DesiredState:
        return self.segment(t).at(min(max(t, self.start_s), self.end_s))

    @property
    def runs(self) -> list[Run]:
        return [s for s in self.segments if isinstance(s, Run)]

    @property
    def pivots(self) -> list[Pivot]:
        return [s for s in self.segments if isinstance(s, Pivot)]

    @property
    def stops(self) -> list[Hold]:
        return [s for s in self.segments if isinstance(s, Hold)]

    def path_xy(self) -> np.ndarray:
        """Every grid point of every run: the path's geometry, for cross-track distances."""
        return np.concatenate([r.xy for r in self.runs])

    def nearest(self, x_m: float, y_m: float, step_s: float = 0.02) -> tuple[float, float]:
        """The time whose desired position is nearest (x, y) and that distance: exact on the
        runs' polylines (`step_s`, the spline's search grid, is not needed here)."""
        best = (self.start_s, math.inf)
        for run in self.runs:
            t, d = run.nearest(x_m, y_m)
            if d < best[1]:
                best = (t, d)
        return best
