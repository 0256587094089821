"""The daemon's configuration schema (one YAML file per vehicle); defaults are the paper's.

Every setting is defined here once, by `setting(...)` (daemon/config/settings.py): its type
and bounds, unit (in its name), default, description, and whether a reload may change it
(live) or not (locked), with the reason. The runtime takes a section's values through that
section's one converter, `resolve()`, into its plain typed dataclass (no defaults there);
the reload rules (daemon/reload/rules.py) are derived from the markers.

Sections: vehicle geometry the controller knows, loop rate, controller (gains given
directly or as dynamics at a nominal speed), setpoint limits, the CAN bus (python-can's own
setting names), the track drives, the MAVLink sensor link, and the trajectory to follow.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import can
from pydantic import Discriminator, Field, Tag, field_validator, model_validator

from daemon.config.paths import config_dir
from daemon.config.settings import setting
from daemon.config.trajectory_file import PathLimitsSpec
from daemon.config.yamlconf import TAG_PREFIX, Strict, load
from daemon.core.controllers import ControllerTuning
from daemon.core.kinematics import VirtualModel
from daemon.core.law import Gains, RestSettings
from daemon.core.law_ff import FeedForwardSettings
from daemon.core.limiter import SetpointLimits
from daemon.core.pursuit import PurePursuitSettings
from daemon.core.rover_pivot import RoverPivotSettings
from daemon.estimation.tuning import (
    ComplementaryGains,
    EstimatorTuning,
    FilterSettings,
    FilterTuning,
    ImuNoise,
)
from daemon.safety.detectors import SafetySettings
from drivers.canopen.cia402 import DriveUnits
from drivers.canopen.drives import HeartbeatSettings, ProfileRamps

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
NodeId = Annotated[int, Field(ge=1, le=127)]

# Why a section's keys are locked (or live), where one reason holds for several keys.
_GEOMETRY = ("the geometry bounds the estimator's model (§4.3 limits) and is the conventional "
             "and pure-pursuit controllers' ideal model, both built at start")
_GAINS = "eq. 15's gains: the law reads them every cycle"
_PURE_PURSUIT = "the pure-pursuit lookahead and along-track gain: read every cycle"
_FIXED_ICR = ("the fixed-icr baseline's model, identified offline, is part of the controller "
              "built at start")
_HOLD = "the direct method's hold threshold, built into its observer at start (crawlerd evaluate)"
_LIMITS = "the limiter's saturation and per-cycle step"
_BUS = "the bus is opened at start"
_DRIVES = "node ids, units, heartbeats and ramps are set up in the drives over SDO at bring-up"
_BRING_UP = "a timeout of the bring-up, which runs once, at start"
_LINK = "the sensor link is opened, and its local frame anchored, at start"
_GCS = "the ground-control link is opened, and its signing key read, at start"
_FILTER = "the EKF's noise densities, gates and parameter variance caps"
_START_ONLY = "a prior of the start pose: spent once the filter runs"
_IMU = "the gyro's noise and bias figures the EKF assumes"
_DIRECT = "the direct method's per-fix gains"
_TELEMETRY = ("the log files and the writer's buffer are set up at start, the CAN log's "
              "listener attached to the bus then")
_SAFETY = ("the fault detectors are armed with their deadlines and windows at start (and "
           "checked against the loop period): a deadline changed under a running detector "
           "could miss a fault or invent one")


class VehicleSection(Strict):
    tread_m: Positive = setting(0.34, "T, between the track centre lines", locked=_GEOMETRY)
    track_length_m: Positive = setting(0.55, "L, the tracks' contact length", locked=_GEOMETRY)
    track_width_m: Positive = setting(0.08, "b, a track's width", locked=_GEOMETRY)


class LoopSection(Strict):
    rate_hz: Annotated[float, Field(ge=10, le=5000, allow_inf_nan=False)] = setting(
        1000.0, "the control loop's rate (the paper's 1 ms period)",
        locked="the period is the ticker's, the limiter's per-cycle step and the filter's time "
               "base, all built at start")
    realtime_priority: Annotated[int, Field(ge=0, le=99)] = setting(
        0, "0: normal scheduling; 1-99: SCHED_FIFO for the loop thread "
           "(daemon/runtime/scheduling.py)",
        locked="the loop thread's scheduling is set once, as it starts")
    lock_memory: bool = setting(False, "mlockall: no page faults inside a cycle",
                                locked="the memory is locked once, at start")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


class DirectGains(Strict):
    """K_x [1/s], K_y [1/m²], K_θ [1/m] of eq. 15 (paper: 1, 1, 0.81)."""

    kx: Positive = setting(1.0, "K_x of eq. 15, 1/s", live=_GAINS)
    ky: Positive = setting(1.0, "K_y of eq. 15, 1/m²", live=_GAINS)
    ktheta: Positive = setting(0.81, "K_θ of eq. 15, 1/m (the paper's: damping 0.405)",
                               live=_GAINS)

    def resolve(self) -> Gains:
        return Gains(self.kx, self.ky, self.ktheta)


class DynamicsGains(Strict):
    """The same law given as along-track time constant, damping and natural frequency."""

    time_constant_s: Positive = setting(..., "1/K_x: the along-track error's time constant",
                                        live=_GAINS)
    damping: Annotated[float, Field(gt=0, le=5, allow_inf_nan=False)] = setting(
        ..., "ζ = K_θ/(2√K_y) of the lateral and heading error", live=_GAINS)
    natural_frequency_radps: Positive = setting(
        ..., "ω_n = V√K_y of the lateral and heading error at nominal_speed_mps", live=_GAINS)
    nominal_speed_mps: Positive = setting(..., "the speed V the dynamics are given at",
                                          live=_GAINS)

    def resolve(self) -> Gains:
        return Gains.from_dynamics(self.time_constant_s, self.damping,
                                   self.natural_frequency_radps, self.nominal_speed_mps)


class FixedModelSection(Strict):
    """A virtual model (x_ō, y_ō, T̄) identified offline."""

    x_m: Annotated[float, Field(allow_inf_nan=False)] = setting(
        ..., "x_ō, the virtual centre's offset along the vehicle's x (forward) axis",
        locked=_FIXED_ICR)
    y_m: Annotated[float, Field(allow_inf_nan=False)] = setting(
        ..., "y_ō, the virtual centre's offset along the vehicle's y (left) axis",
        locked=_FIXED_ICR)
    tread_m: Positive = setting(..., "T̄, the virtual tread", locked=_FIXED_ICR)


class FixedIcrSection(Strict):
    """The `fixed-icr` baseline's constant model: given, or (offline evaluation only)
    identified by the simulator on the soil `identified_on`."""

    identified_on: str = setting("loose_sand", "the soil (config/soils.yaml) crawlerd "
                                 "evaluate identifies the model on; start: each scenario's "
                                 "soil under the vehicle's start", locked=_FIXED_ICR)
    model: FixedModelSection | None = setting(None, "the identified model; null: identify it "
                                              "(crawlerd evaluate only)", locked=_FIXED_ICR)

    def resolve(self) -> VirtualModel | None:
        m = self.model
        return None if m is None else VirtualModel(m.x_m, m.y_m, m.tread_m)


class PurePursuitSection(Strict):
    """Nav2 Regulated Pure Pursuit's defaults: lookahead = speed × 1.5 s within [0.3, 0.9] m."""

    lookahead_time_s: Positive = setting(1.5, "lookahead = speed × this", live=_PURE_PURSUIT)
    min_lookahead_m: Positive = setting(0.3, "the shortest lookahead", live=_PURE_PURSUIT)
    max_lookahead_m: Positive = setting(0.9, "the longest lookahead", live=_PURE_PURSUIT)
    along_track_gain_per_s: NonNegative = setting(
        1.0, "speed correction per metre of along-track error", live=_PURE_PURSUIT)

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


