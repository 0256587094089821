"""The GCS link's shell (issue 14 step 4): MAVLink 2 signing, the GCS heartbeat failsafe,
the key file, the `gcs:` section, supervisor transitions as STATUSTEXT, over real UDP."""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import pytest

from daemon.config.schema import CrawlerdConfig, load_config
from daemon.config.yamlconf import ConfigError
from daemon.gcs.keyfile import load_key
from daemon.gcs.modes import RoverMode
from daemon.gcs.observe import LoopView, Observer
from daemon.gcs.vehicle import GcsSettings
from daemon.safety.states import Supervisor
from drivers.mavlink.wire import mavlink
from tests.gcs_bench import READY, Bench, of, texts

M = mavlink
KEY = hashlib.sha256(b"crawlerd test passphrase").digest()  # MAVProxy's `signing setup`
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
GCS_BEAT = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def test_a_signed_link_obeys_signed_commands_and_refuses_and_counts_unsigned() -> None:
    signed = Bench(key=KEY, client_key=KEY)
    try:
        signed.command(ARM, 1)
        assert signed.reply("COMMAND_ACK", command=ARM).result == M.MAV_RESULT_ACCEPTED
        hb = signed.reply("HEARTBEAT")
        assert hb.get_signed() and signed.client.mav.signing.goodsig_count > 0
    finally:
        signed.close()
    unsigned = Bench(key=KEY)
    try:
        for _ in range(3):
            unsigned.command(ARM, 1)
        heard = unsigned.pump(sim_s=0.5)
        assert not of("COMMAND_ACK", heard) and not unsigned.vehicle.armed
        assert unsigned.link.codec.stats["unsigned_refused"] == 3
    finally:
        unsigned.close()
    wrong = Bench(key=KEY, client_key=hashlib.sha256(b"guess").digest())
    try:
        wrong.command(ARM, 1)
        assert not of("COMMAND_ACK", wrong.pump(sim_s=0.3)) and not wrong.vehicle.armed
    finally:
        wrong.close()


@pytest.mark.parametrize("action", [RoverMode.HOLD, RoverMode.RTL])
def test_losing_the_gcs_heartbeat_in_guided_runs_the_failsafe_action(action) -> None:
    b = Bench(settings=GcsSettings(failsafe_timeout_s=2.0, failsafe_action=action))
    try:
        b.send(GCS_BEAT)
        b.command(ARM, 1)
        b.reply("COMMAND_ACK", command=ARM)
        b.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RoverMode.GUIDED)
        assert b.reply("COMMAND_ACK", command=M.MAV_CMD_DO_SET_MODE).result == 0
        for _ in range(3):  # heartbeats at 1 Hz keep it in GUIDED
            b.send(GCS_BEAT)
            last = b.t_s
            b.pump(sim_s=1.0)
        assert b.vehicle.mode is RoverMode.GUIDED and b.vehicle.failsafes == 0
        b.drain()
        b.reply("HEARTBEAT", sim_s=4.0, custom_mode=action)
        assert 2.0 < b.t_s - last <= 2.05  # the timeout after the last beat, within a poll
        assert any(t.startswith("GCS failsafe") for t in texts(b.heard))
        assert b.vehicle.failsafes == 1
    finally:
        b.close()


def test_the_failsafe_ignores_heartbeats_of_other_systems_when_ids_are_given() -> None:
    b = Bench(settings=GcsSettings(failsafe_timeout_s=1.0, gcs_system_ids=frozenset({255})))
    try:
        b.send(GCS_BEAT)  # from 245: not the configured GCS, so no failsafe is armed by it
        b.command(ARM, 1)
        b.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, RoverMode.GUIDED)
        b.pump(sim_s=3.0)
        assert b.vehicle.mode is RoverMode.GUIDED and b.vehicle.failsafes == 0
    finally:
        b.close()


def test_key_file_raw_or_hex_and_errors_name_the_file_not_the_key(tmp_path: Path) -> None:
    raw, hexed, bad = tmp_path / "raw.key", tmp_path / "hex.key", tmp_path / "bad.key"
    raw.write_bytes(KEY)
    hexed.write_text(KEY.hex() + "\n")
    bad.write_text("secret-passphrase")
    assert load_key(raw) == load_key(hexed) == KEY
    with pytest.raises(ConfigError, match=r"bad\.key") as err:
        load_key(bad)
    assert "secret" not in str(err.value)
    with pytest.raises(ConfigError, match=r"missing\.key"):
        load_key(tmp_path / "missing.key")


