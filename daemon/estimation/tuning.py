"""The estimators' settings as they run, and what a live reload hands an estimator.

Each settings type is filled from its config section by that section's one converter
(daemon/config/schema.py, `resolve()`), where every value is defined with its default,
bounds and live/locked marker: no defaults here. `EstimatorTuning` is what
`ControlLoop.retune` gives the running estimator; each kind takes its own part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

# A gyro sample further than this many output intervals after the last one fused starts a
# new interval instead of closing one: its Δ̄ would average the whole gap (an outage or a
# freeze), several turns' worth of motion compared with one rate, which put the bias 0.1 rad/s
# off and had the fixes rejected for seconds after the IMU came back.
MAX_IMU_GAP_INTERVALS = 4


@dataclass(frozen=True, slots=True)
class ImuNoise:
    """The fitted gyro's datasheet figures (what the filter assumes, not what the sim draws):
    config `estimator.imu`."""

    rate_hz: float
    gyro_noise_density_radps_per_rthz: float
    gyro_bias_sigma_radps: float
    gyro_bias_walk_radps_per_rts: float

    @property
    def gyro_sigma_radps(self) -> float:
        """σ of one averaged sample: N √f_s."""
        return self.gyro_noise_density_radps_per_rthz * math.sqrt(self.rate_hz)


@dataclass(frozen=True, slots=True)
class FilterSettings:
    """Priors (1σ), random-walk densities and gating: config `estimator.filter`
    (daemon/config/schema.py FilterSection, where each is defined)."""

    initial_position_sigma_m: float
    initial_heading_sigma_rad: float
    initial_speed_ratio_sigma: float
    initial_inverse_tread_sigma_per_m: float
    initial_icr_ratio_sigma: float
    initial_gyro_scale_sigma: float
    speed_ratio_walk_per_rts: float
    inverse_tread_walk_per_m_rts: float
    icr_ratio_walk_per_rts: float
    odometry_sigma_m_per_rtm: float
    heading_sigma_rad_per_rtm: float
    gate_probability: float
    gyro_inflation_probability: float
    yaw_model_sigma_ratio: float
    track_spin_max_s: float
    float_sigma_scale: float
    max_consecutive_rejections: int
    history_s: float
    flush_every_steps: int


@dataclass(frozen=True, slots=True)
class FilterTuning:
    """What the filter derives from its settings and the gyro's figures. Built apart from
    the filter (on the reload thread) so that a live retune, on the loop thread, is
    a few assignments: `VirtualModelFilter.retune`.

    Vectors are over the EKF's state (x, y, θ, k, a, b, c, b_g, s_g:
    daemon/estimation/ekf.py). `cap`: the slip parameters', the bias's and the gyro scale's
    prior variances, which their variance never grows beyond (none for the pose); `qrate`:
    random-walk variance per second (none for the scale, a constant of the part); `q_odo`,
    `q_head`: per metre of travel and of track speed difference travelled; `r_gyro`: one
    gyro sample's variance; `gate_gyro`, `gate2`: the χ² thresholds of gyro inflation and
    of the GNSS gates.
    """

    settings: FilterSettings
    cap: np.ndarray
    qrate: np.ndarray
    q_odo: float
    q_head: float
    r_gyro: float
    gate_gyro: float
    gate2: float
    imu_gap_s: float

    @staticmethod
    def of(settings: FilterSettings, imu: ImuNoise) -> FilterTuning:
        s = settings
        cap = np.array([np.inf, np.inf, np.inf, s.initial_speed_ratio_sigma,
                        s.initial_inverse_tread_sigma_per_m, s.initial_icr_ratio_sigma,
                        s.initial_icr_ratio_sigma, imu.gyro_bias_sigma_radps,
                        s.initial_gyro_scale_sigma]) ** 2
        return FilterTuning(
            s, cap,
            np.array([0.0, 0.0, 0.0, s.speed_ratio_walk_per_rts, s.inverse_tread_walk_per_m_rts,
                      s.icr_ratio_walk_per_rts, s.icr_ratio_walk_per_rts,
                      imu.gyro_bias_walk_radps_per_rts, 0.0]) ** 2,
            s.odometry_sigma_m_per_rtm ** 2, s.heading_sigma_rad_per_rtm ** 2,
            imu.gyro_sigma_radps ** 2, chi2_1_isf(s.gyro_inflation_probability),
            chi2_2_ppf(s.gate_probability), MAX_IMU_GAP_INTERVALS / imu.rate_hz)


def chi2_1_isf(p: float) -> float:
    """χ²(1) quantile exceeded with probability p: the square of the normal's two-sided
    one. In closed form, as scipy's chi2 took 140 µs of the reload thread's GIL per retune."""
    return NormalDist().inv_cdf(0.5 * p) ** 2


def chi2_2_ppf(p: float) -> float:
    """χ²(2) quantile below which probability p lies: −2 ln(1 − p) (an exponential)."""
    return -2.0 * math.log1p(-p)


@dataclass(frozen=True, slots=True)
class ComplementaryGains:
    """Per-fix gains of the direct method's pose pull and bias integrator, the speed its
    course needs, and how far back its fix history reaches: config `estimator.direct`."""

    position_gain: float
    heading_gain: float
    gyro_bias_gain: float
    min_course_speed_mps: float
    history_s: float


@dataclass(frozen=True, slots=True)
class EstimatorTuning:
    """A live reload's estimator settings: the EKF takes `filter`, the direct method `direct`."""

    filter: FilterTuning
    direct: ComplementaryGains
