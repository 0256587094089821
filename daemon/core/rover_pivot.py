"""`rover-pivot`: ArduPilot Rover's skid-steer waypoint behaviour, the peer baseline for
paths with pivot turns, on ideal kinematics (it knows no slip).

From ArduPilot master (libraries/AR_WPNav/AR_PivotTurn.cpp at 0957e06,
libraries/APM_Control/AR_AttitudeControl.cpp):

- AR_PivotTurn::check_activation: pivot while |heading error| > WP_PIVOT_ANGLE (60°), i.e.
  `yaw_error > _angle`, until it is below AR_PIVOT_ANGLE_ACCURACY (5°; WP_PIVOT_DELAY 0).
  The heading is the one towards the next waypoint: here the next leg's, θ_od at the end
  of the current rest segment.
- AR_PivotTurn::get_turn_rate_rads → AR_AttitudeControl::get_turn_rate_from_heading:
  rate = ATC_STR_ANG_P (2.0) × error, constrained to ±WP_PIVOT_RATE (60°/s), then to
  ±√(2 |error| ATC_STR_ACC_MAX) (120°/s²) "to stop at heading_rad (i.e. avoid overshoot)".
- AR_AttitudeControl::get_steering_out_rate: the desired rate changes by at most
  ATC_STR_ACC_MAX·dt per call and is limited to ATC_STR_RAT_MAX (120°/s); the rate PID
  (ATC_STR_RAT_FF/P/I 0.2, IMAX 1, its error filtered at ATC_STR_RAT_FLTE 10 Hz) on the
  measured yaw rate gives steering in [−1, 1]: `output = update_all(...) + get_ff()`.
- Skid steering (AP_MotorsUGV): belt outputs throttle ± steering, full scale the drives'
  top speed; no tread, no slip model: the feed-forward gain stands in for T/(2 v_max).

Outside pivots the rover steers by pure pursuit (the carrot of `pure-pursuit`) through the
same rate loop, and keeps to the path's timing with an along-track gain (AR_WPNav's speed
controller is not timed; on a timed path this is the fair equivalent). Throttle is zero
while pivoting. The yaw rate it feeds back is the pose's heading differenced between calls
(ArduPilot reads the gyro).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from daemon.core.kinematics import VirtualModel
from daemon.core.law import TrackingErrors
from daemon.core.pursuit import carrot_curvature
from daemon.core.trajectory import DesiredState
from drivers.ports.geometry import to_body, wrap_angle
from drivers.ports.samples import CrawlerSetpoint, Pose


@dataclass(frozen=True, slots=True)
class RoverPivotSettings:
    """ArduPilot Rover's parameters, at their defaults (WP_PIVOT_ANGLE at the issue's 60°)."""

    pivot_angle_deg: float = 60.0  # WP_PIVOT_ANGLE
    pivot_rate_dps: float = 60.0  # WP_PIVOT_RATE
    pivot_accuracy_deg: float = 5.0  # AR_PIVOT_ANGLE_ACCURACY
    steer_angle_p: float = 2.0  # ATC_STR_ANG_P
    steer_accel_max_dps2: float = 120.0  # ATC_STR_ACC_MAX
    steer_rate_max_dps: float = 120.0  # ATC_STR_RAT_MAX
    rate_ff: float = 0.2  # ATC_STR_RAT_FF
    rate_p: float = 0.2  # ATC_STR_RAT_P
    rate_i: float = 0.2  # ATC_STR_RAT_I
    rate_imax: float = 1.0  # ATC_STR_RAT_IMAX
    rate_filter_hz: float = 10.0  # ATC_STR_RAT_FLTE
    full_scale_mps: float = 1.5  # belt speed at output 1 (limits.max_speed_mps)


class SteeringRateLoop:
    """get_steering_out_rate: accel-limited desired rate, PID with FF, output in [−1, 1]."""

    def __init__(self, s: RoverPivotSettings) -> None:
        self.s = s
        self.desired = 0.0
        self.error = 0.0
        self.integral = 0.0

    def update(self, desired_radps: float, measured_radps: float, dt: float) -> float:
        s = self.s
        step = math.radians(s.steer_accel_max_dps2) * dt
        rate_max = math.radians(s.steer_rate_max_dps)
        self.desired = min(max(desired_radps, self.desired - step, -rate_max),
                           self.desired + step, rate_max)
        alpha = dt / (dt + 1.0 / (2.0 * math.pi * s.rate_filter_hz))
        self.error += alpha * (self.desired - measured_radps - self.error)
        out = s.rate_ff * self.desired + s.rate_p * self.error + self.integral
        if abs(out) < 1.0:  # no wind-up against a limit (AC_PID's limit flag)
            self.integral = min(max(self.integral + s.rate_i * self.error * dt, -s.rate_imax),
                                s.rate_imax)
        return min(max(out, -1.0), 1.0)


class RoverPivotController:
    """Pivot when the heading error passes WP_PIVOT_ANGLE, else pure pursuit; see above."""

    def __init__(self, trajectory, tread_m: float, pure_pursuit, settings: RoverPivotSettings
                 ) -> None:
        self.trajectory = trajectory
        self.fixed_model = VirtualModel.ideal(tread_m)
        self.pursuit = pure_pursuit
        self.s = settings
        self.loop = SteeringRateLoop(settings)
        self.pivoting = False
        self.last: tuple[float, float] | None = None  # (t, θ) of the previous call
        self.errors: TrackingErrors | None = None

    def retune(self, tuning) -> None:
        """A live reload (a ControllerTuning): the pure-pursuit part only; ArduPilot's own
        parameters (controller.rover_pivot) are locked."""
        self.pursuit = tuning.pure_pursuit

    def _target_heading(self, t: float, desired: DesiredState) -> float:
        """Towards the next waypoint: at rest, the heading the rest segment ends on."""
        if desired.speed_mps > 0.0:
            return desired.theta_rad
        return self.trajectory.at(self.trajectory.segment_span(t)[1]).theta_rad

    def command(self, t: float, desired: DesiredState, pose: Pose,
                model: VirtualModel) -> CrawlerSetpoint:
        s = self.s
        dt, yaw_rate = 0.0, 0.0
        if self.last is not None and t > self.last[0]:
            dt = t - self.last[0]
            yaw_rate = wrap_angle(pose.theta_rad - self.last[1]) / dt
        self.last = (t, pose.theta_rad)
        error = wrap_angle(self._target_heading(t, desired) - pose.theta_rad)
        if abs(error) > math.radians(s.pivot_angle_deg):
            self.pivoting = True
        elif self.pivoting and abs(error) < math.radians(s.pivot_accuracy_deg):
            self.pivoting = False
        x_e, y_e = to_body(desired.x_m - pose.x_m, desired.y_m - pose.y_m, pose.theta_rad)
        if self.pivoting or desired.speed_mps <= 0.0:
            rate = self._rate_from_heading(error)
            speed = 0.0 if self.pivoting else self.pursuit.along_track_gain_per_s * x_e
        else:
            speed, rate = self._pursuit(t, desired, pose, x_e)
        steering = self.loop.update(rate, yaw_rate, dt)
        half = steering * s.full_scale_mps
        self.errors = TrackingErrors(x_e, y_e, error, speed, rate)
        return CrawlerSetpoint(left_mps=speed - half, right_mps=speed + half)

    def _rate_from_heading(self, error: float) -> float:
        """get_turn_rate_from_heading with WP_PIVOT_RATE as its limit."""
        s = self.s
        rate = s.steer_angle_p * error
        cap = min(math.radians(s.pivot_rate_dps),
                  math.sqrt(2.0 * abs(error) * math.radians(s.steer_accel_max_dps2)))
        return min(max(rate, -cap), cap)

    def _pursuit(self, t: float, now: DesiredState, pose: Pose,
                 x_e: float) -> tuple[float, float]:
        """(speed, turn rate) towards the pure-pursuit carrot."""
        p = self.pursuit
        curvature = carrot_curvature(self.trajectory, t, now, pose, p)
        speed = now.speed_mps + p.along_track_gain_per_s * x_e
        return speed, speed * curvature
