"""CanopenTrackDrives against two emulated CiA 402 drives on an in-process virtual CAN bus.

Bring-up runs with the emulators on EmulatorPump (the daemon blocks on SDO) and the clock
following real time; afterwards the tests step daemon and emulators in lockstep on the
manual clock, one 1 ms cycle at a time.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
import uuid
from dataclasses import dataclass, field

import can
import pytest
from canopen.nmt import NMT_STATES
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.canopen.cia402 import DriveUnits, State
from drivers.canopen.drives import CanopenTrackDrives, HeartbeatSettings, ProfileRamps
from drivers.canopen.protocol import (
    COB_SDO_RX,
    COB_SDO_TX,
    EMCY_HEARTBEAT_LOST,
    EMCY_OVERCURRENT,
)
from drivers.ports.drives import DriveConfigError, DriveEnableError
from drivers.ports.samples import CrawlerSetpoint, TrackSample
from sim.hardware.drive_emulator import DriveEmulator, EmulatorPump
from tests.loop_cycle import drive_cycle
from tests.manual_clock import ManualClock

LEFT, RIGHT, DAEMON = 1, 2, 0x7F
LEFT_UNITS = DriveUnits(4096, 20, 0.1)
RIGHT_UNITS = DriveUnits(4096, 20, 0.1, invert=True)  # mirrored motor
QUANTUM_M = 1 / LEFT_UNITS.counts_per_m  # one count, in metres
# A long consumer time: bring-up runs in real time on a shared machine and must not trip it.
HEARTBEAT = HeartbeatSettings(daemon_node_id=DAEMON, producer_period_s=0.01,
                              consumer_timeout_s=0.5, drive_period_s=0.1)
RAMPS = ProfileRamps(accel_mps2=20.0, decel_mps2=20.0, quick_stop_decel_mps2=5.0)
STEP_TIMEOUT_S = 0.3
SDO_TIMEOUT_S = 0.5  # generous: the test machine's two cores are shared
CYCLE_S = 0.001
STOP = CrawlerSetpoint(left_mps=0.0, right_mps=0.0)


@dataclass
class Rig:
    drives: CanopenTrackDrives
    left: DriveEmulator
    right: DriveEmulator | None
    clock: ManualClock
    watch: can.BusABC  # a bystander on the bus, to see what goes over the wire
    buses: list[can.BusABC] = field(default_factory=list)

    def emulators(self) -> list[DriveEmulator]:
        return [e for e in (self.left, self.right) if e is not None]

    def bring_up(self, timeout_s: float = 2.0, pump_period_s: float = 0.0005) -> None:
        with self.clock.real_time(), \
                EmulatorPump(self.emulators(), self.clock, period_s=pump_period_s):
            self.drives.bring_up(timeout_s)

    def release(self) -> list[str]:
        with self.clock.real_time(), EmulatorPump(self.emulators(), self.clock):
            return self.drives.release(1.0)

    def step(self, setpoint: CrawlerSetpoint = STOP, *,
             heartbeat: bool = True) -> TrackSample | None:
        """One loop cycle, then the drives run."""
        now, sample = drive_cycle(self.drives, self.clock, CYCLE_S, setpoint, heartbeat=heartbeat)
        for emulator in self.emulators():
            emulator.process(now)
        return sample

    def watched(self) -> list[can.Message]:
        frames = []
        while (msg := self.watch.recv(0.0)) is not None:
            frames.append(msg)
        return frames


def make_rig(*, with_right: bool = True, stale_answers: int = 0) -> Rig:
    """`stale_answers`: that many of the right drive's first SDO downloads meet a late
    answer to an earlier request on the way (StaleAnswers)."""
    channel = f"crawlerd-test-{uuid.uuid4()}"
    buses: list[can.BusABC] = []

    def bus() -> can.BusABC:
        buses.append(can.Bus(interface="virtual", channel=channel))
        return buses[-1]

    clock = ManualClock()
    left = DriveEmulator(bus(), LEFT, LEFT_UNITS)
    right = DriveEmulator(bus(), RIGHT, RIGHT_UNITS) if with_right else None
    daemon_bus = bus()
    if stale_answers:
        daemon_bus = StaleAnswers(daemon_bus, bus(), RIGHT, stale_answers)
    drives = CanopenTrackDrives(daemon_bus, LEFT, RIGHT, LEFT_UNITS, RIGHT_UNITS, clock,
                                heartbeat=HEARTBEAT, ramps=RAMPS, step_timeout_s=STEP_TIMEOUT_S,
                                sdo_timeout_s=SDO_TIMEOUT_S)
    return Rig(drives, left, right, clock, bus(), buses)


class StaleAnswers:
    """The daemon's bus handle. Just before each of the first `count` SDO downloads to `node`
    goes out, the drive's late answer to an earlier device-type read (0x1000, asked while it
    was booting, say) reaches the daemon: it is queued before the download's own answer."""

    def __init__(self, bus: can.BusABC, drive_side: can.BusABC, node: int, count: int) -> None:
        self.bus, self.drive_side, self.node, self.left = bus, drive_side, node, count

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.left and msg.arbitration_id == COB_SDO_RX + self.node \
                and msg.data[0] & 0xE0 == 0x20:  # an initiate-download request
            self.left -= 1
            late = bytes([0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00])  # 0x1000 = 0x20192
            self.drive_side.send(can.Message(arbitration_id=COB_SDO_TX + self.node, data=late,
                                             is_extended_id=False))
        self.bus.send(msg, timeout)

    def __getattr__(self, name: str) -> object:
        return getattr(self.bus, name)


