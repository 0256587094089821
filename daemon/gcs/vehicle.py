"""The vehicle side of a ground-control link, pure: messages in, messages out, clock injected.

`GcsVehicle.handle(msg, snap)` answers one incoming message; `tick(snap)` sends what is due
(HEARTBEAT at 1 Hz, the streams, a paced parameter list, STATUSTEXTs for supervisor
transitions) and runs the GCS failsafe. Replies go to the requester's system and component.
What the ground station asked for (armed, mode, mission, speed, GUIDED target) is state the
loop reads; what the loop did (item reached, mission complete) it reports back with
`reached` and `completed`. The safety supervisor keeps the last word: this core never
commands the drives, and arming is refused while a pre-arm check fails.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from daemon.gcs import telemetry_out as out
from daemon.gcs.commands import AckCache, Command, ack, command_of
from daemon.gcs.guided import GuidedTarget, position_target, reposition
from daemon.gcs.mission_items import Step, steps
from daemon.gcs.mission_transfer import MissionServer
from daemon.gcs.modes import FLOWN, MOVING, RoverMode, heartbeat, requested_mode
from daemon.gcs.params import ParameterServer
from daemon.gcs.prearm import prearm_failures
from daemon.gcs.snapshot import VehicleSnapshot
from daemon.gcs.streams import Streams
from drivers.mavlink.wire import mavlink

R = mavlink  # MAV_RESULT_* and friends
FORCE_MAGIC = 21196  # ARM_DISARM param2: force (honoured for disarm only)
PARAMS_PER_TICK = 10
"""PARAM_VALUEs per tick while a list is sent: a list request costs no cycle more than this."""


@dataclass(frozen=True, slots=True)
class GcsSettings:
    system_id: int = 1
    component_id: int = 1
    failsafe_timeout_s: float = 5.0
    failsafe_action: RoverMode = RoverMode.HOLD
    gcs_system_ids: frozenset[int] = frozenset()
    """Whose HEARTBEATs count for the failsafe (empty: any MAV_TYPE_GCS)."""
    max_speed_mps: float = 1.5
    cruise_speed_mps: float = 0.5
    obeyed: bool = True
    """False with `gcs.autostart: true`, where the loop runs the config's trajectory: the
    commands that would move or stop the vehicle are refused, and HEARTBEAT reports what the
    loop does (armed while the drives follow the config's trajectory, AUTO while tracking).
    True: the loop does what this vehicle was asked (daemon/gcs/pilot.py)."""


CONTROL_COMMANDS = frozenset({
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_DO_SET_MODE,
    mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_CMD_DO_REPOSITION})
NOT_OBEYED = "gcs.autostart: crawlerd runs its config's path"
ENGAGED = frozenset({"tracking", "degraded", "stopping"})
TRACKING = frozenset({"tracking", "degraded"})


@dataclass(frozen=True, slots=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_m: float
    x_m: float
    y_m: float


MISSION_NONE = mavlink.MISSION_STATE_NO_MISSION
MISSION_NOT_STARTED = mavlink.MISSION_STATE_NOT_STARTED
MISSION_ACTIVE = mavlink.MISSION_STATE_ACTIVE
MISSION_COMPLETE = mavlink.MISSION_STATE_COMPLETE


class GcsVehicle:
    def __init__(self, settings: GcsSettings, params: ParameterServer | None = None) -> None:
        self.s = settings
        self.mode = RoverMode.HOLD
        self.armed = False
        self.home: Home | None = None
        self.speed_mps = settings.cruise_speed_mps
        self.guided: GuidedTarget | None = None
        self.mission_seq = 0
        self.mission_state = MISSION_NONE
        self.mission_started = 0  # counts AUTO starts: the loop plans the mission anew
        self.failsafes = 0
        self.outbox: list[Any] = []
        self.acks = AckCache()
        self.streams = Streams()
        self.mission = MissionServer(self.outbox.append, self.say, lambda: self.s.max_speed_mps)
        self.params = params
        self._param_queue: list[str] = []
        self._last_gcs_s: float | None = None
        self._text_id = 0
        self._transitions_sent = 0
        self._mission_version = 0
        self._snap = VehicleSnapshot(0.0)
        self._steps_key: tuple[int, object] | None = None
        self._steps: list[Step] = []
        self._commands: dict[int, Callable[[Command], int]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink.MAV_CMD_DO_SET_MODE: self._do_set_mode,
            mavlink.MAV_CMD_MISSION_START: self._mission_start,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda c: self._set_mode(RoverMode.RTL),
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._get_home,
            mavlink.MAV_CMD_DO_REPOSITION: self._reposition,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._message_interval,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._capabilities,
        }

    # ---- the loop's side ----------------------------------------------------------------

    def steps(self) -> list[Step]:
        """The mission's flown items in the snapshot's local frame (empty before a fix)."""
        frame = self._snap.frame
        if frame is None:
            return []
        key = (self.mission.version, frame)
        if self._steps_key != key:  # 1,000 items take ms to convert: once per mission
            self._steps_key, self._steps = key, steps(self.mission.items, frame)
        return self._steps

    def reached(self, seq: int) -> None:
        """The loop passed or stopped at item `seq`."""
        self.outbox.append(mavlink.MAVLink_mission_item_reached_message(seq))
        self.mission_seq = min(seq + 1, max(len(self.mission.items) - 1, 0))

    def completed(self) -> None:
        """The mission's last item is done: HOLD, as ArduPilot's MIS_DONE_BEHAVE 0."""
        self.mission_state = MISSION_COMPLETE
        self.mode = RoverMode.HOLD
        self.say("Mission complete", mavlink.MAV_SEVERITY_INFO)
        self._stream_one(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)

    # ---- messages in --------------------------------------------------------------------

    def handle(self, msg: Any, snap: VehicleSnapshot) -> list[Any]:
        """Answer one message; returns (and empties) the outbox."""
        self._snap = snap
        if getattr(msg, "target_system", self.s.system_id) not in (0, self.s.system_id):
            return self._flush()  # for another vehicle on a shared link
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self._heartbeat_in(msg, snap.t_s)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(command_of(msg), snap.t_s)
        elif not self.s.obeyed and (kind == "SET_MODE" or kind.startswith("SET_POSITION_")):
            self.say(NOT_OBEYED, mavlink.MAV_SEVERITY_WARNING)
        elif kind == "SET_MODE":
            mode = requested_mode(msg.base_mode, msg.custom_mode)
            if mode is not None:
                self._set_mode(mode)
        elif kind.startswith("MISSION_"):
            self._mission_message(msg, kind, snap.t_s)
        elif kind.startswith("PARAM_") and self.params is not None:
            names = self.params.handle(msg)
            if kind == "PARAM_REQUEST_LIST":
                self._param_queue = names
            else:
                self.outbox.extend(self.params.param_value(n) for n in names)
        elif kind == "REQUEST_DATA_STREAM":
            self.streams.request_data_stream(msg.req_stream_id, msg.req_message_rate,
                                             bool(msg.start_stop))
        elif kind.startswith("SET_POSITION_TARGET_"):
            self._position_target(msg)
        return self._flush()

    def _mission_message(self, msg: Any, kind: str, now_s: float) -> None:
        if kind == "MISSION_SET_CURRENT":
            if 0 < msg.seq < len(self.mission.items):
                self.mission_seq = msg.seq
            self._stream_one(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
            return
        if kind == "MISSION_CLEAR_ALL" and self.mode is RoverMode.AUTO and self.armed:
            self.outbox.append(mavlink.MAVLink_mission_ack_message(
                msg.get_srcSystem(), msg.get_srcComponent(), mavlink.MAV_MISSION_DENIED,
                getattr(msg, "mission_type", 0)))
            self.say("Mission not cleared: the vehicle is in AUTO", mavlink.MAV_SEVERITY_WARNING)
            return
        self.mission.handle(msg, now_s)
        if self.mission.version != self._mission_version:
            self._mission_version = self.mission.version
            self.mission_seq = 1 if len(self.mission.items) > 1 else 0
            self.mission_state = (MISSION_NOT_STARTED if len(self.mission.items) > 1
                                  else MISSION_NONE)

    def _heartbeat_in(self, msg: Any, now_s: float) -> None:
        ids = self.s.gcs_system_ids
        if (msg.get_srcSystem() in ids) if ids else msg.type == mavlink.MAV_TYPE_GCS:
            self._last_gcs_s = now_s

    def _command(self, cmd: Command, now_s: float) -> None:
        result = self.acks.answered(cmd, now_s)
        if result is not None:
            self.outbox.insert(0, ack(cmd, result))
            return
        handler = self._commands.get(cmd.command)
        if not self.s.obeyed and cmd.command in CONTROL_COMMANDS:
            self.outbox.append(ack(cmd, R.MAV_RESULT_DENIED))
            self.say(NOT_OBEYED, mavlink.MAV_SEVERITY_WARNING)
            return
        extra_start = len(self.outbox)
        result = R.MAV_RESULT_UNSUPPORTED if handler is None else handler(cmd)
        self.outbox.insert(extra_start, ack(cmd, result))
        if result == R.MAV_RESULT_ACCEPTED:
            self.acks.remember(cmd, now_s, result)

    # ---- commands: each returns a MAV_RESULT ----------------------------------------------

    def _arm_disarm(self, cmd: Command) -> int:
        arm, force = cmd.params[0], cmd.params[1]
        if arm == 0:
            if self.armed:
                self.armed = False
                self.say("Disarmed", mavlink.MAV_SEVERITY_INFO)
            return R.MAV_RESULT_ACCEPTED
        if arm != 1:
            return R.MAV_RESULT_DENIED
        if self.armed:
            return R.MAV_RESULT_ACCEPTED
        failures = prearm_failures(self._snap)
        if failures:
            for text in failures:
                self.say(text, mavlink.MAV_SEVERITY_CRITICAL)
            if force == FORCE_MAGIC:
                self.say("Arm: force does not skip crawlerd's pre-arm checks",
                         mavlink.MAV_SEVERITY_WARNING)
            return R.MAV_RESULT_FAILED
        self.armed = True
        self._set_home()
        self.say("Armed", mavlink.MAV_SEVERITY_INFO)
        if self.mode in MOVING:
            self._enter(self.mode)
        return R.MAV_RESULT_ACCEPTED

    def _do_set_mode(self, cmd: Command) -> int:
        mode = requested_mode(cmd.params[0], cmd.params[1])
        return R.MAV_RESULT_UNSUPPORTED if mode is None else self._set_mode(mode)

    def _set_mode(self, mode: RoverMode) -> int:
        if mode not in FLOWN:
            self.say(f"Mode {mode.name} is not flown by crawlerd", mavlink.MAV_SEVERITY_WARNING)
            return R.MAV_RESULT_UNSUPPORTED
        if mode is RoverMode.AUTO and len(self.mission.items) < 2:
            self.say("AUTO refused: no mission", mavlink.MAV_SEVERITY_WARNING)
            return R.MAV_RESULT_FAILED
        if mode is RoverMode.RTL and self.home is None and not self._set_home():
            self.say("RTL refused: no home", mavlink.MAV_SEVERITY_WARNING)
            return R.MAV_RESULT_FAILED
        if mode is not self.mode:
            self.mode = mode
            self._enter(mode)
        return R.MAV_RESULT_ACCEPTED

    def _enter(self, mode: RoverMode) -> None:
        if mode is RoverMode.AUTO:
            if self.mission_state == MISSION_COMPLETE or self.mission_seq < 1:
                self.mission_seq = 1
            self.mission_state = MISSION_ACTIVE
            self.mission_started += 1
        elif self.mission_state == MISSION_ACTIVE:
            self.mission_state = mavlink.MISSION_STATE_PAUSED
        if mode is RoverMode.GUIDED:
            self.guided = None  # hold where it is until a target comes
        self._stream_one(mavlink.MAVLINK_MSG_ID_HEARTBEAT)

    def _mission_start(self, cmd: Command) -> int:
        if cmd.params[0] != 0 or cmd.params[1] != 0:
            return R.MAV_RESULT_DENIED  # ArduPilot: a sub-range is not started
        fresh = self.mode is RoverMode.AUTO and self.mission_state == MISSION_ACTIVE \
            and self.mission_seq == 1  # MAVSDK sends it right after DO_SET_MODE AUTO
        was_auto = self.mode is RoverMode.AUTO
        result = self._set_mode(RoverMode.AUTO)
        if result == R.MAV_RESULT_ACCEPTED and not fresh:
            self.mission_seq = 1  # from the first item, whatever ran before
            if was_auto:
                self._enter(RoverMode.AUTO)
        return result

    def _change_speed(self, cmd: Command) -> int:
        speed = cmd.params[1]
        if not (math.isfinite(speed) and 0 < speed <= self.s.max_speed_mps):
            return R.MAV_RESULT_DENIED
        self.speed_mps = speed
        return R.MAV_RESULT_ACCEPTED

    def _get_home(self, cmd: Command) -> int:
        if self.home is None and not self._set_home():
            return R.MAV_RESULT_FAILED
        self._stream_one(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
        return R.MAV_RESULT_ACCEPTED

    def _reposition(self, cmd: Command) -> int:
        frame = self._snap.frame
        if frame is None:
            return R.MAV_RESULT_FAILED
        flags = cmd.params[1]
        change_mode = math.isfinite(flags) and 0 <= flags < 2**31 and bool(
            int(flags) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        if self.mode is not RoverMode.GUIDED:
            if not change_mode:
                return R.MAV_RESULT_DENIED  # ArduPilot: GUIDED first, or the flag asks for it
            self._set_mode(RoverMode.GUIDED)
        target = reposition(frame, cmd.params[4], cmd.params[5], cmd.params[0], cmd.params[3])
        if target is None:
            return R.MAV_RESULT_DENIED
        self.guided = target
        return R.MAV_RESULT_ACCEPTED

    def _position_target(self, msg: Any) -> None:
        if self.mode is not RoverMode.GUIDED:
            return  # ArduPilot ignores position targets outside GUIDED
        target = position_target(msg, self._snap.frame)
        if target is not None:
            self.guided = target

    def _request_message(self, cmd: Command) -> int:
        msg_id = cmd.params[0]
        if not math.isfinite(msg_id):
            return R.MAV_RESULT_DENIED
        msg_id = int(msg_id)
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.outbox.append(out.autopilot_version(self.s.system_id))
            return R.MAV_RESULT_ACCEPTED
        if msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return self._get_home(cmd)
        if not self.streams.knows(msg_id):
            return R.MAV_RESULT_UNSUPPORTED
        return R.MAV_RESULT_ACCEPTED if self._stream_one(msg_id) else R.MAV_RESULT_FAILED

    def _message_interval(self, cmd: Command) -> int:
        msg_id, interval = cmd.params[0], cmd.params[1]
        if not math.isfinite(msg_id) or not self.streams.knows(int(msg_id)):
            return R.MAV_RESULT_UNSUPPORTED
        return (R.MAV_RESULT_ACCEPTED if self.streams.set_interval(int(msg_id), interval)
                else R.MAV_RESULT_DENIED)

    def _capabilities(self, cmd: Command) -> int:
        self.outbox.append(out.autopilot_version(self.s.system_id))
        return R.MAV_RESULT_ACCEPTED

    def _set_home(self) -> bool:
        snap = self._snap
        if snap.pose is None or snap.frame is None:
            return False
        lat, lon, alt = snap.frame.to_geodetic(snap.pose.x_m, snap.pose.y_m, 0.0)
        self.home = Home(lat, lon, alt, snap.pose.x_m, snap.pose.y_m)
        return True

    # ---- messages out -------------------------------------------------------------------

    def say(self, text: str, severity: int) -> None:
        self._text_id = (self._text_id % 0xFFFF) + 1
        self.outbox.extend(out.statustexts(text, severity, self._text_id))

    def tick(self, snap: VehicleSnapshot) -> list[Any]:
        """What is due at `snap.t_s`: streams, paced PARAM_VALUEs, supervisor texts."""
        self._snap = snap
        if not self.s.obeyed:
            now = (snap.supervisor_state in ENGAGED,
                   RoverMode.AUTO if snap.supervisor_state in TRACKING else RoverMode.HOLD)
            if now != (self.armed, self.mode):
                self.armed, self.mode = now
                self._stream_one(mavlink.MAVLINK_MSG_ID_HEARTBEAT)  # at once, as on a change
        self.mission.tick(snap.t_s)
        self._failsafe(snap.t_s)
        for serial, text, severity in snap.transitions:
            if serial > self._transitions_sent:
                self._transitions_sent = serial
                self.say(text, severity)
        for msg_id in self.streams.due(snap.t_s):
            self._stream_one(msg_id)
        if self._param_queue and self.params is not None:
            batch, self._param_queue = (self._param_queue[:PARAMS_PER_TICK],
                                        self._param_queue[PARAMS_PER_TICK:])
            self.outbox.extend(self.params.param_value(n) for n in batch)
        return self._flush()

    def _failsafe(self, now_s: float) -> None:
        last = self._last_gcs_s
        if last is None or self.mode not in MOVING or not self.armed or not self.s.obeyed:
            return
        if now_s - last > self.s.failsafe_timeout_s and self.mode is not self.s.failsafe_action:
            self.failsafes += 1
            self.say(f"GCS failsafe: no heartbeat for {now_s - last:.1f} s, "
                     f"{self.s.failsafe_action.name}", mavlink.MAV_SEVERITY_CRITICAL)
            self._set_mode(self.s.failsafe_action)

    def _stream_one(self, msg_id: int) -> bool:
        msg = self._build(msg_id)
        if msg is None:
            return False
        if isinstance(msg, list):
            self.outbox.extend(msg)
        else:
            self.outbox.append(msg)
        return True

    def _build(self, msg_id: int) -> Any:
        snap = self._snap
        ids = mavlink
        if msg_id == ids.MAVLINK_MSG_ID_HEARTBEAT:
            return heartbeat(self.mode, self.armed, self._system_status())
        if msg_id == ids.MAVLINK_MSG_ID_SYS_STATUS:
            return out.sys_status(snap, not prearm_failures(snap))
        if msg_id == ids.MAVLINK_MSG_ID_GPS_RAW_INT:
            return out.gps_raw_int(snap)
        if msg_id == ids.MAVLINK_MSG_ID_ATTITUDE:
            return out.attitude(snap)
        if msg_id == ids.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return out.global_position_int(snap)
        if msg_id == ids.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return out.local_position_ned(snap)
        if msg_id == ids.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            return out.named_model(snap) or None
        if msg_id == ids.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self._mission_current()
        if msg_id == ids.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT:
            return self._nav_controller_output()
        if msg_id == ids.MAVLINK_MSG_ID_HOME_POSITION:
            return self._home_position()
        return None

    def _system_status(self) -> int:
        snap = self._snap
        if snap.supervisor_fault:
            return mavlink.MAV_STATE_CRITICAL
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY

    def _mission_current(self) -> Any:
        n = len(self.mission.items)
        total = n - 1 if n > 1 else 65535
        return mavlink.MAVLink_mission_current_message(
            self.mission_seq, total, self.mission_state, int(self.mode is RoverMode.AUTO))

    def _nav_controller_output(self) -> Any:
        snap, target = self._snap, self._target_xy()
        bearing, dist = 0, 0
        if target is not None and snap.pose is not None:
            de, dn = target[0] - snap.pose.x_m, target[1] - snap.pose.y_m
            bearing = round(math.degrees(math.atan2(de, dn))) % 360
            dist = min(round(math.hypot(de, dn)), 65535)
        heading = 0 if snap.pose is None else round(
            math.degrees(out.yaw_ned(snap.pose.theta_rad)))
        return mavlink.MAVLink_nav_controller_output_message(
            0.0, 0.0, heading, bearing - 360 if bearing > 180 else bearing, dist, 0.0, 0.0,
            snap.cross_track_m)

    def _target_xy(self) -> tuple[float, float] | None:
        if self.mode is RoverMode.RTL and self.home is not None:
            return self.home.x_m, self.home.y_m
        if self.mode is RoverMode.GUIDED and self.guided is not None \
                and self.guided.x_m is not None and self.guided.y_m is not None:
            return self.guided.x_m, self.guided.y_m
        if self.mode is RoverMode.AUTO:
            for step in self.steps():
                if step.seq >= self.mission_seq and hasattr(step, "x_m"):
                    return step.x_m, step.y_m
        return None

    def _home_position(self) -> Any:
        h = self.home
        if h is None:
            return None
        return mavlink.MAVLink_home_position_message(
            round(h.lat_deg * 1e7), round(h.lon_deg * 1e7), round(h.alt_m * 1000),
            h.y_m, h.x_m, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            round(self._snap.t_s * 1e6))

    def _flush(self) -> list[Any]:
        sent, self.outbox[:] = list(self.outbox), []
        return sent
