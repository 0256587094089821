"""The GCS thread's side of obeying a ground station (`gcs.autostart: false`).

After each poll of the link, `Pilot.step` compares what the ground station asks for
(GcsVehicle: armed, mode, mission start, GUIDED target, speed) with what it last ordered;
on a change it plans the path here, on the GCS thread (daemon/gcs/plan.py: ~50 ms for 200
waypoints, far past a 1 ms cycle), and offers the finished `Order` to the loop, which takes
it at its next cycle boundary (daemon/runtime/orders.py). It then watches the loop's
progress along that order's trajectory and reports MISSION_ITEM_REACHED and the mission's
end through GcsVehicle `reached`/`completed`.

What each state is, for the loop:
- disarmed, HOLD, GUIDED without a target, or a plan that failed: stop. The tracks ramp to
  zero at safety.stop_decel_mps2 and stay at zero with the drives enabled (not quick
  stop, not disabled: an enabled velocity loop at zero holds the tracks against rolling,
  and arming is then immediate, with no CiA 402 re-enable that could fail at that moment);
- AUTO: the mission from its current item, from where the vehicle is;
- RTL: a path home, then stopped there (still RTL, as ArduPilot Rover);
- GUIDED: a path to the target point (then a pivot to its yaw, if given), or a pivot in
  place to a yaw-only target, then stopped.
A path's end is held actively (eq. 15r on its last point) until the vehicle is still, then
the order becomes a stop: the belts at zero rather than servoing on estimate noise.
A DO_CHANGE_SPEED in AUTO, RTL or GUIDED re-plans from where the vehicle is, at its speed.
"""

from __future__ import annotations

from collections.abc import Callable

from daemon.core.path import PathLimits
from daemon.gcs.modes import RoverMode
from daemon.gcs.observe import LoopView
from daemon.gcs.plan import Planned, Target, mission_targets, safe_plan
from daemon.gcs.snapshot import Pose, VehicleSnapshot
from daemon.gcs.vehicle import GcsVehicle
from daemon.runtime.orders import Order
from drivers.mavlink.wire import mavlink

AT_REST_MPS = 0.01
AT_REST_RADPS = 0.02
SETTLE_MAX_S = 3.0
"""A mission is complete when the path has ended and the vehicle is at rest (speed under
AT_REST_MPS, yaw rate under AT_REST_RADPS) while the supervisor lets it track, or when the
path's clock (which runs only then) is this far past its end. A vehicle a fault stopped
short of the end is at rest too: it is not done until tracking resumed and brought it
there."""
TRACKING = frozenset({"tracking", "degraded"})


class Pilot:
    def __init__(self, vehicle: GcsVehicle, offer: Callable[[Order], None],
                 limits: PathLimits) -> None:
        self.vehicle = vehicle
        self.limits = limits
        self._offer = offer
        self._key: tuple[object, ...] | None = None
        self._order: Order | None = None
        self._reaches: list[tuple[int, float]] = []
        self._mission = False  # the order flies the mission: its end completes it
        self._serial = 0
        self.plans = 0
        self.plan_failures = 0

    def _wanted(self) -> tuple[object, ...]:
        """What the ground station asks for, as a key: a new key is a new order."""
        v = self.vehicle
        if not v.armed:
            return ("disarmed",)
        if v.mode is RoverMode.AUTO:
            return ("auto", v.mission_started, v.mission.version, v.speed_mps)
        if v.mode is RoverMode.RTL:
            return ("rtl", v.home, v.speed_mps)
        if v.mode is RoverMode.GUIDED and v.guided is not None:
            return ("guided", v.guided, v.speed_mps)
        return ("hold",)

    def step(self, view: LoopView, snap: VehicleSnapshot) -> None:
        """After a poll: order what is asked if it changed, report the loop's progress."""
        key = self._wanted()
        if key != self._key:
            record = view.record
            if key[0] not in ("disarmed", "hold") and (snap.pose is None or record is None):
                return  # no pose to plan from yet: asked again next poll
            self._key = key
            self._order_for(key, snap.pose, 0.0 if record is None else record.t_s)
        self._progress(view, snap)

    def abandon(self) -> None:
        """After an error in `step`: stop the vehicle, and plan nothing more for what was
        asked until the ask changes."""
        self._key = self._wanted()
        self._reaches, self._mission = [], False
        self._serial += 1
        self._order = Order(None, 0.0, self._serial)
        self._offer(self._order)

    def _order_for(self, key: tuple[object, ...], pose: Pose | None, pose_t_s: float) -> None:
        v = self.vehicle
        self._reaches, self._mission = [], False
        planned: Planned | str | None = None
        if pose is not None and key[0] == "auto":
            home = None if v.home is None else (v.home.x_m, v.home.y_m)
            targets = mission_targets(v.steps(), v.mission_seq, home)
            planned = safe_plan(pose, targets, v.speed_mps, self.limits)
            self._mission = True
        elif pose is not None and key[0] == "rtl" and v.home is not None:
            planned = safe_plan(pose, [Target(v.home.x_m, v.home.y_m)], v.speed_mps,
                                self.limits)
        elif pose is not None and key[0] == "guided" and v.guided is not None:
            g = v.guided
            targets = [] if g.x_m is None or g.y_m is None else [Target(g.x_m, g.y_m)]
            speed = min(g.speed_mps or v.speed_mps, v.s.max_speed_mps)
            planned = safe_plan(pose, targets, speed, self.limits, g.heading_rad)
        if isinstance(planned, str):
            self.plan_failures += 1
            v.say(planned, mavlink.MAV_SEVERITY_WARNING)
            planned, self._mission = None, False
        trajectory = None if planned is None else planned.trajectory
        if planned is not None:
            self.plans += 1
            self._reaches = list(planned.reaches)
        self._serial += 1
        self._order = Order(trajectory, pose_t_s, self._serial)
        self._offer(self._order)

    def _progress(self, view: LoopView, snap: VehicleSnapshot) -> None:
        """Items whose reach time the loop's clock passed; the mission's end once at rest.
        Read order: the loop's order, then its clock (the loop stores them the other way
        round), so a clock read belongs to that order or a later one."""
        order = self._order
        if order is None or view.order is not order:
            return
        elapsed = view.elapsed_s
        while self._reaches and self._reaches[0][1] <= elapsed:
            self.vehicle.reached(self._reaches.pop(0)[0])
        if self._reaches or (order.trajectory is None and not self._mission):
            return
        end = 0.0 if order.trajectory is None else order.trajectory.end_s
        pose = snap.pose
        still = pose is not None and abs(pose.vx_mps) < AT_REST_MPS \
            and abs(pose.omega_radps) < AT_REST_RADPS and snap.supervisor_state in TRACKING
        if not (elapsed >= end and (still or elapsed >= end + SETTLE_MAX_S)):
            return
        if self._mission:  # AUTO's end: HOLD (MIS_DONE_BEHAVE 0), whose order is a stop
            self._mission = False
            self.vehicle.completed()
        else:  # RTL or GUIDED there: stop, in the same mode (the belts at zero, not servoing)
            self._serial += 1
            self._order = Order(None, order.planned_at_s, self._serial)
            self._offer(self._order)
