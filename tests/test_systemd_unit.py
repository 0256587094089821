"""The shipped units pass systemd's own checks; the daemon under a real systemd.

`systemd-analyze verify` runs on a copy of crawlerd.service whose ExecStart names this
checkout's venv instead of /opt/crawlerd/.venv (verify refuses a command that does not exist;
`make install` puts it there). The container test (marked `systemd`) boots systemd-nspawn:
skipped where it cannot run, failed where CI is set.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from tests.systemd import run_container
from tests.unavailable import unavailable

REPO = Path(__file__).resolve().parents[1]
UNIT = REPO / "systemd" / "crawlerd.service"
INSTALLED_VENV = "/opt/crawlerd/.venv"


def _analyze() -> str:
    tool = shutil.which("systemd-analyze")
    if tool is None:
        unavailable("systemd-analyze is not installed (Debian package systemd; "
                    "make systemd-setup installs it)")
    return tool


def test_the_unit_passes_systemd_analyze_verify(tmp_path):
    tool = _analyze()
    text = UNIT.read_text()
    assert f"ExecStart={INSTALLED_VENV}/bin/crawlerd run" in text
    copy = tmp_path / "crawlerd.service"
    copy.write_text(text.replace(INSTALLED_VENV, str(REPO / ".venv")))
    done = subprocess.run([tool, "verify", str(copy)], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and done.stderr == "", done.stderr


def test_the_unit_is_a_watched_notify_service():
    fields = dict(line.split("=", 1) for line in UNIT.read_text().splitlines()
                  if "=" in line and not line.startswith("#"))
    assert fields["Type"] == "notify" and fields["NotifyAccess"] == "main"
    assert fields["WatchdogSec"] and fields["Restart"] == "on-failure"
    assert fields["ProtectSystem"] == "strict" and fields["NoNewPrivileges"] == "yes"
    # live tuning (daemon/reload/sighup.py)
    assert fields["ExecReload"] == "/bin/kill -HUP $MAINPID"


@pytest.mark.systemd
def test_under_a_real_systemd_ready_watchdog_restart_and_clean_stop(tmp_path):
    try:
        run_container.require_nspawn()
    except run_container.ContainerUnavailable as exc:
        unavailable(f"cannot boot a systemd container here: {exc}")
    outcome = run_container.run(tmp_path / "out", timeout_s=120)
    print(run_container.report(outcome, tmp_path / "out"))
    assert outcome.failures == []
