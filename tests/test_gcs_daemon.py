"""The GCS link on the running daemon (crawlerd and the simulated vehicle in one process, in
real time): telemetry of the vehicle as it tracks, supervisor transitions as STATUSTEXT, a
PARAM_SET that the loop applies, and, with `gcs.autostart: true` (the loop runs the config's
trajectory), arming and mode changes refused rather than pretended. The loop obeying the GCS
(`autostart: false`): tests/test_gcs_obey_mavsdk.py, tests/test_gcs_mavproxy.py."""

from __future__ import annotations

import threading
import time
from typing import Any

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.core.controllers import VirtualRobotController
from daemon.gcs.modes import RoverMode
from daemon.service.daemon import Daemon
from drivers.mavlink.wire import mavlink, mavutil
from sim.commands.demo import demo_config, start_vehicle
from sim.scenario.files import load_scenario

M = mavlink
SCENARIO = load_scenario(config_dir() / "scenarios" / "s_curve.yaml")


class Client(threading.Thread):
    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=245,
                                               source_component=190)
        self.heard: list[Any] = []
        self.stop = threading.Event()

    def send(self, msg: Any) -> None:
        self.conn.mav.send(msg)

    def run(self) -> None:
        beat = 0.0
        while not self.stop.is_set():
            if time.monotonic() > beat:
                self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
                beat = time.monotonic() + 1.0
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is not None and m.get_type() != "BAD_DATA":
                self.heard.append(m)

    def of(self, kind: str) -> list[Any]:
        return [m for m in list(self.heard) if m.get_type() == kind]


def test_the_daemon_serves_a_gcs_while_it_tracks() -> None:
    base = demo_config(load_config(config_dir() / "default.yaml"))
    config = base.model_copy(update={"gcs": base.gcs.model_copy(
        update={"connection": "udpin:127.0.0.1:0"})})
    daemon = Daemon(config, SCENARIO.trajectory)
    assert daemon.gcs is not None
    vehicle = start_vehicle(config, SCENARIO, daemon.sensors.local_address[1])
    client = Client(daemon.gcs.link.local_address[1])
    client.start()
    steps = {"param": False, "arm": False}

    def on_cycle(record: Any) -> None:
        elapsed = record.t_s - daemon.start_s
        if elapsed > 1.0 and not steps["param"]:
            steps["param"] = True
            client.send(M.MAVLink_param_set_message(1, 1, b"GAIN_KX", 1.5, 9))
        if elapsed > 1.5 and not steps["arm"]:
            steps["arm"] = True
            client.send(M.MAVLink_command_long_message(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0))
        if elapsed > 15.0 or (elapsed > 4.0 and daemon.tuning.applied and client.of(
                "COMMAND_ACK") and client.of("PARAM_VALUE")):
            daemon.stop_requested.set()  # a loaded host may answer late: wait for it

    try:
        end = time.monotonic() + 10
        while not client.of("HEARTBEAT") and time.monotonic() < end:  # connected first
            time.sleep(0.05)
        daemon.bring_up()
        daemon.wait_for_sensors()
        daemon.run(on_cycle)
        time.sleep(1.5)  # the stop's transitions reach the client
    finally:
        client.stop.set()
        client.join(2)
        vehicle.close_with(daemon)
    beats = client.of("HEARTBEAT")
    armed = M.MAV_MODE_FLAG_SAFETY_ARMED
    assert any(b.base_mode & armed and b.custom_mode == RoverMode.AUTO for b in beats)
    # AUTO only while tracking, and tracking is armed (a loaded host may stop it midway)
    assert all(b.base_mode & armed for b in beats if b.custom_mode == RoverMode.AUTO)
    said = [m.text for m in client.of("STATUSTEXT")]
    assert "ready -> tracking: tracking started" in said, said
    assert any(t.startswith("tracking -> stopping") for t in said), said
    assert len(client.of("GLOBAL_POSITION_INT")) >= 2
    echo = [m for m in client.of("PARAM_VALUE") if m.param_id == "GAIN_KX"]
    assert echo and echo[-1].param_value == 1.5
    assert daemon.tuning.applied == 1, echo
    assert daemon.loop is not None
    assert isinstance(daemon.loop.controller, VirtualRobotController)
    assert daemon.loop.controller.law.gains.kx == 1.5
    arm = [m for m in client.of("COMMAND_ACK") if m.command == 400]
    assert arm and arm[0].result == M.MAV_RESULT_DENIED
    assert daemon.summary()["gcs_handler_errors"] == 0