@pytest.fixture
def rig():
    rig = make_rig()
    yield rig
    for bus in rig.buses:
        bus.shutdown()


@pytest.fixture
def running(rig):
    """Both drives brought up and a few cycles run."""
    rig.bring_up()
    for _ in range(5):
        rig.step()
    return rig


def test_bring_up_reaches_operation_enabled_in_profile_velocity(rig):
    rig.bring_up()
    rig.step()
    status = rig.drives.status()
    for emulator, seen in ((rig.left, status.left), (rig.right, status.right)):
        assert emulator.state is State.OPERATION_ENABLED
        assert emulator.nmt_state == "OPERATIONAL"
        assert emulator.peak_target_counts == 0
        assert seen.state == "operation enabled" and not seen.fault
        assert seen.link_state == "OPERATIONAL"


def test_setpoints_reach_the_drives_and_feedback_returns_in_si(running):
    rig = running
    setpoint = CrawlerSetpoint(right_mps=0.4, left_mps=-0.3)
    for _ in range(50):  # 0.4 m/s at 20 m/s² takes 20 ms
        rig.step(setpoint)
    assert rig.left.target_speed_mps == pytest.approx(-0.3, abs=QUANTUM_M)
    assert rig.right.target_speed_mps == pytest.approx(0.4, abs=QUANTUM_M)
    assert rig.right.target_velocity_counts < 0  # mirrored motor turns the other way
    assert rig.left.target_velocity_counts < 0

    before = rig.step(setpoint)
    rig.left.report(belt_speed_mps=-0.29, belt_position_m=-0.0015)
    rig.right.report(belt_speed_mps=0.41, belt_position_m=0.00225)
    rig.step(setpoint)  # the drives sample on this cycle's SYNC
    sync_time = rig.clock()
    sample = rig.step(setpoint)
    assert sample is not None and before is not None
    assert sample.t_s == sync_time
    assert sample.left_speed_mps == pytest.approx(-0.29, abs=QUANTUM_M)
    assert sample.right_speed_mps == pytest.approx(0.41, abs=QUANTUM_M)
    assert sample.left_position_m - before.left_position_m == pytest.approx(
        -0.0015, abs=QUANTUM_M)
    assert sample.right_position_m - before.right_position_m == pytest.approx(
        0.00225, abs=QUANTUM_M)


def test_position_stays_continuous_across_the_drive_counter_wrap(running):
    rig = running
    wrap_m = 2**31 / LEFT_UNITS.counts_per_m  # ≈ 16.5 km of belt
    samples = []
    for position in (wrap_m - 0.002, wrap_m - 0.001, wrap_m + 0.001):  # 1 m/s of belt
        rig.left.report(1.0, position)
        rig.step()
        samples.append(rig.step())
    assert samples[2].left_position_m - samples[1].left_position_m == pytest.approx(
        0.002, abs=QUANTUM_M)
    assert rig.drives.status().left.position_jumps == 1  # from 0 to 16.5 km: the first step


