"""sd_notify: the test plays systemd's side of $NOTIFY_SOCKET for a daemon run against the
simulated vehicle in-process (CANopen over a python-can virtual bus, MAVLink over UDP)."""

from __future__ import annotations

import os
import re
import signal
import socket
import sys
import tempfile
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import pytest

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.runtime.loop import CycleRecord
from daemon.runtime.timebase import Timebase
from daemon.service.daemon import Daemon
from daemon.service.notify import SdNotify, watchdog_interval_s
from daemon.service.systemd import LoopWatchdog, serve
from drivers.ports.samples import CrawlerSetpoint
from sim.commands.demo import demo_config, start_vehicle
from sim.hardware.drive_emulator import State
from sim.scenario.files import load_scenario

SCENARIO = load_scenario(config_dir() / "scenarios" / "s_curve.yaml")
WATCHDOG_S = 0.2  # → a ping every 0.1 s
STALL_S = 1.0
WINDOW_S = 1.0


@dataclass(frozen=True)
class Received:
    t_s: float
    fields: dict[str, str]
    drives: tuple[State, State]
    gnss_sent: int


def parse(datagram: bytes) -> dict[str, str]:
    return dict(line.split("=", 1) for line in datagram.decode().splitlines())


class FakeManager:
    """systemd's end: a bound AF_UNIX datagram socket, each message stamped on receipt with
    the simulated drives' CiA 402 states at that moment."""

    def __init__(self, address: str | bytes, vehicle=None) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(address)
        self.sock.settimeout(0.05)
        self.vehicle = vehicle
        self.messages: list[Received] = []
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._receive, daemon=True)
        self.thread.start()

    def _receive(self) -> None:
        while not self.done.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            v = self.vehicle
            drives = (v.drive("left").state, v.drive("right").state) if v else (None, None)
            self.messages.append(Received(time.monotonic(), parse(data), drives,
                                          v.counters.gnss_sent if v else 0))

    def wait_for(self, key: str, timeout_s: float = 20.0) -> Received:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in list(self.messages):
                if key in m.fields:
                    return m
            time.sleep(0.01)
        raise AssertionError(f"no {key} within {timeout_s} s: {self.messages}")

    def pings(self, start_s: float, end_s: float) -> list[Received]:
        return [m for m in list(self.messages)
                if "WATCHDOG" in m.fields and start_s <= m.t_s < end_s]

    def close(self) -> None:
        self.done.set()
        self.thread.join()
        self.sock.close()


def test_without_notify_socket_nothing_is_sent_and_no_watchdog():
    n = SdNotify(env={})
    assert not n.enabled
    assert n.ready("tracking") is False
    assert n.ping_interval_s is None


def test_watchdog_belongs_to_the_pid_systemd_named():
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000"}, pid=42) == 2.0
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "42"}, 42) == 2.0
    # a child that inherited the environment must not ping for its parent
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "41"}, 42) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "0"}, 42) is None


@pytest.mark.parametrize("dilation", [1.0, 4.0])
def test_under_a_time_dilation_the_watchdog_is_still_pinged_every_half_interval_of_real_time(
        dilation):
    """systemd's WatchdogSec= is real time; the loop's cycles carry world time, which a
    dilation D slows D times: one world second is D real ones, so 2·D·1 s / WatchdogSec pings."""
    notify = SdNotify({"WATCHDOG_USEC": str(int(WATCHDOG_S * 1e6))}, pid=1)
    daemon = SimpleNamespace(stop_requested=threading.Event(), safety=None,
                             stats=SimpleNamespace(cycles=0, deadline_misses=0))
    hook = LoopWatchdog(notify, daemon, world=Timebase(dilation))
    stopped = CrawlerSetpoint(left_mps=0.0, right_mps=0.0)
    for k in range(1000):  # one world second of 1 ms cycles
        hook.on_cycle(CycleRecord(100.0 + k * 1e-3, None, None, stopped, None, "tracking"))
    assert hook.pings == round(dilation * 1.0 / (WATCHDOG_S / 2))


