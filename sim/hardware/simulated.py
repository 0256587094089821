"""The simulated vehicle as the daemon sees hardware: two CiA 402 drives and a flight controller.

One object ties the track–soil plant to the protocol emulators. `step(now)` advances the
plant to `now` in substeps of at most 1 ms (the step the plant is validated at) with the
belt speed the two DriveEmulators demand; the IMU and GNSS models sample the plant every
substep, and what they emit goes out over MAVLink, stamped with its time of validity; a
drive whose power stage is off lets its belt coast (DriveEmulator.power_stage_on). Then
the drives get their belt's actual speed and position (TPDO1 quantises them to encoder
counts) and process their frames and timers at `now` (SYNC → TPDO1, heartbeats, the
consumer heartbeat timeout, profile and quick-stop ramps). At the 1 kHz rate a step is one
substep; a late step holds the drives' demand over its substeps (a zero-order hold of at
most MAX_CATCH_UP_S), which keeps a starved simulator from spending its time on the bus.

The clock is injected (`step(now)`), so a test runs it in lockstep with the daemon; the
noise comes from the sensor models' seeded generators, so a run is reproducible from its
seed and its sequence of steps. Real-time pacing is sim/hardware/realtime.py; opening buses and
sockets from a config is sim/commands/sim_process.py.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Literal, Protocol

from daemon.core.kinematics import VirtualModel
from drivers.canopen.cia402 import DriveUnits
from drivers.canopen.protocol import EMCY_OVERCURRENT
from drivers.ports.samples import BodyVelocity, CrawlerSetpoint, GnssFix, ImuSample, Pose
from sim.hardware.autopilot import MavlinkEmitter
from sim.hardware.drive_emulator import DriveEmulator
from sim.plant.params import VehicleParams
from sim.plant.soil import Soil
from sim.plant.vehicle import TrackedVehicle

Side = Literal["left", "right"]

MAX_SUBSTEP_S = 0.001
"""The plant's step: its linearly implicit integrator is validated at the 1 ms period."""
MAX_CATCH_UP_S = 0.05
"""A step longer than this (the process was stopped or starved) freezes the world for the
excess: catching up more at once would keep the drives off the bus for longer, so the
simulator would fall further behind each step."""


class ImuModel(Protocol):
    """sim.scenario.sensors.Imu: fed the true motion every substep, returns a sample when one is
    due."""

    def sample(self, t: float, omega: float, force_x: float, force_y: float
               ) -> ImuSample | None: ...


class GnssModel(Protocol):
    """sim.scenario.sensors.Gnss: fed the true pose and body velocity, returns the fix arriving
    now."""

    def sample(self, t: float, x: float, y: float, theta: float, vx: float, vy: float
               ) -> GnssFix | None: ...


class EncoderGeometry(Protocol):
    """sim.scenario.sensors.EncoderSpec: what turns belt metres into encoder counts."""

    counts_per_rev: int
    gear_ratio: float
    sprocket_radius_m: float


def drive_units(encoders: EncoderGeometry, invert: bool = False) -> DriveUnits:
    """The drive units of an emulated drive whose encoder is the sensor setup's: TPDO1 then
    quantises belt travel to the same step as the offline encoder model."""
    return DriveUnits(float(encoders.counts_per_rev), float(encoders.gear_ratio),
                      float(encoders.sprocket_radius_m), invert=invert)


@dataclass(frozen=True, slots=True)
class VehicleTruth:
    """The plant's true state at `t_s`, for scoring; `model` is None while not turning."""

    t_s: float
    pose: Pose
    body: BodyVelocity
    model: VirtualModel | None
    left_speed_mps: float
    right_speed_mps: float


@dataclass
class HardwareCounters:
    """What the simulated hardware did, for logs and tests."""

    steps: int = 0
    substeps: int = 0
    imu_sent: int = 0
    gnss_sent: int = 0
    attitude_sent: int = 0
    skipped_s: float = 0.0  # world time frozen because a step came too late (MAX_CATCH_UP_S)


def compile_plant(vehicle: VehicleParams, soil: Soil) -> None:
    """Step a throwaway plant once: numba compiles (or loads) its kernel on first use, up to
    seconds on a cold cache, which must not happen in the first real-time step (the drives
    would miss the daemon's SDO requests meanwhile). Cheap once done in this process."""
    TrackedVehicle(vehicle, soil).step(MAX_SUBSTEP_S, CrawlerSetpoint(left_mps=0.0, right_mps=0.0))


