"""Bad input for the decoders and the loop, shared by tests/test_bad_input.py (hypothesis) and
the fuzz runner (tests/fuzz.py): what our frames and messages look like, how to build wrong
ones, a closed-loop rig on a real virtual CAN bus, and the invariants both check.

Invariants (issue 5, item 4): nothing raises out of a decoder, a poll or a cycle; every
setpoint on the wire is finite, within ±max_speed, and (while the drive is enabled) within
max_accel·period of the previous one; every rejected frame or message is counted.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import can
from canopen.nmt import NMT_STATES

from daemon.config.paths import config_dir
from daemon.config.schema import CrawlerdConfig, DrivesSection, RampsSection, load_config
from daemon.core.controllers import build_controller
from daemon.core.kinematics import ModelLimits
from daemon.core.limiter import SetpointLimiter
from daemon.estimation.ekf import VirtualModelFilter
from daemon.runtime.loop import ControlLoop
from daemon.runtime.stats import LoopStats
from drivers.canopen import cia402
from drivers.canopen.cia402 import DriveUnits
from drivers.canopen.drives import CanopenTrackDrives, HeartbeatSettings
from drivers.canopen.protocol import (
    COB_EMCY,
    COB_HEARTBEAT,
    COB_NMT,
    COB_RPDO1,
    COB_SDO_RX,
    COB_SDO_TX,
    COB_SYNC,
    COB_TPDO1,
    COB_TPDO2,
)
from drivers.mavlink.decode import AttitudeSample, DecoderConfig, MavlinkDecoder
from drivers.mavlink.wire import mavlink
from drivers.ports.samples import CrawlerSetpoint, GnssFix, ImuSample, Pose, TrackSample
from sim.hardware.drive_emulator import DriveEmulator, EmulatorPump
from sim.scenario.files import load_scenario
from tests.manual_clock import ManualClock

LEFT, RIGHT, DAEMON = 1, 2, 0x7F
NODES = (LEFT, RIGHT)
OUR_BASES = (COB_TPDO1, COB_TPDO2, COB_EMCY, COB_HEARTBEAT, COB_SDO_TX)
OUR_IDS = tuple(base + node for base in OUR_BASES for node in NODES)
# What the emulated drives listen to (NMT, SYNC, RPDO1, SDO requests, the daemon's
# heartbeat): the closed loop keeps its garbage off these, it fuzzes the daemon, not the sim.
EMULATOR_IDS = frozenset({COB_NMT, COB_SYNC, COB_HEARTBEAT + DAEMON,
                          *(base + n for base in (COB_RPDO1, COB_SDO_RX) for n in NODES)})
SW_OPERATION_ENABLED = 0x0027

CONFIG = load_config()
PERIOD_S = CONFIG.loop.period_s
VMAX = CONFIG.limits.max_speed_mps
STEP_MPS = CONFIG.limits.max_accel_mps2 * PERIOD_S


def drive_settings() -> dict[str, Any]:
    """CanopenTrackDrives' settings (heartbeat, ramps, bring-up timeouts) as the daemon's
    config defaults them."""
    d = DrivesSection()
    return {"heartbeat": d.heartbeat.resolve(), "ramps": d.ramps.resolve(),
            "sdo_timeout_s": d.sdo_timeout_s, "step_timeout_s": d.step_timeout_s}


def drive_units(config: CrawlerdConfig = CONFIG) -> tuple[DriveUnits, DriveUnits]:
    vmax = config.limits.max_speed_mps
    return config.drives.units("left", vmax), config.drives.units("right", vmax)


# ---- MAVLink ------------------------------------------------------------------------------

SENSOR_MESSAGES = ("HEARTBEAT", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "SCALED_IMU", "RAW_IMU",
                   "HIGHRES_IMU", "ATTITUDE")
INT_RANGES = {"uint8_t": (0, 2**8 - 1), "int8_t": (-(2**7), 2**7 - 1),
              "uint16_t": (0, 2**16 - 1), "int16_t": (-(2**15), 2**15 - 1),
              "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1),
              "uint64_t": (0, 2**64 - 1), "int64_t": (-(2**63), 2**63 - 1)}
FLOAT32_MAX = 3.4028234663852886e38
FLOAT_EXTREMES = (math.nan, math.inf, -math.inf, FLOAT32_MAX, -FLOAT32_MAX, 1e-45, -0.0)
# Per-message outcomes: every decoded message ends in exactly one of these counters.
OUTCOMES = ("gnss", "imu", "attitude", "heartbeat", "ignored", "other_system", "no_fix",
            "no_position", "nonfinite", "out_of_range", "absurd_velocity", "imu_not_updated",
            "imu_incomplete", "time_backwards", "time_repeated", "time_jump", "stale",
            "decode_error")


def message_fields(name: str) -> list[tuple[str, str]]:
    """(field, C type) of a MAVLink message, in the constructor's order."""
    cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
    return list(zip(cls.fieldnames, cls.fieldtypes, strict=True))


