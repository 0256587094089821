"""The two track drives as CANopen CiA 402 nodes in profile velocity mode.

Split by rate. The cyclic frames (RPDO1 out, SYNC out, TPDO1/TPDO2 in) are raw python-can
messages through precompiled structs: one reused Message per drive, no canopen PDO objects.
The canopen library does what is rare and stateful: NMT commands, SDO configuration, and
consuming EMCY and the drives' heartbeats (its RemoteNode callbacks, fed through
Network.notify).

Threads: bring_up() blocks in canopen's SDO client, which waits for a response another
thread must deliver, so bring_up runs a python-can Notifier for its own duration and stops
it before returning. After that nothing runs behind the loop's back: poll() reads the bus
itself, and every callback runs inside poll().
"""

from __future__ import annotations

import contextlib
import logging
import math
import struct
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import can
import canopen
from canopen.nmt import NMT_STATES
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from drivers.canopen import cia402
from drivers.canopen.cia402 import State, Verdict
from drivers.canopen.protocol import (
    ABORT_QUICK_STOP,
    CIA402_PROFILE,
    COB_EMCY,
    COB_HEARTBEAT,
    COB_ID_INVALID,
    COB_RPDO1,
    COB_SDO_TX,
    COB_SYNC,
    COB_TPDO1,
    COB_TPDO2,
    NMT_PRE_OPERATIONAL,
    NMT_START,
    NMT_STATE_OPERATIONAL,
    NODE_ID_MASK,
    TRANSMISSION_EVENT,
    TRANSMISSION_SYNC_EVERY,
    Od,
    cob_id,
)
from drivers.ports.drives import (
    BusHealth,
    DriveConfigError,
    DriveEnableError,
    DriveHealth,
    DriveStatus,
    TrackDrives,
    TrackDrivesStatus,
)
from drivers.ports.samples import CrawlerSetpoint, TrackSample

_WALK_RESEND_S = 0.01  # resend the walk's controlword if no state change came back
log = logging.getLogger("crawlerd.drives")
# canopen's refusals of an answer that is not to the request sent (drivers: _sdo)
STALE_ANSWER = ("Unexpected response", "Node returned a value for")
STALE_RETRIES = 3
_NOT_AT_REST = frozenset({State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE,
                          State.FAULT_REACTION_ACTIVE, State.UNKNOWN})
"""A drive in these may still move (UNKNOWN: no statusword yet): release() keeps watching."""
_NOTIFIER_TIMEOUT_S = 0.005  # how long stopping bring_up's notifier may take
# The shortest time a TPDO1 position step is judged over (_Drive._travel): 10 ms at the
# feedback plausibility speed (5 m/s) is 5 cm of belt.
JUMP_WINDOW_S = 0.01


@dataclass(frozen=True, slots=True)
class HeartbeatSettings:
    """Daemon ↔ drive liveness (CiA 301 heartbeat), in seconds.

    The daemon produces its heartbeat every `producer_period_s`; each drive's consumer
    (0x1016) quick-stops it when none arrived for `consumer_timeout_s`. The drives produce
    theirs every `drive_period_s` (0x1017). No defaults: the daemon's config defines them
    (`drives.heartbeat`); the checks are what the objects can hold.
    """

    daemon_node_id: int
    producer_period_s: float
    consumer_timeout_s: float
    drive_period_s: float

    def __post_init__(self) -> None:
        if not 1 <= self.daemon_node_id <= 127:
            raise ValueError("daemon_node_id must be 1..127")
        if not 0 < self.producer_period_s < self.consumer_timeout_s <= 65.535:
            raise ValueError("need 0 < producer_period_s < consumer_timeout_s <= 65.535 s")
        if not 0.001 <= self.drive_period_s <= 65.535:
            raise ValueError("drive_period_s must be 1 ms .. 65.535 s")