_AT_REST = "eq. 15r's heading gain and lead: the law reads them every cycle"
_ROVER = "the rover-pivot baseline's parameters are built into its steering loop at start"


class RoverPivotSection(Strict):
    """ArduPilot Rover's pivot and steering-rate parameters (daemon/core/rover_pivot.py)."""

    pivot_angle_deg: Annotated[float, Field(gt=5, le=180, allow_inf_nan=False)] = setting(
        60.0, "WP_PIVOT_ANGLE: pivot above this heading error", locked=_ROVER)
    pivot_rate_dps: Positive = setting(60.0, "WP_PIVOT_RATE", locked=_ROVER)
    steer_accel_max_dps2: Positive = setting(120.0, "ATC_STR_ACC_MAX", locked=_ROVER)
    rate_ff: NonNegative = setting(0.2, "ATC_STR_RAT_FF", locked=_ROVER)
    rate_p: NonNegative = setting(0.2, "ATC_STR_RAT_P", locked=_ROVER)
    rate_i: NonNegative = setting(0.2, "ATC_STR_RAT_I", locked=_ROVER)

    def resolve(self, full_scale_mps: float) -> RoverPivotSettings:
        return RoverPivotSettings(**self.model_dump(), full_scale_mps=full_scale_mps)


_REST = RestSettings()  # the laws' own defaults (daemon/core/law.py), where no config is given