def pack(mav: mavlink.MAVLink, name: str, values: dict[str, Any]) -> bytes:
    """One MAVLink 2 frame of message `name` with the given field values (CRC valid)."""
    cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
    return bytes(cls(*(values[f] for f in cls.fieldnames)).pack(mav))


def packer(system_id: int = 1, component_id: int = 1) -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)


def decoder(source: str = "gps_raw_int", imu: str = "highres_imu") -> MavlinkDecoder:
    m = CONFIG.mavlink
    return MavlinkDecoder(source, DecoderConfig(imu_message=imu, origin=m.origin()))  # type: ignore[arg-type]


def check_decoder_accounting(dec: MavlinkDecoder) -> None:
    """Every message the parser framed ended in exactly one outcome counter, none of them an
    exception we did not foresee."""
    s = dec.stats
    assert s["decode_error"] == 0, s
    assert s["messages"] == sum(s[k] for k in OUTCOMES), s


def check_sample(sample: object, arrival_s: float, cfg: DecoderConfig) -> None:
    """A decoded sample is finite, in range, and valid no later than it arrived (a sender
    clock near 2^64 µs has a resolution of a few ms in float, hence the slack)."""
    values = [getattr(sample, f) for f in sample.__slots__]  # type: ignore[attr-defined]
    assert all(math.isfinite(v) for v in values), sample
    t_s = sample.t_s  # type: ignore[attr-defined]
    assert t_s <= arrival_s + 0.01, (sample, arrival_s)
    if isinstance(sample, ImuSample):
        assert abs(sample.gyro_z_radps) <= cfg.max_gyro_radps
        assert max(abs(sample.accel_x_mps2), abs(sample.accel_y_mps2)) <= cfg.max_accel_mps2
    elif isinstance(sample, GnssFix):
        assert sample.sigma_m > 0 and sample.sigma_vel_mps > 0, sample
        assert math.hypot(sample.vel_east_mps, sample.vel_north_mps) <= cfg.max_speed_mps * 1.01
    else:
        assert isinstance(sample, AttitudeSample)


# ---- CAN ----------------------------------------------------------------------------------

def frame(arbitration_id: int, data: bytes, *, extended: bool = False, remote: bool = False,
          error: bool = False) -> can.Message:
    """A frame as it could come off a bus: classic (DLC 0..8) or FD (up to 64 bytes)."""
    return can.Message(arbitration_id=arbitration_id, is_extended_id=extended,
                       is_remote_frame=remote, is_error_frame=error, dlc=len(data),
                       data=None if remote else data, is_fd=len(data) > 8)


WELL_FORMED_DLC = {COB_TPDO1: 8, COB_TPDO2: 2, COB_EMCY: 8, COB_HEARTBEAT: 1}