@dataclass(frozen=True, slots=True)
class ProfileRamps:
    """Drive-side profile ramps (0x6083/0x6084/0x6085), m/s² at the belt; no defaults: the
    daemon's config defines them (`drives.ramps`)."""

    accel_mps2: float
    decel_mps2: float
    quick_stop_decel_mps2: float

    def __post_init__(self) -> None:
        for value in (self.accel_mps2, self.decel_mps2, self.quick_stop_decel_mps2):
            if not (math.isfinite(value) and value > 0):
                raise ValueError("ramps must be finite and > 0")


DUE_SLACK_S = 1e-6  # a tick that misses a due time only by float rounding is on time


def is_due(now_s: float, due_s: float) -> bool:
    return now_s + DUE_SLACK_S >= due_s


def next_due(due_s: float, period_s: float, now_s: float) -> float:
    """Next time of a periodic frame just sent at `now_s` (due at `due_s`): on the grid of
    the period, without drift, but restarting from now after a stall instead of bursting."""
    following = due_s + period_s
    return following if not is_due(now_s, following) else now_s + period_s


def _u8(v: int) -> bytes:
    return struct.pack("<B", v)


def _i8(v: int) -> bytes:
    return struct.pack("<b", v)


def _u16(v: int) -> bytes:
    return struct.pack("<H", v)


def _i16(v: int) -> bytes:
    return struct.pack("<h", v)


def _u32(v: int) -> bytes:
    return struct.pack("<L", v)


def _i32(v: int) -> bytes:
    return struct.pack("<l", v)


def _pdo_writes(comm: int, mapping: int, cob: int, transmission: int,
                entries: tuple[int, ...], *, inhibit_s: float | None = None,
                event_timer_s: float | None = None) -> list[tuple[int, int, bytes]]:
    """CiA 301 PDO (re)mapping order: disable, set type and timing, clear map, map, count,
    enable. Inhibit time is in 100 µs units, event timer in ms."""
    writes = [(comm, 1, _u32(COB_ID_INVALID | cob)), (comm, 2, _u8(transmission))]
    if inhibit_s is not None:
        writes.append((comm, 3, _u16(round(inhibit_s * 10_000))))
    if event_timer_s is not None:
        writes.append((comm, 5, _u16(round(event_timer_s * 1000))))
    writes.append((mapping, 0, _u8(0)))
    writes += [(mapping, sub, _u32(entry)) for sub, entry in enumerate(entries, start=1)]
    writes += [(mapping, 0, _u8(len(entries))), (comm, 1, _u32(cob))]
    return writes


def configuration_writes(node_id: int, units: cia402.DriveUnits, ramps: ProfileRamps,
                         heartbeat: HeartbeatSettings, status_period_s: float,
                         status_inhibit_s: float) -> list[tuple[int, int, bytes]]:
    """The SDO downloads of bring-up (reference/protocols.md), in order, while pre-operational.

    Starts with disable voltage and a zero target so a drive left enabled by an earlier run
    stops before it is reconfigured. TPDO2 (statusword) goes on change, at least every
    status_period_s, at most every status_inhibit_s: "target reached" (b10) toggles with
    every new setpoint, and without an inhibit time TPDO2 could run at the loop rate.
    """
    consumer = heartbeat.daemon_node_id << 16 | round(heartbeat.consumer_timeout_s * 1000)
    return [
        (Od.CONTROLWORD, 0, _u16(cia402.CW_DISABLE_VOLTAGE)),
        (Od.TARGET_VELOCITY, 0, _i32(0)),
        (Od.MODES, 0, _i8(cia402.MODE_PROFILE_VELOCITY)),
        (Od.PROFILE_ACCEL, 0, _u32(cia402.accel_to_counts(ramps.accel_mps2, units))),
        (Od.PROFILE_DECEL, 0, _u32(cia402.accel_to_counts(ramps.decel_mps2, units))),
        (Od.QUICK_STOP_DECEL, 0, _u32(cia402.accel_to_counts(ramps.quick_stop_decel_mps2, units))),
        *_pdo_writes(Od.RPDO1_COMM, Od.RPDO1_MAPPING, cob_id(COB_RPDO1, node_id),
                     TRANSMISSION_EVENT, cia402.RPDO1_MAPPING),
        *_pdo_writes(Od.TPDO1_COMM, Od.TPDO1_MAPPING, cob_id(COB_TPDO1, node_id),
                     TRANSMISSION_SYNC_EVERY, cia402.TPDO1_MAPPING),
        *_pdo_writes(Od.TPDO2_COMM, Od.TPDO2_MAPPING, cob_id(COB_TPDO2, node_id),
                     TRANSMISSION_EVENT, cia402.TPDO2_MAPPING, inhibit_s=status_inhibit_s,
                     event_timer_s=status_period_s),
        (Od.CONSUMER_HEARTBEAT, 1, _u32(consumer)),
        (Od.PRODUCER_HEARTBEAT, 0, _u16(round(heartbeat.drive_period_s * 1000))),
        (Od.ABORT_CONNECTION, 0, _i16(ABORT_QUICK_STOP)),
    ]