class RestSection(Strict):
    """Eq. 15r, the law at V_od = 0 (stops, pivots; daemon/core/law.py)."""

    heading_gain_per_s: Positive = setting(
        _REST.heading_gain_per_s, "K_ψ, the heading feedback at V_od = 0", live=_AT_REST)
    actuator_lag_s: NonNegative = setting(
        _REST.actuator_lag_s,
        "τ_a, the drives' velocity-loop lag the pivot's rate ramps are led by", live=_AT_REST)

    def resolve(self) -> RestSettings:
        return RestSettings(self.heading_gain_per_s, self.actuator_lag_s)


class FeedForwardSection(Strict):
    """`proposed-ff`'s gains by design at a nominal speed, and its approach angle
    (daemon/core/law_ff.py, eqs. 15a/b): K_x = 1/τ, K_y = (ω_n/V)², K_θ = 2ζω_n/V."""

    time_constant_s: Positive = setting(0.5, "τ = 1/K_x, the along-track error's",
                                        live=_GAINS)
    damping: Annotated[float, Field(gt=0, le=5, allow_inf_nan=False)] = setting(
        1.0, "ζ of the lateral and heading error", live=_GAINS)
    natural_frequency_radps: Positive = setting(
        1.5, "ω_n of the lateral and heading error at nominal_speed_mps", live=_GAINS)
    nominal_speed_mps: Positive = setting(0.5, "the speed V the design is made at",
                                          live=_GAINS)
    max_approach_deg: Annotated[float, Field(gt=0, le=90, allow_inf_nan=False)] = setting(
        45.0, "the lateral term's bound: the steepest heading a large offset is corrected at",
        live=_GAINS)

    def resolve(self) -> FeedForwardSettings:
        gains = Gains.from_dynamics(self.time_constant_s, self.damping,
                                    self.natural_frequency_radps, self.nominal_speed_mps)
        return FeedForwardSettings(gains, math.radians(self.max_approach_deg))


