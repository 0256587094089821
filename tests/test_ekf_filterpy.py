"""daemon/estimation/ekf.py against filterpy's ExtendedKalmanFilter on one replayed run.

The same model and inputs, built here from DESIGN.md §3 rather than from the EKF's code: the
per-cycle motion model and its Jacobian (the EKF accumulates the product in closed form),
the process noise per second, per metre and per metre of track speed difference, the
variance caps, the gyro measurement z = (1 + s_g) a Δ̄ + b_g with Δ̄ the mean of the drives'
speed differences in the IMU's interval (the replayed gyro's scale is 2 % off), its spin and
inflation rules (the encoders spin on stones in the replay), and the EKF's schedule (a
sample's covariance flush in the cycle after it came, its update in the one after that). filterpy
does the covariance propagation P ← F P Fᵀ + Q and the measurement updates (in Joseph form;
the EKF in the short form). The GNSS fixes are left out of the replay: the EKF fuses them
at their time of validity by Larsen's method, which filterpy has no counterpart of.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from daemon.config.schema import load_config
from daemon.estimation.ekf import SLOT_EVERY_S
from daemon.estimation.tuning import MAX_IMU_GAP_INTERVALS, chi2_1_isf
from drivers.ports.samples import CrawlerSetpoint, TrackSample
from sim.lockstep.estimated import make_estimator, record_truth, sense
from sim.scenario.files import load_scenario, shipped_scenarios

X, Y, TH, K, A, B, C, BG, SG = range(9)
N = 9
DURATION_S = 6.0


def turning(t: float) -> CrawlerSetpoint:
    """Straight, then a turn begun at once, then turns of changing sign."""
    turn = 0.0 if t < 1.0 else 0.1 * math.cos(1.2 * (t - 1.0))
    return CrawlerSetpoint(right_mps=0.4 + turn, left_mps=0.4 - turn)


def motion(x: np.ndarray, dr: float, dl: float) -> tuple[np.ndarray, np.ndarray]:
    """One cycle of belt travel: the next state and ∂/∂x of it (DESIGN.md §3)."""
    px, py, th, k, a, b, c = x[:BG]
    dv, dd = 0.5 * (dr + dl), dr - dl
    thm = th + 0.5 * a * dd
    cs, sn = math.cos(thm), math.sin(thm)
    bx, by = k * dv + b * dd, c * dd
    wx, wy = cs * bx - sn * by, sn * bx + cs * by
    nxt = x.copy()
    nxt[X], nxt[Y], nxt[TH] = px + wx, py + wy, th + a * dd
    f = np.eye(N)
    f[X, TH], f[Y, TH] = -wy, wx
    f[X, A], f[Y, A], f[TH, A] = -wy * 0.5 * dd, wx * 0.5 * dd, dd
    f[X, K], f[Y, K] = cs * dv, sn * dv
    f[X, B], f[Y, B] = cs * dd, sn * dd
    f[X, C], f[Y, C] = -sn * dd, cs * dd
    return nxt, f


class FilterpyMirror:
    """The EKF's model and schedule around filterpy's ExtendedKalmanFilter."""

    def __init__(self, ekf, imu) -> None:
        s = ekf.settings
        self.kf = ExtendedKalmanFilter(dim_x=N, dim_z=1)
        self.kf.predict_x = lambda u=0: None  # the mean moves every cycle, in `cycle`
        self.kf.x = np.array(ekf.x, dtype=float).reshape(N, 1)
        self.kf.P = ekf.P.copy()
        prior = np.array([0.0, 0.0, 0.0, s.initial_speed_ratio_sigma,
                          s.initial_inverse_tread_sigma_per_m, s.initial_icr_ratio_sigma,
                          s.initial_icr_ratio_sigma]) ** 2
        self.cap = np.concatenate([[np.inf] * 3, prior[K:], [imu.gyro_bias_sigma_radps ** 2,
                                                             s.initial_gyro_scale_sigma ** 2]])
        self.walk = np.array([0.0, 0.0, 0.0, s.speed_ratio_walk_per_rts,
                              s.inverse_tread_walk_per_m_rts, s.icr_ratio_walk_per_rts,
                              s.icr_ratio_walk_per_rts, 0.0, 0.0]) ** 2
        self.walk[BG] = imu.gyro_bias_walk_radps_per_rts ** 2  # the fitted gyro's datasheet
        self.q_odo, self.q_head = s.odometry_sigma_m_per_rtm ** 2, s.heading_sigma_rad_per_rtm ** 2
        self.r_gyro = imu.gyro_noise_density_radps_per_rthz ** 2 * imu.rate_hz
        self.yaw_ratio = s.yaw_model_sigma_ratio
        self.gate = chi2_1_isf(s.gyro_inflation_probability)
        self.spin_max_s, self.disagree_since = s.track_spin_max_s, None
        self.a_bounds, self.flush_every = ekf.a_bounds, s.flush_every_steps
        self.gap_s = MAX_IMU_GAP_INTERVALS / imu.rate_hz
        self.phi, self.dist, self.turn, self.steps = np.eye(N), 0.0, 0.0, 0
        self.t_flush = self.t_slot = 0.0
        self.last_track: tuple[float, float] | None = None
        self.speeds: list[tuple[float, float, int]] = []
        self.imu_ref = self.next = self.fuse = None
        self.belts, self.untravelled = (0.0, 0.0), np.zeros(2)

    def cycle(self, t: float, track: TrackSample, imu) -> None:
        self._odometry(track)
        self.steps += 1
        fuse, self.fuse = self.fuse, None
        if fuse is not None:
            self._gyro(fuse)
        flush, self.next = self.next, imu
        if flush is not None:
            self._flush(t)
            self.fuse = flush
        elif fuse is None and imu is None:
            if t - self.t_slot >= SLOT_EVERY_S - 1e-9:
                self._flush(t)
                self.t_slot = t
            elif self.steps >= self.flush_every:
                self._flush(t)

    def _odometry(self, track: TrackSample) -> None:
        now = (track.right_position_m, track.left_position_m)
        self.belts = (track.left_speed_mps, track.right_speed_mps)
        diff = track.right_speed_mps - track.left_speed_mps
        if not self.speeds:
            self.speeds.append((track.t_s, 0.0, 0))
        elif track.t_s > self.speeds[-1][0]:
            _, total, count = self.speeds[-1]
            self.speeds.append((track.t_s, total + diff, count + 1))
        last, self.last_track = self.last_track, now
        if last is None:
            return
        dr, dl = now[0] - last[0], now[1] - last[1]
        x, f = motion(self.kf.x[:, 0], dr, dl)
        self.kf.x = x.reshape(N, 1)
        self.phi = f @ self.phi
        self.dist += abs(0.5 * (dr + dl))
        self.turn += abs(dr - dl)

    def _flush(self, t: float) -> None:
        """filterpy's predict with F the cycles' product and Q the noise since, capped."""
        dt = t - self.t_flush
        if self.steps == 0 and dt <= 0.0:
            return
        q = self.walk * dt
        q[X] = q[Y] = self.q_odo * self.dist
        q[TH] = self.q_head * self.turn
        d = np.diag(self.phi @ self.kf.P @ self.phi.T)
        self.kf.F = self.phi
        self.kf.Q = np.diag(np.minimum(d + q, np.maximum(d, self.cap)) - d)
        self.kf.predict()
        self.phi, self.dist, self.turn, self.steps, self.t_flush = np.eye(N), 0.0, 0.0, 0, t

    def _untravel(self, dth: float) -> None:
        """The spinning belt's travel, kept aside until the spin ends (ekf._untravel)."""
        x = self.kf.x[:, 0]
        m = -dth / x[A]
        vl, vr = self.belts
        right, left = vr != 0.0 and (m > 0.0) == (vr > 0.0), vl != 0.0 and (m > 0.0) == (vl < 0.0)
        if right != left:
            body = np.array([x[K] * (-0.5 * m if right else 0.5 * m) - x[B] * m, -x[C] * m])
            c, s = math.cos(x[TH]), math.sin(x[TH])
            self.untravelled += np.array([[c, -s], [s, c]]) @ body

    def _speed_sum_at(self, t: float) -> tuple[float, int]:
        i = len(self.speeds) - 1
        while i > 0 and self.speeds[i][0] > t:
            i -= 1
        return self.speeds[i][1], self.speeds[i][2]

    def _gyro(self, imu) -> None:
        ref = self.imu_ref
        total, count = self._speed_sum_at(imu.t_s)
        self.imu_ref = (imu.t_s, total, count)
        if ref is None or count <= ref[2] or imu.t_s - ref[0] > self.gap_s:
            return
        delta = (total - ref[1]) / (count - ref[2])
        kf, x = self.kf, self.kf.x[:, 0]
        scale = 1.0 + x[SG]
        h = np.zeros((1, N))
        h[0, A], h[0, SG], h[0, BG] = scale * delta, x[A] * delta, 1.0
        r = self.r_gyro + (self.yaw_ratio * x[A] * delta) ** 2
        y = imu.gyro_z_radps - (scale * x[A] * delta + x[BG])
        s = float((h @ kf.P @ h.T)[0, 0]) + r
        if y * y > self.gate * s:
            if self.disagree_since is None:
                self.disagree_since = ref[0]
            if imu.t_s - self.disagree_since <= self.spin_max_s:  # a spin: heading from the gyro
                kf.x[TH, 0] += y / scale * (imu.t_s - ref[0])
                self._untravel(y / scale * (imu.t_s - ref[0]))
                return
            # the slip changed: grow a's (or the bias's) variance
            self.untravelled = np.zeros(2)
            extra = y * y / self.gate - s
            P = kf.P.copy()
            if abs(delta) >= 0.05:
                P[A, A] += extra / (scale * delta) ** 2
            else:
                P[BG, BG] += extra
            kf.P = P
        else:
            if self.disagree_since is not None:  # the spin ended: its belt travel goes
                kf.x[X:Y + 1, 0] += self.untravelled
                self.untravelled = np.zeros(2)
            self.disagree_since = None
        kf.update(np.array([[imu.gyro_z_radps]]), lambda _x: h,
                  lambda v: np.array([[(1.0 + v[SG, 0]) * v[A, 0] * delta + v[BG, 0]]]),
                  R=np.array([[r]]))
        x = kf.x
        x[A, 0] = min(max(x[A, 0], self.a_bounds[0]), self.a_bounds[1])
        x[K, 0] = min(max(x[K, 0], 0.5), 1.5)
        x[SG, 0] = min(max(x[SG, 0], -0.5), 0.5)


