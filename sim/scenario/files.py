"""Scenario files (config/scenarios/*.yaml): soil, vehicle, trajectory (timed waypoints) or
path (a mission: waypoints, speed, limits, stops), duration; optionally soil regions laid on
the ground (`soil_regions`), a start off the path (`start`) and pushes during the run
(`pushes`).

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
from sim.plant.soil import Soil, SoilRegion
from sim.scenario.sensors import (
    EncoderSpec,
    GnssSpec,
    ImuSpec,
    SensorCatalogue,
    SensorSetup,
    load_sensor_presets,
)

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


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


class StripSpec(Strict):
    """A band of ground `width_m` wide, centred on the line through `point_m` at
    `heading_deg` (from +x, anticlockwise), `length_m` long centred on the point."""

    point_m: tuple[Finite, Finite]
    heading_deg: Finite
    width_m: Positive
    length_m: Positive = 2000.0

    def polygon(self) -> tuple[tuple[float, float], ...]:
        c, s = math.cos(math.radians(self.heading_deg)), math.sin(math.radians(self.heading_deg))
        a, w = self.length_m / 2, self.width_m / 2
        x, y = self.point_m
        return tuple((x + c * u - s * v, y + s * u + c * v)
                     for u, v in ((-a, -w), (a, -w), (a, w), (-a, w)))


class SoilRegionSpec(Strict):
    """Another soil (a catalogue name or inline) over a strip or a polygon of the ground."""

    name: str = ""
    soil: str | SoilSpec
    strip: StripSpec | None = None
    polygon: Annotated[tuple[tuple[Finite, Finite], ...], Field(min_length=3)] | None = None

    @model_validator(mode="after")
    def _one_shape(self) -> SoilRegionSpec:
        if (self.strip is None) == (self.polygon is None):
            raise ValueError("give either strip: or polygon:, not "
                             + ("both" if self.strip else "neither"))
        return self


class StartSpec(Strict):
    """The vehicle's start relative to the desired pose at the first time: `along_m` ahead,
    `lateral_m` to the left, `heading_deg` anticlockwise of it, driving straight at
    `speed_mps` (body and belts)."""

    along_m: Finite = 0.0
    lateral_m: Finite = 0.0
    heading_deg: Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False)] = 0.0
    speed_mps: Annotated[float, Field(ge=-2, le=2, allow_inf_nan=False)] = 0.0


class PushSpec(Strict):
    """A push at `t_s` after the start: the vehicle moved `lateral_m` to its left at once,
    and/or its yaw rate changed by `yaw_impulse_nms` / I_z."""

    t_s: Annotated[float, Field(ge=0, allow_inf_nan=False)]
    lateral_m: Annotated[float, Field(ge=-2, le=2, allow_inf_nan=False)] = 0.0
    yaw_impulse_nms: Annotated[float, Field(ge=-20, le=20, allow_inf_nan=False)] = 0.0


class ScenarioSpec(Strict):
    name: str
    soil: str | SoilSpec
    soil_regions: tuple[SoilRegionSpec, ...] = ()
    start: StartSpec | None = None
    pushes: tuple[PushSpec, ...] = ()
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
                 sensors: SensorSetup | None = None,
                 regions: tuple[SoilRegion, ...] = (),
                 start: StartSpec | None = None,
                 pushes: tuple[PushSpec, ...] = ()) -> None:
        self.name = name
        self.soil = soil
        self.vehicle = vehicle
        self.trajectory = trajectory
        self.duration_s = duration_s
        self.path = path
        self.sensors = sensors or load_sensor_presets().default_setup()
        self.regions = regions
        self.start = start
        self.pushes = tuple(sorted(pushes, key=lambda p: p.t_s))

    def _copy(self, **changes) -> Scenario:
        fields = dict(name=self.name, soil=self.soil, vehicle=self.vehicle,
                      trajectory=self.trajectory, duration_s=self.duration_s, path=self.path,
                      sensors=self.sensors, regions=self.regions, start=self.start,
                      pushes=self.pushes)
        return Scenario(**(fields | changes))

    def with_soil(self, soil: Soil) -> Scenario:
        """The same scenario on another soil (for checks on soils nobody tuned on)."""
        return self._copy(name=f"{self.name}@{soil.name}", soil=soil)

    def with_sensors(self, sensors: SensorSetup) -> Scenario:
        return self._copy(sensors=sensors)

    def start_state(self) -> tuple[tuple[float, float, float], float]:
        """(x, y, θ) and forward speed the vehicle starts with: at rest at the origin along
        +x, or `start:` relative to the desired pose at the first time."""
        if self.start is None:
            return (0.0, 0.0, 0.0), 0.0
        d = self.trajectory.at(self.trajectory.start_s)
        st = self.start
        c, s = math.cos(d.theta_rad), math.sin(d.theta_rad)
        return ((d.x_m + c * st.along_m - s * st.lateral_m,
                 d.y_m + s * st.along_m + c * st.lateral_m,
                 d.theta_rad + math.radians(st.heading_deg)), st.speed_mps)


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


def _soil(value: str | SoilSpec, inline_name: str, soils: dict[str, Soil], where: str,
          key: str) -> Soil:
    if isinstance(value, str):
        if value not in soils:
            raise ConfigError(f"{where}: {key} = {value!r}: not in the soil catalogue; "
                              f"known soils: {', '.join(sorted(soils))}")
        return soils[value]
    return value.to_soil(inline_name)


def _regions(spec: ScenarioSpec, soils: dict[str, Soil], source: str,
             lines: dict) -> tuple[SoilRegion, ...]:
    out = []
    for i, r in enumerate(spec.soil_regions):
        line = lines.get(("soil_regions", i, "soil"), lines.get(("soil_regions",), "?"))
        where = f"{source}:{line}"
        name = r.name or f"region{i}"
        soil = _soil(r.soil, f"{spec.name}-{name}", soils, where, f"soil_regions[{i}].soil")
        polygon = r.strip.polygon() if r.strip is not None else tuple(r.polygon)
        out.append(SoilRegion(name, soil, polygon))
    return tuple(out)


def resolve(spec: ScenarioSpec, soils: dict[str, Soil], source: str,
            lines: dict, path: Path | None = None,
            presets: SensorCatalogue | None = None) -> Scenario:
    where = f"{source}:{lines.get(('soil',), '?')}"
    soil = _soil(spec.soil, f"{spec.name}-inline", soils, where, "soil")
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
    return Scenario(spec.name, soil, vehicle, trajectory, duration, path, sensors,
                    _regions(spec, soils, source, lines), spec.start, spec.pushes)


def shipped_scenarios() -> list[Path]:
    return sorted((config_dir() / "scenarios").glob("*.yaml"))
