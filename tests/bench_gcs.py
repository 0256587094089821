"""The loop with a ground station attached against the same run without (issue 14 target):
`crawlerd demo` on the 60 s figure-eight for `--seconds`, once with the `gcs:` link on
127.0.0.1 and a scripted GCS (MAVSDK's ids) that asks for 10 Hz telemetry, downloads the
parameter list and uploads a 1,000-item mission during tracking, once without; then again
in the other order. Prints the loop figures side by side and `gcs_loop_jitter_ratio` (period
jitter p99 with / without, the worse of the two pairs).

    .venv/bin/python -m tests.bench_gcs --seconds 25
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from daemon.config.schema import CrawlerdConfig, load_config
from drivers.mavlink.wire import mavlink, mavutil
from sim.commands.demo import run_demo
from tests.bench import sixty_second_config

M = mavlink
STREAMS = (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
           M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_SYS_STATUS,
           M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT)
ITEMS = 1000


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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


def one_run(config: CrawlerdConfig, path: Path, folder: Path, seconds: float,
            with_gcs: bool) -> dict[str, object]:
    """One demo; with the GCS link, the scripted GCS as its own process (a ground station
    is another machine: its parsing must not share the daemon's GIL)."""
    client = None
    if with_gcs:
        port = free_udp_port()
        config = config.model_copy(update={"gcs": config.gcs.model_copy(
            update={"connection": f"udpin:127.0.0.1:{port}"})})
        client = subprocess.Popen(
            [sys.executable, "-m", "tests.bench_gcs", "--client", str(port),
             str(config.mavlink.origin_lat_deg or 0.0), str(config.mavlink.origin_lon_deg or 0.0),
             str(seconds + 15)], stdout=subprocess.PIPE, text=True)
    try:
        s = run_demo(config, path, seconds, None, folder, quiet=True)
    finally:
        if client is not None:
            client.terminate()
    out: dict[str, object] = {k: s[k] for k in ("period_jitter_p99_us", "cycle_compute_p99_us",
                                                "deadline_misses", "cycles",
                                                "rms_position_error_m")}
    out.update({k: v for k, v in s.items() if k.startswith("gcs_")})
    if client is not None:
        text, _ = client.communicate(timeout=10)
        out.update(json.loads(text.strip().splitlines()[-1]))
    return out


def serve_client(port: int, lat: float, lon: float, lifetime_s: float) -> None:
    gcs = ScriptedGcs(port, (lat, lon))
    gcs.start()
    end = time.monotonic() + lifetime_s
    stopping = threading.Event()
    import signal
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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=25.0)
    parser.add_argument("--client", nargs=4, metavar=("PORT", "LAT", "LON", "LIFETIME_S"))
    args = parser.parse_args()
    if args.client:
        port, lat, lon, life = args.client
        serve_client(int(port), float(lat), float(lon), float(life))
        return
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = sixty_second_config(folder)
        config = load_config(path)
        runs = [one_run(config, path, folder, args.seconds, with_gcs)
                for with_gcs in (False, True, True, False)]
    pairs = [(runs[1], runs[0]), (runs[2], runs[3])]
    ratio = max(w["period_jitter_p99_us"] / max(n["period_jitter_p99_us"], 1e-9)
                for w, n in pairs)
    print(json.dumps({"runs": runs, "gcs_loop_jitter_ratio": round(ratio, 3)}, indent=2))


if __name__ == "__main__":
    main()
