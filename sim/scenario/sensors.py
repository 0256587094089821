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

What real parts do beyond the filter's own model (all off unless configured, so a preset
without them draws the same noise as before):
- GNSS: a time-correlated position error (first-order Gauss–Markov, σ and time constant);
  multipath excursions (they begin at a rate, shift the fix by a set distance in a random
  direction for a set time); RTK fixed → float → fixed (float begins at a rate and lasts an
  exponential time of the given mean; in float the fix carries an offset drawn at its start
  and reports σ = float_sigma_m × float_reported_sigma_ratio, wrong by that factor).
  A receiver with `rtk: true` says which it has, as GPS_RAW_INT does: fix type 6 (RTK fixed)
  and 5 in a float spell; one without reports a 3D fix (3). Float spells need `rtk`.
- IMU: a gyro scale-factor error (ω(1 + s)) and bias steps (at a rate, of the given σ).
- Encoders: a track that spins on a stone: at a rate per metre of belt travel the encoder
  counts `stone_slip_m` of travel the ground did not see, spread over `stone_duration_s`.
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
from drivers.ports.geometry import to_ground
from drivers.ports.samples import (
    FIX_3D,
    FIX_RTK_FIXED,
    FIX_RTK_FLOAT,
    GnssFix,
    ImuSample,
    TrackSample,
)
from sim.plant.vehicle import TrackPair

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class EncoderSpec(Strict):
    counts_per_rev: Annotated[int, Field(gt=0)] = 4096
    gear_ratio: Positive = 20.0
    sprocket_radius_m: Positive = 0.06
    stone_rate_per_m: NonNegative = 0.0
    stone_slip_m: NonNegative = 0.0
    stone_duration_s: Positive = 0.2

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
    gyro_scale_factor_error: Annotated[float, Field(ge=-0.2, le=0.2, allow_inf_nan=False)] = 0.0
    gyro_bias_step_rate_per_s: NonNegative = 0.0
    gyro_bias_step_sigma_radps: NonNegative = 0.0


class GnssSpec(Strict):
    rate_hz: Annotated[float, Field(gt=0, le=50, allow_inf_nan=False)]
    sigma_m: Positive
    sigma_vel_mps: Positive
    latency_s: Annotated[float, Field(ge=0, le=2, allow_inf_nan=False)]
    dropout_probability: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.0
    correlated_sigma_m: NonNegative = 0.0
    correlated_time_s: Positive = 60.0
    multipath_rate_per_s: NonNegative = 0.0
    multipath_m: NonNegative = 0.0
    multipath_duration_s: Positive = 5.0
    float_rate_per_s: NonNegative = 0.0
    float_duration_s: Positive = 10.0
    float_sigma_m: NonNegative = 0.0
    float_reported_sigma_ratio: Positive = 1.0
    rtk: bool = False

    @model_validator(mode="after")
    def _float_needs_rtk(self) -> GnssSpec:
        if self.float_rate_per_s and not self.rtk:
            raise ValueError("float_rate_per_s: RTK float spells need an RTK receiver (rtk: true)")
        return self


class SensorSetup(Strict):
    """What is fitted: encoders, one IMU, one GNSS, and the scheduled GNSS outages."""

    encoders: EncoderSpec = EncoderSpec()
    imu: ImuSpec
    gnss: GnssSpec
    gnss_outages: tuple[tuple[float, float], ...] = ()
    seed: int = 0


class SetupPreset(Strict):
    """A whole fitted set by name: a GNSS and an IMU preset, encoders (default: the
    catalogue's)."""

    gnss: str
    imu: str
    encoders: EncoderSpec | None = None


