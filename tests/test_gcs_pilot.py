"""The pilot (daemon/gcs/pilot.py) and its paths (daemon/gcs/plan.py): what the loop is ordered
for each mode, MISSION_ITEM_REACHED from the loop's progress, the failsafe's HOLD acting, a
speed change re-planning from a moving vehicle; against a scripted pymavlink ground station
over real UDP, the loop's side given as the `LoopView` it publishes (its order and clock)."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import replace

import pytest

from daemon.core.path import PathLimits
from daemon.core.path.segments import Pivot
from daemon.gcs.mission_items import DelayStep, ReturnStep, WaypointStep
from daemon.gcs.modes import RoverMode
from daemon.gcs.observe import LoopView
from daemon.gcs.pilot import Pilot
from daemon.gcs.plan import Target, mission_targets, plan_to
from daemon.gcs.snapshot import Pose
from daemon.runtime.loop import ZERO, CycleRecord
from daemon.runtime.orders import Order
from drivers.mavlink.wire import mavlink
from tests.gcs_bench import READY, Bench, of, texts
from tests.test_gcs_mission import RTL, SPEED, item, upload

M = mavlink
LIMITS = PathLimits()


class Piloted:
    """A Bench whose vehicle a Pilot obeys; `loop_order`/`elapsed_s` stand for the loop."""

    def __init__(self, timeout_s: float = 5.0) -> None:
        from daemon.gcs.vehicle import GcsSettings
        # the supervisor tracks from the start under a GCS: the pilot decides what to drive
        self.bench = Bench(replace(READY, supervisor_state="tracking"),
                           settings=GcsSettings(failsafe_timeout_s=timeout_s))
        self.orders: list[Order] = []
        self.pilot = Pilot(self.bench.vehicle, self.orders.append, LIMITS)
        self.elapsed_s = 0.0

    def step(self, sim_s: float = 0.05) -> None:
        """Pump the link, then the pilot, with the loop following its latest order."""
        self.bench.pump(sim_s=sim_s)
        snap = self.bench.snap
        view = LoopView(CycleRecord(snap.t_s, None, None, ZERO, None), None, snap.frame, True,
                        None, self.orders[-1] if self.orders else None, self.elapsed_s)
        self.pilot.step(view, snap)
        self.bench.pump(sim_s=0.02)  # what the pilot had the vehicle say goes out

    def command(self, command: int, *params: float) -> None:
        self.bench.command(command, *params)
        self.step()


@pytest.fixture
def piloted() -> Iterator[Piloted]:
    p = Piloted()
    p.bench.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0,
                                             3))
    yield p
    p.bench.close()


def auto(p: Piloted) -> None:
    p.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    p.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RoverMode.AUTO)


def test_a_mission_is_ordered_reached_item_by_item_completed_then_held(piloted: Piloted) -> None:
    p = piloted
    upload(p.bench, [item(0), item(1, east_m=3.0), item(2, east_m=3.0, north_m=2.0)])
    p.step()
    assert p.orders[-1].trajectory is None  # disarmed: stop
    auto(p)
    order = p.orders[-1]
    traj = order.trajectory
    assert traj is not None and traj.pivots  # 90° at (3, 0): stop, pivot, go
    end = traj.at(traj.end_s)
    assert (end.x_m, end.y_m) == pytest.approx((3.0, 2.0), abs=0.01)  # degE7: ~1 cm
    p.elapsed_s = traj.segments[0].end_s  # the loop at the corner
    p.step()
    assert [m.seq for m in of("MISSION_ITEM_REACHED", p.bench.heard)] == [1]
    p.elapsed_s = traj.end_s
    p.bench.snap = replace(p.bench.snap, pose=Pose(2.9, 2.0, math.pi / 2),
                           supervisor_state="fault")  # a fault stopped it short: not done
    p.step()
    assert not any(t == "Mission complete" for t in texts(p.bench.heard))
    p.bench.snap = replace(p.bench.snap, pose=Pose(3.0, 2.0, math.pi / 2),
                           supervisor_state="tracking")  # at rest there
    p.step()
    assert [m.seq for m in of("MISSION_ITEM_REACHED", p.bench.heard)] == [1, 2]
    assert "Mission complete" in texts(p.bench.heard)
    current = of("MISSION_CURRENT", p.bench.heard)[-1]
    assert current.mission_state == M.MISSION_STATE_COMPLETE
    assert p.bench.vehicle.mode is RoverMode.HOLD
    p.step()
    assert p.orders[-1].trajectory is None and len(p.orders) == 4  # disarmed, armed, AUTO


def test_the_gcs_failsafe_holds_the_vehicle(piloted: Piloted) -> None:
    p = piloted
    upload(p.bench, [item(0), item(1, east_m=5.0)])
    auto(p)
    assert p.orders[-1].trajectory is not None
    p.bench.pump(sim_s=6.0)  # no heartbeat from the GCS for more than 5 s
    p.step()
    assert p.bench.vehicle.mode is RoverMode.HOLD and p.bench.vehicle.failsafes == 1
    assert p.orders[-1].trajectory is None  # the loop is told to stop
    assert any(t.startswith("GCS failsafe") for t in texts(p.bench.heard))


def test_change_speed_replans_from_the_moving_vehicle_without_a_pivot(piloted: Piloted) -> None:
    p = piloted
    upload(p.bench, [item(0), item(1, east_m=8.0)])
    auto(p)
    p.bench.snap = replace(p.bench.snap, pose=Pose(2.0, 0.0, 0.0, vx_mps=0.5))
    p.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 1.0, -1)
    traj = p.orders[-1].trajectory
    assert traj is not None and len(p.orders) == 3 and not traj.pivots
    start = traj.at(0.0)
    assert (start.x_m, start.speed_mps) == pytest.approx((2.0, 0.5))
    assert max(traj.at(t / 10).speed_mps for t in range(int(traj.end_s * 10))) \
        == pytest.approx(1.0)


def test_rtl_goes_home_and_guided_goes_to_a_point_or_turns_in_place(piloted: Piloted) -> None:
    p = piloted
    p.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # home: the origin
    p.bench.snap = replace(p.bench.snap, pose=Pose(2.0, 1.0, 0.0))
    p.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    rtl = p.orders[-1].trajectory
    assert rtl is not None and rtl.pivots
    assert (rtl.at(rtl.end_s).x_m, rtl.at(rtl.end_s).y_m) == pytest.approx((0.0, 0.0))
    p.elapsed_s = rtl.end_s
    p.bench.snap = replace(p.bench.snap, pose=Pose(0.0, 0.0, math.pi))
    p.step()
    assert p.orders[-1].trajectory is None  # there: stopped, still in RTL
    assert p.bench.vehicle.mode is RoverMode.RTL
    p.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RoverMode.GUIDED)
    assert p.orders[-1].trajectory is None  # GUIDED without a target: stand still
    mask = 0b0000_1001_1111_1000 & ~M.POSITION_TARGET_TYPEMASK_YAW_IGNORE  # yaw only
    mask |= M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    p.bench.send(M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0.0, 0))  # north
    p.step()
    turn = p.orders[-1].trajectory
    assert turn is not None and isinstance(turn.segments[0], Pivot)
    final = turn.at(turn.end_s)
    assert (final.x_m, final.y_m) == pytest.approx((0.0, 0.0))
    assert math.cos(final.theta_rad - math.pi / 2) == pytest.approx(1.0)


def test_mission_targets_fold_delays_speeds_and_the_return_home() -> None:
    steps = [WaypointStep(1, 4.0, 0.0, None, 0.25, None), DelayStep(2, 1.5),
             WaypointStep(4, 4.0, 4.0, 2.0, 0.1, 0.3), ReturnStep(5)]
    targets = mission_targets(steps, 1, (0.0, 0.0))
    assert targets == [Target(4.0, 0.0, (1, 2), 1.5), Target(4.0, 4.0, (4,), 2.0, 0.1, 0.3),
                       Target(0.0, 0.0, (5,))]
    assert mission_targets(steps, 4, (0.0, 0.0))[0].seqs == (4,)
    planned = plan_to(Pose(0.0, 0.0, 0.0), targets, 0.5, LIMITS)
    times = [t for _, t in planned.reaches]
    assert [s for s, _ in planned.reaches] == [1, 2, 4, 5] and times == sorted(times)
    traj = planned.trajectory
    assert traj is not None and len(traj.stops) == 3  # each sharp corner and the end
    # the leg into item 4 at item 3's 0.3 m/s
    leg = traj.runs[1]
    assert max(leg.at(t).speed_mps for t in (leg.start_s + k * 0.5 for k in range(40))) \
        == pytest.approx(0.3)


def test_two_hundred_waypoints_plan_off_the_loop_in_tens_of_ms() -> None:
    """The work the GCS thread carries so that the loop does not, in the thread's CPU time
    (wall time on a shared host measures the other processes too): 30-40 ms on a quiet
    core, printed; asserted only against an order-of-magnitude regression."""
    targets = [Target(2.0 * i, 0.3 * (i % 2), (i + 1,)) for i in range(200)]
    plan_to(Pose(0.0, 0.0, 0.0), targets[:3], 1.0, LIMITS)  # first-call costs aside
    start = time.thread_time()
    planned = plan_to(Pose(0.0, 0.0, 0.0), targets, 1.0, LIMITS)
    took = time.thread_time() - start
    print(f"200 waypoints planned with their reach times in {took * 1e3:.1f} ms of CPU")
    assert len(planned.reaches) == 200 and took < 0.5


def test_disarm_and_hold_stop_the_loop(piloted: Piloted) -> None:
    p = piloted
    upload(p.bench, [item(0), item(1, east_m=5.0), item(2, SPEED, params=(1, 0.4, -1, 0),
                                                         frame=2), item(3, RTL, frame=2)])
    auto(p)
    assert p.orders[-1].trajectory is not None
    p.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RoverMode.HOLD)
    assert p.orders[-1].trajectory is None
    auto(p)
    assert p.orders[-1].trajectory is not None
    p.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert p.orders[-1].trajectory is None and not p.bench.vehicle.armed
    assert READY.pose is not None