class _BusCounters:
    """Sends that python-can refused and error frames seen, shared by both drives and the
    pair's own frames. A refused send is counted and dropped, never raised into the loop:
    the next cycle sends a fresh setpoint anyway, which is the retry, and when the bus stays
    away the drives' heartbeat consumers stop them."""

    __slots__ = ("clock", "error_frames", "last_error_s", "last_ok_s", "send_errors")

    def __init__(self, clock: Callable[[], float]) -> None:
        self.clock = clock
        self.error_frames = self.send_errors = 0
        self.last_error_s: float | None = None
        self.last_ok_s: float | None = None

    def send(self, bus: can.BusABC, msg: can.Message) -> bool:
        try:
            bus.send(msg)
        except (can.CanError, OSError):
            self.send_errors += 1
            self.last_error_s = self.clock()
            return False
        self.last_ok_s = self.clock()
        return True


class _Drive:
    """One drive's cyclic state: its reused RPDO1 frame, last feedback, counters."""

    __slots__ = (
        "bus", "bus_counters", "clamped", "clock", "controlword", "emcy_code", "emcy_count",
        "fresh", "last_feedback_s",
        "last_heartbeat_s", "limit_mps", "node", "node_id", "position_counts", "position_jumps",
        "raw_position",
        "rejected", "rpdo", "rx", "speed_mps", "state", "state_changed", "statusword", "tx",
        "units",
    )

    def __init__(self, bus: can.BusABC, node: canopen.RemoteNode, units: cia402.DriveUnits,
                 clock: Callable[[], float], state_changed: threading.Event,
                 bus_counters: _BusCounters) -> None:
        self.bus = bus
        self.bus_counters = bus_counters
        self.node = node
        self.node_id = node.id
        self.units = units
        self.clock = clock
        self.state_changed = state_changed
        self.limit_mps = units.max_speed_mps
        self.rpdo = can.Message(arbitration_id=cob_id(COB_RPDO1, node.id), is_extended_id=False,
                                data=bytearray(cia402.RPDO1.size))
        self.controlword = cia402.CW_DISABLE_VOLTAGE  # gate: targets stay 0 until enabled
        self.statusword: int | None = None
        self.state = State.UNKNOWN
        self.speed_mps = 0.0
        self.position_counts = 0.0
        self.raw_position: int | None = None
        self.position_jumps = 0
        self.fresh = False
        self.emcy_code: int | None = None
        self.emcy_count = 0
        self.last_feedback_s: float | None = None
        self.last_heartbeat_s: float | None = None
        self.rx = self.tx = self.rejected = self.clamped = 0
        node.emcy.add_callback(self.on_emcy)

    def command(self, speed_mps: float) -> None:
        """Send RPDO1: limited setpoint, zero unless enabled and reported enabled. A setpoint
        inside the limit (every cycle's, the limiter saw to it) skips limit_speed's verdict,
        which would keep it as it is."""
        speed = speed_mps
        limit = self.limit_mps
        if not -limit <= speed <= limit:  # also NaN
            speed, verdict = cia402.limit_speed(speed_mps, limit)
            if verdict is Verdict.CLAMPED:
                self.clamped += 1
            elif verdict is Verdict.REJECTED:
                self.rejected += 1
        controlword = self.controlword
        if controlword != cia402.CW_ENABLE_OPERATION or self.state is not State.OPERATION_ENABLED:
            speed = 0.0
        self._send(controlword, cia402.speed_to_counts(speed, self.units))

    def write_controlword(self, controlword: int) -> None:
        """Send RPDO1 with `controlword` and a zero target."""
        self._send(controlword, 0)

    def _send(self, controlword: int, target_counts: int) -> None:
        cia402.RPDO1.pack_into(self.rpdo.data, 0, controlword, target_counts)
        if self.bus_counters.send(self.bus, self.rpdo):
            self.tx += 1

    def on_tpdo1(self, msg: can.Message) -> None:
        decoded = cia402.decode_tpdo1(msg.data, self.units.feedback_limit_counts)
        if decoded is None:
            self.rejected += 1
            return
        velocity, raw = decoded
        now = self.clock()
        if self.raw_position is None:
            self.position_counts = raw
        else:
            self.position_counts += self._travel(cia402.delta_i32(raw, self.raw_position),
                                                 velocity, now)
        self.raw_position = raw
        self.speed_mps = cia402.counts_to_m(velocity, self.units)
        self.fresh = True
        self.last_feedback_s = now
        self.rx += 1

    def _travel(self, step: int, velocity: int, now: float) -> float:
        """The belt travel since the last TPDO1, in counts. A step no belt could make in the
        time (|step| beyond the feedback plausibility speed over that time, at least over
        JUMP_WINDOW_S so that frames received back to back are not judged on their spacing)
        is the drive's counter starting again (a power-cycled drive, a replaced encoder):
        the odometry re-anchors on the new counter, and the travel in between is taken from
        the reported speed, so the position the daemon sees does not jump."""
        dt = now - self.last_feedback_s if self.last_feedback_s is not None else 0.0
        if abs(step) <= self.units.feedback_limit_counts * max(dt, JUMP_WINDOW_S):
            return step
        self.position_jumps += 1
        return velocity * dt

    def on_tpdo2(self, msg: can.Message) -> None:
        """Statusword. A drive that leaves operation enabled by itself (fault, its heartbeat
        consumer) gets quick stop from then on: some drives would take the streamed 0x0F as
        a new enable command and drive off again. bring_up clears the latch."""
        statusword = cia402.decode_tpdo2(msg.data)
        if statusword is None:
            self.rejected += 1
            return
        self.rx += 1
        self.statusword = statusword
        state = cia402.decode_statusword(statusword)
        if state is not self.state:
            if (self.state is State.OPERATION_ENABLED
                    and self.controlword == cia402.CW_ENABLE_OPERATION):
                self.controlword = cia402.CW_QUICK_STOP
            self.state = state
            self.state_changed.set()

    def on_heartbeat(self) -> None:
        self.last_heartbeat_s = self.clock()

    def on_emcy(self, entry: canopen.emcy.EmcyError) -> None:
        """canopen's EmcyConsumer keeps every EMCY in `log` forever, and every one since the
        last error reset in `active` (a heartbeat-lost EMCY never gets one): keep only the
        last few of each (a drive repeating its EMCY, or garbage on its COB-ID, grew them
        without bound)."""
        self.emcy_code = entry.code
        if entry.code != 0:  # 0x0000 is "error reset", not an emergency
            self.emcy_count += 1
        del self.node.emcy.log[:-16]
        del self.node.emcy.active[:-16]

    def health(self) -> DriveHealth:
        sw = self.statusword
        return DriveHealth(self.state is State.OPERATION_ENABLED,
                           sw is not None and bool(sw & cia402.STATUSWORD_FAULT),
                           self.emcy_count, self.emcy_code, self.last_feedback_s,
                           self.last_heartbeat_s, self.raw_position)

    def status(self) -> DriveStatus:
        fault = self.statusword is not None and bool(self.statusword & cia402.STATUSWORD_FAULT)
        return DriveStatus(
            node_id=self.node_id,
            state=str(self.state),
            fault=fault,
            last_emcy_code=self.emcy_code,
            active_emcy_codes=tuple(e.code for e in self.node.emcy.active),
            link_state=self.node.nmt.state if self.last_heartbeat_s is not None else "unknown",
            frames_rx=self.rx,
            frames_tx=self.tx,
            rejected=self.rejected,
            clamped=self.clamped,
            position_jumps=self.position_jumps,
            last_feedback_s=self.last_feedback_s,
            last_heartbeat_s=self.last_heartbeat_s,
        )