class SensorCatalogue(Strict):
    """config/sensors.yaml: the encoder setup, the named IMU and GNSS presets, and named
    whole setups of them (`crawlerd evaluate --sensors NAME`)."""

    encoders: EncoderSpec = EncoderSpec()
    imu: dict[str, ImuSpec]
    gnss: dict[str, GnssSpec]
    setups: dict[str, SetupPreset] = Field(default_factory=dict)
    default_imu: str
    default_gnss: str

    @model_validator(mode="after")
    def _defaults_exist(self) -> SensorCatalogue:
        if self.default_imu not in self.imu:
            raise ValueError(f"default_imu {self.default_imu!r} is not one of the imu presets")
        if self.default_gnss not in self.gnss:
            raise ValueError(f"default_gnss {self.default_gnss!r} is not one of the gnss presets")
        for name, setup in self.setups.items():
            if setup.gnss not in self.gnss or setup.imu not in self.imu:
                raise ValueError(f"setup {name!r}: gnss {setup.gnss!r} and imu {setup.imu!r} "
                                 "must be presets of this file")
        return self

    def default_setup(self) -> SensorSetup:
        return SensorSetup(encoders=self.encoders, imu=self.imu[self.default_imu],
                           gnss=self.gnss[self.default_gnss])

    def setup(self, name: str) -> SensorSetup:
        """The named setup; KeyError naming the known ones."""
        if name not in self.setups:
            raise KeyError(f"{name!r}: not a sensor setup; known: {', '.join(sorted(self.setups))}")
        preset = self.setups[name]
        return SensorSetup(encoders=preset.encoders or self.encoders, imu=self.imu[preset.imu],
                           gnss=self.gnss[preset.gnss])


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
    """Quantised belt positions and the speeds a drive derives from them; a track that spins
    on a stone counts travel the ground did not see (`rng` draws the stones)."""

    def __init__(self, spec: EncoderSpec, period_s: float,
                 rng: np.random.Generator | None = None) -> None:
        self.spec = spec
        self.resolution_m = spec.resolution_m
        self.period_s = period_s
        self.rng = rng if spec.stone_rate_per_m > 0 and spec.stone_slip_m > 0 else None
        self.last: tuple[float, float] | None = None  # (right, left), as below
        self.true_last: tuple[float, float] | None = None
        self.extra = [0.0, 0.0]  # (right, left) travel counted beyond the truth
        self.spinning = [0, 0]  # steps of a stone's spin left, per side
        self.spin_sign = [1.0, 1.0]
        self.stones = 0

    def _stones(self, positions: tuple[float, float]) -> None:
        spec, last = self.spec, self.true_last or positions
        self.true_last = positions
        steps = max(1, round(spec.stone_duration_s / self.period_s))
        for side in (0, 1):
            travel = positions[side] - last[side]
            if self.spinning[side] == 0 and self.rng.random() < spec.stone_rate_per_m * abs(travel):
                self.spinning[side] = steps
                self.spin_sign[side] = 1.0 if travel >= 0 else -1.0
                self.stones += 1
            if self.spinning[side]:
                self.spinning[side] -= 1
                self.extra[side] += self.spin_sign[side] * spec.stone_slip_m / steps

    def sample(self, t: float, positions: TrackPair) -> TrackSample:
        """positions: true belt travel [m]."""
        res = self.resolution_m
        # (right, left) inside: the order the stone model draws its random numbers in
        travel = (positions.right, positions.left)
        if self.rng is not None:
            self._stones(travel)
            travel = (travel[0] + self.extra[0], travel[1] + self.extra[1])
        right = math.floor(travel[0] / res) * res
        left = math.floor(travel[1] / res) * res
        last = self.last or (right, left)
        self.last = (right, left)
        return TrackSample(t_s=t, left_speed_mps=(left - last[1]) / self.period_s,
                           right_speed_mps=(right - last[0]) / self.period_s,
                           left_position_m=left, right_position_m=right)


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
        self.scale = 1.0 + spec.gyro_scale_factor_error
        self.step_probability = spec.gyro_bias_step_rate_per_s * self.interval_s
        self.uniform = rng
        self.bias_steps = 0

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
        out = ImuSample(t_s=t,
                        gyro_z_radps=self.scale * s[0] * inv + self.gyro_bias
                        + self.gyro_sigma * n(),
                        accel_x_mps2=s[1] * inv + bias_a[0] + self.accel_sigma * n(),
                        accel_y_mps2=s[2] * inv + bias_a[1] + self.accel_sigma * n())
        self.gyro_bias += self.gyro_walk * n()
        if self.step_probability and self.uniform.random() < self.step_probability:
            self.gyro_bias += self.spec.gyro_bias_step_sigma_radps * n()
            self.bias_steps += 1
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
        self.correlated = [0.0, 0.0]  # Gauss–Markov error now (east, north)
        self.phi = math.exp(-self.interval_s / spec.correlated_time_s)
        self.multipath = (0.0, 0.0)
        self.multipath_until = -math.inf
        self.float_offset: tuple[float, float] | None = None  # None: RTK fixed
        self.multipath_events = self.float_events = 0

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
        ex, ey, sigma, fix_type = self._receiver_error(t)
        if self.in_outage(t):
            return
        if spec.dropout_probability and self.uniform.random() < spec.dropout_probability:
            self.dropped += 1
            return
        n = self.normal
        ve, vn = to_ground(vx, vy, theta)
        sv = spec.sigma_vel_mps
        fix = GnssFix(t_s=t, east_m=x + spec.sigma_m * n() + ex,
                      north_m=y + spec.sigma_m * n() + ey,
                      vel_east_mps=ve + sv * n(), vel_north_mps=vn + sv * n(),
                      sigma_m=sigma, sigma_vel_mps=sv, fix_type=fix_type)
        self.pending.append((t + spec.latency_s, fix))

    def _receiver_error(self, t: float) -> tuple[float, float, float, int]:
        """The error beyond white noise at this epoch (east, north), the σ reported and the
        fix type; advances the correlated error, the multipath and the RTK state once per epoch."""
        spec, n, u = self.spec, self.normal, self.uniform
        e = self.correlated
        if spec.correlated_sigma_m:
            drive = spec.correlated_sigma_m * math.sqrt(1.0 - self.phi * self.phi)
            e[0] = self.phi * e[0] + drive * n()
            e[1] = self.phi * e[1] + drive * n()
        begins = spec.multipath_rate_per_s * self.interval_s
        if spec.multipath_m and begins and t > self.multipath_until and u.random() < begins:
            angle = math.tau * u.random()
            self.multipath = (spec.multipath_m * math.cos(angle),
                              spec.multipath_m * math.sin(angle))
            self.multipath_until = t + spec.multipath_duration_s
            self.multipath_events += 1
        mx, my = self.multipath if t <= self.multipath_until else (0.0, 0.0)
        if spec.float_rate_per_s:
            if self.float_offset is None and u.random() < spec.float_rate_per_s * self.interval_s:
                self.float_offset = (spec.float_sigma_m * n(), spec.float_sigma_m * n())
                self.float_events += 1
            elif self.float_offset is not None and \
                    u.random() < self.interval_s / spec.float_duration_s:
                self.float_offset = None
        if self.float_offset is None:
            return e[0] + mx, e[1] + my, spec.sigma_m, FIX_RTK_FIXED if spec.rtk else FIX_3D
        fx, fy = self.float_offset
        return e[0] + mx + fx, e[1] + my + fy, \
            spec.float_sigma_m * spec.float_reported_sigma_ratio, \
            FIX_RTK_FLOAT if spec.rtk else FIX_3D  # (a spec built around the validator)


class SensorSuite:
    """All sensors of one vehicle, each with its own stream from one seed, so changing one
    sensor's rate does not change another's noise."""

    def __init__(self, setup: SensorSetup, period_s: float, t0: float,
                 rng: np.random.Generator | None = None) -> None:
        rng = rng or np.random.default_rng(setup.seed)
        imu_rng, gnss_rng = rng.spawn(2)
        (encoder_rng,) = rng.spawn(1)  # after the others: their streams stay as they were
        self.setup = setup
        self.encoders = TrackEncoders(setup.encoders, period_s, encoder_rng)
        self.imu = Imu(setup.imu, imu_rng, t0)
        self.gnss = Gnss(setup.gnss, gnss_rng, t0, setup.gnss_outages)
