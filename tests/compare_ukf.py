"""EKF (daemon/estimation/ekf.py) against filterpy's UKF on the same model: cost and accuracy.

The UKF has the EKF's state, process model (belt-travel odometry with the slip parameters),
process noise, gyro model and GNSS model; filterpy's UnscentedKalmanFilter with Van der
Merwe's scaled sigma points does the rest. Both see the same sensor draws of an open-loop
turning drive; the fixes are handed over at their time of validity (no latency) so that the
comparison is of the filters, not of the delay handling. The UKF is run twice: predicting
every loop cycle, as the EKF's mean does, and predicting once per IMU sample over the
increments gathered since (the cheapest a UKF can be here).

    python -m tests.bench_estimator --ukf
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from daemon.config.schema import load_config
from daemon.estimation.ekf import BG, TH, A, B, C, K, X, Y
from drivers.ports.samples import Pose
from sim.lockstep.estimated import SensorFrame, make_estimator, record_truth, sense
from sim.scenario.files import load_scenario, shipped_scenarios
from tests.bench_estimator import turning_setpoints


def _fx(x: np.ndarray, dt: float, increments: list[tuple[float, float]]) -> np.ndarray:
    """The EKF's mean propagation over a list of (right, left) belt travel increments."""
    px, py, th, k, a, b, c = x[:7]
    for dr, dl in increments:
        dv, dd = 0.5 * (dr + dl), dr - dl
        dth = a * dd
        thm = th + 0.5 * dth
        bx, by = k * dv + b * dd, c * dd
        px += math.cos(thm) * bx - math.sin(thm) * by
        py += math.sin(thm) * bx + math.cos(thm) * by
        th += dth
    out = x.copy()
    out[X], out[Y], out[TH] = px, py, th
    return out


def _h_gyro(x: np.ndarray, delta: float) -> np.ndarray:
    return np.array([x[A] * delta + x[BG]])


def _h_gnss(x: np.ndarray, mean: float, diff: float) -> np.ndarray:
    cs, sn = math.cos(x[TH]), math.sin(x[TH])
    bx, by = x[K] * mean + x[B] * diff, x[C] * diff
    return np.array([x[X], x[Y], cs * bx - sn * by, sn * bx + cs * by])


class UkfEstimator:
    """The EKF's model in filterpy's UKF; `every_cycle` chooses the predict rate."""

    def __init__(self, ekf, every_cycle: bool) -> None:
        s = ekf.settings
        self.every_cycle = every_cycle
        self.ukf = UnscentedKalmanFilter(8, 1, 0.001, fx=_fx, hx=_h_gyro,
                                         points=MerweScaledSigmaPoints(8, 1e-3, 2.0, 0.0))
        self.ukf.x = np.array(ekf.x, dtype=float)
        self.ukf.P = ekf.P.copy()
        self.qrate = ekf._qrate
        self.q_odo, self.q_head = ekf._q_odo, ekf._q_head
        self.r_gyro = ekf._r_gyro
        self.yaw_ratio = s.yaw_model_sigma_ratio
        self.pending: list[tuple[float, float]] = []
        self.last_track: tuple[float, float] | None = None
        self.imu_ref: tuple[float, float, float] | None = None
        self.t_last = 0.0

    def step(self, f: SensorFrame) -> None:
        tr = f.track
        now = (tr.right_position_m, tr.left_position_m)
        if self.last_track is not None:
            self.pending.append((now[0] - self.last_track[0], now[1] - self.last_track[1]))
        self.last_track = now
        if self.every_cycle or f.imu is not None or f.fix is not None:
            self._predict(f.t_s)
        if f.imu is not None:
            self._gyro(f)
        if f.fix is not None:
            fix = f.fix
            mean = 0.5 * (tr.right_speed_mps + tr.left_speed_mps)
            diff = tr.right_speed_mps - tr.left_speed_mps
            sp, sv = fix.sigma_m ** 2, fix.sigma_vel_mps ** 2
            self.ukf.update(np.array([fix.east_m, fix.north_m, fix.vel_east_mps,
                                      fix.vel_north_mps]), R=np.diag([sp, sp, sv, sv]),
                            hx=_h_gnss, mean=mean, diff=diff)

    def _predict(self, t: float) -> None:
        dt = t - self.t_last
        self.t_last = t
        dist = sum(abs(0.5 * (right + left)) for right, left in self.pending)
        turn = sum(abs(right - left) for right, left in self.pending)
        q = self.qrate * dt
        q[X] = q[Y] = self.q_odo * dist
        q[TH] = self.q_head * turn
        self.ukf.Q = np.diag(q)
        self.ukf.predict(dt, increments=self.pending)
        self.pending = []

    def _gyro(self, f: SensorFrame) -> None:
        tr = f.track
        now = (f.imu.t_s, tr.right_position_m, tr.left_position_m)
        ref, self.imu_ref = self.imu_ref, now
        if ref is None:
            return
        delta = ((now[1] - ref[1]) - (now[2] - ref[2])) / (now[0] - ref[0])
        r = self.r_gyro + (self.yaw_ratio * self.ukf.x[A] * delta) ** 2
        self.ukf.update(np.array([f.imu.gyro_z_radps]), R=np.array([[r]]), hx=_h_gyro,
                        delta=delta)

    @property
    def pose(self) -> Pose:
        x = self.ukf.x
        return Pose(x_m=float(x[X]), y_m=float(x[Y]), theta_rad=float(x[TH]))


