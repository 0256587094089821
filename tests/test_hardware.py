"""The simulated vehicle as hardware, in lockstep with the daemon's drivers.

Daemon side: CanopenTrackDrives on a python-can `virtual` bus and MavlinkSensors on UDP
127.0.0.1 (the kernel picks the port). Vehicle side: SimulatedVehicle with its two drive
emulators on the same virtual channel and its MAVLink emitter sending to that port. Bring-up
blocks on SDO, so the vehicle is paced by run_realtime in a thread for its duration; after
that both sides step on one manual clock, a cycle as the daemon's loop will run it.
"""

from __future__ import annotations

import math
import select
import threading
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest

from daemon.config.paths import config_dir
from daemon.runtime.stats import LoopStats
from drivers.canopen.cia402 import State
from drivers.canopen.drives import CanopenTrackDrives, HeartbeatSettings, ProfileRamps
from drivers.mavlink.decode import DecoderConfig
from drivers.mavlink.source import MavlinkSensors
from drivers.ports.drives import DriveEnableError
from drivers.ports.samples import CrawlerSetpoint, GnssFix, ImuSample, TrackSample
from sim.hardware.autopilot import MavlinkEmitter
from sim.hardware.drive_emulator import DriveEmulator
from sim.hardware.realtime import run_realtime
from sim.hardware.simulated import MAX_CATCH_UP_S, EncoderGeometry, SimulatedVehicle, drive_units
from sim.plant.vehicle import TrackedVehicle
from sim.scenario.files import load_scenario
from sim.scenario.sensors import SensorSuite, load_sensor_presets
from tests.loop_cycle import drive_cycle
from tests.manual_clock import ManualClock

LEFT, RIGHT, DAEMON = 1, 2, 0x7F
ORIGIN = (45.5017, -73.5673, 30.0)
CYCLE_S = 0.001
T0 = 50.0
# Generous consumer time: bring-up runs in real time on a shared 2-core machine.
HEARTBEAT = HeartbeatSettings(daemon_node_id=DAEMON, producer_period_s=0.01,
                              consumer_timeout_s=0.3, drive_period_s=0.1)
RAMPS = ProfileRamps(accel_mps2=4.0, decel_mps2=4.0, quick_stop_decel_mps2=5.0)


@dataclass(frozen=True)
class Encoder:
    """The encoder geometry of config/sensors.yaml (sim.scenario.sensors.EncoderSpec's fields)."""

    counts_per_rev: int = 4096
    gear_ratio: float = 20.0
    sprocket_radius_m: float = 0.06


ENCODER: EncoderGeometry = Encoder()
QUANTUM_M = 1 / drive_units(ENCODER).counts_per_m


@dataclass
class Rig:
    vehicle: SimulatedVehicle
    drives: CanopenTrackDrives
    sensors: MavlinkSensors
    clock: ManualClock
    closers: list = field(default_factory=list)
    imu: list[ImuSample] = field(default_factory=list)
    gnss: list[GnssFix] = field(default_factory=list)
    pacing: LoopStats | None = None

    def bring_up(self) -> None:
        """The daemon's blocking bring-up while the vehicle runs in real time."""
        stop = threading.Event()
        stats = LoopStats(CYCLE_S)
        with self.clock.real_time():
            pacer = threading.Thread(target=run_realtime,
                                     args=(self.vehicle, stop, 1000.0, self.clock),
                                     kwargs={"stats": stats})
            pacer.start()
            try:
                self.drives.bring_up(timeout_s=5.0)
            finally:
                stop.set()
                pacer.join()
        self.pacing = stats

    def cycle(self, setpoint: CrawlerSetpoint, *, heartbeat: bool = True
              ) -> TrackSample | None:
        """One daemon loop cycle, then the vehicle's step at the same instant."""
        now, sample = drive_cycle(self.drives, self.clock, CYCLE_S, setpoint, heartbeat=heartbeat)
        self.vehicle.step(now)
        self.read_mavlink()
        return sample

    def run(self, setpoint: CrawlerSetpoint, seconds: float, **kw) -> TrackSample | None:
        last = None
        for _ in range(round(seconds / CYCLE_S)):
            last = self.cycle(setpoint, **kw) or last
        return last

    def read_mavlink(self, wait_s: float = 0.0) -> None:
        if wait_s:
            select.select([self.sensors.fileno()], [], [], wait_s)
        for sample in self.sensors.poll():
            if isinstance(sample, ImuSample):
                self.imu.append(sample)
            elif isinstance(sample, GnssFix):
                self.gnss.append(sample)


