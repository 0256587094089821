"""The emulated drive's power stage: what it does to its belt when it is disabled or faults
(CiA 402 0x605C, 0x605E), and when its consumer heartbeat fires.

A canopen SDO client writes the objects over a python-can virtual bus, as the daemon's
bring-up does, while EmulatorPump serves the drive on a clock that stands still (nothing
ramps during an SDO exchange, however long the machine takes); then the test steps the drive
itself on its clock, 1 ms at a time.
"""

from __future__ import annotations

import struct
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import can
import canopen
import pytest
from canopen.sdo import SdoAbortedError

from drivers.canopen import cia402
from drivers.canopen.cia402 import DriveUnits, State
from sim.hardware.drive_emulator import (
    COB_HEARTBEAT,
    EMCY_OVERCURRENT,
    DriveEmulator,
    EmulatorPump,
    build_object_dictionary,
)
from tests.manual_clock import ManualClock

NODE, DAEMON = 1, 0x7F
UNITS = DriveUnits(4096, 20, 0.1)
SPEED_MPS = 0.5
SLOW_DOWN_MPS2, QUICK_STOP_MPS2 = 2.0, 8.0
CYCLE_S = 0.001


@dataclass
class Drive:
    emulator: DriveEmulator
    sdo: canopen.sdo.SdoClient
    clock: ManualClock

    def write(self, index: int, value: int, fmt: str) -> None:
        with EmulatorPump([self.emulator], self.clock):  # the clock stands: no ramp meanwhile
            self.sdo.download(index, 0, struct.pack(fmt, value))

    def run(self, seconds: float) -> list[tuple[float, bool]]:
        """Step the drive; (demand m/s, power stage on) after each 1 ms."""
        seen = []
        for _ in range(round(seconds / CYCLE_S)):
            self.clock.now_s = round(self.clock.now_s + CYCLE_S, 9)
            self.emulator.process(self.clock())
            seen.append((self.emulator.target_speed_mps, self.emulator.power_stage_on))
        return seen


@pytest.fixture
def drive() -> Iterator[Drive]:
    """A drive in operation enabled, its demand at SPEED_MPS."""
    channel = f"crawlerd-test-{uuid.uuid4()}"
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(2)]
    clock = ManualClock()
    emulator = DriveEmulator(buses[0], NODE, UNITS)
    network = canopen.Network(buses[1])
    network.NOTIFIER_CYCLE = 0.02  # its thread's poll: the teardown waits for one
    network.connect()
    node = network.add_node(NODE, build_object_dictionary(NODE))
    d = Drive(emulator, node.sdo, clock)
    per_s2 = UNITS.counts_per_m
    d.write(0x6084, round(SLOW_DOWN_MPS2 * per_s2), "<L")
    d.write(0x6085, round(QUICK_STOP_MPS2 * per_s2), "<L")
    d.write(0x6060, cia402.MODE_PROFILE_VELOCITY, "<b")
    for word in (0x06, 0x07, 0x0F):
        d.write(0x6040, word, "<H")
    d.write(0x60FF, round(SPEED_MPS * UNITS.counts_per_m), "<l")
    d.run(0.2)
    assert emulator.state is State.OPERATION_ENABLED and emulator.power_stage_on
    assert emulator.target_speed_mps == pytest.approx(SPEED_MPS, abs=1e-4)
    yield d
    network.disconnect()
    buses[0].shutdown()


def braking_time_s(seen: list[tuple[float, bool]]) -> float:
    """How long the power stage stayed on, braking."""
    return CYCLE_S * sum(on for _, on in seen)


def test_a_fault_brakes_on_the_quick_stop_ramp_by_default_then_the_belt_coasts(drive):
    drive.emulator.inject_fault(EMCY_OVERCURRENT)
    seen = drive.run(0.3)
    assert braking_time_s(seen) == pytest.approx(SPEED_MPS / QUICK_STOP_MPS2, abs=0.003)
    assert drive.emulator.state is State.FAULT and not drive.emulator.power_stage_on