class ControllerSection(Strict):
    kind: Literal["proposed", "proposed-ff", "conventional", "fixed-icr", "pure-pursuit",
                  "rover-pivot"] = setting(
        "proposed", "the controller (README, Controllers)",
        locked="another controller mid-track would jump the command: stop, then start with it")
    gains: GainsForm = DirectGains()
    at_rest: RestSection = RestSection()
    filter_cutoff_hz: Positive = setting(
        10.0, "low-pass on the observed motion before eq. 6 (§4.3)",
        locked="the direct method's low-pass is built for its cut-off at start "
               "(crawlerd evaluate)")
    hold_min_omega_radps: Positive = setting(
        0.01, "below this yaw rate eq. 6 is not evaluated: the model is held", locked=_HOLD)
    hold_min_curvature_per_m: Positive = setting(
        0.02, "... nor below this yaw rate per m/s of track speed", locked=_HOLD)
    fixed_icr: FixedIcrSection = FixedIcrSection()
    pure_pursuit: PurePursuitSection = PurePursuitSection()
    rover_pivot: RoverPivotSection = RoverPivotSection()
    proposed_ff: FeedForwardSection = FeedForwardSection()

    def resolve(self) -> ControllerTuning:
        """What a live reload hands the running controller."""
        return ControllerTuning(self.gains.resolve(), self.pure_pursuit.resolve(),
                                self.at_rest.resolve(), self.proposed_ff.resolve())


class LimitsSection(Strict):
    max_speed_mps: Annotated[float, Field(gt=0, le=5.0, allow_inf_nan=False)] = setting(
        1.5, "belt speed; at most the drives' feedback plausibility limit "
             "(DriveUnits.feedback_limit_mps): faster, the daemon would refuse the feedback of "
             "the speeds it commands. A reload may lower it, not raise it above its value at "
             "start (the drives' own setpoint clamp)", live=_LIMITS)
    max_accel_mps2: Positive = setting(3.0, "belt acceleration", live=_LIMITS)

    def resolve(self) -> SetpointLimits:
        return SetpointLimits(self.max_speed_mps, self.max_accel_mps2)


class CanSection(Strict):
    """python-can bus settings, named as python-can names them."""

    interface: str = setting("virtual", "python-can interface: virtual (the demo's "
                             "in-process bus), socketcan on a vehicle", locked=_BUS)
    channel: str = setting("crawlerd", "python-can channel (can0 on a vehicle)", locked=_BUS)
    bitrate: Annotated[int, Field(ge=10_000, le=1_000_000)] = setting(
        1_000_000, "bit/s; equal to the interface's own (systemd/80-can0.network)",
        locked=_BUS)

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

    daemon_node_id: NodeId = setting(127, "the node id the daemon's heartbeat comes from",
                                     locked=_DRIVES)
    producer_period_s: Positive = setting(0.01, "the daemon's heartbeat period",
                                          locked=_DRIVES)
    consumer_timeout_s: Positive = setting(
        0.1, "a drive quick-stops when the daemon's heartbeat is this late (0x1016): ten "
             "producer periods, as long as a gap the daemon counts as a loop stall "
             "(daemon/safety/detectors.py LOOP_STALL_S)",
        locked=_DRIVES)
    drive_period_s: Annotated[float, Field(ge=0.001, le=65.535, allow_inf_nan=False)] = setting(
        0.1, "the drives' own heartbeat period (0x1017)", locked=_DRIVES)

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

    accel_mps2: Positive = setting(4.0, "profile acceleration (0x6083)", locked=_DRIVES)
    decel_mps2: Positive = setting(4.0, "profile deceleration (0x6084)", locked=_DRIVES)
    quick_stop_decel_mps2: Positive = setting(
        6.0, "quick-stop deceleration (0x6085): a fault's or a lost heartbeat's stop",
        locked=_DRIVES)

    def resolve(self) -> ProfileRamps:
        return ProfileRamps(**self.model_dump())


