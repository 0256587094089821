"""Desired trajectory: a natural cubic spline in time through waypoints (DESIGN.md §1, eq. 9).

scipy builds the spline (its natural boundary conditions are the paper's); evaluation runs
on the 1 kHz path in plain Python over the stored coefficients, which costs a few µs where a
scipy call costs tens.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline


class TrajectoryError(ValueError):
    """A trajectory the controller cannot follow; the message says why and where."""


@dataclass(frozen=True, slots=True)
class DesiredState:
    """p_od, θ_od, V_od, ω_d at one time, with the time derivatives of V_od and ω_d."""

    t_s: float
    x_m: float
    y_m: float
    theta_rad: float
    speed_mps: float
    omega_radps: float
    accel_mps2: float
    omega_dot_radps2: float


class SplineTrajectory:
    """p_od(t) through waypoints [t_s, x_m, y_m] with natural end conditions (ẍ = ÿ = 0)."""

    def __init__(self, waypoints: Sequence[Sequence[float]], min_speed_mps: float = 0.01) -> None:
        pts = np.asarray(waypoints, dtype=float)
        _check_waypoints(pts)
        t = pts[:, 0]
        self.start_s = float(t[0])
        self.end_s = float(t[-1])
        self._breaks = [float(v) for v in t[:-1]]
        cx = CubicSpline(t, pts[:, 1], bc_type="natural").c
        cy = CubicSpline(t, pts[:, 2], bc_type="natural").c
        # Per segment: (a3, a2, a1, a0) for x then y, in powers of (t − t_i); plain floats:
        # numpy scalars would make every figure downstream one (the desired state, the pose
        # the estimator starts from, the setpoints), each operation on them 3–10 × slower
        self._coef = [tuple(cx[:, i].tolist()) + tuple(cy[:, i].tolist())
                      for i in range(cx.shape[1])]
        self._check_speed(min_speed_mps)

    def _segment(self, t: float) -> tuple[float, tuple[float, ...]]:
        i = bisect.bisect_right(self._breaks, t) - 1
        i = min(max(i, 0), len(self._coef) - 1)
        return t - self._breaks[i], self._coef[i]

    def derivatives(self, t: float) -> tuple[float, ...]:
        """(x, ẋ, ẍ, x⃛, y, ẏ, ÿ, y⃛) at t, by Horner on the segment's cubic."""
        h, (a3, a2, a1, a0, b3, b2, b1, b0) = self._segment(t)
        return (
            ((a3 * h + a2) * h + a1) * h + a0,
            (3 * a3 * h + 2 * a2) * h + a1,
            6 * a3 * h + 2 * a2,
            6 * a3,
            ((b3 * h + b2) * h + b1) * h + b0,
            (3 * b3 * h + 2 * b2) * h + b1,
            6 * b3 * h + 2 * b2,
            6 * b3,
        )

    def at(self, t: float) -> DesiredState:
        """Eq. 9 (corrected): θ = atan2(ẏ, ẋ), V = |ṗ|, ω = (ẋÿ − ẏẍ)/(ẋ² + ẏ²)."""
        x, dx, ddx, dddx, y, dy, ddy, dddy = self.derivatives(t)
        v2 = dx * dx + dy * dy
        cross = dx * ddy - dy * ddx
        dot = dx * ddx + dy * ddy
        omega = cross / v2
        omega_dot = (dx * dddy - dy * dddx) / v2 - 2.0 * cross * dot / (v2 * v2)
        speed = math.sqrt(v2)
        return DesiredState(t, x, y, math.atan2(dy, dx), speed, omega, dot / speed, omega_dot)

    def segment_span(self, t: float) -> tuple[float, float]:
        """The stretch of constant kind around t (a path has runs, holds and pivots; a
        spline is one run)."""
        return self.start_s, self.end_s

    def nearest(self, x_m: float, y_m: float, step_s: float = 0.02) -> tuple[float, float]:
        """The time whose desired position is nearest (x, y), on a step_s grid, and that
        distance: where a vehicle that is on the path but not at its start resumes."""
        best_t, best_d2 = self.start_s, math.inf
        for t in np.arange(self.start_s, self.end_s, step_s):
            d = self.derivatives(float(t))
            d2 = (d[0] - x_m) ** 2 + (d[4] - y_m) ** 2
            if d2 < best_d2:
                best_t, best_d2 = float(t), d2
        return best_t, math.sqrt(best_d2)

    def _check_speed(self, min_speed_mps: float) -> None:
        """Reject a path that stops or reverses: Kanayama's law needs V_od > 0 (§1)."""
        for i, t0 in enumerate(self._breaks):
            t1 = self._breaks[i + 1] if i + 1 < len(self._breaks) else self.end_s
            for t in np.linspace(t0, t1, 101):
                _, dx, _, _, _, dy, _, _ = self.derivatives(float(t))
                speed = math.hypot(dx, dy)
                if speed <= min_speed_mps:
                    raise TrajectoryError(
                        f"desired speed V_od = {speed:.4f} m/s at t = {t:.3f} s (segment "
                        f"{i}) is not above {min_speed_mps} m/s: the tracking law needs "
                        "V_od > 0 everywhere; move the waypoints so the path does not stop"
                    )


def _check_waypoints(pts: np.ndarray) -> None:
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise TrajectoryError("waypoints must be a list of [t_s, x_m, y_m] triples")
    if pts.shape[0] < 2:
        raise TrajectoryError("a trajectory needs at least 2 waypoints")
    if not np.all(np.isfinite(pts)):
        raise TrajectoryError("waypoints must be finite numbers")
    steps = np.diff(pts[:, 0])
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise TrajectoryError(
            f"waypoint times must increase strictly: waypoint {k} has t = {pts[k, 0]} s "
            f"after t = {pts[k - 1, 0]} s"
        )
