"""MAVProxy, unchanged and headless, commanding crawlerd and the simulated vehicle in real
time with `gcs.autostart: false` (issue 14 targets): `wp load` of a QGC WPL 110 file with a
pivot corner, `arm throttle`, `mode auto`, `mode hold` mid-mission (stopped within the
deceleration distance), `mode auto` again to the end (every MISSION_ITEM_REACHED, the mission
complete, at rest within 5 cm of the last waypoint), `param set` of a live gain (applied
within a cycle) and of a locked one (refused). Commands go in on stdin once it has connected
(its --cmd lines run before the first HEARTBEAT). One run: ~35 s."""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import pytest

from daemon.core.controllers import VirtualRobotController
from daemon.gcs.modes import RoverMode
from drivers.mavlink.wire import mavlink
from tests.gcs_rig import CRUISE_MPS, ObeyingRig, distance, speed, until
from tests.unavailable import unavailable

MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))
CORNER, LAST = (2.0, 0.0), (2.0, 1.5)


@pytest.fixture(autouse=True)
def _mavproxy_installed() -> None:
    if MAVPROXY is None:
        unavailable("MAVProxy is not installed (the dev extra: make venv)")


def wpl(path: Path, rig: ObeyingRig, points: list[tuple[float, float]]) -> None:
    """QGC WPL 110: seq current frame command p1-p4 lat lon alt autocontinue; line 0 home."""
    lines = ["QGC WPL 110"]
    for seq, (east, north) in enumerate(points):
        lat, lon = rig.geodetic(east, north)
        frame = 0 if seq == 0 else 3
        lines.append("\t".join(str(v) for v in (seq, int(seq == 0), frame, 16, 0, 0, 0, 0,
                                                f"{lat:.8f}", f"{lon:.8f}", 0, 1)))
    path.write_text("\n".join(lines) + "\n")


def test_mavproxy_flies_holds_resumes_and_tunes_crawlerd(tmp_path: Path) -> None:
    rig = ObeyingRig()
    mission = tmp_path / "pivot.txt"
    wpl(mission, rig, [(0.0, 0.0), CORNER, LAST])  # a 90° corner: a pivot
    rig.start()
    daemon = rig.daemon
    vehicle = daemon.gcs.link.vehicle
    proc = subprocess.Popen([MAVPROXY, f"--master=udpout:127.0.0.1:{rig.port}", "--no-state",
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
        rig.cruising_past(1.0)
        stops = len(rig.hold_applied)
        assert say("mode hold", lambda: vehicle.mode is RoverMode.HOLD)
        hold_rest = rig.stopped_after(stops, 5)
        assert say("mode auto", lambda: vehicle.mode is RoverMode.AUTO)
        assert until(lambda: vehicle.mode is RoverMode.HOLD, 40), "mission not complete"
        mission_rest = rig.at_rest(5)
        # its parameter list comes after its MAVFTP download times out
        assert until(lambda: any("Received" in line and "parameters" in line
                                 for line in output), 60)
        assert say("param set GAIN_KX 1.5", lambda: bool(daemon.param_offers))
        assert say("param set LOOP_RATE_HZ 500", lambda: vehicle.params.refused > 0)
        assert say("disarm", lambda: not vehicle.armed)
        assert until(lambda: bool(rig.tuning_cycles), 2)
    finally:
        proc.kill()  # its exit unloads two dozen modules: seconds a test need not wait
        proc.wait(timeout=15)
        reader.join(5)
        rig.close()
    text = "".join(output)
    assert "Got MISSION_ACK: TYPE_MISSION: ACCEPTED" in text
    assert "fence breach" not in text
    (_, at_hold), *_ = rig.hold_applied[stops:]
    v, decel = speed(at_hold), daemon.config.safety.stop_decel_mps2
    bound = v * v / (2 * decel) + v * (daemon.config.controller.at_rest.actuator_lag_s + 0.010)
    stop = distance(hold_rest, at_hold.pose.x_m, at_hold.pose.y_m)
    print(f"HOLD at {v:.3f} m/s: stopped in {stop:.4f} m (bound {bound:.4f} m, as "
          "tests/test_gcs_obey_mavsdk.py)")
    assert v > 0.8 * CRUISE_MPS and stop <= bound
    assert [m.seq for m in rig.monitor.of("MISSION_ITEM_REACHED")] == [1, 2]
    assert any(m.mission_state == mavlink.MISSION_STATE_COMPLETE
               for m in rig.monitor.of("MISSION_CURRENT"))
    end_error = distance(mission_rest, *LAST)
    print(f"at rest {end_error:.4f} m from the last waypoint")
    assert end_error <= 0.05
    (offered_cycle, _), = list(daemon.param_offers)
    applied_cycle, = rig.tuning_cycles
    assert applied_cycle - offered_cycle <= 1
    assert isinstance(daemon.loop.controller, VirtualRobotController)
    assert daemon.loop.controller.law.gains.kx == 1.5
    assert vehicle.params.value("LOOP_RATE_HZ") == 1000.0
    assert daemon.gcs.link.stats["handler_error"] == 0 and daemon.gcs.pilot_errors == 0
    assert daemon.failure is None