def test_a_power_cycled_drive_re_anchors_the_odometry_without_a_jump(running):
    """The drive's counter restarts (at 0, here from 2 m of belt) while the track runs at
    0.4 m/s: the position the daemon sees keeps advancing at the reported speed, and the
    step is counted, not taken as 2 m of travel in a millisecond."""
    rig = running
    position_m, positions = 2.0, []
    for k in range(40):
        position_m += 0.4 * CYCLE_S
        rig.left.report(0.4, position_m if k < 20 else position_m - 2.0)
        sample = rig.step()
        if sample is not None:
            positions.append(sample.left_position_m)
    steps = [b - a for a, b in itertools.pairwise(positions)]
    assert len(steps) > 15
    assert max(abs(step) for step in steps) < 0.4 * 2 * CYCLE_S + QUANTUM_M
    assert rig.drives.status().left.position_jumps == 2  # 0 → 2 m at the start, then back


def test_setpoints_are_limited_and_nonfinite_ones_stop(running):
    rig = running
    for _ in range(200):
        rig.step(CrawlerSetpoint(right_mps=math.nan, left_mps=50.0))
    assert rig.left.target_speed_mps == pytest.approx(LEFT_UNITS.max_speed_mps, abs=QUANTUM_M)
    assert rig.right.target_speed_mps == 0.0
    status = rig.drives.status()
    assert status.left.clamped == 200 and status.left.rejected == 0
    assert status.right.rejected == 200


def test_drive_refusing_to_enable_is_named_and_never_gets_a_target(rig):
    rig.right.refuse_enable = True
    started = time.monotonic()
    with pytest.raises(DriveEnableError) as caught:
        rig.bring_up(timeout_s=2.0)
    elapsed = time.monotonic() - started
    assert caught.value.node == RIGHT
    assert caught.value.state == "switched on"
    assert "node 2" in str(caught.value) and "switched on" in str(caught.value)
    assert STEP_TIMEOUT_S <= elapsed < 2.0
    for _ in range(20):  # the loop carries on sending: nothing may move
        rig.step(CrawlerSetpoint(left_mps=0.5, right_mps=0.5))
    assert rig.right.peak_target_counts == 0
    assert rig.left.peak_target_counts == 0
    assert rig.left.state is State.SWITCH_ON_DISABLED  # the good drive was disabled again


def test_absent_drive_fails_configuration_naming_it():
    rig = make_rig(with_right=False)
    try:
        started = time.monotonic()
        with pytest.raises(DriveConfigError) as caught:
            rig.bring_up(timeout_s=1.5)
        assert caught.value.node == RIGHT
        assert "no SDO answer" in str(caught.value)
        assert time.monotonic() - started < 1.5 + 2 * SDO_TIMEOUT_S  # within the bring-up's
    finally:
        for bus in rig.buses:
            bus.shutdown()


def test_a_late_answer_to_an_earlier_request_is_refused_and_the_request_asked_again(caplog):
    """canopen refuses an SDO answer that is not to the request sent (its command or index);
    bring-up asks again, and the drive comes up. Without that, the first late answer ended
    the bring-up with DriveConfigError ('Unexpected response 0x43')."""
    rig = make_rig(stale_answers=1)
    try:
        with caplog.at_level("INFO", logger="crawlerd.drives"):
            rig.bring_up()
        assert rig.right.state is State.OPERATION_ENABLED
        late = [r for r in caplog.records if "a late answer to an earlier request" in r.message]
        # the first is certain (queued before the request left); the retry may meet the first
        # request's own answer, now late too, and ask again once more
        assert len(late) >= 1, [r.message for r in caplog.records]
    finally:
        for bus in rig.buses:
            bus.shutdown()


def test_drive_that_boots_late_is_waited_for():
    """The daemon may start before a drive has booted: bring-up keeps asking until its
    timeout, so the drive that starts answering 1 s late is enabled."""
    rig = make_rig()
    try:
        with rig.clock.real_time(), EmulatorPump([rig.left], rig.clock):
            booted = threading.Event()

            def boot_right() -> None:
                with EmulatorPump([rig.right], rig.clock):
                    booted.wait()

            late = threading.Timer(1.0, boot_right)
            late.start()
            try:
                rig.drives.bring_up(5.0)
            finally:
                booted.set()
                late.join()
        assert rig.left.state is State.OPERATION_ENABLED
        assert rig.right.state is State.OPERATION_ENABLED
    finally:
        for bus in rig.buses:
            bus.shutdown()


def test_statusword_frames_respect_the_inhibit_time(running):
    rig = running
    rig.watched()
    sent = []
    for cycle in range(300):  # a new target every 6 ms; the ramp needs 5: b10 toggles
        speed = 0.2 if cycle // 6 % 2 else 0.3
        rig.step(CrawlerSetpoint(left_mps=speed, right_mps=speed))
        sent += [rig.clock() for m in rig.watched() if m.arbitration_id == 0x280 + LEFT]
    gaps = [b - a for a, b in itertools.pairwise(sent)]
    assert len(sent) >= 20  # changes still reported, as fast as allowed
    assert min(gaps) >= 0.01 - 1e-9  # status_inhibit_s default