def make_rig(imu=None, gnss=None) -> Rig:
    channel = f"crawlerd-hw-{uuid.uuid4()}"
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(3)]
    clock = ManualClock(T0)
    scenario = load_scenario(config_dir() / "scenarios" / "s_curve.yaml")
    sensors = MavlinkSensors("udpin:127.0.0.1:0", clock,
                             config=DecoderConfig(origin=ORIGIN))
    emitter = MavlinkEmitter(f"udpout:127.0.0.1:{sensors.local_address[1]}", origin=ORIGIN,
                             boot_time_s=T0)
    vehicle = SimulatedVehicle(
        TrackedVehicle(scenario.vehicle, scenario.soil),
        DriveEmulator(buses[0], LEFT, drive_units(ENCODER)),
        DriveEmulator(buses[1], RIGHT, drive_units(ENCODER, invert=True)),
        T0, emitter=emitter, imu=imu, gnss=gnss)
    drives = CanopenTrackDrives(buses[2], LEFT, RIGHT, drive_units(ENCODER),
                                drive_units(ENCODER, invert=True), clock,
                                heartbeat=HEARTBEAT, ramps=RAMPS, sdo_timeout_s=0.5,
                                step_timeout_s=0.5)
    closers = [*(b.shutdown for b in buses), sensors.close, emitter.close]
    return Rig(vehicle, drives, sensors, clock, closers)


@pytest.fixture
def rig():
    rig = make_rig()
    yield rig
    for close in rig.closers:
        close()


@pytest.fixture
def running(rig):
    rig.bring_up()
    rig.run(CrawlerSetpoint(left_mps=0.0, right_mps=0.0), 0.01)
    return rig


def test_bring_up_enables_both_emulated_drives_while_the_vehicle_runs_in_real_time(running):
    rig = running
    for side in ("left", "right"):
        assert rig.vehicle.drive(side).state is State.OPERATION_ENABLED
    status = rig.drives.status()
    assert status.left.state == status.right.state == "operation enabled"
    assert rig.pacing is not None and rig.pacing.cycles > 0  # the runner stepped the vehicle
    truth = rig.vehicle.truth()
    assert truth.t_s == rig.clock() and math.hypot(truth.pose.x_m, truth.pose.y_m) < 1e-6


def test_constant_setpoint_drives_the_vehicle_and_belt_feedback_returns(running):
    rig = running
    start = rig.vehicle.truth()
    sample = rig.run(CrawlerSetpoint(left_mps=0.4, right_mps=0.4), 1.5)
    truth = rig.vehicle.truth()
    assert truth.pose.x_m - start.pose.x_m > 0.4  # 1.5 s at up to 0.4 m/s, after the ramp
    assert abs(truth.pose.y_m) < 0.02 and abs(truth.pose.theta_rad) < 0.02
    assert truth.body.vx_mps == pytest.approx(0.4, abs=0.03)
    assert sample is not None
    # The TPDO1 of this cycle's SYNC: the belts one cycle ago, quantised to counts.
    assert sample.right_speed_mps == pytest.approx(truth.right_speed_mps, abs=0.005)
    assert sample.left_speed_mps == pytest.approx(truth.left_speed_mps, abs=0.005)
    travel = rig.vehicle.plant.track_positions
    assert sample.right_position_m == pytest.approx(travel.right, abs=0.4 * CYCLE_S + QUANTUM_M)
    assert sample.left_position_m == pytest.approx(travel.left, abs=0.4 * CYCLE_S + QUANTUM_M)


