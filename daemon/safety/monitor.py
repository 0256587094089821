"""The supervisor inside the loop: one Observation per cycle → detectors → state machine.

`SafetyMonitor.step` is called by ControlLoop.cycle after the drives and sensors were drained
and the estimator stepped; it returns the state that decides this cycle's setpoint
(daemon/runtime/loop.py). The drives' health snapshot is cheap (drivers DriveHealth); the MAVLink
heartbeat time comes through a callable so any sensor source can provide it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from daemon.core.trajectory import DesiredState
from daemon.estimation.interface import Estimate, StateEstimator
from daemon.safety.detectors import (
    Detection,
    FaultDetectors,
    Observation,
    SafetySettings,
    position_sigma,
)
from daemon.safety.states import ENGAGED, State, Supervisor
from drivers.ports.drives import TrackDrives
from drivers.ports.geometry import position_error_m
from drivers.ports.samples import CrawlerSetpoint, ImuSample


def ramp_down(last: CrawlerSetpoint, step_mps: float) -> CrawlerSetpoint:
    """One period of the controlled stop: both tracks scaled by one factor so the faster
    one loses `step_mps` (the commanded curvature holds while the vehicle slows)."""
    peak = max(abs(last.left_mps), abs(last.right_mps))
    if peak <= step_mps:
        return CrawlerSetpoint(left_mps=0.0, right_mps=0.0)
    k = (peak - step_mps) / peak
    return CrawlerSetpoint(left_mps=last.left_mps * k, right_mps=last.right_mps * k)


def tracking_error_m(desired: DesiredState | None, estimate: Estimate | None) -> float | None:
    """|p_od − p̂|: the position error the controller sees (desired vs. estimated)."""
    if desired is None or estimate is None:
        return None
    p = estimate.pose
    return position_error_m(desired.x_m, desired.y_m, p.x_m, p.y_m)


class SafetyMonitor:
    """Detectors + supervisor fed from the loop; remembers sensor arrival times."""

    def __init__(self, settings: SafetySettings, drives: TrackDrives,
                 mavlink_heartbeat_s: Callable[[], float | None], start_s: float) -> None:
        self.settings = settings
        self.drives = drives
        self.mavlink_heartbeat_s = mavlink_heartbeat_s
        self.detectors = FaultDetectors(settings, start_s)
        self.supervisor = Supervisor(settings)
        self.last_fix_s: float | None = None
        self.last_imu_s: float | None = None
        self.last: list[Detection] = []

    @property
    def state(self) -> State:
        return self.supervisor.state

    def step(self, now: float, imu: ImuSample | None, fix_arrived: bool,
             estimator: StateEstimator, estimate: Estimate | None,
             desired: DesiredState | None, setpoint: CrawlerSetpoint, deadline_misses: int,
             drives_enabled: bool) -> State:
        """Judge this cycle; returns the supervisor's state for it."""
        if imu is not None:
            self.last_imu_s = now
        if fix_arrived:
            self.last_fix_s = now
        left, right, bus = self.drives.health()
        sigma = None
        if estimate is not None:
            pose = estimate.pose
            finite = math.isfinite(pose.x_m + pose.y_m + pose.theta_rad)
            sigma = position_sigma(estimate.pose_covariance) if finite else math.nan
        obs = Observation(now, left, right, bus, setpoint, self.last_fix_s, self.last_imu_s,
                          imu, estimator.gnss_accepted, estimator.gnss_rejected,
                          estimator.gnss_rejected_offset_m, self.mavlink_heartbeat_s(),
                          sigma, tracking_error_m(desired, estimate), deadline_misses)
        sup = self.supervisor
        before = sup.state
        found = self.detectors.check(obs, before in ENGAGED)
        self.last = found
        at_zero = setpoint.right_mps == 0.0 and setpoint.left_mps == 0.0
        state = sup.update(now, found, at_zero, drives_enabled)
        if before is State.READY and state is State.TRACKING:
            self.detectors.rearm(obs)
        return state

    def status(self) -> str:
        """Short text for STATUS= and logs: the state and, when not tracking, why."""
        sup = self.supervisor
        if sup.state in (State.TRACKING, State.INIT) or not sup.events:
            return str(sup.state)
        return f"{sup.state} ({sup.events[-1].cause})"
