"""Sensor models for the simulated vehicle: track encoders, IMU, GNSS (issue 3).

Pure: each model reads the plant's true state when the lockstep loop hands it over and returns
the typed samples drivers would produce (drivers/ports/samples.py), with its noise drawn from an
injected, seeded `numpy.random.Generator`. No I/O, no clock of their own.

- Encoders count belt travel in steps of 2π r / (counts per rev × gear ratio); the speed is
  the count difference over one loop period, as a drive's velocity actual value.
- The IMU reports the average yaw rate and specific force over its sample interval (a
  decimating boxcar, what a MEMS part's output data rate filter does) plus white noise of
  σ = N √f_s, a turn-on bias and a bias random walk b ← b + σ_w √Δt n.
- GNSS samples the true position and ground velocity at its epochs, adds white noise of the
  configured σ, and delivers each fix `latency_s` later, stamped with its time of validity.
  Fixes are lost at random (`dropout_probability`) and in scheduled outages.
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import Field, model_validator

from daemon.config.paths import config_dir
from daemon.config.yamlconf import Strict, load
from drivers.ports.samples import GnssFix, ImuSample, TrackSample

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class EncoderSpec(Strict):
    counts_per_rev: Annotated[int, Field(gt=0)] = 4096
    gear_ratio: Positive = 20.0
    sprocket_radius_m: Positive = 0.06

    @property
    def resolution_m(self) -> float:
        """Belt travel per count."""
        return 2.0 * math.pi * self.sprocket_radius_m / (self.counts_per_rev * self.gear_ratio)


class ImuSpec(Strict):
    rate_hz: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)]
    gyro_noise_density_radps_per_rthz: NonNegative
    gyro_bias_sigma_radps: NonNegative
    gyro_bias_walk_radps_per_rts: NonNegative
    accel_noise_density_mps2_per_rthz: NonNegative
    accel_bias_sigma_mps2: NonNegative
    accel_bias_walk_mps2_per_rts: NonNegative


class GnssSpec(Strict):
    rate_hz: Annotated[float, Field(gt=0, le=50, allow_inf_nan=False)]
    sigma_m: Positive
    sigma_vel_mps: Positive
    latency_s: Annotated[float, Field(ge=0, le=2, allow_inf_nan=False)]
    dropout_probability: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.0


class SensorSetup(Strict):
    """What is fitted: encoders, one IMU, one GNSS, and the scheduled GNSS outages."""

    encoders: EncoderSpec = EncoderSpec()
    imu: ImuSpec
    gnss: GnssSpec
    gnss_outages: tuple[tuple[float, float], ...] = ()
    seed: int = 0


class SensorCatalogue(Strict):
    """config/sensors.yaml: the encoder setup and the named IMU and GNSS presets."""

    encoders: EncoderSpec = EncoderSpec()
    imu: dict[str, ImuSpec]
    gnss: dict[str, GnssSpec]
    default_imu: str
    default_gnss: str

    @model_validator(mode="after")
    def _defaults_exist(self) -> SensorCatalogue:
        if self.default_imu not in self.imu:
            raise ValueError(f"default_imu {self.default_imu!r} is not one of the imu presets")
        if self.default_gnss not in self.gnss:
            raise ValueError(f"default_gnss {self.default_gnss!r} is not one of the gnss presets")
        return self

    def default_setup(self) -> SensorSetup:
        return SensorSetup(encoders=self.encoders, imu=self.imu[self.default_imu],
                           gnss=self.gnss[self.default_gnss])


def load_sensor_presets(path: Path | None = None) -> SensorCatalogue:
    """The sensor presets (config/sensors.yaml by default)."""
    return load(SensorCatalogue, path or config_dir() / "sensors.yaml")


class _Normals:
    """Standard normals drawn in blocks: one Generator call per 4096 draws, not per draw."""

    def __init__(self, rng: np.random.Generator, block: int = 4096) -> None:
        self.rng = rng
        self.block = block
        self.values: list[float] = []
        self.i = 0

    def __call__(self) -> float:
        if self.i >= len(self.values):
            self.values = self.rng.standard_normal(self.block).tolist()
            self.i = 0
        self.i += 1
        return self.values[self.i - 1]


class TrackEncoders:
    """Quantised belt positions and the speeds a drive derives from them."""

    def __init__(self, spec: EncoderSpec, period_s: float) -> None:
        self.resolution_m = spec.resolution_m
        self.period_s = period_s
        self.last: tuple[float, float] | None = None

    def sample(self, t: float, positions: tuple[float, float]) -> TrackSample:
        """positions: true (right, left) belt travel [m]."""
        res = self.resolution_m
        right = math.floor(positions[0] / res) * res
        left = math.floor(positions[1] / res) * res
        last = self.last or (right, left)
        self.last = (right, left)
        return TrackSample(t, (left - last[1]) / self.period_s, (right - last[0]) / self.period_s,
                           left, right)


class Imu:
    """Gyro z and accelerometer x/y, averaged over each output interval, with bias drift."""

    def __init__(self, spec: ImuSpec, rng: np.random.Generator, t0: float) -> None:
        self.spec = spec
        self.normal = _Normals(rng)
        self.interval_s = 1.0 / spec.rate_hz
        self.next_s = t0 + self.interval_s
        self.gyro_bias = spec.gyro_bias_sigma_radps * self.normal()
        self.accel_bias = [spec.accel_bias_sigma_mps2 * self.normal() for _ in range(2)]
        rt = math.sqrt(spec.rate_hz)
        self.gyro_sigma = spec.gyro_noise_density_radps_per_rthz * rt
        self.accel_sigma = spec.accel_noise_density_mps2_per_rthz * rt
        rw = math.sqrt(self.interval_s)
        self.gyro_walk = spec.gyro_bias_walk_radps_per_rts * rw
        self.accel_walk = spec.accel_bias_walk_mps2_per_rts * rw
        self.sums = [0.0, 0.0, 0.0]
        self.count = 0

    def sample(self, t: float, omega: float, force_x: float, force_y: float) -> ImuSample | None:
        """Accumulate this step's true motion; a sample when the output interval is over."""
        s = self.sums
        s[0] += omega
        s[1] += force_x
        s[2] += force_y
        self.count += 1
        if t < self.next_s - 1e-9:
            return None
        n = self.normal
        inv = 1.0 / self.count
        bias_a = self.accel_bias
        out = ImuSample(t, s[0] * inv + self.gyro_bias + self.gyro_sigma * n(),
                        s[1] * inv + bias_a[0] + self.accel_sigma * n(),
                        s[2] * inv + bias_a[1] + self.accel_sigma * n())
        self.gyro_bias += self.gyro_walk * n()
        bias_a[0] += self.accel_walk * n()
        bias_a[1] += self.accel_walk * n()
        self.sums = [0.0, 0.0, 0.0]
        self.count = 0
        self.next_s += self.interval_s
        return out


