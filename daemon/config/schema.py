"""The daemon's configuration schema (one YAML file per vehicle); defaults are the paper's.

Sections: vehicle geometry the controller knows, loop rate, controller (gains given
directly or as dynamics at a nominal speed), setpoint limits, the CAN bus (python-can's own
setting names), the track drives, the MAVLink sensor link, and the trajectory to follow.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import can
from pydantic import Discriminator, Field, Tag, field_validator, model_validator

from daemon.config.paths import config_dir
from daemon.config.yamlconf import TAG_PREFIX, Strict, load
from daemon.core.controllers import PurePursuitSettings
from daemon.core.kinematics import VirtualModel
from daemon.core.law import Gains
from daemon.core.limiter import SetpointLimits
from daemon.estimation.direct_pose import ComplementaryGains
from daemon.estimation.ekf import FilterSettings, ImuNoise
from daemon.safety.detectors import SafetySettings
from drivers.canopen.cia402 import DriveUnits
from drivers.canopen.drives import HeartbeatSettings, ProfileRamps

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class VehicleSection(Strict):
    tread_m: Positive = 0.34
    track_length_m: Positive = 0.55
    track_width_m: Positive = 0.08


class LoopSection(Strict):
    rate_hz: Annotated[float, Field(ge=10, le=5000, allow_inf_nan=False)] = 1000.0
    # 0: normal scheduling; 1-99: SCHED_FIFO for the loop thread (daemon/runtime/scheduling.py)
    realtime_priority: Annotated[int, Field(ge=0, le=99)] = 0
    lock_memory: bool = False  # mlockall: no page faults inside a cycle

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


class FixedModelSection(Strict):
    """A virtual model (x_ō, y_ō, T̄) identified offline."""

    x_m: Annotated[float, Field(allow_inf_nan=False)]
    y_m: Annotated[float, Field(allow_inf_nan=False)]
    tread_m: Positive


class FixedIcrSection(Strict):
    """The `fixed-icr` baseline's constant model: given, or (offline evaluation only)
    identified by the simulator on the soil `identified_on`."""

    identified_on: str = "loose_sand"
    model: FixedModelSection | None = None

    def resolve(self) -> VirtualModel | None:
        m = self.model
        return None if m is None else VirtualModel(m.x_m, m.y_m, m.tread_m)


class PurePursuitSection(Strict):
    lookahead_time_s: Positive = 1.5
    min_lookahead_m: Positive = 0.3
    max_lookahead_m: Positive = 0.9
    along_track_gain_per_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 1.0

    def resolve(self) -> PurePursuitSettings:
        return PurePursuitSettings(**self.model_dump())


def _gains_form(value: object) -> str:
    """The gains' form by their keys, so an error names the key alone (not both forms')."""
    dynamics = isinstance(value, DynamicsGains) or (
        isinstance(value, dict) and bool(value.keys() & DynamicsGains.model_fields.keys()))
    return f"{TAG_PREFIX}{'dynamics' if dynamics else 'direct'}"


GainsForm = Annotated[
    Annotated[DirectGains, Tag(f"{TAG_PREFIX}direct")]
    | Annotated[DynamicsGains, Tag(f"{TAG_PREFIX}dynamics")],
    Discriminator(_gains_form)]


class ControllerSection(Strict):
    kind: Literal["proposed", "conventional", "fixed-icr", "pure-pursuit"] = "proposed"
    gains: GainsForm = DirectGains()
    filter_cutoff_hz: Positive = 10.0
    hold_min_omega_radps: Positive = 0.01
    hold_min_curvature_per_m: Positive = 0.02
    fixed_icr: FixedIcrSection = FixedIcrSection()
    pure_pursuit: PurePursuitSection = PurePursuitSection()


class LimitsSection(Strict):
    # At most the drives' feedback plausibility limit (DriveUnits.feedback_limit_mps): faster,
    # the daemon would refuse the feedback of the speeds it commands (and DriveUnits raised).
    max_speed_mps: Annotated[float, Field(gt=0, le=5.0, allow_inf_nan=False)] = 1.5
    max_accel_mps2: Positive = 3.0

    def resolve(self) -> SetpointLimits:
        return SetpointLimits(self.max_speed_mps, self.max_accel_mps2)


class CanSection(Strict):
    """python-can bus settings, named as python-can names them."""

    interface: str = "virtual"
    channel: str = "crawlerd"
    bitrate: Annotated[int, Field(ge=10_000, le=1_000_000)] = 1_000_000

    @field_validator("interface")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in can.VALID_INTERFACES:
            raise ValueError(f"not a python-can interface; one of {sorted(can.VALID_INTERFACES)}")
        return v

    def bus_kwargs(self) -> dict[str, object]:
        return {"interface": self.interface, "channel": self.channel, "bitrate": self.bitrate}


class HeartbeatSection(Strict):
    """CiA 301 heartbeats: the daemon's (watched by the drives) and the drives' own."""

    daemon_node_id: Annotated[int, Field(ge=1, le=127)] = 127
    producer_period_s: Positive = 0.01
    consumer_timeout_s: Positive = 0.1
    drive_period_s: Annotated[float, Field(ge=0.001, le=65.535, allow_inf_nan=False)] = 0.1

    @model_validator(mode="after")
    def _consumer_outlasts_producer(self) -> HeartbeatSection:
        if not self.producer_period_s < self.consumer_timeout_s <= 65.535:
            raise ValueError(
                f"consumer_timeout_s ({self.consumer_timeout_s}) must be longer than "
                f"producer_period_s ({self.producer_period_s}) and at most 65.535 s: the "
                "drives would quick-stop between two of the daemon's heartbeats")
        return self

    def resolve(self) -> HeartbeatSettings:
        return HeartbeatSettings(**self.model_dump())


class RampsSection(Strict):
    """Drive-side profile ramps (0x6083/0x6084/0x6085) at the belt."""

    accel_mps2: Positive = 4.0
    decel_mps2: Positive = 4.0
    quick_stop_decel_mps2: Positive = 6.0

    def resolve(self) -> ProfileRamps:
        return ProfileRamps(**self.model_dump())


class DrivesSection(Strict):
    """The two track drives: CANopen CiA 402 nodes in profile velocity mode."""

    protocol: Literal["canopen"] = "canopen"
    left_node_id: Annotated[int, Field(ge=1, le=127)] = 1
    right_node_id: Annotated[int, Field(ge=1, le=127)] = 2
    counts_per_rev: Positive = 4096
    gear_ratio: Positive = 20.0
    sprocket_radius_m: Positive = 0.06
    invert_left: bool = False
    invert_right: bool = False
    bring_up_timeout_s: Positive = 5.0
    sdo_timeout_s: Positive = 0.3   # per SDO answer during bring-up
    step_timeout_s: Positive = 0.5  # per CiA 402 state change during bring-up
    heartbeat: HeartbeatSection = HeartbeatSection()
    ramps: RampsSection = RampsSection()

    @model_validator(mode="after")
    def _units_fit_int32(self) -> DrivesSection:
        """DriveUnits refuses (at `crawlerd run`, with a traceback) units in which its
        feedback plausibility limit overflows the INT32 velocity objects: say it here."""
        try:
            DriveUnits(self.counts_per_rev, self.gear_ratio, self.sprocket_radius_m)
        except ValueError as exc:
            raise ValueError(f"counts_per_rev × gear_ratio / (2π sprocket_radius_m) is too "
                             f"fine: {exc}") from None
        return self

    @model_validator(mode="after")
    def _distinct_nodes(self) -> DrivesSection:
        ids = {self.left_node_id, self.right_node_id, self.heartbeat.daemon_node_id}
        if len(ids) != 3:
            raise ValueError("left_node_id, right_node_id and heartbeat.daemon_node_id must "
                             "be three different CANopen node ids")
        return self

    def units(self, side: Literal["left", "right"], max_speed_mps: float) -> DriveUnits:
        invert = self.invert_left if side == "left" else self.invert_right
        return DriveUnits(self.counts_per_rev, self.gear_ratio, self.sprocket_radius_m,
                          invert=invert, max_speed_mps=max_speed_mps)


class MavlinkSection(Strict):
    """GPS/IMU source: a pymavlink connection string and which messages to use."""

    connection: str = "udpin:127.0.0.1:14550"
    gnss_source: Literal["gps_raw_int", "global_position_int"] = "gps_raw_int"
    imu_message: Literal["highres_imu", "scaled_imu", "raw_imu"] = "highres_imu"
    origin_lat_deg: Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False)] | None = None
    origin_lon_deg: Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False)] | None = None
    origin_alt_m: Annotated[float, Field(ge=-500, le=9000, allow_inf_nan=False)] = 0.0
    sensor_timeout_s: Positive = 10.0

    @model_validator(mode="after")
    def _origin_pair(self) -> MavlinkSection:
        if (self.origin_lat_deg is None) != (self.origin_lon_deg is None):
            raise ValueError("give both origin_lat_deg and origin_lon_deg, or neither (then "
                             "the local frame is anchored at the first good fix)")
        return self

    def origin(self) -> tuple[float, float, float] | None:
        if self.origin_lat_deg is None or self.origin_lon_deg is None:
            return None
        return self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m


class TrajectorySection(Strict):
    """What to follow: a scenario file's trajectory (path relative to this config file)."""

    scenario: str = "scenarios/s_curve.yaml"
