"""The paper's direct method with field sensors, behind the common estimator interface.

The paper computes eq. 6 on low-pass-filtered measured motion (daemon/estimation/direct_model.py).
In the field "measured" means: ω from the gyro, (v_ox, v_oy) from the last GNSS velocity
turned into Σ_R with the current heading estimate, held between fixes. The pose comes from a
complementary filter: gyro heading and virtual-robot odometry (eq. 5 with the direct model),
pulled towards each GNSS fix by fixed gains at the fix's time of validity (the displacement
since then is kept), with a gyro bias integrator on the course error. This is the baseline
the EKF (daemon/estimation/ekf.py) is compared with.
"""

from __future__ import annotations

import math
from collections import deque

from daemon.estimation.direct_model import DirectModelEstimator
from daemon.estimation.interface import Estimate
from daemon.estimation.tuning import ComplementaryGains, EstimatorTuning
from drivers.ports.geometry import to_body, to_ground, wrap_angle
from drivers.ports.samples import BodyVelocity, GnssFix, ImuSample, Pose, TrackSample


class DirectStateEstimator:
    """Complementary pose + the paper's LPF/eq. 6 model, one `step` per loop cycle."""

    def __init__(self, model: DirectModelEstimator, gains: ComplementaryGains, period_s: float,
                 pose: Pose) -> None:
        self.direct = model
        self.gains = gains
        self.period_s = period_s
        self.x, self.y, self.theta = pose.x_m, pose.y_m, pose.theta_rad
        self.bias = 0.0
        self.omega = 0.0
        self.body_xy = (0.0, 0.0)
        self.model = model.observer.model
        self.history: deque[tuple[float, float, float, float]] = deque(
            maxlen=max(2, round(gains.history_s / period_s)))
        self.gnss_accepted = 0
        self.gnss_rejected = 0
        self.gnss_rejected_offset_m = math.nan  # it refuses only unusable fixes

    def retune(self, tuning: EstimatorTuning) -> None:
        """A live reload: the per-fix gains from the next fix on (the history keeps its
        length; the filter's part is not this estimator's)."""
        self.gains = tuning.direct

    def step(self, t: float, track: TrackSample, imu: ImuSample | None,
             fix: GnssFix | None) -> Estimate:
        if imu is not None and math.isfinite(imu.gyro_z_radps):
            self.omega = imu.gyro_z_radps
        if fix is not None:
            self._fix(fix)
        vr, vl = track.right_speed_mps, track.left_speed_mps
        w = self.omega - self.bias
        m = self.model
        w_model = (vr - vl) / m.tread_m
        vx = 0.5 * (vr + vl) + w_model * m.y_m
        vy = -w_model * m.x_m
        dt = self.period_s
        th = self.theta + 0.5 * w * dt
        ve, vn = to_ground(vx, vy, th)
        self.x += ve * dt
        self.y += vn * dt
        self.theta += w * dt
        self.history.append((t, self.x, self.y, self.theta))
        bx, by = self.body_xy
        self.model = self.direct.update(BodyVelocity(vx_mps=bx, vy_mps=by, omega_radps=w),
                                        left_mps=vl, right_mps=vr)
        return Estimate(t, Pose(x_m=self.x, y_m=self.y, theta_rad=self.theta),
                        BodyVelocity(vx_mps=vx, vy_mps=vy, omega_radps=w), self.model)

    def _fix(self, fix: GnssFix) -> None:
        past = next((h for h in reversed(self.history) if h[0] <= fix.t_s + 1e-9), None)
        if past is None or not all(map(math.isfinite, (fix.east_m, fix.north_m,
                                                      fix.vel_east_mps, fix.vel_north_mps))):
            self.gnss_rejected += 1
            return
        self.gnss_accepted += 1
        g = self.gains
        _, px, py, th = past
        self.x += g.position_gain * (fix.east_m - px)
        self.y += g.position_gain * (fix.north_m - py)
        ve, vn = fix.vel_east_mps, fix.vel_north_mps
        self.body_xy = to_body(ve, vn, th)
        bx = self.body_xy[0]
        if math.hypot(ve, vn) >= g.min_course_speed_mps:
            m = self.model
            slip = math.atan2(-self.omega * m.x_m, max(bx, 1e-3))
            err = wrap_angle(math.atan2(vn, ve) - (th + slip))
            self.theta += g.heading_gain * err
            self.bias -= g.gyro_bias_gain * err
