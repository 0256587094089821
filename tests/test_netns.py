"""Cross-process CAN on this host: python-can udp_multicast inside a private namespace.

The kernel here has no SocketCAN, and the `virtual` bus does not cross processes, so two
processes share a bus over udp_multicast, confined to a network namespace that holds only
loopback (tests/netns.py). Needs root and iproute2; skipped, with the reason, where the
namespace cannot be made.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from drivers.can.bus import UnconfinedTransportError, ensure_loopback_only, network_interfaces
from tests.netns import NetnsUnavailable, in_netns, interfaces, private_netns, routes
from tests.unavailable import unavailable

ROOT = Path(__file__).resolve().parent.parent
PYTHON = sys.executable
CRAWLERD = str(Path(sys.executable).parent / "crawlerd")
PROBE = [PYTHON, "-m", "tests.netns_probe"]


@pytest.fixture
def netns():
    try:
        with private_netns() as name:
            yield name
    except NetnsUnavailable as exc:
        unavailable(f"cannot make a network namespace here: {exc}")


class Output:
    """Lines of a child's stream, collected by a thread; wait for one that contains a text."""

    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._changed.notify_all()
        with self._changed:
            self.lines.append("<eof>")
            self._changed.notify_all()

    def wait_for(self, text: str, timeout_s: float = 30.0) -> bool:
        with self._changed:
            return self._changed.wait_for(
                lambda: any(text in x or x == "<eof>" for x in self.lines), timeout_s) and any(
                text in x for x in self.lines)

    def text(self) -> str:
        self._thread.join(timeout=5.0)
        return "\n".join(self.lines)


def start(argv: list[str]) -> tuple[subprocess.Popen, Output, Output]:
    child = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    return child, Output(child.stdout), Output(child.stderr)


def last_json(out: Output) -> dict:
    return json.loads([x for x in out.text().splitlines() if x.startswith("{")][-1])


def test_namespace_holds_only_loopback_and_nothing_can_leave(netns):
    assert interfaces(netns) == ["lo"]
    assert routes(netns) and all(" dev lo" in route for route in routes(netns))
    outside = subprocess.run(in_netns(netns, ["ip", "route", "get", "192.0.2.1"]),
                             capture_output=True, text=True)
    assert outside.returncode != 0 and "unreachable" in outside.stderr.lower()
    inside = subprocess.run(in_netns(netns, [PYTHON, "-c", (
        "from drivers.can.bus import ensure_loopback_only; "
        "ensure_loopback_only('udp_multicast')")]), capture_output=True, text=True)
    assert inside.returncode == 0, inside.stderr


def test_udp_multicast_is_refused_outside_a_loopback_only_namespace():
    if set(network_interfaces()) <= {"lo"}:
        pytest.skip(reason="this process already runs in a loopback-only namespace")
    with pytest.raises(UnconfinedTransportError, match="private namespace"):
        ensure_loopback_only("udp_multicast")


def test_two_processes_exchange_can_frames_over_udp_multicast(netns):
    receiver, rx_out, rx_err = start(in_netns(netns, [*PROBE, "--receive", "3"]))
    try:
        assert rx_out.wait_for("ready"), rx_err.text()
        sender = subprocess.run(in_netns(netns, [*PROBE, "--send", "3"]), cwd=ROOT,
                                capture_output=True, text=True, timeout=30)
        assert sender.returncode == 0, sender.stderr
        assert receiver.wait(timeout=30) == 0, rx_err.text()
    finally:
        receiver.kill()
    assert last_json(rx_out)["received"] == [[0x100 + k, bytes([k] * 8).hex()]
                                             for k in range(3)]


def test_crawlerd_sim_process_answers_the_drives_and_stops_cleanly(netns, tmp_path):
    config = tmp_path / "sim.yaml"
    config.write_text(
        "sim:\n"
        "  can: {interface: udp_multicast, channel: 239.74.163.2, bitrate: 1000000}\n"
        "  mavlink_connection: udpout:127.0.0.1:14550\n"
        "  seed: 3\n"
        "  status_period_s: 0.5\n")
    sim, _, sim_err = start(in_netns(netns, [CRAWLERD, "sim", "--config", str(config)]))
    try:
        assert sim_err.wait_for("running"), sim_err.text()
        daemon = subprocess.run(in_netns(netns, [*PROBE, "--drive", "1.5",
                                                 "--speed-mps", "0.3"]),
                                cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert daemon.returncode == 0, daemon.stderr + sim_err.text()
        result = json.loads(daemon.stdout.splitlines()[-1])
        sim.send_signal(signal.SIGTERM)
        assert sim.wait(timeout=20) == 0, sim_err.text()
    finally:
        sim.kill()
    assert result["states"] == ["operation enabled", "operation enabled"]
    sample = result["sample"]
    assert sample["left_speed_mps"] == pytest.approx(0.3, abs=0.03)
    assert sample["right_speed_mps"] == pytest.approx(0.3, abs=0.03)
    assert sample["left_position_m"] > 0.1
    assert result["mavlink"]["imu"] > 50 and result["mavlink"]["gnss"] >= 1
    log = sim_err.text()
    assert "stopped:" in log and "late_p99_us=" in log


def test_crawlerd_sim_refuses_udp_multicast_outside_a_namespace(tmp_path):
    if set(network_interfaces()) <= {"lo"}:
        pytest.skip(reason="this process already runs in a loopback-only namespace")
    config = tmp_path / "sim.yaml"
    config.write_text("sim:\n  can: {interface: udp_multicast, channel: 239.74.163.2}\n")
    run = subprocess.run([CRAWLERD, "sim", "--config", str(config)], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 78
    assert "private namespace" in run.stderr