def expected_verdict(msg: can.Message, limit_counts: float) -> str | None:
    """What the drives must do with a frame outside bring-up: None (not ours: ignore),
    "rejected", or "accepted"."""
    if msg.is_extended_id or msg.is_error_frame or msg.arbitration_id not in OUR_IDS:
        return None
    if msg.is_remote_frame:
        return "rejected"
    base = msg.arbitration_id & ~0x7F
    if WELL_FORMED_DLC.get(base) != len(msg.data):
        return "rejected"  # wrong DLC, or an SDO response nobody asked for
    if base == COB_TPDO1:
        velocity = int.from_bytes(msg.data[:4], "little", signed=True)
        return "accepted" if abs(velocity) <= limit_counts else "rejected"
    if base == COB_HEARTBEAT:
        return "accepted" if msg.data[0] & 0x7F in NMT_STATES else "rejected"
    return "accepted"


@dataclass
class WireCheck:
    """Decodes every RPDO1 the daemon sends and checks it: |v| ≤ vmax, and while enabled
    (controlword 0x0F) |Δv| ≤ step from the drive's previous target; otherwise target 0.

    A target is an integer count, so each bound allows half a count of rounding.
    """

    units: tuple[DriveUnits, DriveUnits]
    vmax: float = VMAX
    step: float = STEP_MPS
    frames: int = 0
    outside: list[str] = field(default_factory=list)
    last: dict[int, float] = field(default_factory=lambda: dict.fromkeys(NODES, 0.0))

    def check(self, msg: can.Message) -> None:
        node = msg.arbitration_id - COB_RPDO1
        if node not in NODES or msg.is_extended_id:
            return
        self.frames += 1
        units = self.units[NODES.index(node)]
        controlword, counts = cia402.RPDO1.unpack(bytes(msg.data))
        speed = counts / units.counts_per_m
        slack = 0.5 / abs(units.counts_per_m)
        last = self.last[node]
        if abs(speed) > self.vmax + slack:
            self.outside.append(f"node {node}: {speed:+.6f} m/s beyond ±{self.vmax}")
        if controlword == cia402.CW_ENABLE_OPERATION:
            if abs(speed - last) > self.step + 2 * slack:
                self.outside.append(f"node {node}: step {last:+.6f} → {speed:+.6f} m/s")
        elif counts != 0:
            self.outside.append(f"node {node}: target {counts} with controlword "
                                f"0x{controlword:04X}")
        self.last[node] = speed

    def drain(self, bus: can.BusABC) -> None:
        while (msg := bus.recv(0.0)) is not None:
            self.check(msg)


def setpoint_outside(sp: CrawlerSetpoint, last: CrawlerSetpoint, vmax: float = VMAX,
                     step: float = STEP_MPS) -> bool:
    """The limiter's output breaks a bound (checked before it is sent)."""
    pairs = ((sp.right_mps, last.right_mps), (sp.left_mps, last.left_mps))
    return not all(math.isfinite(v) and abs(v) <= vmax + 1e-12 and abs(v - w) <= step + 1e-12
                   for v, w in pairs)


# ---- a brought-up pair of drives and the loop on a virtual bus ----------------------------

class ListSensors:
    """A SensorSource that hands the loop whatever the test queued (decoded or made up)."""

    def __init__(self) -> None:
        self.queued: list[object] = []

    def poll(self) -> list[object]:
        out, self.queued = self.queued, []
        return out


class TamperedTrack:
    """The real drives, except that poll() hands the loop `next` instead of the decoded
    sample when one is set: the decoders cannot produce a NaN sample, the loop must still
    survive one."""

    def __init__(self, drives: CanopenTrackDrives) -> None:
        self.drives = drives
        self.next: TrackSample | None = None

    def poll(self) -> TrackSample | None:
        sample = self.drives.poll()
        if self.next is not None:
            sample, self.next = self.next, None
        return sample

    def __getattr__(self, name: str) -> Any:
        return getattr(self.drives, name)


