"""crawlerd obeying a ground station (`gcs.autostart: false`) and the simulated vehicle, in
one process and in real time, for the real clients' tests (MAVSDK, MAVProxy): the daemon's
loop on its own thread, the vehicle's truth, and a pymavlink monitor on the GCS link that
records what the vehicle says to every client (MISSION_ITEM_REACHED, MISSION_CURRENT)."""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from daemon.config.paths import config_dir
from daemon.runtime.loop import CycleRecord
from daemon.runtime.scheduling import GIL_SWITCH_S
from daemon.service.daemon import Daemon
from drivers.mavlink.geodesy import LocalTangentPlane
from drivers.mavlink.wire import mavlink, mavutil
from sim.commands.demo import demo_config, start_vehicle
from sim.hardware.simulated import VehicleTruth
from sim.scenario.files import load_scenario
from tests.fault_suite import suite_config

SCENARIO = load_scenario(config_dir() / "scenarios" / "s_curve.yaml")  # its world: dry clay,
# the vehicle at rest at the origin heading +x
CRUISE_MPS = 0.7


class Monitor(threading.Thread):
    """A pymavlink GCS (system 250) that heartbeats and keeps what it hears, with the time."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250,
                                               source_component=190)
        self.heard: list[tuple[float, Any]] = []
        self.stop = threading.Event()

    def run(self) -> None:
        beat = 0.0
        while not self.stop.is_set():
            if time.monotonic() > beat:
                self.conn.mav.send(mavlink.MAVLink_heartbeat_message(
                    mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
                beat = time.monotonic() + 1.0
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is not None and m.get_type() != "BAD_DATA":
                self.heard.append((time.monotonic(), m))

    def of(self, kind: str) -> list[Any]:
        return [m for _, m in list(self.heard) if m.get_type() == kind]

    def close(self) -> None:
        self.stop.set()
        self.join(2)
        self.conn.close()


class ObeyingRig:
    """`start()`: the daemon brings up the drives and sensors and waits disarmed; `close()`
    stops it (SIGTERM's path) and the vehicle."""

    def __init__(self) -> None:
        # The shipped defaults but for a drive feedback timeout that rides out the in-process
        # simulator's TPDO1 gaps on a busy machine (18-22 ms seen; tests/test_gnss_gap.py
        # does the same): these tests are about obeying the GCS, not about those stops.
        base = demo_config(suite_config(feedback_timeout_s=0.1))
        self.config = base.model_copy(update={"gcs": base.gcs.model_copy(update={
            "connection": "udpin:127.0.0.1:0", "autostart": False,
            "cruise_speed_mps": CRUISE_MPS})})
        origin = self.config.mavlink.origin()
        assert origin is not None
        self.frame = LocalTangentPlane.at(*origin)
        self.daemon = Daemon(self.config, SCENARIO.trajectory)
        assert self.daemon.gcs is not None
        self.port = self.daemon.gcs.link.local_address[1]
        self.vehicle = start_vehicle(self.config, SCENARIO,
                                     self.daemon.sensors.local_address[1])
        self.monitor = Monitor(self.port)
        self.error: BaseException | None = None
        self.hold_applied: list[tuple[float, VehicleTruth]] = []  # (loop time, truth then)
        self._holding = True
        self._tunings = 0
        self.tuning_cycles: list[int] = []  # the loop's cycle count when a plan applied
        self._switch = sys.getswitchinterval()
        self._thread = threading.Thread(target=self._run, name="crawlerd-test", daemon=True)

    def start(self) -> None:
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(GIL_SWITCH_S)  # the demo's: busy threads beside the loop
        self.monitor.start()
        self._thread.start()
        assert until(lambda: self.daemon.loop is not None or self.error is not None, 30), \
            "the daemon did not start"
        assert self.error is None, self.error

    def _run(self) -> None:
        try:
            self.daemon.bring_up()
            self.daemon.wait_for_sensors()
            self.daemon.run(self._on_cycle)
        except BaseException as exc:  # reported by start() or close()
            self.error = exc

    def _on_cycle(self, record: CycleRecord) -> None:
        daemon = self.daemon
        if daemon.tuning.applied != self._tunings:  # a plan applied after this cycle
            self._tunings = daemon.tuning.applied
            self.tuning_cycles.append(daemon.stats.cycles)
        loop = daemon.loop
        if loop is not None and loop.holding != self._holding:
            self._holding = loop.holding
            if loop.holding:  # a stop order just applied: where the true vehicle is now
                self.hold_applied.append((record.t_s, self.vehicle.recorder.vehicle.truth()))

    def truth(self) -> VehicleTruth:
        return self.vehicle.recorder.samples[-1]

    def geodetic(self, east_m: float, north_m: float) -> tuple[float, float]:
        lat, lon, _ = self.frame.to_geodetic(east_m, north_m, 0.0)
        return lat, lon

    def at_rest(self, timeout_s: float = 10.0) -> VehicleTruth:
        """The truth once both belts have been still for 0.3 s."""
        def still() -> bool:
            samples = self.vehicle.recorder.samples[-30:]
            return len(samples) == 30 and all(
                max(abs(s.left_speed_mps), abs(s.right_speed_mps)) < 1e-3 for s in samples)
        assert until(still, timeout_s), f"not at rest within {timeout_s} s: {self.truth()}"
        return self.truth()

    def cruising_past(self, x_m: float, timeout_s: float = 20.0) -> None:
        """Until the true vehicle is past x at cruise speed (a GNSS gap on a loaded host
        degrades it to half speed for a while: a HOLD is to be judged from cruise)."""
        assert until(lambda: self.truth().pose.x_m > x_m
                     and speed(self.truth()) > 0.9 * CRUISE_MPS, timeout_s), self.truth()

    def stopped_after(self, stops: int, timeout_s: float) -> VehicleTruth:
        """The truth at rest once the loop took another stop order than the first `stops`
        (a path's end: the pilot stops the vehicle there)."""
        assert until(lambda: len(self.hold_applied) > stops, timeout_s), \
            f"no stop order within {timeout_s} s: {self.truth()}"
        return self.at_rest(5)

    def close(self) -> None:
        self.daemon.stop_requested.set()
        self._thread.join(15)
        self.monitor.close()
        self.vehicle.close_with(self.daemon)
        sys.setswitchinterval(self._switch)
        assert self.error is None, self.error


def until(cond: Callable[[], bool], timeout_s: float, step_s: float = 0.05) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not cond():
        time.sleep(step_s)
    return cond()


def distance(truth: VehicleTruth, x_m: float, y_m: float) -> float:
    return math.hypot(truth.pose.x_m - x_m, truth.pose.y_m - y_m)


def speed(truth: VehicleTruth) -> float:
    return (truth.left_speed_mps + truth.right_speed_mps) / 2.0