class FilterSection(Strict):
    """The EKF's priors (1σ), random-walk densities and gating (daemon/estimation/ekf.py)."""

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
    """The direct method's complementary pose filter: per-fix gains
    (daemon/estimation/direct_pose.py)."""

    position_gain: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.3
    heading_gain: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.3
    gyro_bias_gain: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.02
    min_course_speed_mps: Positive = 0.1

    def resolve(self) -> ComplementaryGains:
        return ComplementaryGains(self.position_gain, self.heading_gain, self.gyro_bias_gain,
                                  self.min_course_speed_mps)


class ImuNoiseSection(Strict):
    """The fitted gyro's datasheet figures, as the filter assumes them (consumer MEMS)."""

    rate_hz: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = 200.0
    gyro_noise_density_radps_per_rthz: Positive = 2.4e-4
    gyro_bias_sigma_radps: Positive = 1.7e-3
    gyro_bias_walk_radps_per_rts: Positive = 2.0e-5

    def resolve(self) -> ImuNoise:
        return ImuNoise(**self.model_dump())


class EstimatorSection(Strict):
    """State estimation when the state is not given: the EKF or the paper's direct method."""

    kind: Literal["filter", "direct"] = "filter"
    filter: FilterSection = FilterSection()
    direct: DirectSection = DirectSection()
    imu: ImuNoiseSection = ImuNoiseSection()


