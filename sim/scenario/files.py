"""Scenario files (config/scenarios/*.yaml): soil, vehicle, trajectory (timed waypoints) or
path (a mission: waypoints, speed, limits, stops), duration.

The format is shared with other tools, so it is strict: unknown keys and bad values are
errors that name the key and its line.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Annotated

from pydantic import Field, model_validator

from daemon.config.paths import config_dir
from daemon.config.trajectory_file import (
    PathSpec,
    TrajectorySpec,
    build_path,
    build_trajectory,
    read_yaml,
)
from daemon.config.yamlconf import ConfigError, Strict, load, name_or_inline, validate
from daemon.core.path import PathTrajectory
from daemon.core.trajectory import SplineTrajectory
from sim.plant.params import VehicleParams
from sim.plant.soil import Soil
from sim.scenario.sensors import (
    EncoderSpec,
    GnssSpec,
    ImuSpec,
    SensorCatalogue,
    SensorSetup,
    load_sensor_presets,
)

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class SoilSpec(Strict):
    """A soil in the units of Wong's table; sinkage parameters are optional."""

    description: str = ""
    cohesion_kpa: Annotated[float, Field(ge=0, le=500, allow_inf_nan=False)]
    friction_angle_deg: Annotated[float, Field(ge=0, le=60, allow_inf_nan=False)]
    shear_modulus_m: Annotated[float, Field(gt=0, le=0.5, allow_inf_nan=False)]
    sinkage_exponent: Annotated[float, Field(gt=0, le=3, allow_inf_nan=False)] | None = None
    k_c_kn_per_m_n1: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    k_phi_kn_per_m_n2: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None

    def to_soil(self, name: str) -> Soil:
        kc = None if self.k_c_kn_per_m_n1 is None else self.k_c_kn_per_m_n1 * 1e3
        kphi = None if self.k_phi_kn_per_m_n2 is None else self.k_phi_kn_per_m_n2 * 1e3
        return Soil(name, self.cohesion_kpa * 1e3, math.radians(self.friction_angle_deg),
                    self.shear_modulus_m, self.sinkage_exponent, kc, kphi)


class SoilCatalogue(Strict):
    soils: dict[str, SoilSpec]


class VehicleOverrides(Strict):
    mass_kg: Positive | None = None
    yaw_inertia_kgm2: Positive | None = None
    tread_m: Positive | None = None
    track_length_m: Positive | None = None
    track_width_m: Positive | None = None


class SensorsSpec(Strict):
    """The scenario's `sensors:` block: presets by name (config/sensors.yaml) or inline values,
    GNSS outages as [t_start_s, t_end_s] windows of time of validity, and the noise seed."""

    gnss: name_or_inline(GnssSpec) | None = None
    imu: name_or_inline(ImuSpec) | None = None
    encoders: EncoderSpec | None = None
    gnss_outages: tuple[tuple[float, float], ...] = ()
    seed: Annotated[int, Field(ge=0)] = 0

    @model_validator(mode="after")
    def _outages_ordered(self) -> SensorsSpec:
        for start, end in self.gnss_outages:
            if not (math.isfinite(start) and math.isfinite(end) and start < end):
                raise ValueError(f"outage [{start}, {end}]: need finite t_start_s < t_end_s")
        return self


class ScenarioSpec(Strict):
    name: str
    soil: str | SoilSpec
    vehicle: VehicleOverrides = VehicleOverrides()
    trajectory: TrajectorySpec | None = None
    path: PathSpec | None = None
    duration_s: Positive | None = None
    sensors: name_or_inline(SensorsSpec) | None = None

    @model_validator(mode="after")
    def _one_of_trajectory_or_path(self) -> ScenarioSpec:
        if (self.trajectory is None) == (self.path is None):
            raise ValueError("give either trajectory: (timed waypoints) or path: (a "
                             "mission), not " + ("both" if self.path else "neither"))
        return self