def test_turn_command_turns_the_vehicle_with_slip(running):
    rig = running
    rig.run(CrawlerSetpoint(right_mps=0.5, left_mps=0.2), 1.5)
    truth = rig.vehicle.truth()
    assert truth.body.omega_radps > 0.3  # ideal (0.5 − 0.2)/0.34 = 0.88 rad/s, less on soil
    assert truth.model is not None and truth.model.tread_m > rig.vehicle.plant.vehicle.tread_m


def test_silent_daemon_stops_the_simulated_tracks(running):
    rig = running
    cruise = CrawlerSetpoint(left_mps=0.5, right_mps=0.5)
    rig.run(cruise, 0.5)
    assert rig.vehicle.truth().body.vx_mps > 0.4
    # The last heartbeat went out within one producer period before this; the loop goes on
    # streaming 0x0F and 0.5 m/s, as a daemon whose heartbeat stalled.
    rig.run(cruise, HEARTBEAT.consumer_timeout_s - 0.02, heartbeat=False)
    assert rig.vehicle.truth().right_speed_mps > 0.45  # not yet timed out
    braking_s = 0.5 / RAMPS.quick_stop_decel_mps2
    rig.run(cruise, 0.02 + braking_s + 0.1, heartbeat=False)  # + the plant's drive lag
    truth = rig.vehicle.truth()
    assert abs(truth.right_speed_mps) < 0.01 and abs(truth.left_speed_mps) < 0.01
    assert abs(truth.body.vx_mps) < 0.02
    for side in ("left", "right"):
        assert rig.vehicle.drive(side).state is State.QUICK_STOP_ACTIVE
    assert rig.drives.status().left.state == "quick stop active"


def test_refused_enable_fails_bring_up_and_nothing_moves(rig):
    rig.vehicle.refuse_enable("right")
    with pytest.raises(DriveEnableError) as caught:
        rig.bring_up()
    assert caught.value.node == RIGHT
    rig.run(CrawlerSetpoint(left_mps=0.5, right_mps=0.5), 0.2)
    assert abs(rig.vehicle.truth().body.vx_mps) < 1e-9


def test_frozen_feedback_and_injected_fault(running):
    rig = running
    rig.run(CrawlerSetpoint(left_mps=0.3, right_mps=0.3), 0.5)
    rig.vehicle.freeze_feedback("left")
    frozen = rig.run(CrawlerSetpoint(left_mps=0.3, right_mps=0.3), 0.05)
    later = rig.run(CrawlerSetpoint(left_mps=0.3, right_mps=0.3), 0.2)
    assert later.left_position_m == frozen.left_position_m  # stuck encoder
    assert later.right_position_m > frozen.right_position_m + 0.05
    rig.vehicle.inject_drive_fault("right")
    rig.run(CrawlerSetpoint(left_mps=0.3, right_mps=0.3), 0.3)
    status = rig.drives.status()
    assert status.right.fault and status.right.state == "fault"
    # the quick-stop ramp (0x605E = 2), then the power stage is off: the faulted track rolls
    # with the vehicle the left one still drives, as a free motor lets it
    truth = rig.vehicle.truth()
    assert not rig.vehicle.drive("right").power_stage_on
    assert truth.right_speed_mps == pytest.approx(truth.body.vx_mps, abs=0.02)


def test_a_drive_whose_enable_dropped_lets_its_track_coast(running):
    """Power stage off (enable input lost): no force on the belt, which the soil drags along
    at the vehicle's speed, while the other drive brakes its own track to the setpoint."""
    rig = running
    rig.run(CrawlerSetpoint(right_mps=0.5, left_mps=0.5), 1.0)
    rig.vehicle.drop_enable("left")
    rig.run(CrawlerSetpoint(right_mps=0.5, left_mps=0.5), 0.2)
    truth = rig.vehicle.truth()
    assert rig.vehicle.drive("left").state is State.SWITCH_ON_DISABLED
    assert truth.left_speed_mps > 0.3  # braked at up to 300 N it would be at rest by now
    assert rig.vehicle.plant.unconverged_steps == 0


