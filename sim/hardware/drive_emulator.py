"""An emulated CiA 402 drive (profile velocity mode) for one track, on a python-can bus.

The node is a canopen LocalNode with an object dictionary built in code (below, rather than
an EDS file: every object is next to the logic that uses it, and the default COB-IDs depend
on the node id). canopen supplies the SDO server, the NMT slave and the EMCY producer; this
module adds what LocalNode leaves out: PDOs (it does not apply received RPDOs, nor send
TPDOs on SYNC), the 402 state machine, profile ramps, and the consumer heartbeat.

The cyclic path is raw frames (what runs every millisecond in the demo, beside the daemon's
loop under one GIL): an RPDO is cut by its mapping and each object goes through the same
write handler and into the same data store as an SDO download; a TPDO is packed with one
precompiled struct from the live values and the stored objects its mapping names; the
stored parameters a step reads (ramps, option codes) come straight from the data store.
LocalNode's get_data/set_data (object lookup, read callbacks, encode per object) stay for
SDO. `od_pdos=True` runs the PDOs through get_data/set_data instead, as this module did
before: the reference that tests/test_drive_emulator_raw.py holds the raw path to, frame for
frame, and the "before" of tests/bench_sim_vehicle.py.

No threads. process(now) drains the bus, runs the timers and sends what is due, so a test
can run it in lockstep with the daemon on an injected clock. canopen's NMT slave produces
its heartbeat through Network.send_periodic, which would start a python-can sender thread;
_LoopNetwork overrides it so those frames go out from process() too. EmulatorPump is the
one thread here, for when the other side blocks (the daemon's bring-up waits on SDO).

Quick stop follows option code 6: brake on the quick-stop ramp (0x6085), then stay in quick
stop active. Leaving it takes disable voltage, or an enable-operation command that differs
from the previous controlword, so a daemon still streaming 0x0F does not re-enable a drive
that its heartbeat consumer stopped.

The power stage is on in operation enabled and quick stop active, and while a reaction
brakes: fault reaction per 0x605E (0 coast at once, 1 slow-down ramp 0x6084, 2 quick-stop
ramp 0x6085), disable operation per 0x605C (0 coast at once, 1 slow-down ramp first).
Otherwise it is off and exerts no force: the simulated belt coasts (`power_stage_on`).
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import can
import canopen
import canopen.objectdictionary as cod
from canopen.sdo import SdoAbortedError

from drivers.canopen import cia402
from drivers.canopen.cia402 import State
from drivers.canopen.drives import is_due, next_due
from drivers.canopen.protocol import (
    CIA402_PROFILE,
    COB_HEARTBEAT,
    COB_ID_INVALID,
    COB_NMT,
    COB_RPDO1,
    COB_SDO_RX,
    COB_SYNC,
    COB_TPDO1,
    COB_TPDO2,
    EMCY_HEARTBEAT_LOST,
    EMCY_OVERCURRENT,
    ERROR_REGISTER_COMMUNICATION,
    ERROR_REGISTER_GENERIC,
    PDO_MAPPING_OFFSET,
    Od,
    cob_id,
)

SDO_ABORT_VALUE_RANGE = 0x06090030
SDO_ABORT_CANNOT_MAP = 0x06040041
SDO_ABORT_PDO_TOO_LONG = 0x06040042
SDO_ABORT_DEVICE_STATE = 0x08000022

_STATUSWORD = {
    State.NOT_READY_TO_SWITCH_ON: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY_TO_SWITCH_ON: 0x0021,
    State.SWITCHED_ON: 0x0033,  # + b4 voltage enabled
    State.OPERATION_ENABLED: 0x0037,
    State.QUICK_STOP_ACTIVE: 0x0017,
    State.FAULT_REACTION_ACTIVE: 0x001F,
    State.FAULT: 0x0008,
}
_SW_REMOTE = 0x0200
_SW_TARGET_REACHED = 0x0400

FAULT_REACTION_COAST, FAULT_REACTION_SLOW_DOWN, FAULT_REACTION_QUICK_STOP = 0, 1, 2
DISABLE_OPERATION_COAST, DISABLE_OPERATION_SLOW_DOWN = 0, 1
_OPTION_CODE_MAX = {Od.DISABLE_OPERATION_OPTION: DISABLE_OPERATION_SLOW_DOWN,
                    Od.FAULT_REACTION_OPTION: FAULT_REACTION_QUICK_STOP}

_TPDO_COMM = (Od.TPDO1_COMM, Od.TPDO2_COMM)
_MAX_FRAMES_PER_PROCESS = 256
_DEVICE_TYPE = 0x0002_0000 | CIA402_PROFILE  # velocity drive (0x1000 bits 23..16: 2)


def next_state(state: State, controlword: int, previous: int, *, may_enable: bool) -> State:
    """CiA 402 state transition for a received controlword (device control, §6.2).

    `previous` is the controlword before this one: fault reset acts on the rising edge of
    bit 7, and quick stop active → operation enabled needs a new enable command.
    """
    if controlword & cia402.CW_FAULT_RESET:
        rising = not previous & cia402.CW_FAULT_RESET
        return State.SWITCH_ON_DISABLED if state is State.FAULT and rising else state
    if state in (State.FAULT, State.FAULT_REACTION_ACTIVE, State.NOT_READY_TO_SWITCH_ON):
        return state
    if not controlword & 0x02:  # disable voltage: 0xxx xx0x
        return State.SWITCH_ON_DISABLED
    if not controlword & 0x04:  # quick stop: 0xxx x01x
        if state is State.OPERATION_ENABLED:
            return State.QUICK_STOP_ACTIVE
        return state if state is State.QUICK_STOP_ACTIVE else State.SWITCH_ON_DISABLED
    if state is State.QUICK_STOP_ACTIVE:
        new_enable = controlword & 0x0F == 0x0F and controlword != previous
        return State.OPERATION_ENABLED if new_enable and may_enable else state
    if not controlword & 0x01:  # shutdown: 0xxx x110
        return State.READY_TO_SWITCH_ON
    if state is State.SWITCH_ON_DISABLED:
        return state
    if not controlword & 0x08:  # switch on / disable operation: 0xxx 0111
        return State.SWITCHED_ON
    if state is State.OPERATION_ENABLED or may_enable:  # enable operation: 0xxx 1111
        return State.OPERATION_ENABLED
    return State.SWITCHED_ON


def _var(name: str, index: int, subindex: int, data_type: int, default: int,
         access: str = "rw", mappable: bool = False) -> cod.ODVariable:
    var = cod.ODVariable(name, index, subindex)
    var.data_type = data_type
    var.default = default
    var.access_type = access
    var.pdo_mappable = mappable
    return var


def _record(name: str, index: int, members: Iterable[cod.ODVariable]) -> cod.ODRecord:
    record = cod.ODRecord(name, index)
    for member in members:
        record.add_member(member)
    return record


def _pdo_comm(name: str, index: int, cob: int) -> cod.ODRecord:
    return _record(name, index, (
        _var("highest sub-index", index, 0, cod.UNSIGNED8, 5, "ro"),
        _var("COB-ID", index, 1, cod.UNSIGNED32, COB_ID_INVALID | cob),
        _var("transmission type", index, 2, cod.UNSIGNED8, 255),
        _var("inhibit time", index, 3, cod.UNSIGNED16, 0),
        _var("event timer", index, 5, cod.UNSIGNED16, 0),
    ))


def _pdo_map(name: str, index: int) -> cod.ODRecord:
    return _record(name, index, [_var("number of entries", index, 0, cod.UNSIGNED8, 0)] + [
        _var(f"entry {sub}", index, sub, cod.UNSIGNED32, 0) for sub in range(1, 9)])


def build_object_dictionary(node_id: int) -> cod.ObjectDictionary:
    """What the daemon configures and reads, with defaults of a drive fresh from power-on:
    all PDOs disabled and unmapped, heartbeat off, mode unset."""
    dictionary = cod.ObjectDictionary()
    consumer = cod.ODArray("consumer heartbeat time", Od.CONSUMER_HEARTBEAT)
    consumer.add_member(_var("number of entries", Od.CONSUMER_HEARTBEAT, 0, cod.UNSIGNED8, 1,
                             "ro"))
    consumer.add_member(_var("consumer 1", Od.CONSUMER_HEARTBEAT, 1, cod.UNSIGNED32, 0))
    for obj in (
        _var("device type", Od.DEVICE_TYPE, 0, cod.UNSIGNED32, _DEVICE_TYPE, "ro"),
        _var("error register", Od.ERROR_REGISTER, 0, cod.UNSIGNED8, 0, "ro"),
        consumer,
        _var("producer heartbeat time", Od.PRODUCER_HEARTBEAT, 0, cod.UNSIGNED16, 0),
        _pdo_comm("RPDO1 communication", Od.RPDO1_COMM, cob_id(COB_RPDO1, node_id)),
        _pdo_map("RPDO1 mapping", Od.RPDO1_MAPPING),
        _pdo_comm("TPDO1 communication", Od.TPDO1_COMM, cob_id(COB_TPDO1, node_id)),
        _pdo_comm("TPDO2 communication", Od.TPDO2_COMM, cob_id(COB_TPDO2, node_id)),
        _pdo_map("TPDO1 mapping", Od.TPDO1_MAPPING),
        _pdo_map("TPDO2 mapping", Od.TPDO2_MAPPING),
        _var("abort connection option", Od.ABORT_CONNECTION, 0, cod.INTEGER16, 1),
        _var("error code", Od.ERROR_CODE, 0, cod.UNSIGNED16, 0, "ro", mappable=True),
        _var("controlword", Od.CONTROLWORD, 0, cod.UNSIGNED16, 0, mappable=True),
        _var("statusword", Od.STATUSWORD, 0, cod.UNSIGNED16, 0, "ro", mappable=True),
        _var("modes of operation", Od.MODES, 0, cod.INTEGER8, 0, mappable=True),
        _var("modes of operation display", Od.MODES_DISPLAY, 0, cod.INTEGER8, 0, "ro",
             mappable=True),
        _var("position actual value", Od.POSITION_ACTUAL, 0, cod.INTEGER32, 0, "ro",
             mappable=True),
        _var("velocity actual value", Od.VELOCITY_ACTUAL, 0, cod.INTEGER32, 0, "ro",
             mappable=True),
        _var("profile acceleration", Od.PROFILE_ACCEL, 0, cod.UNSIGNED32, 1_000_000),
        _var("profile deceleration", Od.PROFILE_DECEL, 0, cod.UNSIGNED32, 1_000_000),
        _var("quick stop deceleration", Od.QUICK_STOP_DECEL, 0, cod.UNSIGNED32, 2_000_000),
        _var("target velocity", Od.TARGET_VELOCITY, 0, cod.INTEGER32, 0, mappable=True),
        _var("disable operation option code", Od.DISABLE_OPERATION_OPTION, 0, cod.INTEGER16,
             DISABLE_OPERATION_SLOW_DOWN),
        _var("fault reaction option code", Od.FAULT_REACTION_OPTION, 0, cod.INTEGER16,
             FAULT_REACTION_QUICK_STOP),
    ):
        dictionary.add_object(obj)
    return dictionary


class _LoopTask:
    """A periodic frame sent from _LoopNetwork.service(), shaped like canopen's task."""

    def __init__(self, network: _LoopNetwork, can_id: int, data: bytes, period_s: float
                 ) -> None:
        self._network = network
        self._msg = can.Message(arbitration_id=can_id, is_extended_id=False, data=data)
        self._period_s = period_s
        self._due_s: float | None = None  # first frame at the next service()

    def service(self, now_s: float) -> None:
        if self._due_s is None or is_due(now_s, self._due_s):
            self._network.bus.send(self._msg)
            due = now_s if self._due_s is None else self._due_s
            self._due_s = next_due(due, self._period_s, now_s)

    def update(self, data: bytes) -> None:
        self._msg.data = bytearray(data)

    def stop(self) -> None:
        self._network.tasks.remove(self)