class Scenario:
    """A validated scenario, resolved: soil, vehicle parameters, trajectory, duration."""

    def __init__(self, name: str, soil: Soil, vehicle: VehicleParams,
                 trajectory: SplineTrajectory | PathTrajectory, duration_s: float,
                 path: Path | None,
                 sensors: SensorSetup | None = None) -> None:
        self.name = name
        self.soil = soil
        self.vehicle = vehicle
        self.trajectory = trajectory
        self.duration_s = duration_s
        self.path = path
        self.sensors = sensors or load_sensor_presets().default_setup()

    def with_soil(self, soil: Soil) -> Scenario:
        """The same scenario on another soil (for checks on soils nobody tuned on)."""
        return Scenario(f"{self.name}@{soil.name}", soil, self.vehicle, self.trajectory,
                        self.duration_s, self.path, self.sensors)

    def with_sensors(self, sensors: SensorSetup) -> Scenario:
        return Scenario(self.name, self.soil, self.vehicle, self.trajectory, self.duration_s,
                        self.path, sensors)


def load_soils(path: Path | None = None) -> dict[str, Soil]:
    """The soil catalogue (config/soils.yaml by default)."""
    path = path or config_dir() / "soils.yaml"
    catalogue = load(SoilCatalogue, path)
    return {name: spec.to_soil(name) for name, spec in catalogue.soils.items()}


def load_scenario(path: Path, soils: dict[str, Soil] | None = None,
                  presets: SensorCatalogue | None = None) -> Scenario:
    """Read and resolve a scenario file; every error names the file, line and key."""
    data, lines = read_yaml(path)
    spec = validate(ScenarioSpec, data, str(path), lines)
    return resolve(spec, soils or load_soils(), str(path), lines, path, presets)


def _preset(kind: str, value, presets: dict, source: str, lines: dict):
    if not isinstance(value, str):
        return value
    if value not in presets:
        line = lines.get(("sensors", kind), lines.get(("sensors",), "?"))
        raise ConfigError(f"{source}:{line}: sensors.{kind} = {value!r}: not a {kind} preset; "
                          f"known presets: {', '.join(sorted(presets))}")
    return presets[value]


def resolve_sensors(spec: str | SensorsSpec | None, presets: SensorCatalogue, source: str,
                    lines: dict) -> SensorSetup:
    """The fitted sensors: a GNSS preset name alone, or the block, over the defaults."""
    if spec is None:
        return presets.default_setup()
    if isinstance(spec, str):
        spec = SensorsSpec(gnss=spec)
    gnss = _preset("gnss", spec.gnss or presets.default_gnss, presets.gnss, source, lines)
    imu = _preset("imu", spec.imu or presets.default_imu, presets.imu, source, lines)
    return SensorSetup(encoders=spec.encoders or presets.encoders, imu=imu, gnss=gnss,
                       gnss_outages=tuple(spec.gnss_outages), seed=spec.seed)


def resolve(spec: ScenarioSpec, soils: dict[str, Soil], source: str,
            lines: dict, path: Path | None = None,
            presets: SensorCatalogue | None = None) -> Scenario:
    where = f"{source}:{lines.get(('soil',), '?')}"
    if isinstance(spec.soil, str):
        if spec.soil not in soils:
            raise ConfigError(f"{where}: soil = {spec.soil!r}: not in the soil catalogue; "
                              f"known soils: {', '.join(sorted(soils))}")
        soil = soils[spec.soil]
    else:
        soil = spec.soil.to_soil(f"{spec.name}-inline")
    vehicle = replace(VehicleParams(), **spec.vehicle.model_dump(exclude_none=True))
    if spec.path is not None:
        trajectory = build_path(spec.path, source, lines)
    else:
        trajectory = build_trajectory(spec.trajectory, source, lines)
    span = trajectory.end_s - trajectory.start_s
    duration = spec.duration_s if spec.duration_s is not None else span
    # a path ends at rest: running on after its end shows how the vehicle settles
    if spec.path is None and duration > span + 1e-9:
        raise ConfigError(
            f"{source}:{lines.get(('duration_s',), '?')}: duration_s = {duration}: "
            f"longer than the trajectory ({span} s from the first to the last waypoint)")
    sensors = resolve_sensors(spec.sensors, presets or load_sensor_presets(), source, lines)
    return Scenario(spec.name, soil, vehicle, trajectory, duration, path, sensors)


def shipped_scenarios() -> list[Path]:
    return sorted((config_dir() / "scenarios").glob("*.yaml"))
