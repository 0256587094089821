"""The drive emulator's raw-frame PDO path puts the same frames on the bus as the reference.

sim/hardware/drive_emulator.py runs its PDOs as raw frames (RPDO cut by its mapping into the
write handler and the data store, TPDO packed by one struct); `od_pdos=True` runs them
through canopen's LocalNode get_data/set_data, as the emulator did before. One scripted
master drives both over the wire, frame for frame on one stepped clock — SDO configuration
as the daemon's bring-up writes it (drivers/canopen/drives.py configuration_writes), NMT,
the enable walk, setpoints and SYNC every millisecond, quick stop, an injected fault and its
reset, 0x605C/0x605E reactions, a silent master (the consumer heartbeat fires), a short RPDO,
a PDO remapped, a reset node — and every frame each drive sent, and its state after every
step, must be equal. The raw one is on an InProcessBus, the reference on python-can's
`virtual` bus, so the cheap bus is checked on the way.
"""

from __future__ import annotations

import struct
import uuid

import can

from daemon.config.schema import DrivesSection, HeartbeatSection
from drivers.canopen import cia402
from drivers.canopen.drives import configuration_writes
from drivers.canopen.protocol import COB_NMT, COB_RPDO1, COB_SDO_RX, COB_SYNC, Od, cob_id
from sim.hardware.drive_emulator import EMCY_OVERCURRENT, DriveEmulator
from sim.hardware.inprocess_bus import InProcessBus

NODE = 3
UNITS = cia402.DriveUnits(4096, 20, 0.06)
HEARTBEAT = HeartbeatSection(consumer_timeout_s=0.05, producer_period_s=0.02,
                             drive_period_s=0.1).resolve()


def frame(cob: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cob, is_extended_id=False, data=data)


def sdo_write(index: int, subindex: int, data: bytes) -> can.Message:
    """An expedited SDO download request (CiA 301: ccs 1, e = s = 1, n unused bytes)."""
    command = 0x23 | (4 - len(data)) << 2
    return frame(cob_id(COB_SDO_RX, NODE),
                 struct.pack("<BHB", command, index, subindex) + data.ljust(4, b"\0"))


def sdo_read(index: int, subindex: int = 0) -> can.Message:
    return frame(cob_id(COB_SDO_RX, NODE), struct.pack("<BHB4x", 0x40, index, subindex))


def rpdo(controlword: int, target: int) -> can.Message:
    return frame(cob_id(COB_RPDO1, NODE), cia402.RPDO1.pack(controlword, target))


class Master:
    """Sends the script to one emulator and records what comes back, step by step."""

    def __init__(self, od_pdos: bool) -> None:
        channel = f"crawlerd-test-raw-{uuid.uuid4()}"
        open_bus = InProcessBus if not od_pdos else (
            lambda channel: can.Bus(interface="virtual", channel=channel))
        self.bus = open_bus(channel)
        self.node_bus = open_bus(channel)
        self.now = 100.0
        self.emulator = DriveEmulator(self.node_bus, NODE, UNITS, lambda: self.now,
                                      od_pdos=od_pdos)
        self.trace: list[tuple] = []
        self.belt_m = 0.0

    def step(self, *frames: can.Message, heartbeat: bool = True, ms: int = 1) -> None:
        for _ in range(ms):
            if heartbeat and round(self.now * 1000) % 20 == 0:
                self.bus.send(frame(0x700 + HEARTBEAT.daemon_node_id, b"\x05"))
            for msg in frames:
                self.bus.send(msg)
            frames = ()
            self.now = round(self.now + 0.001, 9)
            speed = self.emulator.target_speed_mps if self.emulator.power_stage_on else 0.0
            self.belt_m += speed * 0.001
            self.emulator.report(speed, self.belt_m)
            self.emulator.process(self.now)
            e = self.emulator
            self.trace.append(("state", self.now, e.state, e.statusword, e.nmt_state,
                               e.target_speed_mps, e.power_stage_on, e.rejected,
                               e.heartbeat_timeouts))
            while (msg := self.bus.recv(0.0)) is not None:
                self.trace.append((self.now, msg.arbitration_id, msg.dlc, bytes(msg.data)))

    def cycle(self, controlword: int, target: int, ms: int, **kw: bool) -> None:
        """Setpoint then SYNC every millisecond, as the daemon's loop sends them."""
        for _ in range(ms):
            self.step(rpdo(controlword, target), frame(COB_SYNC, b""), **kw)

    def close(self) -> None:
        self.bus.shutdown()
        self.node_bus.shutdown()