def test_abstract_socket_names_reach_the_manager():
    name = f"crawlerd-test-{uuid.uuid4().hex}"
    manager = FakeManager(b"\0" + name.encode())
    try:
        n = SdNotify(env={"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "500000"})
        assert n.ping_interval_s == 0.25
        assert n.ready("tracking") and n.watchdog("ok") and n.stopping()
        manager.wait_for("STOPPING")
        assert [m.fields for m in manager.messages] == [
            {"READY": "1", "STATUS": "tracking"}, {"WATCHDOG": "1", "STATUS": "ok"},
            {"STOPPING": "1", "STATUS": "stopping"}]
    finally:
        manager.close()


def test_manager_gone_does_not_raise(tmp_path):
    n = SdNotify(env={"NOTIFY_SOCKET": str(tmp_path / "nobody")})
    assert n.watchdog() is False
    assert n.failed == 1


@pytest.fixture
def supervised_rig():
    config = demo_config(load_config(config_dir() / "default.yaml"))
    # The drives must outlast the injected stall: with their usual 0.1 s heartbeat timeout
    # they quick-stop during it (as they should) and the daemon ends the run.
    heartbeat = config.drives.heartbeat.model_copy(update={"consumer_timeout_s": 3 * STALL_S})
    config = config.model_copy(update={
        "drives": config.drives.model_copy(update={"heartbeat": heartbeat})})
    daemon = Daemon(config, SCENARIO.trajectory)
    vehicle = start_vehicle(config, SCENARIO, daemon.sensors.local_address[1])
    folder = Path(tempfile.mkdtemp(prefix="crawlerd-notify-"))  # short: sun_path ≤ 108 bytes
    manager = FakeManager(str(folder / "notify"), vehicle.recorder.vehicle)
    notify = SdNotify(env={"NOTIFY_SOCKET": str(folder / "notify"),
                           "WATCHDOG_USEC": str(int(WATCHDOG_S * 1e6)),
                           "WATCHDOG_PID": str(os.getpid())})
    switch = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)  # as crawlerd demo: two busy threads share the GIL
    yield daemon, notify, manager
    sys.setswitchinterval(switch)
    manager.close()
    notify.close()
    vehicle.close_with(daemon)
    (folder / "notify").unlink(missing_ok=True)
    folder.rmdir()


@pytest.mark.slow
def test_ready_after_enable_pings_at_half_the_interval_none_while_stalled_stopping_last(
        supervised_rig):
    daemon, notify, manager = supervised_rig
    marks: dict[str, float] = {}

    def systemd_side() -> None:
        manager.wait_for("READY")
        time.sleep(0.3)
        marks["window"] = time.monotonic()
        time.sleep(WINDOW_S)
        marks["stall"] = time.monotonic()
        os.kill(os.getpid(), signal.SIGUSR1)  # the test hook: the loop sleeps STALL_S once
        time.sleep(STALL_S + 1.0)
        marks["term"] = time.monotonic()
        if not daemon.stop_requested.is_set():  # serve() still has its handler installed
            os.kill(os.getpid(), signal.SIGTERM)

    side = threading.Thread(target=systemd_side, daemon=True)
    side.start()
    serve(daemon, notify, stall_s=STALL_S)
    side.join()
    assert daemon.failure is None
    m = manager.messages

    enabled = (State.OPERATION_ENABLED, State.OPERATION_ENABLED)
    ready = next(i for i, r in enumerate(m) if "READY" in r.fields)
    assert m[0].fields["STATUS"] == "bringing up drives" and m[0].drives != enabled
    assert all("WATCHDOG" not in r.fields for r in m[:ready])
    assert m[ready].drives == enabled, "READY=1 before both drives were enabled"
    assert m[ready].gnss_sent > 0, "READY=1 before the vehicle sent a GNSS fix"

    window = manager.pings(marks["window"], marks["window"] + WINDOW_S)
    expected = WINDOW_S / (WATCHDOG_S / 2)
    assert expected - 2 <= len(window) <= expected + 1, [r.t_s for r in window]
    status = window[-1].fields["STATUS"]
    e = float(re.fullmatch(r"tracking, cycles \d+, \|e\| ([0-9.]+) m, deadline misses \d+",
                           status).group(1))
    assert e < 0.1

    stalled = manager.pings(marks["stall"] + 0.05, marks["stall"] + STALL_S - 0.05)
    assert stalled == [], "the watchdog was pinged while the loop was stalled"
    assert manager.pings(marks["stall"] + STALL_S, marks["term"]), "pings did not resume"

    stopping = [i for i, r in enumerate(m) if "STOPPING" in r.fields]
    assert len(stopping) == 1 and m[stopping[0]].t_s >= marks["term"]
    assert m[stopping[0]].t_s - marks["term"] < 0.05, "STOPPING=1 not within a cycle"