class _LoopNetwork(canopen.Network):
    """A canopen Network whose periodic frames go out from the owner's loop, not a thread."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(bus)
        self.tasks: list[_LoopTask] = []

    def send_periodic(self, can_id: int, data: bytes, period: float, remote: bool = False
                      ) -> _LoopTask:
        task = _LoopTask(self, can_id, bytes(data or b""), period)
        self.tasks.append(task)
        return task

    def service(self, now_s: float) -> None:
        for task in tuple(self.tasks):
            task.service(now_s)


@dataclass(frozen=True, slots=True)
class _Pdo:
    """One PDO as configured: enabled COB-ID (or None), type, timer, mapped objects, and
    for a TPDO the struct and value getters that pack its payload (the raw path)."""

    cob_id: int | None
    transmission: int
    inhibit_s: float
    event_timer_s: float
    entries: tuple[tuple[int, int, int], ...]  # (index, subindex, bytes)
    size: int
    codec: struct.Struct
    values: tuple[Callable[[], int], ...]


class DriveEmulator:
    """One CiA 402 drive node; the vehicle simulator drives its belt.

    Simulator side: read `power_stage_on` (off: the belt coasts) and `target_speed_mps`
    (the velocity-loop reference after the profile ramp, belt m/s in the vehicle's sense; 0
    unless operation enabled or braking), call `report(speed, position)` with the belt's
    actual motion, and `process(now)` every step. Test levers: `refuse_enable`,
    `inject_fault(code)`. `clock`: the time a frame is taken off the bus, when that is later
    than the `now` process() was given (a real-time step calls it after computing the plant):
    a heartbeat is stamped with it, so the consumer never fires before its timeout.
    """

    def __init__(self, bus: can.BusABC, node_id: int, units: cia402.DriveUnits,
                 clock: Callable[[], float] | None = None, *, od_pdos: bool = False) -> None:
        self.units = units
        self._od_pdos = od_pdos
        self.refuse_enable = False
        self.rejected = 0
        self.heartbeat_timeouts = 0
        self.peak_target_counts = 0  # largest |0x60FF| ever received
        self.target_velocity_counts = 0
        self.state = State.SWITCH_ON_DISABLED
        self._bus = bus
        self._clock = clock
        self._slowing_down = False  # disable operation with 0x605C = 1: braking, then off
        self._network = _LoopNetwork(bus)
        self._node = self._network.create_node(node_id, build_object_dictionary(node_id))
        self._node.add_read_callback(self._on_read)
        self._node.add_write_callback(self._on_write)
        self._sdo_rx = cob_id(COB_SDO_RX, node_id)
        self._controlword = 0
        self._demand_counts = 0.0
        self._reported = (0, 0)
        self._error_code = 0
        self._pending_fault: int | None = None
        self._now_s: float | None = None
        self._consumer_cob: int | None = None
        self._consumer_timeout_s = 0.0
        self._consumer_seen_s: float | None = None
        self._pdos: dict[int, _Pdo] = {}
        self._cyclic: tuple[int | None, tuple[tuple[int, _Pdo], ...],
                            tuple[tuple[int, _Pdo], ...]] | None = None
        self._sync_count: dict[int, int] = {}
        self._event_sent: dict[int, tuple[bytes, float]] = {}
        self._live = self._live_objects()
        self._defaults: dict[tuple[int, int], bytes] = {}
        self._boot()
        self._operational = False  # nmt_state == "OPERATIONAL", kept by _on_nmt_change

    # ---- simulator / test API -----------------------------------------------------------

    @property
    def node_id(self) -> int:
        return self._node.id

    @property
    def nmt_state(self) -> str:
        return self._node.nmt.state

    @property
    def target_speed_mps(self) -> float:
        return self._demand_counts / self.units.counts_per_m

    @property
    def power_stage_on(self) -> bool:
        """Whether the drive exerts force on its belt (off: the belt coasts)."""
        return self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE,
                              State.FAULT_REACTION_ACTIVE) \
            or (self._slowing_down and self.state is State.SWITCHED_ON)

    @property
    def statusword(self) -> int:
        word = _STATUSWORD[self.state] | _SW_REMOTE
        at_goal = self._demand_counts == (
            self.target_velocity_counts if self.state is State.OPERATION_ENABLED else 0)
        return word | _SW_TARGET_REACHED if at_goal else word

    def report(self, belt_speed_mps: float, belt_position_m: float) -> None:
        """Set what TPDO1 sends: quantised to counts, position wrapped like an INT32 counter."""
        scale = self.units.counts_per_m
        self._reported = (cia402.wrap_i32(round(belt_speed_mps * scale)),
                          cia402.wrap_i32(round(belt_position_m * scale)))

    def inject_fault(self, code: int = EMCY_OVERCURRENT) -> None:
        """Make the drive fault at the next process(): fault reaction, EMCY, then fault."""
        self._pending_fault = code

    def drop_enable(self) -> None:
        """Fall to switch on disabled as a lost enable input would: power stage off, no
        fault; the master must walk it back up."""
        if self.state is not State.FAULT:
            self.state = State.SWITCH_ON_DISABLED
            self._slowing_down = False

    def process(self, now_s: float) -> None:
        """Handle received frames, then the timers: ramps, heartbeats, timeouts, TPDOs."""
        dt = 0.0 if self._now_s is None else max(0.0, now_s - self._now_s)
        self._now_s = now_s
        drained = False
        for _ in range(_MAX_FRAMES_PER_PROCESS):
            msg = self._bus.recv(0.0)
            if msg is None:
                drained = True
                break
            self._on_frame(msg)
        if self._pending_fault is not None:
            self._enter_fault(self._pending_fault, ERROR_REGISTER_GENERIC)
            self._pending_fault = None
        if drained:  # with frames still queued, a heartbeat may be among them
            self._watch_consumer(self._received_s())
        self._ramp(dt)
        self._network.service(now_s)
        self._send_event_pdos(now_s)

    # ---- frames -------------------------------------------------------------------------

    def _on_frame(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            return
        cob = msg.arbitration_id
        try:
            if cob == COB_SYNC:
                self._on_sync()
            elif cob == self._consumer_cob:
                self._consumer_seen_s = self._received_s()
            elif cob in (COB_NMT, self._sdo_rx):
                before = self.nmt_state
                self._network.notify(cob, msg.data, msg.timestamp)
                if self.nmt_state != before:
                    self._on_nmt_change()
            elif self._operational and cob == self._plan()[0]:
                self._on_rpdo(msg.data)
        except struct.error:  # canopen's NMT/SDO decoders on a short frame
            self.rejected += 1

    def _received_s(self) -> float:
        """When the frame being handled came off the bus (and the consumer's time): the
        clock's reading now, not the `now` of a process() called after the step's compute."""
        now = self._now_s if self._clock is None else self._clock()
        return now if self._now_s is None else max(now, self._now_s)

    def _on_rpdo(self, data: bytearray) -> None:
        """Each mapped object in turn, as set_data would: the write handler (which may
        refuse it, and the rest of the frame with it), then the data store. The mapping was
        checked when written (_mapped_size): each object exists, is mappable and is as long
        as its slice, and none is 0x1017 (canopen's NMT slave's write callback)."""
        pdo = self._pdo(Od.RPDO1_COMM)
        if len(data) != pdo.size:
            self.rejected += 1
            return
        offset = 0
        store = self._node.data_store
        try:
            for index, subindex, size in pdo.entries:
                chunk = bytes(data[offset:offset + size])
                if self._od_pdos:
                    self._node.set_data(index, subindex, chunk)
                else:
                    self._written(index, subindex, chunk)
                    store.setdefault(index, {})[subindex] = chunk
                offset += size
        except SdoAbortedError:
            self.rejected += 1

    def _on_sync(self) -> None:
        if not self._operational:
            return
        for comm, pdo in self._plan()[1]:
            count = self._sync_count.get(comm, 0) + 1
            if count >= pdo.transmission:
                count = 0
                self._bus.send(can.Message(arbitration_id=pdo.cob_id, is_extended_id=False,
                                           data=self._payload(pdo)))
            self._sync_count[comm] = count

    def _send_event_pdos(self, now_s: float) -> None:
        """Event-driven TPDOs (type 254/255): on change of the mapped data and on the event
        timer, never twice within the inhibit time (a change waits for it to pass)."""
        if not self._operational:
            return
        for comm, pdo in self._plan()[2]:
            last = self._event_sent.get(comm)
            if last is not None and now_s - last[1] < pdo.inhibit_s:
                continue
            payload = self._payload(pdo)
            timer_due = last is not None and pdo.event_timer_s > 0 \
                and now_s - last[1] >= pdo.event_timer_s
            if last is None or payload != last[0] or timer_due:
                self._bus.send(can.Message(arbitration_id=pdo.cob_id, is_extended_id=False,
                                           data=payload))
                self._event_sent[comm] = (payload, now_s)

    def _payload(self, pdo: _Pdo) -> bytes:
        if self._od_pdos:
            return b"".join(self._node.get_data(index, sub) for index, sub, _ in pdo.entries)
        return pdo.codec.pack(*[value() for value in pdo.values])

    def _on_nmt_change(self) -> None:
        if self.nmt_state == "INITIALISING":  # reset node / communication
            self._node.data_store.clear()
            self._pdos.clear()
            self._cyclic = None
            self.state = State.SWITCH_ON_DISABLED
            self._boot()
        self._sync_count.clear()
        self._event_sent.clear()  # entering operational sends the event TPDOs at once
        self._operational = self.nmt_state == "OPERATIONAL"

    def _boot(self) -> None:
        """Boot-up frame, then pre-operational; canopen's NMT slave starts the heartbeat
        (0x1017) on that transition."""
        self._node.nmt.state = "INITIALISING"
        self._node.nmt.state = "PRE-OPERATIONAL"

    # ---- object dictionary --------------------------------------------------------------

    def _stored(self, index: int, subindex: int, fmt: str) -> int:
        """A stored object's value, as get_data gives it for an object that is not live:
        the data store, else the dictionary's default (cached: defaults never change)."""
        if self._od_pdos:
            return struct.unpack(fmt, self._node.get_data(index, subindex))[0]
        raw = self._node.data_store.get(index, {}).get(subindex)
        if raw is None:
            raw = self._defaults.get((index, subindex))
            if raw is None:
                raw = self._defaults[index, subindex] = self._node.get_data(index, subindex)
        return struct.unpack(fmt, raw)[0]

    def _value(self, index: int, subindex: int) -> Callable[[], int]:
        """What a TPDO maps at index:subindex, as an int: live, or stored."""
        live = self._live.get(index)
        if live is not None:
            return live
        var = self._node.object_dictionary.get_variable(index, subindex)
        fmt = var.STRUCT_TYPES[var.data_type].format
        return lambda: self._stored(index, subindex, fmt)

    def _codec(self, entries: Iterable[tuple[int, int, int]]) -> struct.Struct:
        """One struct for a PDO's mapped objects, little-endian, in mapping order."""
        dictionary = self._node.object_dictionary
        parts = []
        for index, subindex, _ in entries:
            var = dictionary.get_variable(index, subindex)
            parts.append(var.STRUCT_TYPES[var.data_type].format.lstrip("<"))
        return struct.Struct("<" + "".join(parts))

    def _live_objects(self) -> dict[int, Callable[[], int]]:
        """Objects the drive computes rather than stores, read by SDO and TPDOs alike."""
        return {
            Od.STATUSWORD: lambda: self.statusword,
            Od.VELOCITY_ACTUAL: lambda: self._reported[0],
            Od.POSITION_ACTUAL: lambda: self._reported[1],
            Od.MODES_DISPLAY: lambda: self._stored(Od.MODES, 0, "<b"),
            Od.ERROR_CODE: lambda: self._error_code,
            Od.ERROR_REGISTER: lambda: ERROR_REGISTER_GENERIC if self._error_code else 0,
        }

    def _on_read(self, index: int, subindex: int, od: cod.ODVariable) -> int | None:
        getter = self._live.get(index)
        return getter() if getter is not None else None

    def _on_write(self, index: int, subindex: int, od: cod.ODVariable, data: bytes) -> None:
        self._written(index, subindex, data)

    def _written(self, index: int, subindex: int, data: bytes) -> None:
        """Side effects of a write (SDO or RPDO); raising SdoAbortedError refuses it. The
        two objects of every RPDO first (the conditions are disjoint, so order is free)."""
        if index == Od.CONTROLWORD:
            self._apply_controlword(struct.unpack("<H", data)[0])
        elif index == Od.TARGET_VELOCITY:
            self.target_velocity_counts = struct.unpack("<l", data)[0]
            self.peak_target_counts = max(self.peak_target_counts,
                                          abs(self.target_velocity_counts))
        elif 0x1400 <= index <= 0x1BFF:
            self._check_pdo_write(index, subindex, data)
            self._pdos.clear()
            self._cyclic = None
        elif index == Od.CONSUMER_HEARTBEAT and subindex == 1:
            value = struct.unpack("<L", data)[0]
            producer, time_ms = value >> 16 & 0xFF, value & 0xFFFF
            self._consumer_cob = COB_HEARTBEAT + producer if producer and time_ms else None
            self._consumer_timeout_s = time_ms / 1000.0
            self._consumer_seen_s = None  # armed by the first heartbeat received
        elif index in _OPTION_CODE_MAX:
            if not 0 <= struct.unpack("<h", data)[0] <= _OPTION_CODE_MAX[index]:
                raise SdoAbortedError(SDO_ABORT_VALUE_RANGE)
        elif index == Od.MODES and struct.unpack("<b", data)[0] != cia402.MODE_PROFILE_VELOCITY:
            raise SdoAbortedError(SDO_ABORT_VALUE_RANGE)

    def _check_pdo_write(self, index: int, subindex: int, data: bytes) -> None:
        """CiA 301: PDO parameters change only in pre-operational, mapping only while the
        PDO is disabled and its entry count is 0; mapped objects must exist and fit 8 bytes."""
        if self.nmt_state != "PRE-OPERATIONAL":
            raise SdoAbortedError(SDO_ABORT_DEVICE_STATE)
        if not 0x1600 <= index <= 0x17FF and not 0x1A00 <= index <= 0x1BFF:
            return
        comm = index - PDO_MAPPING_OFFSET
        if not self._stored(comm, 1, "<L") & COB_ID_INVALID:
            raise SdoAbortedError(SDO_ABORT_DEVICE_STATE)
        value = struct.unpack("<L" if subindex else "<B", data)[0]
        if subindex:
            if self._stored(index, 0, "<B"):
                raise SdoAbortedError(SDO_ABORT_DEVICE_STATE)
            self._mapped_size(value)
        elif sum(self._mapped_size(self._stored(index, s, "<L"))
                 for s in range(1, value + 1)) > 8:
            raise SdoAbortedError(SDO_ABORT_PDO_TOO_LONG)

    def _mapped_size(self, entry: int) -> int:
        """Bytes of a mapping entry's object; aborts if it does not exist or is not mappable."""
        index, subindex, bits = entry >> 16, entry >> 8 & 0xFF, entry & 0xFF
        try:
            var = self._node.object_dictionary.get_variable(index, subindex)
        except KeyError:
            var = None
        if var is None or not var.pdo_mappable or len(var) != bits:
            raise SdoAbortedError(SDO_ABORT_CANNOT_MAP)
        return bits // 8

    def _plan(self) -> tuple[int | None, tuple[tuple[int, _Pdo], ...],
                             tuple[tuple[int, _Pdo], ...]]:
        """What the cyclic path needs of the PDOs, cached with them until a PDO write or a
        reset: RPDO1's COB-ID, the enabled SYNC TPDOs and the enabled event TPDOs."""
        plan = self._cyclic
        if plan is None:
            tpdos = [(comm, self._pdo(comm)) for comm in _TPDO_COMM]
            plan = self._cyclic = (
                self._pdo(Od.RPDO1_COMM).cob_id,
                tuple((c, p) for c, p in tpdos
                      if p.cob_id is not None and 1 <= p.transmission <= 240),
                tuple((c, p) for c, p in tpdos if p.cob_id is not None and p.transmission >= 254))
        return plan

    def _pdo(self, comm: int) -> _Pdo:
        """The PDO at `comm` (0x14xx / 0x18xx) as currently configured, cached until a write."""
        pdo = self._pdos.get(comm)
        if pdo is None:
            stored_cob = self._stored(comm, 1, "<L")
            mapping = comm + PDO_MAPPING_OFFSET
            entries = []
            for sub in range(1, self._stored(mapping, 0, "<B") + 1):
                entry = self._stored(mapping, sub, "<L")
                entries.append((entry >> 16, entry >> 8 & 0xFF, (entry & 0xFF) // 8))
            pdo = _Pdo(cob_id=None if stored_cob & COB_ID_INVALID else stored_cob & 0x7FF,
                       transmission=self._stored(comm, 2, "<B"),
                       inhibit_s=self._stored(comm, 3, "<H") / 10_000.0,
                       event_timer_s=self._stored(comm, 5, "<H") / 1000.0,
                       entries=tuple(entries), size=sum(e[2] for e in entries),
                       codec=self._codec(entries),
                       values=tuple(self._value(index, sub) for index, sub, _ in entries))
            self._pdos[comm] = pdo
        return pdo

    # ---- drive behaviour ----------------------------------------------------------------

    def _apply_controlword(self, controlword: int) -> None:
        previous, self._controlword = self._controlword, controlword
        new = next_state(self.state, controlword, previous, may_enable=not self.refuse_enable)
        if self.state is State.FAULT and new is not State.FAULT:
            self._error_code = 0
            self._node.emcy.reset()
        if self.state is State.OPERATION_ENABLED and new is State.SWITCHED_ON:
            option = self._stored(0x605C, 0, "<h")
            self._slowing_down = option == DISABLE_OPERATION_SLOW_DOWN
        elif new is not State.SWITCHED_ON:
            self._slowing_down = False
        self.state = new

    def _enter_fault(self, code: int, register: int) -> None:
        """Fault reaction per 0x605E; with 0 (coast) the drive is in fault at once."""
        self._error_code = code
        self._slowing_down = False
        coast = self._stored(0x605E, 0, "<h") == FAULT_REACTION_COAST
        self.state = State.FAULT if coast else State.FAULT_REACTION_ACTIVE
        self._node.emcy.send(code, register)

    def _watch_consumer(self, now_s: float) -> None:
        """Consumer heartbeat (0x1016): act per 0x6007 once the daemon has been silent too
        long; monitoring re-arms at the next heartbeat received."""
        seen = self._consumer_seen_s
        if seen is None or now_s - seen <= self._consumer_timeout_s:
            return
        self._consumer_seen_s = None
        self.heartbeat_timeouts += 1
        self._node.emcy.send(EMCY_HEARTBEAT_LOST,
                             ERROR_REGISTER_GENERIC | ERROR_REGISTER_COMMUNICATION)
        option = self._stored(Od.ABORT_CONNECTION, 0, "<h")
        if option == 1:
            self._enter_fault(EMCY_HEARTBEAT_LOST, ERROR_REGISTER_COMMUNICATION)
        elif option in (2, 3):
            # As if commanded, but not remembered as the last controlword: the daemon's
            # unchanged 0x0F must not count as a new enable command afterwards.
            command = cia402.CW_DISABLE_VOLTAGE if option == 2 else cia402.CW_QUICK_STOP
            self.state = next_state(self.state, command, self._controlword, may_enable=False)

    def _ramp(self, dt: float) -> None:
        """Profile velocity: the demand follows the target on 0x6083/0x6084, brakes to 0 on
        0x6085 in quick stop, on the ramp 0x605E names in fault reaction, on 0x6084 in a
        disable-operation slow-down, and is 0 with the power stage off."""
        state = self.state
        if state is State.OPERATION_ENABLED:
            goal = float(self.target_velocity_counts)
            speeding_up = abs(goal) > abs(self._demand_counts) and goal * self._demand_counts >= 0
            rate = self._stored(Od.PROFILE_ACCEL if speeding_up else Od.PROFILE_DECEL, 0, "<L")
        elif state is State.QUICK_STOP_ACTIVE:
            goal, rate = 0.0, self._stored(Od.QUICK_STOP_DECEL, 0, "<L")
        elif state is State.FAULT_REACTION_ACTIVE:
            slow = self._stored(Od.FAULT_REACTION_OPTION, 0, "<h") == FAULT_REACTION_SLOW_DOWN
            goal, rate = 0.0, self._stored(Od.PROFILE_DECEL if slow else Od.QUICK_STOP_DECEL, 0,
                                           "<L")
        elif self._slowing_down and state is State.SWITCHED_ON:
            goal, rate = 0.0, self._stored(Od.PROFILE_DECEL, 0, "<L")
        else:
            self._demand_counts = 0.0
            return
        step = rate * dt
        error = goal - self._demand_counts
        self._demand_counts = goal if abs(error) <= step else \
            self._demand_counts + math.copysign(step, error)
        if self._demand_counts == 0.0:
            self._slowing_down = False
            if state is State.FAULT_REACTION_ACTIVE:
                self.state = State.FAULT


class EmulatorPump:
    """Calls process() on emulators from a thread, for while the daemon blocks (bring-up).

    The only thread in the emulator; stop it to go back to lockstep.
    """

    def __init__(self, emulators: Iterable[DriveEmulator], clock: Callable[[], float],
                 period_s: float = 0.0005) -> None:
        self._emulators = tuple(emulators)
        self._clock = clock
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="drive-emulators", daemon=True)

    def __enter__(self) -> EmulatorPump:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set():
            for emulator in self._emulators:
                emulator.process(self._clock())
            time.sleep(self._period_s)
