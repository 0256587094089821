"""Natural spline trajectory: derivatives, eq. 9, and rejection of paths that stop."""

import math

import numpy as np
import pytest

from daemon.core.trajectory import SplineTrajectory, TrajectoryError

WAYPOINTS = [[0, 0, 0], [4, 2, 0], [8, 4, 1], [12, 5, 3]]


def test_passes_through_waypoints_with_natural_ends():
    traj = SplineTrajectory(WAYPOINTS)
    for t, x, y in WAYPOINTS:
        d = traj.derivatives(t)
        assert (d[0], d[4]) == pytest.approx((x, y), abs=1e-12)
    for t in (0, 12):
        d = traj.derivatives(t)
        assert (d[2], d[6]) == pytest.approx((0, 0), abs=1e-12)


@pytest.mark.parametrize("t", np.linspace(0.3, 11.7, 17))
def test_derivatives_match_finite_differences(t):
    traj = SplineTrajectory(WAYPOINTS)
    h = 1e-5
    a, b = traj.at(t - h), traj.at(t + h)
    now = traj.at(t)
    assert now.omega_radps == pytest.approx(
        math.remainder(b.theta_rad - a.theta_rad, math.tau) / (2 * h), rel=1e-5, abs=1e-8)
    assert now.accel_mps2 == pytest.approx((b.speed_mps - a.speed_mps) / (2 * h), rel=1e-5,
                                           abs=1e-8)
    assert now.omega_dot_radps2 == pytest.approx(
        (b.omega_radps - a.omega_radps) / (2 * h), rel=1e-4, abs=1e-6)
    xa, xb = traj.derivatives(t - h), traj.derivatives(t + h)
    d = traj.derivatives(t)
    for i in (0, 1, 2, 4, 5, 6):
        assert d[i + 1] == pytest.approx((xb[i] - xa[i]) / (2 * h), rel=1e-5, abs=1e-7)


def test_eq9_on_a_circle():
    """On a circle of radius R at speed V: θ̇ = ω = V/R, V_od = V."""
    r, v = 2.0, 0.5
    ts = np.linspace(0, 20, 81)
    pts = [[t, r * math.sin(v * t / r), r * (1 - math.cos(v * t / r))] for t in ts]
    d = SplineTrajectory(pts).at(10.0)
    assert d.speed_mps == pytest.approx(v, rel=1e-4)
    assert d.omega_radps == pytest.approx(v / r, rel=1e-3)
    assert d.theta_rad == pytest.approx(math.remainder(v * 10 / r, math.tau), abs=1e-4)


def test_path_that_stops_is_rejected_with_the_time():
    with pytest.raises(TrajectoryError, match=r"V_od = .* at t = "):
        SplineTrajectory([[0, 0, 0], [2, 1, 0], [4, 1, 0], [6, 2, 0]])


@pytest.mark.parametrize(("waypoints", "message"), [
    ([[0, 0, 0]], "at least 2"),
    ([[0, 0, 0], [0, 1, 0]], "increase strictly"),
    ([[0, 0, 0], [1, math.nan, 0]], "finite"),
    ([[0, 0], [1, 1]], r"\[t_s, x_m, y_m\]"),
])
def test_bad_waypoints_are_explained(waypoints, message):
    with pytest.raises(TrajectoryError, match=message):
        SplineTrajectory(waypoints)


def test_the_desired_state_is_plain_floats():
    """numpy scalars from the spline's coefficients would make the pose the estimator starts
    from, the law's errors and the setpoints numpy scalars too: every operation on them in
    the 1 kHz path 3–10 × slower (round() 11 ×), with the same values."""
    d = SplineTrajectory(WAYPOINTS).at(5.5)
    values = (d.t_s, d.x_m, d.y_m, d.theta_rad, d.speed_mps, d.omega_radps, d.accel_mps2,
              d.omega_dot_radps2)
    assert {type(v) for v in values} == {float}