def test_fault_reaction_slow_down_ramp(drive):
    drive.write(0x605E, 1, "<h")
    drive.emulator.inject_fault(EMCY_OVERCURRENT)
    seen = drive.run(0.5)
    assert braking_time_s(seen) == pytest.approx(SPEED_MPS / SLOW_DOWN_MPS2, abs=0.003)
    assert drive.emulator.state is State.FAULT


def test_fault_reaction_coast_turns_the_power_stage_off_at_once(drive):
    drive.write(0x605E, 0, "<h")
    drive.emulator.inject_fault(EMCY_OVERCURRENT)
    drive.run(CYCLE_S)
    assert drive.emulator.state is State.FAULT and not drive.emulator.power_stage_on


def test_disable_operation_slows_down_then_coasts_by_default(drive):
    drive.write(0x6040, cia402.CW_SWITCH_ON, "<H")
    seen = drive.run(0.5)
    assert drive.emulator.state is State.SWITCHED_ON
    assert braking_time_s(seen) == pytest.approx(SPEED_MPS / SLOW_DOWN_MPS2, abs=0.003)
    assert not drive.emulator.power_stage_on


def test_disable_operation_with_option_0_coasts_at_once(drive):
    drive.write(0x605C, 0, "<h")
    drive.write(0x6040, cia402.CW_SWITCH_ON, "<H")
    assert not drive.emulator.power_stage_on


@pytest.mark.parametrize(("index", "value"), [(0x605C, 2), (0x605E, 3), (0x605E, -1)])
def test_reactions_the_drive_does_not_have_are_refused(drive, index, value):
    with pytest.raises(SdoAbortedError):
        drive.write(index, value, "<h")


def test_a_lost_enable_input_lets_the_belt_coast(drive):
    drive.emulator.drop_enable()
    assert not drive.emulator.power_stage_on


def test_the_consumer_fires_no_earlier_than_its_timeout_after_the_heartbeat_arrived():
    """process(now) runs after the step's compute, with the step's start as now: a
    heartbeat that arrived during a long step was stamped with that start, so a short step
    later fired the consumer early by the difference. Stamped with the clock's reading when
    the drive takes it off the bus, the consumer fires its timeout after the arrival."""
    channel = f"crawlerd-test-{uuid.uuid4()}"
    buses = [can.Bus(interface="virtual", channel=channel) for _ in range(2)]
    long_step_s, timeout_s = 0.03, 0.1
    clock = ManualClock()  # the real time at which the drive runs
    emulator = DriveEmulator(buses[0], NODE, UNITS, clock=clock)
    network = canopen.Network(buses[1])
    network.NOTIFIER_CYCLE = 0.02  # its thread's poll: the teardown waits for one
    network.connect()
    node = network.add_node(NODE, build_object_dictionary(NODE))
    try:
        with EmulatorPump([emulator], clock):
            node.sdo.download(0x1016, 1, struct.pack("<L", DAEMON << 16 | round(timeout_s * 1e3)))
            node.sdo.download(0x6007, 0, struct.pack("<h", 3))
        step_start = clock.now_s + 1.0
        clock.now_s = step_start + long_step_s  # the plant took this long
        buses[1].send(can.Message(arbitration_id=COB_HEARTBEAT + DAEMON, data=[0x05],
                                  is_extended_id=False))
        arrived = clock()
        emulator.process(step_start)
        for k in range(1, 300):  # then quick steps
            clock.now_s = step_start + k * CYCLE_S
            emulator.process(clock.now_s)
            if emulator.heartbeat_timeouts:
                break
        assert emulator.heartbeat_timeouts == 1
        assert timeout_s < clock() - arrived <= timeout_s + 2 * CYCLE_S
    finally:
        network.disconnect()
        buses[0].shutdown()