def _score(run_step, frames: list[SensorFrame], pose) -> dict:
    clock = time.perf_counter_ns
    costs, e2, h2 = [], [], []
    for f in frames:
        start = clock()
        run_step(f)
        costs.append(clock() - start)
        p, est = f.truth.pose, pose()
        if f.t_s >= 2.0:
            e2.append((est.x_m - p.x_m) ** 2 + (est.y_m - p.y_m) ** 2)
            h2.append((est.theta_rad - p.theta_rad) ** 2)
    us = np.asarray(costs) / 1e3
    return {"rms_position_mm": 1e3 * math.sqrt(np.mean(e2)),
            "rms_heading_mrad": 1e3 * math.sqrt(np.mean(h2)),
            "step_p50_us": float(np.percentile(us, 50)),
            "step_p99_us": float(np.percentile(us, 99))}


def compare(seeds: int = 4, duration_s: float = 15.0) -> dict:
    """Mean over sensor draws of each filter's RMS errors and per-cycle cost."""
    config = load_config()
    scenario = load_scenario(shipped_scenarios()[0])
    truth = record_truth(scenario, turning_setpoints, duration_s)
    rows: dict[str, list[dict]] = {"ekf": [], "ukf_every_cycle": [], "ukf_per_imu_sample": []}
    for seed in range(seeds):
        frames = sense(truth, scenario.sensors.model_copy(update={"seed": seed}))
        on_time = _on_time(frames)
        ekf = make_estimator("filter", scenario, config, 0.0, truth[0].pose)
        last = [None]

        def ekf_step(f: SensorFrame, ekf=ekf, last=last) -> None:
            last[0] = ekf.step(f.t_s, f.track, f.imu, f.fix)

        rows["ekf"].append(_score(ekf_step, on_time, lambda last=last: last[0].pose))
        for name, every in (("ukf_every_cycle", True), ("ukf_per_imu_sample", False)):
            ukf = UkfEstimator(make_estimator("filter", scenario, config, 0.0,
                                              truth[0].pose), every)
            rows[name].append(_score(ukf.step, on_time, lambda u=ukf: u.pose))
    return {name: {k: float(np.mean([r[k] for r in rs])) for k in rs[0]}
            for name, rs in rows.items()}


def _on_time(frames: list[SensorFrame]) -> list[SensorFrame]:
    """Each fix delivered at the cycle of its time of validity."""
    by_cycle = {round(f.fix.t_s * 1000): f.fix for f in frames if f.fix is not None}
    return [dataclasses.replace(f, fix=by_cycle.get(round(f.t_s * 1000))) for f in frames]