class Gnss:
    """Fixes at the configured rate, delivered `latency_s` after their time of validity."""

    def __init__(self, spec: GnssSpec, rng: np.random.Generator, t0: float,
                 outages: tuple[tuple[float, float], ...] = ()) -> None:
        self.spec = spec
        self.normal = _Normals(rng)
        self.uniform = rng
        self.interval_s = 1.0 / spec.rate_hz
        self.next_s = t0 + self.interval_s
        self.outages = outages
        self.pending: deque[tuple[float, GnssFix]] = deque()
        self.dropped = 0

    def in_outage(self, t: float) -> bool:
        return any(start <= t <= end for start, end in self.outages)

    def sample(self, t: float, x: float, y: float, theta: float, vx: float,
               vy: float) -> GnssFix | None:
        """True pose and body velocity now; returns the fix (if any) that arrives now."""
        if t >= self.next_s - 1e-9:
            self.next_s += self.interval_s
            self._measure(t, x, y, theta, vx, vy)
        pending = self.pending
        if pending and pending[0][0] <= t + 1e-9:
            return pending.popleft()[1]
        return None

    def _measure(self, t: float, x: float, y: float, theta: float, vx: float, vy: float) -> None:
        spec = self.spec
        if self.in_outage(t):
            return
        if spec.dropout_probability and self.uniform.random() < spec.dropout_probability:
            self.dropped += 1
            return
        n = self.normal
        c, s = math.cos(theta), math.sin(theta)
        sv = spec.sigma_vel_mps
        fix = GnssFix(t, x + spec.sigma_m * n(), y + spec.sigma_m * n(),
                      c * vx - s * vy + sv * n(), s * vx + c * vy + sv * n(), spec.sigma_m, sv)
        self.pending.append((t + spec.latency_s, fix))


class SensorSuite:
    """All sensors of one vehicle, each with its own stream from one seed, so changing one
    sensor's rate does not change another's noise."""

    def __init__(self, setup: SensorSetup, period_s: float, t0: float,
                 rng: np.random.Generator | None = None) -> None:
        rng = rng or np.random.default_rng(setup.seed)
        imu_rng, gnss_rng = rng.spawn(2)
        self.setup = setup
        self.encoders = TrackEncoders(setup.encoders, period_s)
        self.imu = Imu(setup.imu, imu_rng, t0)
        self.gnss = Gnss(setup.gnss, gnss_rng, t0, setup.gnss_outages)