class TelemetrySection(Strict):
    """Per-cycle CSV log and optional candump-format CAN log (daemon/telemetry/writer.py); paths
    relative to this config file's folder, null for off (`crawlerd demo` always writes the
    CSV into its --out folder)."""

    path: str | None = None
    max_file_mb: Annotated[float, Field(ge=0.01, le=4096, allow_inf_nan=False)] = 50.0
    files_kept: Annotated[int, Field(ge=1, le=1000)] = 10
    every_n_cycles: Annotated[int, Field(ge=1, le=100_000)] = 1
    buffer_rows: Annotated[int, Field(ge=64, le=1_000_000)] = 8192
    can_log: str | None = None

    @field_validator("path", "can_log")
    @classmethod
    def _not_empty(cls, v: str | None) -> str | None:
        if v is not None and not v.strip():
            raise ValueError("give a file path, or null for off")
        return v

    @field_validator("can_log")
    @classmethod
    def _candump_suffix(cls, v: str | None) -> str | None:
        if v is not None and not v.endswith(".log"):
            raise ValueError("the candump format is written to a file named *.log")
        return v

    @model_validator(mode="after")
    def _consistent_files(self) -> TelemetrySection:
        if self.can_log is not None and self.path is None:
            raise ValueError("can_log is written with the per-cycle log: set path too")
        if self.path is not None and self.path == self.can_log:
            raise ValueError(f"path and can_log are the same file ({self.path!r}): the CSV "
                             "and the CAN log would overwrite each other")
        return self


Count = Annotated[int, Field(ge=1, le=10_000)]


