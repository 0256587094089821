"""QGroundControl's connect sequence, replayed by a scripted pymavlink client (QGC cannot run
here). The steps follow QGC's src/Vehicle/InitialConnectStateMachine.cc and its APM firmware
plugin: HEARTBEAT from 255/190; REQUEST_MESSAGE(AUTOPILOT_VERSION) to component 1 (the
capabilities decide MISSION_INT); PROTOCOL_VERSION skipped for ArduPilot; component
information (REQUEST_MESSAGE COMPONENT_METADATA) and standard modes (AVAILABLE_MODES),
which a vehicle may refuse; the APM plugin's REQUEST_DATA_STREAMs; the parameter list
(PARAM_REQUEST_LIST, every index from 0 to param_count − 1); the mission (MISSION_REQUEST_LIST,
then each item, then MISSION_ACK); fence and rally only when the capabilities announce them
(here they do not, and a request still gets count 0); HOME_POSITION by
MAV_CMD_GET_HOME_POSITION; then arming and DO_SET_MODE as its fly view sends them."""

from __future__ import annotations

from daemon.config.schema import load_config
from daemon.gcs.modes import RoverMode
from daemon.gcs.params import ParameterServer
from drivers.mavlink.wire import mavlink
from tests.gcs_bench import Bench, of
from tests.test_gcs_mission import square_with_pivot, upload

M = mavlink
QGC = (255, 190)
COMPONENT_METADATA = 397  # not in pymavlink's dialect; QGC's ComponentInformationManager asks


def test_qgc_initial_connect_then_arm_and_mode() -> None:
    b = Bench(gcs=QGC)
    b.vehicle.params = ParameterServer(load_config(), b.vehicle.outbox.append, b.vehicle.say,
                                       lambda plan, new: None)
    try:
        b.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        hb = b.reply("HEARTBEAT", sim_s=1.5)
        assert hb.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1
        assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA  # → QGC's APM firmware plugin
        # 1. AUTOPILOT_VERSION
        b.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        ack = b.reply("COMMAND_ACK", command=M.MAV_CMD_REQUEST_MESSAGE)
        assert ack.result == M.MAV_RESULT_ACCEPTED and (ack.target_system,
                                                        ack.target_component) == QGC
        caps = b.reply("AUTOPILOT_VERSION").capabilities
        assert caps & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert caps & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert not caps & (M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                           | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
        # 2. component information, standard modes: refused, QGC moves on
        for msg_id in (COMPONENT_METADATA, M.MAVLINK_MSG_ID_AVAILABLE_MODES):
            b.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
            assert b.reply("COMMAND_ACK").result == M.MAV_RESULT_UNSUPPORTED
        # 3. the APM plugin's stream rates
        for stream in (M.MAV_DATA_STREAM_RAW_SENSORS, M.MAV_DATA_STREAM_EXTENDED_STATUS,
                       M.MAV_DATA_STREAM_RC_CHANNELS, M.MAV_DATA_STREAM_POSITION,
                       M.MAV_DATA_STREAM_EXTRA1, M.MAV_DATA_STREAM_EXTRA2,
                       M.MAV_DATA_STREAM_EXTRA3):
            b.send(M.MAVLink_request_data_stream_message(1, 1, stream, 2, 1))
        # 4. parameters: the whole list, every index once
        b.send(M.MAVLink_param_request_list_message(1, 1))
        count = len(b.vehicle.params.names)
        b.pump(lambda new: len(of("PARAM_VALUE", b.heard + new)) >= count, sim_s=3.0)
        values = of("PARAM_VALUE", b.heard)
        assert sorted(v.param_index for v in values) == list(range(count))
        # 5. the mission: empty at first (count 0), then after an upload, item by item
        b.send(M.MAVLink_mission_request_list_message(1, 1, M.MAV_MISSION_TYPE_MISSION))
        assert b.reply("MISSION_COUNT").count == 0
        for kind in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
            b.send(M.MAVLink_mission_request_list_message(1, 1, kind))
            assert b.reply("MISSION_COUNT", mission_type=kind).count == 0
        assert upload(b, square_with_pivot()) == M.MAV_MISSION_ACCEPTED
        b.send(M.MAVLink_mission_request_list_message(1, 1, M.MAV_MISSION_TYPE_MISSION))
        n = b.reply("MISSION_COUNT").count
        for seq in range(n):
            b.send(M.MAVLink_mission_request_int_message(1, 1, seq, 0))
            assert b.reply("MISSION_ITEM_INT", seq=seq).target_system == QGC[0]
        b.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, 0))
        # 6. home, the streams QGC asked for
        b.command(M.MAV_CMD_GET_HOME_POSITION)
        assert b.reply("HOME_POSITION")
        heard = b.pump(sim_s=1.0)
        for kind in ("SYS_STATUS", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "ATTITUDE",
                     "MISSION_CURRENT"):
            assert len(of(kind, heard)) >= 2, kind  # 2 Hz as asked
        # 7. the fly view: arm, AUTO, HOLD
        b.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert b.reply("COMMAND_ACK", command=M.MAV_CMD_COMPONENT_ARM_DISARM).result == 0
        for mode in (RoverMode.AUTO, RoverMode.HOLD):
            b.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
            assert b.reply("COMMAND_ACK", command=M.MAV_CMD_DO_SET_MODE).result == 0
            assert b.reply("HEARTBEAT", custom_mode=mode)
        assert b.vehicle.mission_started == 1
    finally:
        b.close()
