"""The loop's latest state as a `VehicleSnapshot`, built on the GCS thread.

The loop thread only stores a reference to each cycle's record (`Daemon.last_record`): the
snapshot is made here from it and from objects the loop owns (the supervisor's transitions,
the drives' status, the sensor link's frame), read without locks. Each read is one attribute
or one C-level copy (list(deque)) under the GIL, so a value may be a cycle old, never torn.
"""

from __future__ import annotations

from dataclasses import dataclass

from daemon.gcs.snapshot import GnssView, Pose, VehicleSnapshot, VirtualModelView
from daemon.runtime.loop import CycleRecord
from daemon.safety.monitor import SafetyMonitor
from daemon.safety.states import State, Transition
from drivers.mavlink.geodesy import LocalTangentPlane
from drivers.mavlink.wire import mavlink
from drivers.ports.samples import GnssFix

GNSS_FRESH_S = 1.0
FAULTED = frozenset({State.FAULT, State.STOPPING})


@dataclass(frozen=True, slots=True)
class LoopView:
    """What the observer reads; each field is the loop's own object."""

    record: CycleRecord | None
    safety: SafetyMonitor | None
    frame: LocalTangentPlane | None
    drives_enabled: bool
    fix: GnssFix | None
    """The last fix the loop took: its σ, its solution (3D, RTK float or fixed) and its
    satellites go on to the ground station's GPS_RAW_INT."""
    order: object | None = None
    """The order the loop follows (daemon/runtime/orders.py), and its trajectory's clock:
    the loop stores the clock first, then the order, so read them the other way round."""
    elapsed_s: float = 0.0


class Observer:
    """Turns `LoopView`s into snapshots; numbers the supervisor's transitions once each."""

    def __init__(self, boot_s: float) -> None:
        self.boot_s = boot_s
        self._last_event: Transition | None = None
        self._serial = 0
        self._texts: list[tuple[int, str, int]] = []

    def snapshot(self, now_s: float, view: LoopView) -> VehicleSnapshot:
        record, safety, frame = view.record, view.safety, view.frame
        estimate = None if record is None else record.estimate
        pose = model = None
        if estimate is not None:
            p, b, m = estimate.pose, estimate.body, estimate.model
            pose = Pose(p.x_m, p.y_m, p.theta_rad, b.vx_mps, b.vy_mps, b.omega_radps)
            model = VirtualModelView(m.x_m, m.y_m, m.tread_m)
        state = State.INIT if safety is None else safety.state
        fresh = (safety is not None and safety.last_fix_s is not None
                 and now_s - safety.last_fix_s < GNSS_FRESH_S)
        gnss = None
        if fresh and frame is not None and pose is not None:
            lat, lon, alt = frame.to_geodetic(pose.x_m, pose.y_m, 0.0)
            fix = view.fix
            gnss = GnssView(lat, lon, alt, mavlink.GPS_FIX_TYPE_3D_FIX, 0, 0.0) if fix is None \
                else GnssView(lat, lon, alt, fix.fix_type, fix.satellites, fix.sigma_m)
        if safety is not None:
            self._number(list(safety.supervisor.events))
        return VehicleSnapshot(
            t_s=now_s, drives_enabled=view.drives_enabled, gnss=gnss,
            imu_ok=safety is not None and safety.last_imu_s is not None
            and now_s - safety.last_imu_s < GNSS_FRESH_S,
            estimator_converged=estimate is not None, supervisor_state=str(state),
            supervisor_fault=state in FAULTED, pose=pose, frame=frame, model=model,
            boot_s=self.boot_s, transitions=tuple(self._texts))

    def _number(self, events: list[Transition]) -> None:
        new: list[Transition] = []
        for event in reversed(events):
            if event is self._last_event:
                break
            new.append(event)
        for event in reversed(new):
            self._serial += 1
            warn = event.target in (State.STOPPING, State.FAULT, State.DEGRADED)
            severity = mavlink.MAV_SEVERITY_WARNING if warn else mavlink.MAV_SEVERITY_INFO
            self._texts.append((self._serial, f"{event.source} -> {event.target}: "
                                              f"{event.cause}", severity))
        if events:
            self._last_event = events[-1]
        del self._texts[:-16]  # the last few are enough: each goes out once