def test_daemon_heartbeat_is_produced_at_its_period(running):
    rig = running
    rig.watched()
    beats = []
    for _ in range(100):
        rig.step()
        beats += [(rig.clock(), bytes(m.data)) for m in rig.watched()
                  if m.arbitration_id == 0x700 + DAEMON]
    assert len(beats) == 10
    assert all(data == b"\x05" for _, data in beats)  # operational
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(beats)]
    assert all(g == pytest.approx(HEARTBEAT.producer_period_s, abs=CYCLE_S) for g in gaps)


def test_heartbeat_schedule_keeps_its_period_from_the_first_beat(rig):
    beats = []
    for _ in range(35):
        rig.step()
        beats += [rig.clock() for m in rig.watched() if m.arbitration_id == 0x700 + DAEMON]
    assert beats == pytest.approx([beats[0] + k * HEARTBEAT.producer_period_s
                                   for k in range(4)])


def test_bring_up_keeps_the_heartbeat_going_while_it_blocks_on_sdo(running):
    """A drive armed by an earlier run's heartbeats must keep hearing the daemon while
    bring-up blocks in SDO configuration (checked by order on the wire, not by timing)."""
    rig = running
    rig.watched()
    rig.bring_up(timeout_s=5.0, pump_period_s=0.003)  # slow drives: configuring takes ≥ 0.1 s
    frames = [(m.arbitration_id, bytes(m.data[:1])) for m in rig.watched()]
    first_sdo = next(i for i, (cob, _) in enumerate(frames) if cob == 0x600 + LEFT)
    nmt_start = frames.index((0x000, b"\x01"))
    configuring = frames[first_sdo:nmt_start]
    assert sum(cob == 0x700 + DAEMON for cob, _ in configuring) >= 3


def test_silent_daemon_makes_the_drives_quick_stop_within_the_consumer_time(running):
    rig = running
    cruise = CrawlerSetpoint(left_mps=0.5, right_mps=0.5)
    for _ in range(50):
        rig.step(cruise)
    assert rig.left.target_speed_mps == pytest.approx(0.5, abs=QUANTUM_M)
    rig.watched()
    last_beat = None
    while last_beat is None:  # stop right after a heartbeat went out
        rig.step(cruise)
        if any(m.arbitration_id == 0x700 + DAEMON for m in rig.watched()):
            last_beat = rig.clock()

    stopped_at = {}
    while len(stopped_at) < 2 and rig.clock() < last_beat + 2 * HEARTBEAT.consumer_timeout_s:
        rig.step(cruise, heartbeat=False)  # the loop still streams 0x0F and 0.5 m/s
        for emulator in rig.emulators():
            if emulator.state is State.QUICK_STOP_ACTIVE:
                stopped_at.setdefault(emulator.node_id, rig.clock())
    limit = HEARTBEAT.consumer_timeout_s
    assert all(last_beat + limit < t <= last_beat + limit + 0.010 for t in stopped_at.values())
    assert len(stopped_at) == 2

    braking_from = max(stopped_at.values())
    for _ in range(40):
        rig.step(cruise, heartbeat=False)
    # 0.5 m/s braking at 5 m/s² (quick-stop ramp), 40 ms in: about 0.3 m/s left.
    assert rig.left.target_speed_mps == pytest.approx(
        0.5 - RAMPS.quick_stop_decel_mps2 * (rig.clock() - braking_from), abs=0.01)
    for _ in range(100):
        rig.step(cruise, heartbeat=True)  # heartbeat back: still stopped until bring-up
    assert rig.left.target_speed_mps == 0.0 and rig.right.target_speed_mps == 0.0
    last_rpdo = [m for m in rig.watched() if m.arbitration_id == 0x200 + LEFT][-1]
    assert bytes(last_rpdo.data) == bytes.fromhex("020000000000")  # quick stop, target 0
    status = rig.drives.status()
    for seen in (status.left, status.right):
        assert seen.state == "quick stop active"
        assert seen.last_emcy_code == EMCY_HEARTBEAT_LOST
    assert rig.left.state is State.QUICK_STOP_ACTIVE

    rig.bring_up()
    for _ in range(50):
        rig.step(cruise)
    assert rig.left.target_speed_mps == pytest.approx(0.5, abs=QUANTUM_M)