def script(master: Master) -> None:
    ramps = DrivesSection().ramps.resolve()
    master.step(frame(COB_NMT, bytes([0x80, NODE])))
    master.step(sdo_read(Od.DEVICE_TYPE))
    for index, subindex, data in configuration_writes(NODE, UNITS, ramps, HEARTBEAT, 0.1,
                                                      0.01):
        master.step(sdo_write(index, subindex, data))
    master.step(sdo_read(Od.MODES_DISPLAY))
    master.step(frame(COB_NMT, bytes([0x01, NODE])))
    master.step(sdo_read(Od.STATUSWORD))
    fast = round(0.4 * UNITS.counts_per_m)
    for word in (0x06, 0x07, 0x0F):
        master.cycle(word, 0, 3)
    master.cycle(0x0F, fast, 300)  # accelerating on 0x6083, TPDO2 on change / inhibit / timer
    master.step(sdo_read(Od.VELOCITY_ACTUAL), rpdo(0x0F, fast), frame(COB_SYNC, b""))
    master.cycle(0x0B, fast, 60)  # quick stop (0x6085), stays in quick stop active
    master.cycle(0x0F, fast, 5)  # unchanged enable: stays
    master.cycle(0x07, fast, 3)
    master.cycle(0x0F, fast, 200)  # a new enable command
    master.emulator.inject_fault(EMCY_OVERCURRENT)
    master.cycle(0x0F, fast, 150)  # fault reaction on the quick-stop ramp, EMCY, fault
    master.cycle(0x80, 0, 3)  # fault reset on the rising edge
    master.step(sdo_write(Od.FAULT_REACTION_OPTION, 0, struct.pack("<h", 1)))
    master.step(sdo_write(Od.DISABLE_OPERATION_OPTION, 0, struct.pack("<h", 0)))
    master.step(sdo_write(Od.FAULT_REACTION_OPTION, 0, struct.pack("<h", 7)))  # refused
    for word in (0x06, 0x07, 0x0F):
        master.cycle(word, 0, 3)
    master.cycle(0x0F, -fast, 200)
    master.cycle(0x07, -fast, 20)  # disable operation, 0x605C = 0: coasts at once
    master.cycle(0x0F, fast, 200)
    master.emulator.inject_fault(EMCY_OVERCURRENT)
    master.cycle(0x0F, fast, 150)  # fault reaction per 0x605E = 1: the slow-down ramp
    master.cycle(0x80, 0, 3)
    for word in (0x06, 0x07, 0x0F):
        master.cycle(word, 0, 3)
    master.cycle(0x0F, fast, 100)
    master.step(frame(cob_id(COB_RPDO1, NODE), b"\x0f\x00"), frame(COB_SYNC, b""))  # short
    master.cycle(0x0F, fast, 100, heartbeat=False)  # the master falls silent: consumer fires
    master.cycle(0x0F, fast, 100)
    master.step(frame(COB_NMT, bytes([0x80, NODE])))  # remap TPDO1 in pre-operational
    tpdo1_mapping = Od.TPDO1_MAPPING
    for index, subindex, data in (
            (Od.TPDO1_COMM, 1, struct.pack("<L", 0x80000000 | 0x180 + NODE)),
            (tpdo1_mapping, 0, b"\0"),
            (tpdo1_mapping, 1, struct.pack("<L", Od.STATUSWORD << 16 | 16)),
            (tpdo1_mapping, 2, struct.pack("<L", Od.MODES_DISPLAY << 16 | 8)),
            (tpdo1_mapping, 3, struct.pack("<L", Od.CONTROLWORD << 16 | 16)),
            (tpdo1_mapping, 4, struct.pack("<L", Od.TARGET_VELOCITY << 16 | 32)),
            (tpdo1_mapping, 0, b"\x04"),
            (Od.TPDO1_COMM, 2, b"\x02"),  # every 2nd SYNC
            (Od.TPDO1_COMM, 1, struct.pack("<L", 0x180 + NODE))):
        master.step(sdo_write(index, subindex, data))
    master.step(frame(COB_NMT, bytes([0x01, NODE])))
    master.cycle(0x0F, fast, 20)
    master.step(frame(COB_NMT, bytes([0x81, NODE])))  # reset node: boot-up, defaults
    master.cycle(0x0F, fast, 20)


def test_the_raw_pdo_path_sends_the_frames_the_object_dictionary_path_sends():
    traces = []
    for od_pdos in (True, False):
        master = Master(od_pdos)
        try:
            script(master)
        finally:
            master.close()
        traces.append(master.trace)
    reference, raw = traces
    frames = [t for t in reference if t[0] != "state"]
    assert len(frames) > 1500  # TPDO1 on every SYNC, SDO answers, EMCY, heartbeats
    kinds = {t[1] & 0x780 for t in frames}
    assert {0x180, 0x280, 0x580, 0x080, 0x700} <= kinds
    assert any(t[0] == "state" and t[8] for t in reference)  # the consumer fired
    for seen, wanted in zip(raw, reference, strict=True):
        assert seen == wanted
