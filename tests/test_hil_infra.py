"""The HIL runner on real SocketCAN vcan0: in a VM (virtme-ng, TCG) when the host has no CAN.

Marked ``hil``: where the host kernel lacks vcan, each test boots a VM (15-30 s under
emulation). Skipped, with the fix, when neither host vcan nor a provisioned VM is there.
"""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from tests.hil import run_in_vm
from tests.hil.can_pingpong import PING_ID, PONG_ID, payload
from tests.hil.require import require_vcan_somewhere, require_vm

pytestmark = pytest.mark.hil
REPO = Path(__file__).resolve().parents[1]
PYTHON = str(REPO / ".venv" / "bin" / "python")
FRAMES = 200


@pytest.fixture(scope="module")
def vcan_somewhere() -> None:
    require_vcan_somewhere()


def test_two_processes_exchange_frames_and_the_candump_log_replays(
    vcan_somewhere: None, tmp_path: Path
) -> None:
    log = tmp_path / "pingpong.log"
    cmd = [PYTHON, "tests/hil/can_pingpong.py", "--frames", str(FRAMES), "--log", str(log)]
    result = run_in_vm.run(cmd, tmp_path, timeout_s=300, cwd=REPO)
    print(run_in_vm.report(result))
    assert result.status == 0, run_in_vm.explain(result, 300, 180)
    stdout = (tmp_path / "stdout.log").read_text()
    assert f"pingpong: {FRAMES}/{FRAMES} replies on vcan0" in stdout
    # The log written in the guest is on the host too (--rwdir) and holds the whole exchange.
    frames = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(log)]
    expected = [(i, payload(s)) for s in range(FRAMES) for i in (PING_ID, PONG_ID)]
    assert sorted(frames) == sorted(expected)


def test_command_status_and_streams_come_back(vcan_somewhere: None, tmp_path: Path) -> None:
    cmd = ["sh", "-c", "ip link show vcan0 | grep -q UP && echo up; echo oops >&2; exit 7"]
    result = run_in_vm.run(cmd, tmp_path, timeout_s=60, cwd=REPO)
    assert result.status == 7
    assert (tmp_path / "stdout.log").read_text() == "up\n"
    assert (tmp_path / "stderr.log").read_text() == "oops\n"
    assert (tmp_path / "status").read_text().strip() == "7"


def test_a_stalled_boot_is_killed_and_reported(tmp_path: Path) -> None:
    require_vm()
    result = run_in_vm.run(["true"], tmp_path, boot_timeout_s=1.0, mode="vm", cwd=REPO)
    assert result.status == run_in_vm.STATUS_BOOT_STALLED
    assert result.boot_s is None
    assert "boot stalled" in run_in_vm.explain(result, 600, 1.0)
    assert not (tmp_path / "status").exists()


def test_host_mode_gives_the_same_result_files_and_enforces_the_limit(tmp_path: Path) -> None:
    """The path taken where the host has vcan0 (forced here: it needs no VM)."""
    done = run_in_vm.run(["sh", "-c", "echo out; echo err >&2; exit 3"], tmp_path, mode="host")
    assert (done.status, done.mode) == (3, "host")
    assert (tmp_path / "stdout.log").read_text() == "out\n"
    assert (tmp_path / "stderr.log").read_text() == "err\n"
    hung = run_in_vm.run(["sleep", "60"], tmp_path / "hung", mode="host", timeout_s=0.5)
    assert hung.status == run_in_vm.STATUS_TIMEOUT
    assert (tmp_path / "hung" / "status").read_text().strip() == str(run_in_vm.STATUS_TIMEOUT)
