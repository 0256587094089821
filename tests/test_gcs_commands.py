"""The vehicle side of the GCS link, step 1: identity, commands, arming, modes, streams
(issue 14), against a scripted pymavlink ground station over real UDP."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import pytest

from daemon.gcs.modes import RoverMode
from daemon.gcs.snapshot import Pose
from drivers.mavlink.wire import mavlink
from tests.gcs_bench import FRAME, GCS, NOT_READY, READY, Bench, of, texts

M = mavlink


@pytest.fixture
def bench() -> Iterator[Bench]:
    b = Bench()
    b.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    yield b
    b.close()


def ack_for(bench: Bench, command: int) -> object:
    return bench.reply("COMMAND_ACK", command=command)


def test_heartbeat_is_an_ardupilot_rover_from_component_1(bench: Bench) -> None:
    hb = bench.reply("HEARTBEAT")
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_GROUND_ROVER, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == RoverMode.HOLD and hb.system_status == M.MAV_STATE_STANDBY
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    beats = of("HEARTBEAT", bench.pump(sim_s=3.0))
    assert 2 <= len(beats) <= 4  # 1 Hz


def test_arming_refused_with_the_reasons_then_accepted_once_ready(bench: Bench) -> None:
    bench.snap = NOT_READY
    bench.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    ack = ack_for(bench, M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack.result == M.MAV_RESULT_FAILED
    assert (ack.target_system, ack.target_component) == GCS
    bench.pump(sim_s=0.05)
    said = texts(bench.heard)
    assert "PreArm: no GNSS 3D fix" in said and "PreArm: estimator not converged" in said
    assert not bench.vehicle.armed
    bench.snap = replace(READY, t_s=bench.t_s)
    bench.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack_for(bench, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED
    armed = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED
    hb = bench.reply("HEARTBEAT", sim_s=1.5, base_mode=armed)
    assert hb.system_status == M.MAV_STATE_ACTIVE
    assert bench.vehicle.home is not None


def test_supervisor_fault_refuses_arming_even_forced(bench: Bench) -> None:
    bench.snap = replace(READY, supervisor_fault=True, supervisor_state="fault")
    bench.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)
    assert ack_for(bench, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_FAILED
    assert "PreArm: safety supervisor in fault" in texts(bench.pump(sim_s=0.05) + bench.heard)
    assert not bench.vehicle.armed


def test_a_resent_command_gets_the_same_ack_and_runs_once(bench: Bench) -> None:
    for _ in range(3):  # MAVSDK's resends at 0.5, 1.0, 1.5 s
        bench.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack_for(bench, M.MAV_CMD_COMPONENT_ARM_DISARM).result == M.MAV_RESULT_ACCEPTED
        bench.pump(sim_s=0.5)
    assert texts(bench.heard).count("Armed") == 1
    assert bench.vehicle.acks.resends == 2


def test_modes_hold_guided_rtl_and_refusals(bench: Bench) -> None:
    custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    for mode, result in [(RoverMode.GUIDED, M.MAV_RESULT_ACCEPTED),
                         (RoverMode.RTL, M.MAV_RESULT_ACCEPTED),
                         (RoverMode.MANUAL, M.MAV_RESULT_UNSUPPORTED),
                         (RoverMode.AUTO, M.MAV_RESULT_FAILED),  # no mission
                         (RoverMode.HOLD, M.MAV_RESULT_ACCEPTED)]:
        bench.command(M.MAV_CMD_DO_SET_MODE, custom, mode)
        assert ack_for(bench, M.MAV_CMD_DO_SET_MODE).result == result, mode
        if result == M.MAV_RESULT_ACCEPTED:
            assert bench.reply("HEARTBEAT", custom_mode=mode)
    assert "AUTO refused: no mission" in texts(bench.heard)
    bench.send(M.MAVLink_set_mode_message(1, custom, RoverMode.GUIDED))  # MAVProxy's older way
    assert bench.reply("HEARTBEAT", custom_mode=RoverMode.GUIDED)


def test_everything_unknown_is_unsupported_long_and_int(bench: Bench) -> None:
    bench.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10)
    assert ack_for(bench, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_UNSUPPORTED
    bench.command(31337, float("nan"), float("inf"))
    assert ack_for(bench, 31337).result == M.MAV_RESULT_UNSUPPORTED
    bench.send(M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_INT,
                                             M.MAV_CMD_DO_SET_ROI_LOCATION, 0, 0,
                                             0, 0, 0, 0, 481370000, 115750000, 0))
    assert ack_for(bench, M.MAV_CMD_DO_SET_ROI_LOCATION).result == M.MAV_RESULT_UNSUPPORTED


def test_autopilot_version_has_mission_int_and_home_on_request(bench: Bench) -> None:
    bench.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    version = bench.reply("AUTOPILOT_VERSION")
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert ack_for(bench, M.MAV_CMD_REQUEST_MESSAGE).result == M.MAV_RESULT_ACCEPTED
    bench.command(M.MAV_CMD_GET_HOME_POSITION)
    home = bench.reply("HOME_POSITION")
    assert abs(home.latitude * 1e-7 - 48.137) < 1e-6 and abs(home.longitude * 1e-7 - 11.575) < 1e-6


def test_message_interval_and_data_stream_set_rates(bench: Bench) -> None:
    bench.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 100_000)
    assert ack_for(bench, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == M.MAV_RESULT_ACCEPTED
    heard = bench.pump(sim_s=2.0)
    assert 18 <= len(of("ATTITUDE", heard)) <= 22
    bench.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_POSITION, 5, 1))
    heard = bench.pump(sim_s=2.0)
    assert 9 <= len(of("GLOBAL_POSITION_INT", heard)) <= 11
    assert 9 <= len(of("LOCAL_POSITION_NED", heard)) <= 11
    bench.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    ack_for(bench, M.MAV_CMD_SET_MESSAGE_INTERVAL)
    bench.pump(sim_s=0.05)
    assert not of("ATTITUDE", bench.pump(sim_s=2.0))
    model = {m.name: m.value for m in of("NAMED_VALUE_FLOAT", bench.heard)}
    assert model["VM_TREAD"] == pytest.approx(0.52)


def test_telemetry_positions_match_the_pose(bench: Bench) -> None:
    bench.snap = replace(READY, pose=Pose(3.0, 4.0, math.pi / 2, 0.5, 0.0, 0.1))
    gpi = bench.reply("GLOBAL_POSITION_INT", sim_s=1.5)
    east, north, _ = FRAME.to_enu(gpi.lat * 1e-7, gpi.lon * 1e-7, FRAME.alt0_m)
    assert (east, north) == (pytest.approx(3.0, abs=0.02), pytest.approx(4.0, abs=0.02))
    assert gpi.hdg == 0 and gpi.vx == 50 and gpi.vy == 0  # heading north, 0.5 m/s north
    ned = bench.reply("LOCAL_POSITION_NED", sim_s=1.5)
    assert (ned.x, ned.y) == (pytest.approx(4.0), pytest.approx(3.0))
    att = bench.reply("ATTITUDE", sim_s=1.5)
    assert att.yaw == pytest.approx(0.0, abs=1e-6) and att.yawspeed == pytest.approx(-0.1)
    status = bench.reply("SYS_STATUS", sim_s=1.5)
    gps = M.MAV_SYS_STATUS_SENSOR_GPS
    assert status.onboard_control_sensors_health & gps
    assert not status.onboard_control_sensors_present & M.MAV_SYS_STATUS_GEOFENCE


def test_guided_targets_reposition_local_target_and_yaw_only_pivot(bench: Bench) -> None:
    lat, lon, _ = FRAME.to_geodetic(5.0, 2.0, 0.0)
    reposition = M.MAVLink_command_int_message(
        1, 1, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, 0, 0, -1,
        M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan, round(lat * 1e7), round(lon * 1e7), 0)
    bench.send(reposition)
    assert ack_for(bench, M.MAV_CMD_DO_REPOSITION).result == M.MAV_RESULT_ACCEPTED
    g = bench.vehicle.guided
    assert bench.vehicle.mode is RoverMode.GUIDED and g is not None
    assert (g.x_m, g.y_m, g.heading_rad) == (pytest.approx(5.0, abs=0.02),
                                             pytest.approx(2.0, abs=0.02), None)
    ignore_all_but_position = 0b0000_1111_1111_1000
    bench.send(M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, ignore_all_but_position, 3.0, 1.0, 0, 0, 0, 0, 0, 0, 0,
        0, 0))  # north 3, east 1
    bench.pump(sim_s=0.05)
    assert (bench.vehicle.guided.x_m, bench.vehicle.guided.y_m) == (1.0, 3.0)
    yaw_only = 0b0000_1001_1111_1111  # position, velocity, acceleration, yaw rate ignored
    bench.send(M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, yaw_only, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0.0, 0))
    bench.pump(sim_s=0.05)
    g = bench.vehicle.guided
    assert g.x_m is None and g.heading_rad == pytest.approx(math.pi / 2)  # north: a pivot
    bench.send(M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, ignore_all_but_position, math.nan, 1.0, 0, 0, 0, 0, 0,
        0, 0, 0, 0))
    bench.pump(sim_s=0.05)
    assert bench.vehicle.guided == g  # a NaN target is not flown
