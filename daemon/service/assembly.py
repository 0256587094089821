"""The one place that builds the daemon's parts from a validated config.

`crawlerd run`, `crawlerd demo`, the HIL and systemd runs (through daemon/service/daemon.py)
and the lockstep runs of the simulator (sim/lockstep/) take their drives, estimator,
controller, limiter and safety monitor from here, so a setting means the same thing in each
of them. The lockstep runs pass what the simulated world fixes instead of the config: the
scenario's vehicle geometry and the fitted IMU's noise.

Every combination the schema accepts can be built: what cannot (a fixed-icr controller
without its model on the vehicle) is refused by the schema, before any drive is enabled.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import can

from daemon.config.schema import CrawlerdConfig
from daemon.core.controllers import Controller, build_controller
from daemon.core.kinematics import ModelLimits, VirtualModel
from daemon.core.limiter import SetpointLimiter
from daemon.core.path import PathTrajectory
from daemon.core.trajectory import SplineTrajectory
from daemon.estimation.direct_model import DirectModelEstimator
from daemon.estimation.direct_pose import DirectStateEstimator
from daemon.estimation.ekf import VirtualModelFilter
from daemon.estimation.interface import StateEstimator
from daemon.estimation.tuning import ImuNoise
from daemon.gcs.keyfile import load_key
from daemon.gcs.link import GcsLink
from daemon.gcs.modes import RoverMode
from daemon.gcs.observe import LoopView
from daemon.gcs.params import ParameterServer
from daemon.gcs.pilot import Pilot
from daemon.gcs.runner import Boundary, GcsRunner
from daemon.gcs.vehicle import GcsSettings, GcsVehicle
from daemon.reload.rules import Plan
from daemon.runtime.orders import Order
from daemon.safety.monitor import SafetyMonitor
from drivers.canopen.drives import CanopenTrackDrives
from drivers.mavlink.codec import MavlinkCodec
from drivers.mavlink.decode import DecoderConfig
from drivers.mavlink.source import MavlinkSensors
from drivers.ports.drives import TrackDrives
from drivers.ports.samples import Pose

Clock = Callable[[], float]
DriveBackend = Callable[[CrawlerdConfig, can.BusABC, Clock], TrackDrives]


def canopen_drives(config: CrawlerdConfig, bus: can.BusABC, clock: Clock) -> TrackDrives:
    """Two CiA 402 drives in profile velocity mode (drivers/canopen/drives.py)."""
    d, vmax = config.drives, config.limits.max_speed_mps
    return CanopenTrackDrives(
        bus, d.left_node_id, d.right_node_id, d.units("left", vmax), d.units("right", vmax),
        clock, heartbeat=d.heartbeat.resolve(), ramps=d.ramps.resolve(),
        sdo_timeout_s=d.sdo_timeout_s, step_timeout_s=d.step_timeout_s)


# drives.protocol → its backend; a second drive family plugs in here (and in the schema's
# Literal, which tests/test_assembly.py holds equal to these keys).
DRIVE_BACKENDS: dict[str, DriveBackend] = {"canopen": canopen_drives}


def build_drives(config: CrawlerdConfig, bus: can.BusABC, clock: Clock) -> TrackDrives:
    return DRIVE_BACKENDS[config.drives.protocol](config, bus, clock)


def build_sensors(config: CrawlerdConfig, clock: Clock) -> MavlinkSensors:
    m = config.mavlink
    return MavlinkSensors(m.connection, clock, source=m.gnss_source,
                          config=DecoderConfig(imu_message=m.imu_message, origin=m.origin()))


def model_limits(config: CrawlerdConfig, tread_m: float | None = None,
                 track_length_m: float | None = None) -> ModelLimits:
    """The §4.3 bounds of the virtual model, from the vehicle's geometry."""
    v = config.vehicle
    return ModelLimits(tread_m or v.tread_m, track_length_m or v.track_length_m)