class DrivesSection(Strict):
    """The two track drives: CANopen CiA 402 nodes in profile velocity mode."""

    protocol: Literal["canopen"] = setting("canopen", "the drives' protocol family",
                                           locked="the drive backend is built at start")
    left_node_id: NodeId = setting(1, "the left drive's CANopen node id", locked=_DRIVES)
    right_node_id: NodeId = setting(2, "the right drive's CANopen node id", locked=_DRIVES)
    counts_per_rev: Positive = setting(4096, "encoder counts per motor revolution",
                                       locked=_DRIVES)
    gear_ratio: Positive = setting(20.0, "motor revolutions per sprocket revolution",
                                   locked=_DRIVES)
    sprocket_radius_m: Positive = setting(0.06, "the belt's radius on the sprocket",
                                          locked=_DRIVES)
    invert_left: bool = setting(False, "true where the left motor is mounted mirrored",
                                locked=_DRIVES)
    invert_right: bool = setting(False, "true where the right motor is mounted mirrored",
                                 locked=_DRIVES)
    bring_up_timeout_s: Positive = setting(5.0, "both drives operation enabled within this",
                                           locked=_BRING_UP)
    sdo_timeout_s: Positive = setting(0.3, "per SDO answer during bring-up", locked=_BRING_UP)
    step_timeout_s: Positive = setting(0.5, "per CiA 402 state change during bring-up",
                                       locked=_BRING_UP)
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

    connection: str = setting("udpin:127.0.0.1:14550", "pymavlink connection string "
                              "(/dev/ttyACM0,921600: serial device,baud)", locked=_LINK)
    gnss_source: Literal["gps_raw_int", "global_position_int"] = setting(
        "gps_raw_int", "the MAVLink message the GNSS fix comes from", locked=_LINK)
    imu_message: Literal["highres_imu", "scaled_imu", "raw_imu"] = setting(
        "highres_imu", "the MAVLink message the IMU sample comes from", locked=_LINK)
    origin_lat_deg: Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False)] | None = setting(
        None, "the local ENU origin's latitude; null (with origin_lon_deg): the first good fix",
        locked=_LINK)
    origin_lon_deg: Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False)] | None = \
        setting(None, "the local ENU origin's longitude", locked=_LINK)
    origin_alt_m: Annotated[float, Field(ge=-500, le=9000, allow_inf_nan=False)] = setting(
        0.0, "the local ENU origin's altitude", locked=_LINK)
    sensor_timeout_s: Positive = setting(
        10.0, "at start, a GNSS fix and an IMU sample within this, or exit 69", locked=_LINK)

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


class GcsSection(Strict):
    """The ground-control link (daemon/gcs/): null connection, no link. Heartbeats from
    `gcs_system_ids` (empty: any MAV_TYPE_GCS) feed the failsafe; the signing key file holds
    the 32-byte key (raw, or 64 hex digits) and is never logged."""

    connection: str | None = setting(None, "pymavlink connection string of the GCS link; "
                                     "null: no link", locked=_GCS)
    system_id: Annotated[int, Field(ge=1, le=255)] = setting(1, "our MAVLink system id",
                                                             locked=_GCS)
    component_id: Literal[1] = setting(1, "MAVSDK and QGroundControl take component 1 as the "
                                       "vehicle", locked=_GCS)
    gcs_system_ids: tuple[Annotated[int, Field(ge=1, le=255)], ...] = setting(
        (), "whose HEARTBEATs feed the failsafe; empty: any MAV_TYPE_GCS", locked=_GCS)
    failsafe_timeout_s: Annotated[float, Field(ge=1, le=600, allow_inf_nan=False)] = setting(
        5.0, "GCS heartbeat loss in AUTO/GUIDED/RTL before the failsafe action", locked=_GCS)
    failsafe_action: Literal["hold", "rtl"] = setting("hold", "what the GCS failsafe does",
                                                      locked=_GCS)
    signing_key_file: str | None = setting(None, "MAVLink 2 signing key: 32 raw bytes or 64 "
                                           "hex digits; relative to this file", locked=_GCS)
    require_signing: bool = setting(True, "with a key: unsigned frames dropped and counted",
                                    locked=_GCS)
    autostart: bool = setting(True, "arm and run the trajectory at start, as without a GCS; "
                              "false: wait disarmed for the GCS's commands", locked=_GCS)
    cruise_speed_mps: Positive = setting(0.5, "mission speed before any DO_CHANGE_SPEED",
                                         locked=_GCS)
    poll_period_s: Annotated[float, Field(ge=0.001, le=0.1, allow_inf_nan=False)] = setting(
        0.01, "the GCS thread's poll period when the link is quiet", locked=_GCS)
    path: PathLimitsSpec = PathLimitsSpec()
    """The limits of the paths crawlerd plans for AUTO, RTL and GUIDED."""

    @field_validator("connection", "signing_key_file")
    @classmethod
    def _not_empty(cls, v: str | None) -> str | None:
        if v is not None and not v.strip():
            raise ValueError("give a value, or null for none")
        return v


