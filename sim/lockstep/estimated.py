"""Lockstep with sensors and an estimator between the plant and the controller (issue 3).

Each cycle the sensor models sample the plant, the estimator (the EKF or the paper's direct
method) turns the samples into pose and virtual model, and the controller runs on those, not
on the truth. Besides the tracking metrics of the truth loop, the record scores the estimate:

- rms_estimate_position_error_m: |p̂ − p| over every cycle;
- rms_virtual_model_error {x_m, y_m, tread_m}: against eq. 6 on the true motion, over the cycles
  the vehicle is turning (|ω| ≥ 0.02 rad/s and a radius under 20 m: elsewhere eq. 6 is
  singular and no model is "true");
- gnss_rejected: fixes the χ² gate refused; gnss_downgraded: fixes of an RTK float after a
  fixed solution, fused relative to their spell's start (filter only); nees_pose_mean: the
  normalised estimation error squared of (x, y, θ), sampled once a second (3 for a
  consistent filter; filter only);
- with scheduled GNSS outages, the worst one's outage_drift_m = |e(t_end) − e(t_start)|, e the
  estimate's position error, and the true distance travelled in it, outage_distance_m.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from daemon.config.schema import CrawlerdConfig
from daemon.core.kinematics import VirtualModel
from daemon.estimation.interface import StateEstimator
from daemon.estimation.tuning import ImuNoise
from daemon.service import assembly
from drivers.ports.geometry import wrap_angle
from drivers.ports.samples import (
    BodyVelocity,
    CrawlerSetpoint,
    GnssFix,
    ImuSample,
    Pose,
    TrackSample,
)
from sim.lockstep.events import Pushes, make_plant
from sim.lockstep.results import (
    RECORD_EVERY,
    RunResult,
    Trace,
    TrackingScore,
    make_controller,
    row,
)
from sim.plant.vehicle import TrackedVehicle, TrackPair
from sim.scenario.files import Scenario
from sim.scenario.sensors import SensorSetup, SensorSuite

TURNING_MIN_OMEGA_RADPS = 0.02
TURNING_MIN_CURVATURE_PER_M = 0.05
NEES_EVERY_S = 1.0


def make_estimator(name: str, scenario: Scenario, config: CrawlerdConfig, t0: float,
                   pose: Pose) -> StateEstimator:
    """The named estimator for this scenario's vehicle and fitted IMU, starting at `pose`."""
    vehicle, imu = scenario.vehicle, scenario.sensors.imu
    noise = ImuNoise(imu.rate_hz, imu.gyro_noise_density_radps_per_rthz,
                     imu.gyro_bias_sigma_radps, imu.gyro_bias_walk_radps_per_rts)
    return assembly.build_estimator(
        config, t0, pose, kind=name, imu=noise,
        limits=assembly.model_limits(config, vehicle.tread_m, vehicle.track_length_m))


def initial_guess(p: Pose, config: CrawlerdConfig, rng: np.random.Generator) -> Pose:
    """The start pose as the estimator is told it: the truth plus the prior's error."""
    f = config.estimator.filter
    ex, ey = rng.normal(0.0, f.initial_position_sigma_m, 2)
    return Pose(x_m=p.x_m + ex, y_m=p.y_m + ey, theta_rad=p.theta_rad + rng.normal(0.0,
                                                                                   f.initial_heading_sigma_rad))


class _Scores:
    """Accumulates the estimate's errors; see the module docstring."""

    def __init__(self, outages: tuple[tuple[float, float], ...]) -> None:
        self.n = 0
        self.sum_e2 = 0.0
        self.model_n = 0
        self.model_e2 = [0.0, 0.0, 0.0]
        self.nees: list[float] = []
        self.next_nees = NEES_EVERY_S
        self.outages = list(outages)
        self.open: tuple[float, float, float, float] | None = None
        self.distance = 0.0
        self.last_xy: tuple[float, float] | None = None
        self.finished: list[tuple[float, float]] = []

    def add(self, t: float, t0: float, plant: TrackedVehicle, est, fresh_cov: bool) -> None:
        true = plant.pose
        ex, ey = est.pose.x_m - true.x_m, est.pose.y_m - true.y_m
        self.n += 1
        self.sum_e2 += ex * ex + ey * ey
        self._model(plant, est)
        if fresh_cov and est.pose_covariance is not None and t - t0 >= self.next_nees:
            self.next_nees += NEES_EVERY_S
            eth = wrap_angle(est.pose.theta_rad - true.theta_rad)
            e = np.array([ex, ey, eth])
            self.nees.append(float(e @ np.linalg.solve(est.pose_covariance, e)))
        if self.outages or self.open:
            self._outage(t, true, ex, ey)

    def _model(self, plant: TrackedVehicle, est) -> None:
        body = plant.body_velocity
        w = abs(body.omega_radps)
        if w < TURNING_MIN_OMEGA_RADPS or w < TURNING_MIN_CURVATURE_PER_M * abs(body.vx_mps):
            return
        true = plant.true_virtual_model()
        m = est.model
        e2 = self.model_e2
        e2[0] += (m.x_m - true.x_m) ** 2
        e2[1] += (m.y_m - true.y_m) ** 2
        e2[2] += (m.tread_m - true.tread_m) ** 2
        self.model_n += 1

    def _outage(self, t: float, true: Pose, ex: float, ey: float) -> None:
        if self.open is None and self.outages and t >= self.outages[0][0]:
            _, end = self.outages.pop(0)
            self.open = (end, ex, ey, 0.0)
            self.distance = 0.0
            self.last_xy = (true.x_m, true.y_m)
        if self.open is None:
            return
        lx, ly = self.last_xy
        self.distance += math.hypot(true.x_m - lx, true.y_m - ly)
        self.last_xy = (true.x_m, true.y_m)
        end, sx, sy, _ = self.open
        if t >= end:
            self.finished.append((math.hypot(ex - sx, ey - sy), self.distance))
            self.open = None

    def record(self, estimator_name: str, estimator) -> dict:
        out: dict = {
            "state": "estimated", "estimator": estimator_name,
            "rms_estimate_position_error_m": math.sqrt(self.sum_e2 / max(self.n, 1)),
        }
        out["rms_virtual_model_error"] = {
            key: math.sqrt(e2 / self.model_n) if self.model_n else None
            for key, e2 in zip(("x_m", "y_m", "tread_m"), self.model_e2, strict=True)}
        out["gnss_rejected"] = estimator.gnss_rejected
        out["gnss_downgraded"] = getattr(estimator, "gnss_downgraded", 0)
        if self.nees:
            out["nees_pose_mean"] = float(np.mean(self.nees))
        if self.finished:
            drift, dist = max(self.finished, key=lambda d: d[0] / max(d[1], 1e-9))
            out["outage_drift_m"] = drift
            out["outage_distance_m"] = dist
        return out


