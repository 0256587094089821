"""The scripted ground station of tests/bench_gcs.py, as its own light process (it imports
pymavlink only: the simulator's imports took longer than a run on a loaded host).

    python -m tests.bench_gcs_client PORT LAT LON LIFETIME_S
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

from drivers.mavlink.wire import mavlink, mavutil

M = mavlink
STREAMS = (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
           M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_SYS_STATUS,
           M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)
ITEMS = 1000


class ScriptedGcs(threading.Thread):
    """Heartbeats at 1 Hz; streams at 10 Hz; the parameter list; a 1,000-item upload."""

    def __init__(self, port: int, home: tuple[float, float]) -> None:
        super().__init__(name="scripted-gcs", daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}",
                                               source_system=245, source_component=190)
        self.home = home
        self.stop = threading.Event()
        self.counts: dict[str, int] = {}
        self.figures: dict[str, object] = {}

    def _send(self, msg: object) -> None:
        self.conn.mav.send(msg)

    def _beat(self) -> None:
        self._send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                               0, 0, 0, 3))

    def _item(self, seq: int) -> object:
        lat, lon = self.home
        return M.MAVLink_mission_item_int_message(
            1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
            0, 0, 0, 0, round((lat + 1e-5 * (seq % 50)) * 1e7),
            round((lon + 1e-5 * (seq // 50)) * 1e7), 0, 0)

    def run(self) -> None:
        next_beat = 0.0
        phase, params, upload_start = "connect", 0, 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_beat:
                self._beat()
                next_beat = now + 1.0
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            kind = msg.get_type()
            self.counts[kind] = self.counts.get(kind, 0) + 1
            if phase == "connect" and kind == "HEARTBEAT":
                for msg_id in STREAMS:
                    self._send(M.MAVLink_command_long_message(
                        1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 100_000, 0, 0, 0, 0, 0))
                self._send(M.MAVLink_param_request_list_message(1, 1))
                phase = "params"
            elif phase == "params" and kind == "PARAM_VALUE":
                params += 1
                if params >= msg.param_count:
                    self.figures["params_received"] = params
                    upload_start = time.monotonic()
                    self._send(M.MAVLink_mission_count_message(1, 1, ITEMS, 0))
                    phase = "upload"
            elif phase == "upload" and kind == "MISSION_REQUEST_INT":
                self._send(self._item(msg.seq))
            elif phase == "upload" and kind == "MISSION_ACK":
                self.figures["mission_ack"] = msg.type
                self.figures["mission_upload_s"] = round(time.monotonic() - upload_start, 2)
                phase = "watch"
        self.conn.close()


def serve_client(port: int, lat: float, lon: float, lifetime_s: float) -> None:
    gcs = ScriptedGcs(port, (lat, lon))
    gcs.start()
    print("ready", flush=True)
    end = time.monotonic() + lifetime_s
    stopping = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stopping.set())
    start = time.monotonic()
    while not stopping.is_set() and time.monotonic() < end:
        stopping.wait(0.1)
    gcs.stop.set()
    gcs.join(2)
    span = time.monotonic() - start
    rate = {f"{k.lower()}_hz": round(gcs.counts.get(k, 0) / span, 1)
            for k in ("GLOBAL_POSITION_INT", "ATTITUDE", "HEARTBEAT")}
    print(json.dumps({**gcs.figures, **rate}), flush=True)


if __name__ == "__main__":
    port, lat, lon, life = sys.argv[1:5]
    serve_client(int(port), float(lat), float(lon), float(life))