def test_the_gcs_section_is_strict_and_autostart_false_is_accepted() -> None:
    config = CrawlerdConfig.model_validate({"gcs": {"connection": "udpin:0.0.0.0:14550"}})
    assert config.gcs.autostart and config.gcs.component_id == 1
    with pytest.raises(ValueError, match="component_id"):
        CrawlerdConfig.model_validate({"gcs": {"component_id": 2}})
    with pytest.raises(ValueError, match="sysid"):
        CrawlerdConfig.model_validate({"gcs": {"sysid": 2}})
    obeying = CrawlerdConfig.model_validate({"gcs": {"connection": "udpin:0.0.0.0:14550",
                                                     "autostart": False}})
    assert not obeying.gcs.autostart and obeying.gcs.path.pivot_angle_deg == 60.0


def test_every_supervisor_transition_goes_out_once_as_statustext() -> None:
    sup = Supervisor(load_config().safety.resolve())
    observer = Observer(0.0)

    class Safety:
        supervisor, state, last_fix_s, last_imu_s = sup, sup.state, 0.0, 0.0

    view = LoopView(None, Safety(), None, True, None)  # type: ignore[arg-type]
    b = Bench()
    try:
        b.send(GCS_BEAT)  # a udpin link answers the clients it heard
        b.pump(sim_s=0.02)
        sup.ready(1.0)
        sup.start(1.1)
        b.snap = replace(observer.snapshot(1.2, view), t_s=1.2)
        b.pump(sim_s=0.1)
        b.snap = replace(observer.snapshot(1.3, view), t_s=1.3)  # nothing new
        b.pump(sim_s=0.1)
        said = [t for t in texts(b.heard) if "->" in t]
        assert said == ["init -> ready: drives enabled, sensors live",
                        "ready -> tracking: tracking started"]
    finally:
        b.close()
    assert READY.gnss is not None


def test_fuzzed_messages_neither_crash_the_core_nor_leave_its_limits() -> None:
    """A slice of tests/fuzz_gcs.py (the full run: python -m tests.fuzz_gcs)."""
    from tests.fuzz_gcs import run
    result = run(1500, seed=7)
    assert result["messages"] == 1500
    assert result["crashes"] == result["unencodable"] == result["outside_limits"] == 0


def test_the_ground_station_sees_the_receivers_solution_rtk_float_or_fixed() -> None:
    """GPS_RAW_INT's fix_type, h_acc and satellites are the last fix's, as the loop took it:
    an operator watches RTK fixed turn float in QGroundControl's GPS widget, not a 3D fix
    with no satellites always."""
    from daemon.core.kinematics import VirtualModel
    from daemon.estimation.interface import Estimate
    from daemon.gcs.telemetry_out import gps_raw_int
    from daemon.runtime.loop import CycleRecord
    from drivers.ports.samples import (
        FIX_RTK_FIXED,
        FIX_RTK_FLOAT,
        BodyVelocity,
        CrawlerSetpoint,
        GnssFix,
        Pose,
    )
    from tests.gcs_bench import FRAME

    sup = Supervisor(load_config().safety.resolve())

    class Safety:
        supervisor, state, last_fix_s, last_imu_s = sup, sup.state, 9.9, 9.9

    estimate = Estimate(10.0, Pose(x_m=3.0, y_m=4.0, theta_rad=0.1),
                        BodyVelocity(vx_mps=0.5, vy_mps=0.0, omega_radps=0.0),
                        VirtualModel(-0.02, 0.0, 0.5))
    record = CycleRecord(10.0, None, estimate, CrawlerSetpoint(left_mps=0.5, right_mps=0.5),
                         None)
    observer = Observer(0.0)
    seen = []
    for fix_type, sigma_m, satellites in ((FIX_RTK_FIXED, 0.02, 17), (FIX_RTK_FLOAT, 0.3, 11)):
        fix = GnssFix(t_s=9.9, east_m=3.0, north_m=4.0, vel_east_mps=0.5, vel_north_mps=0.0,
                      sigma_m=sigma_m, fix_type=fix_type, satellites=satellites)
        view = LoopView(record, Safety(), FRAME, True, fix)  # type: ignore[arg-type]
        msg = gps_raw_int(observer.snapshot(10.0, view))
        wire = M.MAVLink(None, 1, 1).decode(bytearray(msg.pack(M.MAVLink(None, 1, 1))))
        seen.append((wire.fix_type, wire.h_acc, wire.satellites_visible))
    assert seen == [(M.GPS_FIX_TYPE_RTK_FIXED, 20, 17), (M.GPS_FIX_TYPE_RTK_FLOAT, 300, 11)]