def test_fault_is_surfaced_and_bring_up_clears_it(running):
    rig = running
    rig.left.inject_fault(EMCY_OVERCURRENT)
    for _ in range(5):
        rig.step(CrawlerSetpoint(left_mps=0.5, right_mps=0.5))
    left = rig.drives.status().left
    assert left.fault and left.state == "fault"
    assert left.last_emcy_code == EMCY_OVERCURRENT
    assert left.active_emcy_codes == (EMCY_OVERCURRENT,)
    assert rig.left.target_velocity_counts == 0  # no target for a drive not enabled

    rig.bring_up()
    rig.step()
    left = rig.drives.status().left
    assert left.state == "operation enabled" and not left.fault
    assert left.active_emcy_codes == () and left.last_emcy_code == 0  # EMCY error reset


def test_quick_stop_and_disable_commands(running):
    rig = running
    for _ in range(50):
        rig.step(CrawlerSetpoint(left_mps=0.5, right_mps=0.5))
    rig.drives.quick_stop()
    for _ in range(150):
        rig.step(CrawlerSetpoint(left_mps=0.5, right_mps=0.5))
    assert rig.left.state is State.QUICK_STOP_ACTIVE and rig.left.target_speed_mps == 0.0
    rig.drives.disable()
    rig.step(CrawlerSetpoint(left_mps=0.5, right_mps=0.5))
    assert rig.left.state is rig.right.state is State.SWITCH_ON_DISABLED
    rig.step()  # the daemon reads the new statusword (TPDO2) at the next poll
    assert rig.drives.status().left.state == "switch on disabled"


def silence(rig: Rig) -> None:
    """The daemon gone: well past the consumer time without a heartbeat."""
    for _ in range(round(2 * HEARTBEAT.consumer_timeout_s / CYCLE_S)):
        rig.step(heartbeat=False)


def test_a_clean_stop_leaves_the_drives_at_rest_without_a_heartbeat_fault(running):
    rig = running
    for _ in range(50):
        rig.step(CrawlerSetpoint(left_mps=0.5, right_mps=0.5))
    for _ in range(100):
        rig.step()
    rig.drives.disable()
    rig.step()
    assert rig.release() == []
    silence(rig)
    for emulator in rig.emulators():
        assert emulator.state is State.SWITCH_ON_DISABLED
        assert emulator.heartbeat_timeouts == 0
    rig.bring_up()  # armed again
    for _ in range(10):
        rig.step()
    silence(rig)
    assert [e.heartbeat_timeouts for e in rig.emulators()] == [1, 1]


def test_a_drive_still_enabled_at_the_end_keeps_its_consumer_heartbeat(running):
    rig = running
    kept = rig.release()  # not disabled first: both still in operation enabled
    assert len(kept) == 2 and all("left armed" in k for k in kept)
    assert "node 1" in kept[0] and "operation enabled" in kept[0]
    silence(rig)
    assert [e.heartbeat_timeouts for e in rig.emulators()] == [1, 1]


OUR_FRAMES = {  # base COB-ID: the DLC a well-formed frame has (None: check separately)
    0x180: 8,  # TPDO1
    0x280: 2,  # TPDO2
    0x080: 8,  # EMCY
    0x700: 1,  # heartbeat
    0x580: None,  # SDO response: never expected outside bring-up
}


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(base=st.sampled_from(sorted(OUR_FRAMES)), node=st.sampled_from([LEFT, RIGHT]),
       data=st.binary(max_size=8), remote=st.booleans())
def test_garbage_frames_are_counted_never_raised(rig, base, node, data, remote):
    side = "left" if node == LEFT else "right"
    before = getattr(rig.drives.status(), side)
    rig.watch.send(can.Message(arbitration_id=base + node, is_extended_id=False,
                               is_remote_frame=remote, dlc=len(data),
                               data=None if remote else data))
    rig.drives.poll()
    after = getattr(rig.drives.status(), side)
    expected_dlc = OUR_FRAMES[base]
    well_formed = not remote and expected_dlc == len(data)
    if base == 0x180 and well_formed:
        velocity = int.from_bytes(data[:4], "little", signed=True)
        well_formed = abs(velocity) <= LEFT_UNITS.feedback_limit_counts
    if base == 0x700 and well_formed:  # an NMT state canopen knows (bit 7: toggle)
        well_formed = data[0] & 0x7F in NMT_STATES
    assert after.rejected - before.rejected == (0 if well_formed else 1)
    assert after.frames_rx - before.frames_rx == (1 if well_formed else 0)