def test_the_hand_written_ekf_steps_as_filterpy_s_on_a_replayed_turning_drive():
    config = load_config()
    mems = config.estimator.filter.model_copy(update={"initial_gyro_scale_sigma": 0.005})
    config = config.model_copy(update={"estimator": config.estimator.model_copy(
        update={"filter": mems})})  # the scale state in play (config/vehicle.example.yaml's)
    scenario = load_scenario(shipped_scenarios()[0])
    truth = record_truth(scenario, turning, DURATION_S, config.loop.period_s)
    stony = scenario.sensors.encoders.model_copy(update={
        "stone_rate_per_m": 1.0, "stone_slip_m": 0.02, "stone_duration_s": 0.2})  # spins
    imu = scenario.sensors.imu.model_copy(update={"gyro_scale_factor_error": 0.02})
    sensors = scenario.sensors.model_copy(update={"encoders": stony, "imu": imu})
    frames = [dataclasses.replace(f, fix=None)
              for f in sense(truth, sensors, config.loop.period_s)]
    ekf = make_estimator("filter", scenario, config, 0.0, truth[0].pose)
    mirror = FilterpyMirror(ekf, scenario.sensors.imu)
    worst_x = worst_p = 0.0
    updates = 0
    for f in frames:
        ekf.step(f.t_s, f.track, f.imu, None)
        mirror.cycle(f.t_s, f.track, f.imu)
        updates += f.imu is not None
        worst_x = max(worst_x, float(np.max(np.abs(np.asarray(ekf.x) - mirror.kf.x[:, 0]))))
        if mirror.steps == 0:  # both have just flushed: the covariances are comparable
            scale = np.sqrt(np.outer(np.diag(ekf.P), np.diag(ekf.P)))
            worst_p = max(worst_p, float(np.max(np.abs(ekf.P - mirror.kf.P) / scale)))
    assert updates > 0.9 * DURATION_S * scenario.sensors.imu.rate_hz
    assert ekf.gyro_spins > 0 and ekf.gyro_inflations > 0  # both of the gate's branches ran
    assert abs(ekf.x[SG]) > 1e-4  # the scale state took part
    assert worst_x <= 1e-9, worst_x
    assert worst_p <= 1e-9, worst_p
    assert ekf.x[A] == pytest.approx(mirror.kf.x[A, 0], abs=1e-12)