class SafetySection(Strict):
    """Fault detection deadlines and reactions of the supervisor (daemon/safety/detectors.py,
    README "Safety supervisor"). A timeout is how long a signal may be missing before the
    fault is declared; detection happens in the first cycle after it."""

    feedback_timeout_s: Positive = 0.018         # drive TPDO1 (speed/position) missing
    feedback_frozen_s: Positive = 0.05           # position unchanged while commanded to move
    frozen_min_speed_mps: Positive = 0.05        # ... at least this setpoint
    drive_heartbeat_timeout_s: Positive = 0.25   # a drive's own heartbeat (0x1017) missing
    can_send_fail_s: Positive = 0.005            # python-can refusing every send this long
    can_error_frames_max: Count = 10             # this many error frames ...
    can_error_window_s: Positive = 0.1           # ... within this window
    gnss_timeout_s: Positive = 0.3               # 1.5 × the 5 Hz GNSS period
    gnss_jump_rejections: Count = 3              # fixes in a row the estimator's gate rejected
    gnss_jump_min_m: Positive = 0.25             # ... each at least this far from the estimate
    imu_timeout_s: Positive = 0.025              # 5 periods of the 200 Hz IMU
    imu_frozen_samples: Count = 10               # identical IMU samples in a row
    mavlink_timeout_s: Positive = 2.5            # no HEARTBEAT (1 Hz) from the autopilot
    max_position_sigma_m: Positive = 1.0         # estimator divergence: √(σx² + σy²)
    max_tracking_error_m: Positive = 0.5         # |desired − estimated position|
    overruns_max: Count = 100                    # cycles that overran their period ...
    overrun_window_s: Positive = 1.0             # ... within this window
    degraded_speed_ratio: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.5
    degraded_max_s: Positive = 3.0               # dead-reckoning time before stopping
    stop_decel_mps2: Positive = 2.0              # controlled stop ramp (belt), then quick stop
    recovery_hold_s: Positive = 0.5              # faults clear this long before re-enabling
    recovery_timeout_s: Positive = 1.0           # re-enable walk must finish within this
    reset_drive_faults: bool = True              # a drive fault may be reset automatically
    max_recoveries: Annotated[int, Field(ge=0, le=10_000)] = 10   # per run

    def resolve(self) -> SafetySettings:
        return SafetySettings(**self.model_dump())


class CrawlerdConfig(Strict):
    vehicle: VehicleSection = VehicleSection()
    loop: LoopSection = LoopSection()
    controller: ControllerSection = ControllerSection()
    limits: LimitsSection = LimitsSection()
    can: CanSection = CanSection()
    drives: DrivesSection = DrivesSection()
    mavlink: MavlinkSection = MavlinkSection()
    trajectory: TrajectorySection = TrajectorySection()
    estimator: EstimatorSection = EstimatorSection()
    telemetry: TelemetrySection = TelemetrySection()
    safety: SafetySection = SafetySection()

    @model_validator(mode="after")
    def _fixed_icr_has_its_model(self) -> CrawlerdConfig:
        """On the vehicle nothing can identify the fixed-icr model: it must be given."""
        c = self.controller
        if c.kind == "fixed-icr" and c.fixed_icr.model is None:
            raise ValueError("controller: kind fixed-icr needs controller.fixed_icr.model "
                             "(x_m, y_m, tread_m identified offline; identified_on serves "
                             "crawlerd evaluate --controller fixed-icr only)")
        return self

    @model_validator(mode="after")
    def _deadlines_fit_the_loop(self) -> CrawlerdConfig:
        """The detectors sample once per cycle and TPDO1 comes once per SYNC (per cycle): a
        timeout under two periods would fire on one late cycle."""
        s, period = self.safety, self.loop.period_s
        short = [name for name in ("feedback_timeout_s", "feedback_frozen_s", "imu_timeout_s",
                                   "can_send_fail_s") if getattr(s, name) < 2 * period]
        if short:
            raise ValueError(f"safety: {', '.join(short)} must be at least two loop periods "
                             f"({2 * period:g} s at {self.loop.rate_hz:g} Hz)")
        if s.imu_timeout_s <= 1.0 / self.estimator.imu.rate_hz:
            raise ValueError(f"safety: imu_timeout_s ({s.imu_timeout_s}) must be longer than "
                             f"the IMU period ({1.0 / self.estimator.imu.rate_hz:g} s)")
        if s.drive_heartbeat_timeout_s <= self.drives.heartbeat.drive_period_s:
            raise ValueError("safety: drive_heartbeat_timeout_s must be longer than "
                             "drives.heartbeat.drive_period_s (the drives' heartbeat period)")
        return self



def load_config(path: Path | None = None) -> CrawlerdConfig:
    """Load and validate a config file (config/default.yaml when none is given)."""
    return load(CrawlerdConfig, path or config_dir() / "default.yaml")
