"""What a lockstep run produces, shared by the truth and the estimated runs: the recorded
trace, the tracking score and the run's result; and the controllers they build."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from daemon.config.schema import CrawlerdConfig
from daemon.config.yamlconf import ConfigError
from daemon.core.kinematics import VirtualModel
from daemon.core.path import PathTrajectory
from daemon.core.trajectory import DesiredState
from daemon.service import assembly
from drivers.ports.geometry import position_error_m, wrap_angle
from drivers.ports.samples import CrawlerSetpoint, Pose
from sim.lockstep.events import make_plant, recoveries, terrain_changes
from sim.lockstep.mission_score import mission_metrics
from sim.plant.params import VehicleParams
from sim.plant.soil import Soil
from sim.plant.vehicle import TrackedVehicle
from sim.scenario.files import Scenario, load_soils

IDENTIFIED_ON_START = "start"  # controller.fixed_icr.identified_on: the soil at the start
RECORD_EVERY = 10  # steps between recorded samples (10 ms at 1 kHz) for plots and logs


@dataclass
class Trace:
    """Recorded run: one row every RECORD_EVERY steps."""

    columns: tuple[str, ...] = (
        "t_s", "x_d", "y_d", "x", "y", "theta", "error_m", "model_x", "model_y", "model_tread",
        "true_x", "true_y", "true_tread", "v_right", "v_left", "soil")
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
    newton_unconverged_steps: int
    newton_worst_residual: float
    estimation: dict[str, float | str] | None = None
    mission: dict[str, float | None] | None = None  # a path's metrics (mission_score.py)
    events: dict | None = None  # terrain changes and recoveries (events.py)

    def metrics(self) -> dict[str, float | str | None]:
        record = {k: getattr(self, k) for k in (
            "scenario", "controller", "rms_position_error_m", "max_position_error_m",
            "rms_heading_error_rad", "final_position_error_m", "realtime_factor",
            "newton_unconverged_steps", "newton_worst_residual")}
        return record | (self.mission or {}) | (self.estimation or {}) | (self.events or {})


class TrackingScore:
    """Position error |p_o − p_od| and heading error θ_od − θ at each step of a run."""

    def __init__(self) -> None:
        self.sum_e2 = self.sum_h2 = self.max_e = self.last_e = 0.0
        self.n = 0

    def add(self, desired: DesiredState, pose: Pose) -> float:
        e = position_error_m(desired.x_m, desired.y_m, pose.x_m, pose.y_m)
        h = wrap_angle(desired.theta_rad - pose.theta_rad)
        self.sum_e2 += e * e
        self.sum_h2 += h * h
        self.max_e = max(self.max_e, e)
        self.last_e = e
        self.n += 1
        return e

    def result(self, scenario: str, controller: str, realtime_factor: float, trace: Trace,
               plant: TrackedVehicle, estimation: dict | None = None,
               trajectory=None, events_of: Scenario | None = None) -> RunResult:
        """The run's figures; the plant's Newton counters say whether its steps converged;
        on a path (`trajectory` a PathTrajectory) its mission metrics."""
        mission = None
        if isinstance(trajectory, PathTrajectory):
            a = trace.array()
            c = trace.columns
            mission = mission_metrics(trajectory, a[:, 0], a[:, c.index("x")],
                                      a[:, c.index("y")], a[:, c.index("theta")])
        return RunResult(scenario, controller, math.sqrt(self.sum_e2 / self.n), self.max_e,
                         math.sqrt(self.sum_h2 / self.n), self.last_e, realtime_factor, trace,
                         plant.unconverged_steps, plant.worst_residual, estimation, mission,
                         event_metrics(trace, events_of) if events_of else None)


def _worst(values: list[float | None]) -> float | None:
    return None if any(v is None for v in values) else max(values)


def event_metrics(trace: Trace, scenario: Scenario) -> dict | None:
    """Per terrain change and per recovery (sim/lockstep/events.py), with the worst of each
    figure at the top level; None for a scenario without such events."""
    a = trace.array()
    col = trace.columns.index
    changes = terrain_changes(a, col)
    recovered = recoveries(a, col, scenario)
    out: dict = {}
    if changes:
        out["terrain_changes"] = changes
        out["reconvergence_s"] = _worst([c["reconvergence_s"] for c in changes])
        out["terrain_peak_error_3s_m"] = max(c["peak_error_3s_m"] for c in changes)
    if recovered:
        out["recoveries"] = recovered
        out["recovery_s"] = _worst([r["recovery_s"] for r in recovered])
        out["recovery_overshoot_m"] = max(r["recovery_overshoot_m"] for r in recovered)
    return out or None


@lru_cache(maxsize=16)
def identify_fixed_model(soil: Soil, vehicle: VehicleParams, speed_mps: float = 0.4,
                         omega_radps: float = 0.4) -> VirtualModel:
    """Offline identification of a constant model (Martinez 2005 style): a steady turn on
    `soil`, eq. 6 averaged over its last 2 s."""
    plant = TrackedVehicle(vehicle, soil)
    half = vehicle.tread_m * omega_radps / 2
    command = CrawlerSetpoint(left_mps=speed_mps - half, right_mps=speed_mps + half)
    models = []
    for k in range(6000):
        plant.step(0.001, command)
        if k >= 4000:
            models.append(plant.true_virtual_model())
    return VirtualModel(*(float(np.mean([getattr(m, a) for m in models]))
                          for a in ("x_m", "y_m", "tread_m")))


def identification_soil(scenario: Scenario, identified_on: str) -> Soil:
    """The soil named (config/soils.yaml), or `start`: the one under the vehicle's centre
    where the scenario starts, as a user identifies the model on the ground the vehicle
    sets off on (issue 15: a fixed model identified on the first soil)."""
    if identified_on != IDENTIFIED_ON_START:
        soils = load_soils()
        if identified_on not in soils:
            raise ConfigError(f"controller.fixed_icr.identified_on: {identified_on!r} is "
                              f"not a soil of config/soils.yaml ({', '.join(sorted(soils))}) "
                              f"nor {IDENTIFIED_ON_START!r}")
        return soils[identified_on]
    region = make_plant(scenario).soil_region
    return scenario.soil if region == 0 else scenario.regions[region - 1].soil


def make_controller(name: str, scenario: Scenario, config: CrawlerdConfig):
    """The named controller on this scenario's trajectory, with the config's settings."""
    c = config.controller
    fixed = c.fixed_icr.resolve()
    if name == "fixed-icr" and fixed is None:
        fixed = identify_fixed_model(identification_soil(scenario, c.fixed_icr.identified_on),
                                     scenario.vehicle)
    return assembly.build_control(config, scenario.trajectory, kind=name,
                                  tread_m=scenario.vehicle.tread_m, fixed_model=fixed)


def row(t, desired, pose, e, controller, model, plant, setpoint) -> tuple[float, ...]:
    used = controller.fixed_model or model
    true = plant.true_virtual_model()
    tx, ty, tt = (true.x_m, true.y_m, true.tread_m) if true else (math.nan,) * 3
    return (t, desired.x_m, desired.y_m, pose.x_m, pose.y_m, pose.theta_rad, e, used.x_m,
            used.y_m, used.tread_m, tx, ty, tt, setpoint.right_mps, setpoint.left_mps,
            float(plant.soil_region))
