"""Plane geometry of the two frames the samples are in: the ground frame Σ_U (x east,
y north) and the body frame Σ_R (X_R forward, Y_R left), θ the heading of Σ_R in Σ_U.

Here, at the lowest layer, because the MAVLink driver wraps headings, the core rotates
between the frames (eqs. 11, 13, 14), and the safety monitor, the telemetry and the
simulator score the same position error.
"""

from __future__ import annotations

import math


def to_body(east_m: float, north_m: float, theta_rad: float) -> tuple[float, float]:
    """R(−θ)·v: a ground-frame vector (or velocity) in the body frame (eq. 14)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return c * east_m + s * north_m, -s * east_m + c * north_m


def to_ground(forward_m: float, left_m: float, theta_rad: float, *,
              origin_east_m: float = 0.0, origin_north_m: float = 0.0) -> tuple[float, float]:
    """origin + R(θ)·v: a body-frame vector (or velocity) in the ground frame; with the
    origin at a body's position, where its point v is (eqs. 11, 13)."""
    c, s = math.cos(theta_rad), math.sin(theta_rad)
    return (origin_east_m + c * forward_m - s * left_m,
            origin_north_m + s * forward_m + c * left_m)


def wrap_angle(angle_rad: float) -> float:
    """The angle in [−π, π], exactly (math.remainder is exact, atan2(sin, cos) is not)."""
    return math.remainder(angle_rad, math.tau)


def position_error_m(desired_x_m: float, desired_y_m: float, x_m: float, y_m: float
                     ) -> float:
    """|p_od − p_o|: the distance from a point to where it should be (Figure 6's error)."""
    return math.hypot(desired_x_m - x_m, desired_y_m - y_m)