class TrajectorySection(Strict):
    """What to follow: a scenario file's trajectory (path relative to this config file)."""

    scenario: str = setting(
        "scenarios/s_curve.yaml", "a scenario file whose trajectory: block the daemon follows",
        locked="the vehicle is partway along the loaded trajectory: another would jump the "
               "desired pose")


class FilterSection(Strict):
    """The EKF's priors (1σ), random-walk densities and gating (daemon/estimation/ekf.py)."""

    initial_position_sigma_m: Positive = setting(
        0.02, "1σ of the start pose the vehicle is given", locked=_START_ONLY)
    initial_heading_sigma_rad: Positive = setting(0.005, "1σ of the start heading",
                                                  locked=_START_ONLY)
    initial_speed_ratio_sigma: Positive = setting(
        0.01, "k in v_ox = k V̄ + b Δ (straight-line slip), 1σ; its variance cap", live=_FILTER)
    initial_inverse_tread_sigma_per_m: Positive = setting(
        1.0, "a = 1/T̄, 1σ; its variance cap", live=_FILTER)
    initial_icr_ratio_sigma: Positive = setting(
        0.1, "b = y_ō/T̄ and c = −x_ō/T̄, 1σ; their variance cap", live=_FILTER)
    initial_gyro_scale_sigma: Annotated[float, Field(ge=0, le=0.2, allow_inf_nan=False)] = \
        setting(0.0, "s_g in z = (1 + s_g) ω + b_g (gyro scale-factor error), 1σ; its variance "
                "cap (0: the gyro's scale taken as exact; a MEMS part: 0.005)", live=_FILTER)
    speed_ratio_walk_per_rts: NonNegative = setting(1e-4, "random walk of k, per √s",
                                                    live=_FILTER)
    inverse_tread_walk_per_m_rts: NonNegative = setting(0.05, "random walk of a, per √s",
                                                        live=_FILTER)
    icr_ratio_walk_per_rts: NonNegative = setting(0.005, "random walk of b and c, per √s",
                                                  live=_FILTER)
    odometry_sigma_m_per_rtm: NonNegative = setting(
        1e-3, "unmodelled slip, per √m of travel", live=_FILTER)
    heading_sigma_rad_per_rtm: NonNegative = setting(
        1e-3, "... per √m of track speed difference travelled", live=_FILTER)
    gate_probability: Annotated[float, Field(gt=0.5, lt=1, allow_inf_nan=False)] = setting(
        0.999, "χ² gate on GNSS position and velocity", live=_FILTER)
    gyro_inflation_probability: Annotated[float, Field(gt=0, lt=0.5, allow_inf_nan=False)] = \
        setting(1e-6, "a gyro innovation this unlikely grows the slip variance", live=_FILTER)
    yaw_model_sigma_ratio: NonNegative = setting(
        0.01, "ω = aΔ holds to this fraction (drive/soil lag)", live=_FILTER)
    track_spin_max_s: Annotated[float, Field(ge=0, le=5, allow_inf_nan=False)] = setting(
        0.3, "gyro and belts disagreeing this long at most: a track spun on a stone (heading "
        "from the gyro); longer, the slip changed (0: never a spin)", live=_FILTER)
    float_sigma_scale: Annotated[float, Field(ge=1, le=100, allow_inf_nan=False)] = setting(
        1.0, "in a spell of a lower solution than the best seen (RTK float after fixed), "
        "fused less its first fix's offset, a fix's position σ times this (1: as reported; "
        "more for a float that wanders within its spell)", live=_FILTER)
    max_consecutive_rejections: Annotated[int, Field(ge=1)] = setting(
        5, "then the GNSS solution moved: re-anchor on it", live=_FILTER)
    history_s: Annotated[float, Field(gt=0, le=5, allow_inf_nan=False)] = setting(
        0.6, "the longest GNSS latency handled",
        locked="it sizes the filter's history buffers at start")
    flush_every_steps: Annotated[int, Field(ge=1, le=1000)] = setting(
        10, "covariance propagation at least this often, in cycles", live=_FILTER)

    def resolve(self) -> FilterSettings:
        return FilterSettings(**self.model_dump())


