"""The daemon's configuration schema (one YAML file per vehicle); defaults are the paper's.

Sections: vehicle geometry the controller knows, loop rate, controller (gains given
directly or as dynamics at a nominal speed), setpoint limits.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from daemon.control import Gains
from daemon.controllers import PurePursuitSettings
from daemon.direct_state import ComplementaryGains
from daemon.estimator import FilterSettings
from daemon.limits import SetpointLimits
from daemon.paths import config_dir
from daemon.yamlconf import Strict, load

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class VehicleSection(Strict):
    tread_m: Positive = 0.34
    track_length_m: Positive = 0.55
    track_width_m: Positive = 0.08


class LoopSection(Strict):
    rate_hz: Annotated[float, Field(ge=10, le=5000, allow_inf_nan=False)] = 1000.0

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


class DirectGains(Strict):
    """K_x [1/s], K_y [1/m²], K_θ [1/m] of eq. 15 (paper: 1, 1, 0.81)."""

    kx: Positive = 1.0
    ky: Positive = 1.0
    ktheta: Positive = 0.81

    def resolve(self) -> Gains:
        return Gains(self.kx, self.ky, self.ktheta)


class DynamicsGains(Strict):
    """The same law given as along-track time constant, damping and natural frequency."""

    time_constant_s: Positive
    damping: Annotated[float, Field(gt=0, le=5, allow_inf_nan=False)]
    natural_frequency_radps: Positive
    nominal_speed_mps: Positive

    def resolve(self) -> Gains:
        return Gains.from_dynamics(self.time_constant_s, self.damping,
                                   self.natural_frequency_radps, self.nominal_speed_mps)


class FixedIcrSection(Strict):
    """The `fixed-icr` baseline's constant model, identified offline on this soil."""

    identified_on: str = "loose_sand"


class PurePursuitSection(Strict):
    lookahead_time_s: Positive = 1.5
    min_lookahead_m: Positive = 0.3
    max_lookahead_m: Positive = 0.9
    along_track_gain_per_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 1.0

    def resolve(self) -> PurePursuitSettings:
        return PurePursuitSettings(**self.model_dump())


class ControllerSection(Strict):
    kind: Literal["proposed", "conventional", "fixed-icr", "pure-pursuit"] = "proposed"
    gains: DirectGains | DynamicsGains = DirectGains()
    filter_cutoff_hz: Positive = 10.0
    hold_min_omega_radps: Positive = 0.01
    hold_min_curvature_per_m: Positive = 0.02
    fixed_icr: FixedIcrSection = FixedIcrSection()
    pure_pursuit: PurePursuitSection = PurePursuitSection()


class LimitsSection(Strict):
    max_speed_mps: Positive = 1.5
    max_accel_mps2: Positive = 3.0

    def resolve(self) -> SetpointLimits:
        return SetpointLimits(self.max_speed_mps, self.max_accel_mps2)


class FilterSection(Strict):
    """The EKF's priors (1σ), random-walk densities and gating (daemon/estimator.py)."""

    initial_position_sigma_m: Positive = 0.02
    initial_heading_sigma_rad: Positive = 0.005
    initial_speed_ratio_sigma: Positive = 0.01
    initial_inverse_tread_sigma_per_m: Positive = 1.0
    initial_icr_ratio_sigma: Positive = 0.1
    speed_ratio_walk_per_rts: NonNegative = 1e-4
    inverse_tread_walk_per_m_rts: NonNegative = 0.05
    icr_ratio_walk_per_rts: NonNegative = 0.005
    odometry_sigma_m_per_rtm: NonNegative = 1e-3
    heading_sigma_rad_per_rtm: NonNegative = 1e-3
    gate_probability: Annotated[float, Field(gt=0.5, lt=1, allow_inf_nan=False)] = 0.999
    gyro_inflation_probability: Annotated[float, Field(gt=0, lt=0.5, allow_inf_nan=False)] = 1e-6
    yaw_model_sigma_ratio: NonNegative = 0.01
    max_consecutive_rejections: Annotated[int, Field(ge=1)] = 5
    history_s: Annotated[float, Field(gt=0, le=5, allow_inf_nan=False)] = 0.6
    flush_every_steps: Annotated[int, Field(ge=1, le=1000)] = 10

    def resolve(self) -> FilterSettings:
        return FilterSettings(**self.model_dump())


class DirectSection(Strict):
    """The direct method's complementary pose filter: per-fix gains (daemon/direct_state.py)."""

    position_gain: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.3
    heading_gain: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.3
    gyro_bias_gain: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.02
    min_course_speed_mps: Positive = 0.1

    def resolve(self) -> ComplementaryGains:
        return ComplementaryGains(self.position_gain, self.heading_gain, self.gyro_bias_gain,
                                  self.min_course_speed_mps)


class EstimatorSection(Strict):
    """State estimation when the state is not given: the EKF or the paper's direct method."""

    kind: Literal["filter", "direct"] = "filter"
    filter: FilterSection = FilterSection()
    direct: DirectSection = DirectSection()


class CrawlerdConfig(Strict):
    vehicle: VehicleSection = VehicleSection()
    loop: LoopSection = LoopSection()
    controller: ControllerSection = ControllerSection()
    limits: LimitsSection = LimitsSection()
    estimator: EstimatorSection = EstimatorSection()



def load_config(path: Path | None = None) -> CrawlerdConfig:
    """Load and validate a config file (config/default.yaml when none is given)."""
    return load(CrawlerdConfig, path or config_dir() / "default.yaml")