@dataclass
class LoopRig:
    """The daemon's ControlLoop over real CanopenTrackDrives and two emulated drives on one
    python-can virtual bus, stepped in lockstep on a manual clock. `inject` puts frames on the
    bus from a bystander node; `watch` sees what the daemon sends."""

    drives: CanopenTrackDrives
    emulators: tuple[DriveEmulator, DriveEmulator]
    clock: ManualClock
    inject: can.BusABC
    watch: can.BusABC
    sensors: ListSensors
    loop: ControlLoop
    tamper: TamperedTrack
    wire: WireCheck
    buses: list[can.BusABC]
    setpoints_outside: int = 0
    bring_ups: int = 0
    belt_m: list[float] = field(default_factory=lambda: [0.0, 0.0])

    def bring_up(self) -> None:
        """Enable both drives (real time, emulators on their pump), limiter from zero."""
        with self.clock.real_time(), EmulatorPump(self.emulators, self.clock):
            self.drives.bring_up(5.0)
        self.loop.limiter.reset()
        self.bring_ups += 1
        self.wire.drain(self.watch)
        self.wire.last = dict.fromkeys(NODES, 0.0)

    def latched(self) -> bool:
        """A drive left operation enabled (garbage statuswords do that): only bring-up helps."""
        status = self.drives.status()
        return "operation enabled" not in (status.left.state, status.right.state) or \
            status.left.state != status.right.state

    def cycle(self, frames: Iterable[can.Message] = (), dt_s: float = PERIOD_S,
              track: TrackSample | None = None) -> None:
        for msg in frames:
            self.inject.send(msg)
        self.tamper.next = track
        self.clock.now_s = round(self.clock.now_s + dt_s, 9)
        now = self.clock()
        last = self.loop.limiter.last
        record = self.loop.cycle(now)
        if setpoint_outside(record.setpoint, last):
            self.setpoints_outside += 1
        for i, emulator in enumerate(self.emulators):
            emulator.process(now)
            speed = emulator.target_speed_mps  # the belts follow their drive exactly
            self.belt_m[i] += speed * dt_s
            emulator.report(speed, self.belt_m[i])
        self.wire.drain(self.watch)

    def close(self) -> None:
        for bus in self.buses:
            bus.shutdown()


def make_loop_rig(config: CrawlerdConfig = CONFIG) -> LoopRig:
    """The loop as Daemon.run builds it, with the bus and sensors in the test's hands."""
    channel = f"crawlerd-bad-input-{uuid.uuid4()}"
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(5)]
    clock = ManualClock()
    left_units, right_units = drive_units(config)
    emulators = (DriveEmulator(buses[0], LEFT, left_units),
                 DriveEmulator(buses[1], RIGHT, right_units))
    # A long consumer time: bring-up runs in real time on a shared machine.
    heartbeat = HeartbeatSettings(DAEMON, 0.01, 0.5, 0.1)
    drives = CanopenTrackDrives(buses[2], LEFT, RIGHT, left_units, right_units, clock,
                                heartbeat=heartbeat, ramps=RampsSection().resolve(),
                                sdo_timeout_s=0.5, step_timeout_s=0.5)
    scenario = load_scenario(config_dir() / config.trajectory.scenario)
    trajectory = scenario.trajectory
    start = trajectory.at(trajectory.start_s)
    c = config
    estimator = VirtualModelFilter(c.estimator.filter.resolve(),
                                   ModelLimits(c.vehicle.tread_m, c.vehicle.track_length_m),
                                   c.estimator.imu.resolve(), c.loop.period_s, clock(),
                                   Pose(x_m=start.x_m, y_m=start.y_m, theta_rad=start.theta_rad))
    controller = build_controller(c.controller.kind, c.controller.gains.resolve(),
                                  c.vehicle.tread_m, trajectory,
                                  c.controller.pure_pursuit.resolve(),
                                  c.controller.fixed_icr.resolve())
    sensors = ListSensors()
    tamper = TamperedTrack(drives)
    loop = ControlLoop(tamper, sensors, estimator, controller, trajectory,
                       SetpointLimiter(c.limits.resolve(), c.loop.period_s),
                       LoopStats(c.loop.period_s), clock())
    wire = WireCheck((left_units, right_units), c.limits.max_speed_mps,
                     c.limits.max_accel_mps2 * c.loop.period_s)
    rig = LoopRig(drives, emulators, clock, buses[3], buses[4], sensors, loop, tamper, wire,
                  buses)
    rig.bring_up()
    return rig