def test_imu_and_gnss_from_the_sensor_models_arrive_through_mavlink():
    setup = load_sensor_presets().default_setup()
    suite = SensorSuite(setup, CYCLE_S, T0)
    rig = make_rig(imu=suite.imu, gnss=suite.gnss)
    try:
        rig.bring_up()
        start = rig.clock()
        truths = {}
        for _ in range(1500):
            rig.cycle(CrawlerSetpoint(right_mps=0.5, left_mps=0.3))
            truths[round(rig.clock(), 6)] = rig.vehicle.truth()
        rig.read_mavlink(wait_s=0.05)
        imu_rate = setup.imu.rate_hz
        assert len(rig.imu) >= 0.9 * 1.5 * imu_rate
        turning = [s for s in rig.imu if s.t_s > start + 1.0]
        omega = truths[max(truths)].body.omega_radps
        mean_gyro = sum(s.gyro_z_radps for s in turning) / len(turning)
        assert mean_gyro == pytest.approx(omega, abs=0.02)  # the bias is a few mrad/s
        assert len(rig.gnss) >= 3
        for fix in rig.gnss:
            near = truths.get(round(fix.t_s, 3)) or min(
                truths.values(), key=lambda t: abs(t.t_s - fix.t_s))
            error = math.hypot(fix.east_m - near.pose.x_m, fix.north_m - near.pose.y_m)
            assert error < 6 * setup.gnss.sigma_m + 0.01  # the fix at its time of validity
        rig.vehicle.set_gnss_output(False)
        before = len(rig.gnss)
        rig.run(CrawlerSetpoint(left_mps=0.3, right_mps=0.5), 1.0)
        rig.read_mavlink(wait_s=0.05)
        assert len(rig.gnss) == before
    finally:
        for close in rig.closers:
            close()


def test_a_stalled_step_catches_up_a_bounded_span_and_freezes_the_rest(rig):
    vehicle = rig.vehicle
    vehicle.step(T0 + 0.0105)  # on time: whole substeps of at most 1 ms
    assert vehicle.counters.substeps == 11
    vehicle.step(T0 + 2.0105)  # two seconds late
    assert vehicle.counters.substeps == 11 + round(MAX_CATCH_UP_S / 0.001)
    assert vehicle.counters.skipped_s == pytest.approx(2.0 - MAX_CATCH_UP_S)
    assert vehicle.truth().t_s == T0 + 2.0105


def test_realtime_runner_measures_lateness_and_skips_overrun_deadlines():
    class FakeTime:
        """Sleep overshoots by 30.5 µs; a step takes 200.5 µs, or 3.5 periods once."""

        def __init__(self) -> None:
            self.now = 10.0
            self.sleeps: list[float] = []

        def clock(self) -> float:
            return self.now

        def sleep(self, seconds: float) -> None:
            assert seconds > 0
            self.sleeps.append(seconds)
            self.now += seconds + 30.5e-6

    fake = FakeTime()
    stop = threading.Event()
    steps: list[float] = []

    class Vehicle:
        def step(self, now_s: float) -> None:
            steps.append(now_s)
            fake.now += 0.0035 if len(steps) == 50 else 200.5e-6
            if len(steps) == 100:
                stop.set()

    stats = run_realtime(Vehicle(), stop, 1000.0, fake.clock, sleep=fake.sleep)
    assert stats.cycles == 100
    assert stats.deadline_misses == 2  # the step overran two whole periods
    assert stats.jitter.percentile(0.5) == 31.0  # 30.5 µs late: the 30..31 µs bin
    assert stats.jitter.max_us == pytest.approx(2530.5, abs=0.1)  # the cycle after it
    assert stats.compute.percentile(0.5) == 201.0
    assert len(fake.sleeps) == 99  # one sleep per wait, none after the overrun: no spinning
    assert steps[50] - steps[49] == pytest.approx(0.0035)  # at once, then back on the grid
    assert steps[51] - steps[50] == pytest.approx(0.0005)  # the next deadline of the grid


def test_shipped_sim_config_loads():
    from sim.commands.sim_config import load_sim_config

    section = load_sim_config(config_dir() / "sim.yaml")
    assert section.scenario == config_dir() / "scenarios" / "s_curve.yaml"
    assert Path(section.scenario).is_file()