class DirectSection(Strict):
    """The direct method's complementary pose filter: per-fix gains
    (daemon/estimation/direct_pose.py)."""

    position_gain: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = setting(
        0.3, "fraction of a fix's position error taken", live=_DIRECT)
    heading_gain: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = setting(
        0.3, "fraction of a fix's course error taken", live=_DIRECT)
    gyro_bias_gain: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = setting(
        0.02, "fraction of a fix's course error integrated into the gyro bias", live=_DIRECT)
    min_course_speed_mps: Positive = setting(
        0.1, "the course of a fix slower than this is not used", live=_DIRECT)
    history_s: Annotated[float, Field(gt=0, le=5, allow_inf_nan=False)] = setting(
        0.6, "the longest GNSS latency handled",
        locked="it sizes the estimator's pose history at start")

    def resolve(self) -> ComplementaryGains:
        return ComplementaryGains(**self.model_dump())


class ImuNoiseSection(Strict):
    """The fitted gyro's datasheet figures, as the filter assumes them (consumer MEMS)."""

    rate_hz: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)] = setting(
        200.0, "the IMU's output rate", live=_IMU)
    gyro_noise_density_radps_per_rthz: Positive = setting(2.4e-4, "gyro white noise",
                                                          live=_IMU)
    gyro_bias_sigma_radps: Positive = setting(1.7e-3, "gyro bias, 1σ; its variance cap",
                                              live=_IMU)
    gyro_bias_walk_radps_per_rts: Positive = setting(2.0e-5, "gyro bias random walk",
                                                     live=_IMU)

    def resolve(self) -> ImuNoise:
        return ImuNoise(**self.model_dump())


class EstimatorSection(Strict):
    """State estimation when the state is not given: the EKF or the paper's direct method."""

    kind: Literal["filter", "direct"] = setting(
        "filter", "filter (the EKF, daemon/estimation/ekf.py) or direct (the paper's eq. 6 "
                  "on sensors)", locked="another estimator would start from scratch mid-track")
    filter: FilterSection = FilterSection()
    direct: DirectSection = DirectSection()
    imu: ImuNoiseSection = ImuNoiseSection()

    def resolve(self) -> EstimatorTuning:
        """What a live reload hands the running estimator (χ² quantiles computed here, off
        the loop thread)."""
        return EstimatorTuning(FilterTuning.of(self.filter.resolve(), self.imu.resolve()),
                               self.direct.resolve())