class SimulatedVehicle:
    """Plant, two drive emulators and a MAVLink flight controller on one injected clock.

    `left` / `right` are the drive emulators of the two tracks, each on its own bus handle
    (each drains its own receive queue). `emitter` None: no MAVLink (CAN-only tests); `imu`,
    `gnss` None: that sensor is not fitted. `attitude_period_s`: also send ATTITUDE from the
    true heading at this period (a perfect autopilot estimate; off by default).
    """

    def __init__(self, plant: TrackedVehicle, left: DriveEmulator, right: DriveEmulator,
                 t0_s: float, *, emitter: MavlinkEmitter | None = None,
                 imu: ImuModel | None = None, gnss: GnssModel | None = None,
                 attitude_period_s: float | None = None) -> None:
        if attitude_period_s is not None and not attitude_period_s > 0:
            raise ValueError("attitude_period_s must be > 0 (or None for no ATTITUDE)")
        self.plant = plant
        self.counters = HardwareCounters()
        self._drives = {"left": left, "right": right}
        self._emitter = emitter
        self._imu = imu
        self._gnss = gnss
        self._attitude_period_s = attitude_period_s
        self._next_attitude_s = t0_s
        self._t = t0_s
        self._imu_on = self._gnss_on = self._mavlink_on = True
        self._imu_frozen: ImuSample | None = None
        self._freeze_imu = False
        self._gyro_held: float | None = None  # a stuck gyro's rate; None: it lives
        self._freeze_gyro = False
        self._gnss_offset = (0.0, 0.0)
        self._efficiency = {"left": 1.0, "right": 1.0}
        self._frozen: set[Side] = set()
        self._lock = threading.Lock()  # truth() may be read from another thread
        self._report()
        compile_plant(plant.vehicle, plant.soil)

    @property
    def t_s(self) -> float:
        """The time the plant has been advanced to."""
        return self._t

    def drive(self, side: Side) -> DriveEmulator:
        return self._drives[side]

    # ---- the clock's call ----------------------------------------------------------------

    def step(self, now_s: float) -> None:
        """Advance to `now_s` (no-op for the plant if not later, but the drives still serve
        their bus, so SDO is answered while the clock stands still)."""
        with self._lock:
            self.counters.steps += 1
            span = now_s - self._t
            if not span > 0:
                self._serve(self._t)
                return
            if span > MAX_CATCH_UP_S:
                self.counters.skipped_s += span - MAX_CATCH_UP_S
                self._t = now_s - MAX_CATCH_UP_S
                span = MAX_CATCH_UP_S
            n = math.ceil(span / MAX_SUBSTEP_S - 1e-9)
            start, h = self._t, span / n
            left, right = self._drives["left"], self._drives["right"]
            eff = self._efficiency
            self.plant.set_power_stages(left.power_stage_on, right.power_stage_on)
            demand = CrawlerSetpoint(left_mps=left.target_speed_mps * eff["left"],
                                     right_mps=right.target_speed_mps * eff["right"])
            for k in range(1, n + 1):
                self.plant.step(h, demand)
                self._sense(now_s if k == n else start + k * h)
            self.counters.substeps += n
            self._t = now_s
            self._report()
            self._serve(now_s)
            if self._emitter is not None and self._mavlink_on:
                self._emitter.heartbeat(now_s)

    def _report(self) -> None:
        speeds, positions = self.plant.track_speeds, self.plant.track_positions
        if "left" not in self._frozen:
            self._drives["left"].report(speeds.left, positions.left)
        if "right" not in self._frozen:
            self._drives["right"].report(speeds.right, positions.right)

    def _serve(self, t: float) -> None:
        for drive in self._drives.values():
            drive.process(t)

    def _sense(self, t: float) -> None:
        """Sample the sensor models every substep (their noise streams do not depend on
        whether the output is on); send what they give."""
        plant = self.plant
        emitter = self._emitter if self._mavlink_on else None
        body = plant.body_velocity
        if self._imu is not None:
            imu = self._imu.sample(t, body.omega_radps, *plant.specific_force)
            if imu is not None and self._freeze_imu:
                held = self._imu_frozen = self._imu_frozen or imu
                imu = ImuSample(t_s=imu.t_s, gyro_z_radps=held.gyro_z_radps,
                                accel_x_mps2=held.accel_x_mps2, accel_y_mps2=held.accel_y_mps2)
            elif imu is not None and self._freeze_gyro:
                if self._gyro_held is None:
                    self._gyro_held = imu.gyro_z_radps
                imu = ImuSample(t_s=imu.t_s, gyro_z_radps=self._gyro_held,
                                accel_x_mps2=imu.accel_x_mps2, accel_y_mps2=imu.accel_y_mps2)
            if imu is not None and self._imu_on and emitter is not None:
                emitter.send_imu(imu.t_s, imu.gyro_z_radps, imu.accel_x_mps2, imu.accel_y_mps2)
                self.counters.imu_sent += 1
        if self._gnss is not None:
            pose = plant.pose
            fix = self._gnss.sample(t, pose.x_m, pose.y_m, pose.theta_rad, body.vx_mps,
                                    body.vy_mps)
            if fix is not None and self._gnss_on and emitter is not None:
                de, dn = self._gnss_offset
                emitter.send_gnss(fix.t_s, fix.east_m + de, fix.north_m + dn, fix.vel_east_mps,
                                  fix.vel_north_mps, fix.sigma_m,
                                  sigma_vel_mps=fix.sigma_vel_mps, fix_type=fix.fix_type)
                self.counters.gnss_sent += 1
        period = self._attitude_period_s
        if period is not None and emitter is not None and t + 1e-9 >= self._next_attitude_s:
            emitter.send_attitude(t, 0.0, 0.0, plant.pose.theta_rad, yaw_rate=body.omega_radps)
            self.counters.attitude_sent += 1
            self._next_attitude_s = max(self._next_attitude_s + period, t)

    # ---- scoring --------------------------------------------------------------------------

    def truth(self) -> VehicleTruth:
        with self._lock:
            plant = self.plant
            speeds = plant.track_speeds
            return VehicleTruth(t_s=self._t, pose=plant.pose, body=plant.body_velocity,
                                model=plant.true_virtual_model(), left_speed_mps=speeds.left,
                                right_speed_mps=speeds.right)

    # ---- fault hooks ----------------------------------------------------------------------

    def refuse_enable(self, side: Side, refuse: bool = True) -> None:
        """The drive answers everything but will not enter operation enabled."""
        self._drives[side].refuse_enable = refuse

    def inject_drive_fault(self, side: Side, code: int = EMCY_OVERCURRENT) -> None:
        """The drive faults at its next process(): fault reaction (quick-stop ramp), EMCY."""
        self._drives[side].inject_fault(code)

    def freeze_feedback(self, side: Side, frozen: bool = True) -> None:
        """A stuck encoder: TPDO1 keeps coming, with the speed and position of now."""
        with self._lock:
            if frozen:
                self._frozen.add(side)
            else:
                self._frozen.discard(side)

    def set_imu_output(self, on: bool) -> None:
        """Stop (or resume) IMU messages; the model keeps running, so its noise stream and
        bias walk are the same as in a run without the outage."""
        self._imu_on = on

    def set_gnss_output(self, on: bool) -> None:
        """Stop (or resume) GNSS fixes, as a receiver that lost its antenna."""
        self._gnss_on = on

    def freeze_imu(self, frozen: bool = True) -> None:
        """A hung IMU: samples keep coming, all with the values of the first frozen one."""
        self._freeze_imu = frozen
        self._imu_frozen = None

    def freeze_gyro(self, frozen: bool = True) -> None:
        """A stuck rate channel: the gyro repeats the rate of the first frozen sample while
        the accelerometer goes on measuring."""
        self._freeze_gyro = frozen
        self._gyro_held = None

    def set_mavlink_output(self, on: bool) -> None:
        """The flight controller goes silent (or comes back): no HEARTBEAT, IMU or GNSS."""
        self._mavlink_on = on

    def set_gnss_offset(self, east_m: float, north_m: float) -> None:
        """Every fix from now on is off by this much: a receiver that jumped (multipath,
        a lost RTK fix, a wrong correction stream)."""
        self._gnss_offset = (east_m, north_m)

    def set_track_efficiency(self, side: Side, factor: float) -> None:
        """The belt moves at `factor` × the drive's speed demand (a slipping clutch, a
        track caught on an obstacle): the encoder reports the slow belt truthfully."""
        with self._lock:
            self._efficiency[side] = factor

    def drop_enable(self, side: Side) -> None:
        """The drive leaves operation enabled by itself, without a fault (its enable input
        or safe torque off dropped)."""
        self._drives[side].drop_enable()
