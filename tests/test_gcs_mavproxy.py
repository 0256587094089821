"""MAVProxy, unchanged and headless, against the GCS link (issue 14 targets, the parts the
protocol core answers without the loop): `wp load` of a QGC WPL 110 file with a pivot corner,
`arm throttle`, `mode auto`, `mode hold`, `param set` of a live gain and of a locked one.
Commands go in on stdin once it has connected (its --cmd lines run before the first
HEARTBEAT). The vehicle stands still: following the mission needs the loop (step 5)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from daemon.config.schema import load_config
from daemon.gcs.modes import RoverMode
from daemon.gcs.params import ParameterServer
from tests.gcs_bench import FRAME, LiveVehicle
from tests.unavailable import unavailable

MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))


@pytest.fixture(autouse=True)
def _mavproxy_installed() -> None:
    if MAVPROXY is None:
        unavailable("MAVProxy is not installed (the dev extra: make venv)")


def wpl(path: Path, points: list[tuple[float, float]]) -> None:
    """QGC WPL 110: seq current frame command p1-p4 lat lon alt autocontinue; line 0 home."""
    lines = ["QGC WPL 110"]
    for seq, (east, north) in enumerate(points):
        lat, lon, _ = FRAME.to_geodetic(east, north, 0.0)
        frame = 0 if seq == 0 else 3
        lines.append("\t".join(str(v) for v in (seq, int(seq == 0), frame, 16, 0, 0, 0, 0,
                                                f"{lat:.8f}", f"{lon:.8f}", 0, 1)))
    path.write_text("\n".join(lines) + "\n")


def until(cond: Callable[[], bool], timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not cond():
        time.sleep(0.05)
    return cond()


def test_mavproxy_wp_load_arm_modes_and_param_set(tmp_path: Path) -> None:
    plans = []
    live = LiveVehicle()
    vehicle = live.vehicle
    vehicle.params = ParameterServer(load_config(), vehicle.outbox.append, vehicle.say,
                                     lambda plan, new: plans.append(plan))
    mission = tmp_path / "pivot.txt"
    wpl(mission, [(0.0, 0.0), (3.0, 0.0), (3.0, 3.0)])  # a 90° corner at (3, 0): a pivot
    proc = subprocess.Popen([MAVPROXY, f"--master=udpout:127.0.0.1:{live.port}", "--no-state",
                             "--source-system=255"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    output: list[str] = []
    reader = threading.Thread(target=lambda: output.extend(proc.stdout), daemon=True)
    reader.start()

    def say(command: str, cond: Callable[[], bool], timeout_s: float = 10.0) -> bool:
        """The command, again if nothing came of it (MAVProxy drops lines typed while it
        is still loading its modules)."""
        for _ in range(3):
            proc.stdin.write(command + "\n")
            proc.stdin.flush()
            if until(cond, timeout_s):
                return True
        print("".join(output))
        return False

    try:
        assert until(lambda: any("online system 1" in line for line in output), 60)
        assert say("wp load " + str(mission), lambda: len(vehicle.mission.items) == 3)
        assert say("arm throttle", lambda: vehicle.armed)
        assert say("mode auto", lambda: vehicle.mode is RoverMode.AUTO)
        assert say("mode hold", lambda: vehicle.mode is RoverMode.HOLD)
        # its parameter list comes after its MAVFTP download times out
        assert until(lambda: any("Received" in line and "parameters" in line
                                 for line in output), 60)
        assert say("param set GAIN_KX 1.5", lambda: bool(plans))
        assert vehicle.params.value("GAIN_KX") == 1.5
        assert say("param set LOOP_RATE_HZ 500", lambda: vehicle.params.refused > 0)
        assert vehicle.params.value("LOOP_RATE_HZ") == 1000.0
    finally:
        proc.kill()  # its exit unloads two dozen modules: seconds a test need not wait
        proc.wait(timeout=15)
        reader.join(5)
        live.close()
    text = "".join(output)
    assert "Got MISSION_ACK: TYPE_MISSION: ACCEPTED" in text
    assert "fence breach" not in text
    assert live.link.stats["handler_error"] == 0