@dataclass(frozen=True, slots=True)
class TruthFrame:
    """The plant's true state at one loop cycle, as the sensor models read it."""

    t_s: float
    pose: Pose
    body: BodyVelocity
    track_positions: TrackPair
    specific_force: tuple[float, float]
    model: VirtualModel | None


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """One loop cycle: what the sensors gave, and the truth they measured."""

    t_s: float
    track: TrackSample
    imu: ImuSample | None
    fix: GnssFix | None
    truth: TruthFrame


def record_truth(scenario: Scenario, setpoints: Callable[[float], CrawlerSetpoint],
                 duration_s: float, period_s: float = 0.001) -> list[TruthFrame]:
    """Drive the plant open-loop with `setpoints(t)`; its true state at every cycle."""
    plant = make_plant(scenario)
    frames = []
    for k in range(round(duration_s / period_s)):
        t = k * period_s
        frames.append(TruthFrame(t, plant.pose, plant.body_velocity, plant.track_positions,
                                 plant.specific_force, plant.true_virtual_model()))
        plant.step(period_s, setpoints(t))
    return frames


def sense(truth: list[TruthFrame], setup: SensorSetup,
          period_s: float = 0.001) -> list[SensorFrame]:
    """The sensors' samples of a recorded drive (one noise draw per seed of `setup`), so an
    estimator can be replayed on many draws, or on altered streams, without the plant."""
    suite = SensorSuite(setup, period_s, truth[0].t_s if truth else 0.0)
    frames = []
    for f in truth:
        p, b = f.pose, f.body
        track = suite.encoders.sample(f.t_s, f.track_positions)
        imu = suite.imu.sample(f.t_s, b.omega_radps, *f.specific_force)
        fix = suite.gnss.sample(f.t_s, p.x_m, p.y_m, p.theta_rad, b.vx_mps, b.vy_mps)
        frames.append(SensorFrame(f.t_s, track, imu, fix, f))
    return frames


def run_estimated(scenario: Scenario, controller_name: str, config: CrawlerdConfig,
                  estimator_name: str,
                  progress: Callable[[float], None] | None = None) -> RunResult:
    """The lockstep loop of sim/lockstep/truth.py with sensors and an estimator in between."""
    dt = config.loop.period_s
    plant = make_plant(scenario)
    pushes = Pushes(scenario)
    controller = make_controller(controller_name, scenario, config)
    limiter = assembly.build_limiter(config)
    traj = scenario.trajectory
    t0 = traj.start_s
    rng = np.random.default_rng(scenario.sensors.seed)
    suite = SensorSuite(scenario.sensors, dt, t0, rng.spawn(1)[0])
    estimator = make_estimator(estimator_name, scenario, config, t0,
                               initial_guess(plant.pose, config, rng))
    encoders, imu_model, gnss = suite.encoders, suite.imu, suite.gnss
    scores = _Scores(tuple(sorted(scenario.sensors.gnss_outages)))
    steps = round(scenario.duration_s / dt)
    trace = Trace(columns=(*Trace().columns, "est_x", "est_y", "est_theta"))
    score = TrackingScore()
    started = time.perf_counter()
    for k in range(steps + 1):
        t = t0 + k * dt
        if pushes.pending:
            pushes.apply(k * dt, plant)
        pose = plant.pose
        desired = traj.at(t)
        e = score.add(desired, pose)
        if k == steps:
            break
        body = plant.body_velocity
        track = encoders.sample(t, plant.track_positions)
        imu = imu_model.sample(t, body.omega_radps, *plant.specific_force)
        fix = gnss.sample(t, pose.x_m, pose.y_m, pose.theta_rad, body.vx_mps, body.vy_mps)
        est = estimator.step(t, track, imu, fix)
        scores.add(t, t0, plant, est, imu is not None)
        setpoint = limiter.apply(controller.command(t, desired, est.pose, est.model))
        if k % RECORD_EVERY == 0:
            p = est.pose
            trace.rows.append((*row(t, desired, pose, e, controller, est.model, plant,
                                     setpoint), p.x_m, p.y_m, p.theta_rad))
            if progress is not None and k % 1000 == 0:
                progress(t - t0)
        plant.step(dt, setpoint)
    wall = time.perf_counter() - started
    return score.result(scenario.name, controller_name, scenario.duration_s / wall, trace,
                        plant, scores.record(estimator_name, estimator), traj, scenario)