# Frames that go to canopen, with the DLC canopen's decoders assume (they raise otherwise).
_CANOPEN_DLC = {COB_EMCY: 8, COB_HEARTBEAT: 1, COB_SDO_TX: 8}


class CanopenTrackDrives(TrackDrives):
    """Left and right CiA 402 drives in profile velocity mode on one python-can bus.

    `clock` is the process's injected monotonic clock: it stamps samples (t_s is the clock
    at the SYNC the drives sampled on) and status times. bring_up's own waits use real time.
    """

    def __init__(self, bus: can.BusABC, left_node_id: int, right_node_id: int,
                 left_units: cia402.DriveUnits, right_units: cia402.DriveUnits,
                 clock: Callable[[], float], *,
                 heartbeat: HeartbeatSettings,
                 ramps: ProfileRamps,
                 step_timeout_s: float,
                 sdo_timeout_s: float,
                 status_period_s: float = 0.1,
                 status_inhibit_s: float = 0.01,
                 max_frames_per_poll: int = 64) -> None:
        ids = {left_node_id, right_node_id}
        self._hb = heartbeat
        if len(ids) != 2 or not ids <= set(range(1, 128)) or self._hb.daemon_node_id in ids:
            raise ValueError("node ids must be distinct, 1..127, and not the daemon's")
        self._bus = bus
        self._clock = clock
        self._ramps = ramps
        if not 0 <= status_inhibit_s < status_period_s <= 65.535:
            raise ValueError("need 0 <= status_inhibit_s < status_period_s <= 65.535 s")
        self._status_period_s = status_period_s
        self._status_inhibit_s = status_inhibit_s
        self._step_timeout_s = step_timeout_s
        self._max_frames = max_frames_per_poll
        self._network = canopen.Network(bus)  # never connect(): no notifier thread of its own
        self._state_changed = threading.Event()
        self._counters = _BusCounters(clock)
        self._left = self._make_drive(left_node_id, left_units, sdo_timeout_s)
        self._right = self._make_drive(right_node_id, right_units, sdo_timeout_s)
        self._drives = (self._left, self._right)
        self._routes = self._build_routes()
        self._sync_msg = can.Message(arbitration_id=COB_SYNC, is_extended_id=False, data=b"")
        self._heartbeat_msg = can.Message(
            arbitration_id=cob_id(COB_HEARTBEAT, self._hb.daemon_node_id), is_extended_id=False,
            data=bytes([NMT_STATE_OPERATIONAL]))
        self._sync_t: float | None = None
        self._next_heartbeat_s = -math.inf
        self._sdo_open = False  # SDO responses expected only while bring_up runs

    def _make_drive(self, node_id: int, units: cia402.DriveUnits, sdo_timeout_s: float
                    ) -> _Drive:
        node = canopen.RemoteNode(node_id, canopen.ObjectDictionary())
        node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
        self._network.add_node(node)
        return _Drive(self._bus, node, units, self._clock, self._state_changed, self._counters)

    def _build_routes(self) -> dict[int, Callable[[can.Message], None]]:
        routes: dict[int, Callable[[can.Message], None]] = {}
        for drive in self._drives:
            nid = drive.node_id
            routes[cob_id(COB_TPDO1, nid)] = drive.on_tpdo1
            routes[cob_id(COB_TPDO2, nid)] = drive.on_tpdo2
            for base in _CANOPEN_DLC:
                routes[cob_id(base, nid)] = self._canopen_route(drive, base)
        return routes

    def _canopen_route(self, drive: _Drive, base: int) -> Callable[[can.Message], None]:
        dlc = _CANOPEN_DLC[base]

        def route(msg: can.Message) -> None:
            # Outside bring-up no SDO is pending, and canopen would queue the frame forever.
            # A heartbeat state canopen does not know (bit 7 is the toggle bit) became its
            # node's NMT state, and the next NMT command of bring_up raised KeyError.
            if len(msg.data) != dlc or (base == COB_SDO_TX and not self._sdo_open) or (
                    base == COB_HEARTBEAT and msg.data[0] & 0x7F not in NMT_STATES):
                drive.rejected += 1
                return
            try:
                self._network.notify(msg.arbitration_id, msg.data, msg.timestamp)
            except Exception:  # a canopen decoder choked on it: count, never raise
                drive.rejected += 1
                return
            drive.rx += 1
            if base == COB_HEARTBEAT:
                drive.on_heartbeat()

        return route

    def _on_message(self, msg: can.Message) -> None:
        """Route one received frame; foreign frames are ignored, malformed ours counted."""
        if msg.is_error_frame:
            self._counters.error_frames += 1
            return
        route = self._routes.get(msg.arbitration_id)
        if route is None or msg.is_extended_id:
            return
        if msg.is_remote_frame:
            self._owner(msg.arbitration_id).rejected += 1
            return
        route(msg)

    def _owner(self, cob: int) -> _Drive:
        return self._left if cob & NODE_ID_MASK == self._left.node_id else self._right

    # ---- the loop's calls ---------------------------------------------------------------

    def poll(self) -> TrackSample | None:
        recv = self._bus.recv
        for _ in range(self._max_frames):
            msg = recv(0.0)
            if msg is None:
                break
            self._on_message(msg)
        left, right = self._left, self._right
        if not (left.fresh and right.fresh):
            return None
        left.fresh = right.fresh = False
        t_s = self._sync_t if self._sync_t is not None else self._clock()
        return TrackSample(
            t_s=t_s,
            left_speed_mps=left.speed_mps,
            right_speed_mps=right.speed_mps,
            left_position_m=cia402.counts_to_m(left.position_counts, left.units),
            right_position_m=cia402.counts_to_m(right.position_counts, right.units),
        )

    def send(self, setpoint: CrawlerSetpoint) -> None:
        self._left.command(setpoint.left_mps)
        self._right.command(setpoint.right_mps)

    def sync(self) -> None:
        self._sync_t = self._clock()
        self._counters.send(self._bus, self._sync_msg)

    def heartbeat(self, now_s: float) -> None:
        if is_due(now_s, self._next_heartbeat_s):
            self._counters.send(self._bus, self._heartbeat_msg)
            self._next_heartbeat_s = next_due(self._next_heartbeat_s,
                                              self._hb.producer_period_s, now_s)

    def quick_stop(self) -> None:
        self._hold(cia402.CW_QUICK_STOP)

    def disable(self) -> None:
        self._hold(cia402.CW_DISABLE_VOLTAGE)

    def _hold(self, controlword: int) -> None:
        for drive in self._drives:
            drive.controlword = controlword
            drive.write_controlword(controlword)

    def status(self) -> TrackDrivesStatus:
        return TrackDrivesStatus(left=self._left.status(), right=self._right.status())

    def health(self) -> tuple[DriveHealth, DriveHealth, BusHealth]:
        c = self._counters
        return (self._left.health(), self._right.health(),
                BusHealth(c.error_frames, c.send_errors, c.last_error_s, c.last_ok_s))

    def recover_step(self) -> bool:
        """The bring-up walk without blocking: each call picks the controlword that moves
        each drive one step towards operation enabled (fault reset on a rising edge of bit
        7 first); send() carries it, with a zero target until the drive reports enabled."""
        ready = True
        for drive in self._drives:
            if drive.state is State.OPERATION_ENABLED and \
                    drive.controlword == cia402.CW_ENABLE_OPERATION:
                continue
            ready = False
            step = cia402.next_enable_command(drive.state, drive.controlword)
            drive.controlword = cia402.CW_ENABLE_OPERATION if step is None else step
        return ready

    # ---- bring-up (blocking) ------------------------------------------------------------

    def bring_up(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        for drive in self._drives:
            drive.controlword = cia402.CW_DISABLE_VOLTAGE
        with self._blocking():
            try:
                for drive in self._drives:
                    self._configure(drive, deadline)
                for drive in self._drives:
                    drive.node.nmt.send_command(NMT_START)
                self._walk(deadline)
            except BaseException:
                self.disable()
                raise
        for drive in self._drives:
            drive.controlword = cia402.CW_ENABLE_OPERATION

    @contextlib.contextmanager
    def _blocking(self) -> Iterator[None]:
        """While this thread blocks on SDO (bring-up, release): frames received by a
        Notifier, and the daemon's heartbeat produced by python-can's cyclic sender (a drive
        whose consumer is armed would stop on its own); heartbeat(now) takes over after."""
        self._sdo_open = True
        notifier = can.Notifier(self._bus, [self._on_message], timeout=_NOTIFIER_TIMEOUT_S)
        beat = self._bus.send_periodic(self._heartbeat_msg, self._hb.producer_period_s)
        try:
            yield
        finally:
            beat.stop()
            notifier.stop(timeout=10 * _NOTIFIER_TIMEOUT_S)
            self._sdo_open = False

    def release(self, timeout_s: float) -> list[str]:
        """Disarm each drive's consumer heartbeat (0x1016:1 = 0) once its statusword shows it
        at rest (not in operation enabled, quick stop or fault reaction): armed, every clean
        exit left both drives with a heartbeat-lost EMCY (and a fault, where 0x6007 asks for
        one). A drive not at rest by `timeout_s`, or that refuses the write, keeps its
        consumer and stops on its own."""
        deadline = time.monotonic() + timeout_s
        kept: list[str] = []
        with self._blocking():
            for drive in self._drives:
                while drive.state in _NOT_AT_REST and time.monotonic() < deadline:
                    self._state_changed.wait(0.002)
                    self._state_changed.clear()
                problem = self._disarm(drive)
                if problem is not None:
                    kept.append(f"drive node {drive.node_id} ({drive.state}): {problem}")
        return kept

    def _disarm(self, drive: _Drive) -> str | None:
        if drive.state in _NOT_AT_REST:
            return "not at rest, consumer heartbeat left armed"
        try:
            drive.node.sdo.download(Od.CONSUMER_HEARTBEAT, 1, _u32(0))
        except (SdoAbortedError, SdoCommunicationError) as exc:
            return f"write 0x1016:1 refused ({exc}), consumer heartbeat left armed"
        return None

    def _configure(self, drive: _Drive, deadline: float) -> None:
        """NMT pre-operational, check it is a 402 drive, then the SDO downloads."""
        device_type = self._first_answer(drive, deadline)
        if device_type & 0xFFFF != CIA402_PROFILE:
            raise DriveConfigError(drive.node_id, str(drive.state),
                                   f"device type 0x{device_type:08X} is not a CiA 402 drive")
        writes = configuration_writes(drive.node_id, drive.units, self._ramps, self._hb,
                                      self._status_period_s, self._status_inhibit_s)
        for index, subindex, data in writes:
            self._sdo(drive, deadline, f"write 0x{index:04X}:{subindex}",
                      drive.node.sdo.download, index, subindex, data)
        mode = self._upload(drive, Od.MODES_DISPLAY, 0, "<b", deadline)
        if mode != cia402.MODE_PROFILE_VELOCITY:
            raise DriveConfigError(drive.node_id, str(drive.state),
                                   f"mode display 0x6061 = {mode}, wanted profile velocity")

    def _first_answer(self, drive: _Drive, deadline: float) -> int:
        """NMT pre-operational and the device type (0x1000), repeated until the drive answers
        or the bring-up deadline passes: a daemon started with the vehicle may be up before
        its drives have booted."""
        told = False
        while True:
            drive.node.nmt.send_command(NMT_PRE_OPERATIONAL)
            try:
                return self._upload(drive, Od.DEVICE_TYPE, 0, "<L", deadline)
            except DriveConfigError as exc:
                retry_ends = time.monotonic() + drive.node.sdo.RESPONSE_TIMEOUT
                if not isinstance(exc.__cause__, SdoCommunicationError) or retry_ends > deadline:
                    raise
                if not told:
                    told = True
                    log.info("drive node %d not answering yet; asking again until the "
                             "bring-up timeout", drive.node_id)

    def _upload(self, drive: _Drive, index: int, subindex: int, fmt: str, deadline: float
                ) -> int:
        data = self._sdo(drive, deadline, f"read 0x{index:04X}:{subindex}",
                         drive.node.sdo.upload, index, subindex)
        try:
            return struct.unpack(fmt, data)[0]
        except struct.error as exc:
            raise DriveConfigError(drive.node_id, str(drive.state),
                                   f"read 0x{index:04X}:{subindex}: {len(data)} bytes") from exc

    def _sdo(self, drive: _Drive, deadline: float, what: str,
             call: Callable[..., bytes | None], *args: object) -> bytes:
        """One SDO transfer. A late answer to an earlier request (one that timed out while the
        drive was booting or starved of CPU) reaches the request after it; canopen refuses
        it by its command or index (the transfer is not taken for another's), and the
        request is asked again, up to STALE_RETRIES times, within the bring-up deadline."""
        attempt = 0
        while True:
            if time.monotonic() > deadline:
                raise DriveConfigError(drive.node_id, str(drive.state),
                                       f"bring-up timed out before {what}")
            try:
                return call(*args) or b""
            except SdoAbortedError as exc:
                raise DriveConfigError(drive.node_id, str(drive.state),
                                       f"{what} refused: {exc}") from exc
            except SdoCommunicationError as exc:
                attempt += 1
                if attempt > STALE_RETRIES or not str(exc).startswith(STALE_ANSWER):
                    raise DriveConfigError(drive.node_id, str(drive.state),
                                           f"{what}: no SDO answer ({exc})") from exc
                log.info("drive node %d: %s: a late answer to an earlier request (%s); "
                         "asking again", drive.node_id, what, exc)

    def _walk(self, deadline: float) -> None:
        """Controlword steps until both drives report operation enabled (TPDO2).

        Each drive must change state within step_timeout_s of the last change; the whole
        walk must end by `deadline`.
        """
        for drive in self._drives:
            drive.statusword = self._upload(drive, Od.STATUSWORD, 0, "<H", deadline)
            drive.state = cia402.decode_statusword(drive.statusword)
        now = time.monotonic()
        seen = {d.node_id: (d.state, now) for d in self._drives}
        sent = {d.node_id: cia402.CW_DISABLE_VOLTAGE for d in self._drives}
        next_send = now
        while True:
            now = time.monotonic()
            pending = [d for d in self._drives if d.state is not State.OPERATION_ENABLED]
            if not pending:
                return
            changed = False
            for drive in pending:
                state, since = seen[drive.node_id]
                if drive.state is not state:
                    seen[drive.node_id] = (drive.state, now)
                    changed = True
                elif now - since > self._step_timeout_s or now > deadline:
                    raise DriveEnableError(
                        drive.node_id, str(drive.state),
                        f"no progress towards operation enabled after controlword "
                        f"0x{sent[drive.node_id]:04X} for {now - since:.2f} s")
            if changed or now >= next_send:
                for drive in pending:
                    # drive.state is the receive thread's: it may have reached operation
                    # enabled since `pending` was taken (then there is no next step)
                    step = cia402.next_enable_command(drive.state, sent[drive.node_id])
                    if step is not None:
                        sent[drive.node_id] = step
                        drive.write_controlword(step)
                next_send = now + _WALK_RESEND_S
            self._state_changed.wait(0.002)
            self._state_changed.clear()