class TelemetrySection(Strict):
    """Per-cycle CSV log and optional candump-format CAN log (daemon/telemetry/writer.py); paths
    relative to this config file's folder, null for off (`crawlerd demo` always writes the
    CSV into its --out folder)."""

    path: str | None = setting(None, "the per-cycle CSV; null: off", locked=_TELEMETRY)
    max_file_mb: Annotated[float, Field(ge=0.01, le=4096, allow_inf_nan=False)] = setting(
        50.0, "per file; then telemetry.csv rotates to telemetry.1.csv, ... (≈ 280 B a row)",
        locked=_TELEMETRY)
    files_kept: Annotated[int, Field(ge=1, le=1000)] = setting(
        10, "files on disk, the one being written included", locked=_TELEMETRY)
    every_n_cycles: Annotated[int, Field(ge=1, le=100_000)] = setting(
        1, "a row every this many cycles", locked=_TELEMETRY)
    buffer_rows: Annotated[int, Field(ge=64, le=1_000_000)] = setting(
        8192, "rows the loop may queue while the disk is slow; beyond, dropped and counted",
        locked=_TELEMETRY)
    can_log: str | None = setting(None, "the CAN traffic in candump -l format (*.log, needs "
                                  "path); null: off", locked=_TELEMETRY)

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

    feedback_timeout_s: Positive = setting(0.018, "drive TPDO1 (speed/position) missing",
                                           locked=_SAFETY)
    feedback_frozen_s: Positive = setting(0.05, "position unchanged while commanded to move",
                                          locked=_SAFETY)
    frozen_min_speed_mps: Positive = setting(0.05, "... at least this setpoint",
                                             locked=_SAFETY)
    drive_heartbeat_timeout_s: Positive = setting(
        0.25, "a drive's own heartbeat (0x1017) missing", locked=_SAFETY)
    can_send_fail_s: Positive = setting(0.005, "python-can refusing every send this long",
                                        locked=_SAFETY)
    can_error_frames_max: Count = setting(10, "this many error frames ...", locked=_SAFETY)
    can_error_window_s: Positive = setting(0.1, "... within this window", locked=_SAFETY)
    gnss_timeout_s: Positive = setting(0.3, "no fix this long: 1.5 × the 5 Hz GNSS period",
                                       locked=_SAFETY)
    gnss_jump_rejections: Count = setting(
        3, "fixes in a row the estimator's gate rejected ...", locked=_SAFETY)
    gnss_jump_min_m: Positive = setting(
        0.25, "... each at least this far from the estimate (the RTK gate, σ 2 cm, also "
              "rejects fixes 5-10 cm off while the estimator recovers from a stall or a fault)",
        locked=_SAFETY)
    imu_timeout_s: Positive = setting(0.025, "no IMU sample this long: 5 periods at 200 Hz",
                                      locked=_SAFETY)
    imu_frozen_samples: Count = setting(10, "identical IMU samples in a row", locked=_SAFETY)
    mavlink_timeout_s: Positive = setting(2.5, "no HEARTBEAT (1 Hz) from the autopilot",
                                          locked=_SAFETY)
    max_position_sigma_m: Positive = setting(1.0, "estimator divergence: √(σx² + σy²)",
                                             locked=_SAFETY)
    max_tracking_error_m: Positive = setting(0.5, "|desired − estimated position|",
                                             locked=_SAFETY)
    overruns_max: Count = setting(100, "cycles that overran their period ...", locked=_SAFETY)
    overrun_window_s: Positive = setting(1.0, "... within this window", locked=_SAFETY)
    degraded_speed_ratio: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = setting(
        0.5, "speed (and trajectory clock) while degraded", locked=_SAFETY)
    degraded_max_s: Positive = setting(3.0, "dead-reckoning time before stopping",
                                       locked=_SAFETY)
    stop_decel_mps2: Positive = setting(2.0, "controlled stop ramp (belt), then quick stop",
                                        locked=_SAFETY)
    recovery_hold_s: Positive = setting(0.5, "faults clear this long before re-enabling",
                                        locked=_SAFETY)
    recovery_timeout_s: Positive = setting(1.0, "the re-enable walk must finish within this",
                                           locked=_SAFETY)
    reset_drive_faults: bool = setting(True, "a drive fault may be reset automatically",
                                       locked=_SAFETY)
    max_recoveries: Annotated[int, Field(ge=0, le=10_000)] = setting(
        10, "recoveries per run", locked=_SAFETY)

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
    gcs: GcsSection = GcsSection()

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
