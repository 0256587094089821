"""Paths from waypoints (daemon/core/path): limits, stops, corners, refused missions."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from daemon.core.path import Mission, PathError, PathLimits, PathTrajectory, Waypoint
from daemon.core.path.segments import Hold, Pivot, Run

TOL = 1e-6


def sample(traj: PathTrajectory, step_s: float = 0.005) -> list:
    return [traj.at(t) for t in np.arange(traj.start_s, traj.end_s + step_s, step_s)]


coordinate = st.floats(-10.0, 10.0)
waypoint = st.builds(Waypoint, coordinate, coordinate,
                     st.one_of(st.none(), st.floats(0.0, 2.0)),
                     st.floats(0.02, 1.0), st.one_of(st.none(), st.floats(0.1, 1.5)))
limits = st.builds(PathLimits, st.floats(0.05, 2.0), st.floats(0.05, 2.0),
                   st.floats(0.05, 2.0), st.floats(0.1, 3.0), st.floats(0.1, 5.0),
                   st.floats(math.radians(10), math.radians(170)))


def _distinct(points: list[Waypoint]) -> bool:
    return all(math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) > 0.05
               for a, b in itertools.pairwise(points))


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(waypoint, min_size=2, max_size=8).filter(_distinct), st.floats(0.1, 1.5),
       limits)
def test_profile_keeps_every_limit_and_stops_where_asked(points, cruise, lim):
    traj = PathTrajectory(Mission(tuple(points), cruise, lim))
    top = max([cruise, *(w.speed_mps for w in points if w.speed_mps is not None)])
    states = sample(traj, 0.02)
    for d in states:
        v, w = d.speed_mps, d.omega_radps
        assert -TOL <= v <= top + TOL
        assert abs(w) <= lim.turn_rate_radps + TOL
        assert abs(v * w) <= lim.lateral_accel_mps2 + TOL  # V² κ
        assert -lim.decel_mps2 - TOL <= d.accel_mps2 <= lim.accel_mps2 + TOL
        assert abs(d.omega_dot_radps2) <= lim.turn_accel_radps2 + TOL
    # the reported rates are the states' real rates (finite differences, 20 ms)
    v = np.array([d.speed_mps for d in states])
    w = np.array([d.omega_radps for d in states])
    assert np.all(np.abs(np.diff(v)) <= 0.02 * max(lim.accel_mps2, lim.decel_mps2) + 1e-6)
    assert np.all(np.abs(np.diff(w)) <= 0.02 * lim.turn_accel_radps2 + 1e-6)
    # at rest at every stop, and at the end, on the waypoint
    for hold in traj.stops:
        for t in (hold.start_s, hold.end_s):
            d = traj.at(t)
            assert d.speed_mps == 0.0
            assert math.hypot(d.x_m - hold.x_m, d.y_m - hold.y_m) < 1e-9
    asked = [w for w in points[1:-1] if w.stops]
    assert len(traj.stops) >= len(asked) + 1
    end = traj.at(traj.end_s)
    assert (end.x_m, end.y_m) == pytest.approx((points[-1].x_m, points[-1].y_m), abs=1e-6)


def test_collinear_waypoints_plan_as_one_straight_leg():
    traj = PathTrajectory(Mission((Waypoint(0, 0), Waypoint(1, 0), Waypoint(2.5, 0),
                                   Waypoint(5, 0)), 0.5))
    assert [type(s) for s in traj.segments] == [Run, Hold]
    states = sample(traj)
    assert max(d.speed_mps for d in states) == pytest.approx(0.5)
    assert all(abs(d.y_m) < 1e-12 and d.omega_radps == 0.0 for d in states)
    # rest only at the two ends
    moving = [d.speed_mps > 0 for d in states]
    assert moving.index(True) == 1 and all(moving[1:-1][:-5])


def test_repeated_waypoints_are_merged():
    once = PathTrajectory(Mission((Waypoint(0, 0), Waypoint(2, 0), Waypoint(3, 1.5)), 0.5))
    twice = PathTrajectory(Mission((Waypoint(0, 0), Waypoint(2, 0), Waypoint(2, 0),
                                    Waypoint(2.0000001, 0), Waypoint(3, 1.5)), 0.5))
    assert twice.end_s == pytest.approx(once.end_s, abs=1e-9)
    assert twice.at(4.0) == once.at(4.0)


def test_a_repeated_stop_keeps_its_hold():
    traj = PathTrajectory(Mission((Waypoint(0, 0), Waypoint(2, 0), Waypoint(2, 0, hold_s=3.0),
                                   Waypoint(4, 0)), 0.5))
    holds = [s for s in traj.stops if s.end_s > s.start_s]
    assert len(holds) == 1 and holds[0].end_s - holds[0].start_s == pytest.approx(3.0)


def test_corners_above_the_pivot_angle_stop_and_pivot_below_blend():
    sharp = PathTrajectory(Mission((Waypoint(0, 0), Waypoint(3, 0), Waypoint(3, 3)), 0.5))
    assert [type(s) for s in sharp.segments] == [Run, Hold, Pivot, Run, Hold]
    pivot = sharp.pivots[0]
    assert pivot.target_rad == pytest.approx(math.pi / 2)
    for t in np.linspace(pivot.start_s, pivot.end_s, 50):
        d = sharp.at(t)
        assert d.speed_mps == 0.0 and (d.x_m, d.y_m) == (3.0, 0.0)
    gentle = PathTrajectory(Mission((Waypoint(0, 0), Waypoint(3, 0), Waypoint(6, 1.5)), 0.5))
    assert [type(s) for s in gentle.segments] == [Run, Hold]
    apex = min(math.hypot(x - 3, y) for x, y in gentle.path_xy())
    assert 0.0 < apex <= 0.25 + 1e-6  # within the default acceptance radius


def test_a_stop_mid_path_holds_and_resumes():
    traj = PathTrajectory(Mission((Waypoint(0, 0), Waypoint(2, 0, hold_s=2.0), Waypoint(4, 0)),
                                  0.5))
    hold = next(s for s in traj.stops if s.end_s > s.start_s)
    assert hold.end_s - hold.start_s == pytest.approx(2.0)
    assert traj.at(hold.start_s + 1.0).speed_mps == 0.0
    assert traj.at(hold.end_s + 1.0).speed_mps > 0.0


@pytest.mark.parametrize(("points", "kwargs", "message"), [
    ([(0, 0)], {}, "at least 2"),
    ([(0, 0), (0, 0)], {}, "at least 2"),
    ([(0, 0), (math.nan, 1)], {}, "waypoint 1: x_m"),
    ([(0, 0), (1, 1), (2, math.inf)], {}, "waypoint 2: y_m"),
    ([(0, 0), (1, 2e9)], {}, "waypoint 1: y_m = 2000000000.0: beyond"),
    ([(0, 0), (1, 0)], {"cruise": -0.5}, "cruise_speed_mps = -0.5"),
    ([(0, 0), (1, 0)], {"limits": PathLimits(accel_mps2=-1)}, "limits.accel_mps2 = -1"),
    ([(0, 0), (1, 0)], {"limits": PathLimits(turn_rate_radps=0)}, "limits.turn_rate_radps"),
])
def test_refused_missions_name_the_waypoint_and_key(points, kwargs, message):
    mission = Mission(tuple(Waypoint(x, y) for x, y in points), kwargs.get("cruise", 0.5),
                      kwargs.get("limits", PathLimits()))
    with pytest.raises(PathError, match=message.replace("(", r"\(")):
        PathTrajectory(mission)


def test_a_waypoint_option_out_of_range_is_named():
    bad = Mission((Waypoint(0, 0), Waypoint(1, 0, speed_mps=-1.0)), 0.5)
    with pytest.raises(PathError, match=r"waypoint 1: speed_mps = -1\.0"):
        PathTrajectory(bad)
    bad = Mission((Waypoint(0, 0), Waypoint(1, 0, hold_s=math.nan)), 0.5)
    with pytest.raises(PathError, match="waypoint 1: hold_s = nan"):
        PathTrajectory(bad)


def test_nearest_finds_the_time_on_the_path():
    traj = PathTrajectory(Mission((Waypoint(0, 0), Waypoint(4, 0), Waypoint(4, 4)), 0.5))
    t, dist = traj.nearest(2.0, 0.05)
    assert dist == pytest.approx(0.05, abs=1e-9)
    assert traj.at(t).x_m == pytest.approx(2.0, abs=0.06)
