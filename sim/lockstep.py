"""Controller and simulated vehicle in lockstep on one clock: the paper's simulation.

The controller sees the simulator's true motion through the §4.3 low-pass filter (the
paper's setting); the same controller objects run in the daemon.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from daemon.config import CrawlerdConfig
from daemon.controllers import build_controller
from daemon.direct_estimator import DirectModelEstimator
from daemon.kinematics import ModelLimits, VirtualModel
from daemon.limits import SetpointLimiter
from daemon.samples import CrawlerSetpoint, Pose
from daemon.trajectory import DesiredState
from sim.scenario import Scenario, load_soils
from sim.soil import Soil
from sim.vehicle import TrackedVehicle
from sim.vehicle_params import VehicleParams

RECORD_EVERY = 10  # steps between recorded samples (10 ms at 1 kHz) for plots and logs


@dataclass
class Trace:
    """Recorded run: one row every RECORD_EVERY steps."""

    columns: tuple[str, ...] = (
        "t_s", "x_d", "y_d", "x", "y", "theta", "error_m", "model_x", "model_y", "model_tread",
        "true_x", "true_y", "true_tread", "v_right", "v_left")
    rows: list[tuple[float, ...]] = field(default_factory=list)

    def array(self) -> np.ndarray:
        return np.asarray(self.rows, dtype=float).reshape(-1, len(self.columns))


@dataclass
class RunResult:
    scenario: str
    controller: str
    rms_position_error_m: float
    max_position_error_m: float
    rms_heading_error_rad: float
    final_position_error_m: float
    realtime_factor: float
    trace: Trace
    estimation: dict[str, float | str] | None = None

    def metrics(self) -> dict[str, float | str]:
        record = {k: getattr(self, k) for k in (
            "scenario", "controller", "rms_position_error_m", "max_position_error_m",
            "rms_heading_error_rad", "final_position_error_m", "realtime_factor")}
        return record | (self.estimation or {})


class TrackingScore:
    """Position error |p_o − p_od| and heading error θ_od − θ at each step of a run."""

    def __init__(self) -> None:
        self.sum_e2 = self.sum_h2 = self.max_e = self.last_e = 0.0
        self.n = 0

    def add(self, desired: DesiredState, pose: Pose) -> float:
        e = math.hypot(desired.x_m - pose.x_m, desired.y_m - pose.y_m)
        h = math.remainder(desired.theta_rad - pose.theta_rad, math.tau)
        self.sum_e2 += e * e
        self.sum_h2 += h * h
        self.max_e = max(self.max_e, e)
        self.last_e = e
        self.n += 1
        return e

    def result(self, scenario: str, controller: str, realtime_factor: float, trace: Trace,
               estimation: dict | None = None) -> RunResult:
        return RunResult(scenario, controller, math.sqrt(self.sum_e2 / self.n), self.max_e,
                         math.sqrt(self.sum_h2 / self.n), self.last_e, realtime_factor, trace,
                         estimation)


@lru_cache(maxsize=16)
def identify_fixed_model(soil: Soil, vehicle: VehicleParams, speed_mps: float = 0.4,
                         omega_radps: float = 0.4) -> VirtualModel:
    """Offline identification of a constant model (Martinez 2005 style): a steady turn on
    `soil`, eq. 6 averaged over its last 2 s."""
    plant = TrackedVehicle(vehicle, soil)
    half = vehicle.tread_m * omega_radps / 2
    command = CrawlerSetpoint(speed_mps + half, speed_mps - half)
    models = []
    for k in range(6000):
        plant.step(0.001, command)
        if k >= 4000:
            models.append(plant.true_virtual_model())
    return VirtualModel(*(float(np.mean([getattr(m, a) for m in models]))
                          for a in ("x_m", "y_m", "tread_m")))


def make_controller(name: str, scenario: Scenario, config: CrawlerdConfig):
    """The named controller on this scenario's trajectory, with the config's settings."""
    c = config.controller
    fixed = c.fixed_icr.resolve()
    if name == "fixed-icr" and fixed is None:
        soil = load_soils()[c.fixed_icr.identified_on]
        fixed = identify_fixed_model(soil, scenario.vehicle)
    return build_controller(name, c.gains.resolve(), scenario.vehicle.tread_m,
                            scenario.trajectory, c.pure_pursuit.resolve(), fixed)


def run(scenario: Scenario, controller_name: str, config: CrawlerdConfig,
        progress: Callable[[float], None] | None = None, state: str = "truth",
        estimator: str | None = None) -> RunResult:
    """Run one scenario in lockstep at the config's control period; the simulator steps
    once per control period (1 ms by default).

    state="truth": the controller sees the simulator's true motion through the §4.3 filter
    (the paper's setting). state="estimated": it sees what an estimator (`filter`, the
    config's default, or `direct`) makes of the scenario's sensor models (sim/estimated.py).
    """
    if state == "estimated":
        from sim.estimated import run_estimated
        return run_estimated(scenario, controller_name, config,
                             estimator or config.estimator.kind, progress)
    if state != "truth":
        raise ValueError(f"unknown state source {state!r}: truth or estimated")
    return _run_truth(scenario, controller_name, config, progress)


def _run_truth(scenario: Scenario, controller_name: str, config: CrawlerdConfig,
               progress: Callable[[float], None] | None) -> RunResult:
    dt = config.loop.period_s
    c = config.controller
    vehicle = scenario.vehicle
    plant = TrackedVehicle(vehicle, scenario.soil)
    controller = make_controller(controller_name, scenario, config)
    limits = ModelLimits(vehicle.tread_m, vehicle.track_length_m)
    estimator = DirectModelEstimator(limits, c.filter_cutoff_hz, dt, c.hold_min_omega_radps,
                                     c.hold_min_curvature_per_m)
    limiter = SetpointLimiter(config.limits.resolve(), dt)
    traj = scenario.trajectory
    steps = round(scenario.duration_s / dt)
    trace = Trace()
    score = TrackingScore()
    started = time.perf_counter()
    for k in range(steps + 1):
        t = traj.start_s + k * dt
        pose = plant.pose
        desired = traj.at(t)
        e = score.add(desired, pose)
        if k == steps:
            break
        right, left = plant.track_speeds
        model = estimator.update(plant.body_velocity, right, left)
        setpoint = limiter.apply(controller.command(t, desired, pose, model))
        if k % RECORD_EVERY == 0:
            trace.rows.append(_row(t, desired, pose, e, controller, model, plant, setpoint))
            if progress is not None and k % 1000 == 0:
                progress(t - traj.start_s)
        plant.step(dt, setpoint)
    wall = time.perf_counter() - started
    return score.result(scenario.name, controller_name, scenario.duration_s / wall, trace)


def _row(t, desired, pose, e, controller, model, plant, setpoint) -> tuple[float, ...]:
    used = controller.fixed_model or model
    true = plant.true_virtual_model()
    tx, ty, tt = (true.x_m, true.y_m, true.tread_m) if true else (math.nan,) * 3
    return (t, desired.x_m, desired.y_m, pose.x_m, pose.y_m, pose.theta_rad, e, used.x_m,
            used.y_m, used.tread_m, tx, ty, tt, setpoint.right_mps, setpoint.left_mps)