def build_direct_model(config: CrawlerdConfig, limits: ModelLimits) -> DirectModelEstimator:
    """The paper's direct method: eq. 6 on the low-pass-filtered motion (§4.3)."""
    c = config.controller
    return DirectModelEstimator(limits, c.filter_cutoff_hz, config.loop.period_s,
                                c.hold_min_omega_radps, c.hold_min_curvature_per_m)


def build_estimator(config: CrawlerdConfig, start_s: float, pose: Pose, *,
                    kind: str | None = None, limits: ModelLimits | None = None,
                    imu: ImuNoise | None = None) -> StateEstimator:
    """`estimator.kind` (or `kind`): the EKF or the direct method, started at `pose`."""
    kind = kind or config.estimator.kind
    limits = limits or model_limits(config)
    period = config.loop.period_s
    if kind == "filter":
        return VirtualModelFilter(config.estimator.filter.resolve(), limits,
                                  imu or config.estimator.imu.resolve(), period, start_s, pose)
    if kind == "direct":
        return DirectStateEstimator(build_direct_model(config, limits),
                                    config.estimator.direct.resolve(), period, pose)
    raise ValueError(f"unknown estimator kind {kind!r}")


def build_control(config: CrawlerdConfig, trajectory: SplineTrajectory | PathTrajectory, *,
                  kind: str | None = None, tread_m: float | None = None,
                  fixed_model: VirtualModel | None = None) -> Controller:
    """`controller.kind` (or `kind`) on `trajectory`; fixed-icr takes `fixed_model`, else the
    config's controller.fixed_icr.model."""
    c = config.controller
    return build_controller(kind or c.kind, c.gains.resolve(), tread_m or config.vehicle.tread_m,
                            trajectory, c.pure_pursuit.resolve(),
                            fixed_model or c.fixed_icr.resolve(), c.at_rest.resolve(),
                            c.rover_pivot.resolve(config.limits.max_speed_mps),
                            c.proposed_ff.resolve())


def build_limiter(config: CrawlerdConfig) -> SetpointLimiter:
    return SetpointLimiter(config.limits.resolve(), config.loop.period_s)


def build_safety(config: CrawlerdConfig, drives: TrackDrives,
                 mavlink_heartbeat_s: Callable[[], float | None], start_s: float
                 ) -> SafetyMonitor:
    return SafetyMonitor(config.safety.resolve(), drives, mavlink_heartbeat_s, start_s)


def build_gcs(config: CrawlerdConfig, config_dir: Path, clock: Clock,
              view: Callable[[], LoopView], on_plan: Callable[[Plan], None],
              boundary: Boundary | None = None,
              on_order: Callable[[Order], None] | None = None) -> GcsRunner | None:
    """The ground-control link of the `gcs:` section (None when it has no connection);
    its key file is relative to the config file's folder. With `gcs.autostart: false` its
    pilot gives the loop its orders through `on_order` (daemon/gcs/pilot.py)."""
    g = config.gcs
    if g.connection is None:
        return None
    key = None
    if g.signing_key_file is not None:
        path = Path(g.signing_key_file)
        key = load_key(path if path.is_absolute() else config_dir / path)
    settings = GcsSettings(g.system_id, g.component_id, g.failsafe_timeout_s,
                           RoverMode[g.failsafe_action.upper()], frozenset(g.gcs_system_ids),
                           config.limits.max_speed_mps, g.cruise_speed_mps,
                           obeyed=not g.autostart)  # autostart: the loop runs the config's path
    vehicle = GcsVehicle(settings)
    vehicle.params = ParameterServer(config, vehicle.outbox.append, vehicle.say,
                                     lambda plan, _new: on_plan(plan))
    link = GcsLink(g.connection, vehicle, MavlinkCodec(g.system_id, g.component_id, key,
                                                       g.require_signing))
    pilot = None
    if not g.autostart and on_order is not None:
        pilot = Pilot(vehicle, on_order, g.path.resolve())
    return GcsRunner(link, view, clock, g.poll_period_s, boundary, pilot)
