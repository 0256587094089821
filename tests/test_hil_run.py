"""The HIL run (make hil): `crawlerd run` and `crawlerd sim` as separate processes on one bus.

tests/hil/hil_scenario.py tracks the HIL scenario, then kills the daemon with SIGKILL
mid-run; the simulated drives' heartbeat consumers must stop the tracks within the
configured timeout plus the quick-stop ramp. Two transports:

- SocketCAN vcan0, in a VM (virtme-ng, TCG) where the host kernel has no CAN, its world
  time-dilated (the tracking phase; the plant's numba cache comes from `make hil-setup`).
  Skipped under `make test`'s workers, with the reason (BESIDE_MAKE_TEST); run alone, it is
  skipped with the fix when no VM is provisioned, and fails instead when CI is set.
- python-can udp_multicast inside a loopback-only network namespace (tests/netns.py), on
  the host: ~45 s. Needs root and iproute2 (skipped, with the reason, without them).

Marked hil.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import can
import pytest
import yaml

from daemon.config.schema import load_config
from tests.hil import run_in_vm
from tests.hil.hil_scenario import CLOCKS_AGREE_MS
from tests.hil.require import require_vcan_somewhere
from tests.netns import MULTICAST_GROUP, NetnsUnavailable, in_netns, private_netns
from tests.unavailable import unavailable

pytestmark = pytest.mark.hil
REPO = Path(__file__).resolve().parents[1]
PYTHON = str(REPO / ".venv" / "bin" / "python")
SCENARIO = [PYTHON, "tests/hil/hil_scenario.py"]
CONFIG = REPO / "config" / "hil.yaml"
SIM_CONFIG = REPO / "config" / "hil-sim.yaml"
TIMEOUT_S = 420  # the host namespace run
VM_TIMEOUT_S = 600  # the guest's command (make hil's, with the kill phase: 900)
KILL_MARGIN_S = 0.3  # hil_scenario's default: the guest's scheduling beyond timeout + ramp
PATH_BOUND_M = 0.5  # hil_scenario's default (its module doc says why)


def kill_bound_ms(speed_mps: float) -> float:
    """Consumer heartbeat timeout + quick-stop ramp from the speed at the kill, + margin."""
    d = load_config(CONFIG).drives
    return 1e3 * (d.heartbeat.consumer_timeout_s + speed_mps / d.ramps.quick_stop_decel_mps2
                  + KILL_MARGIN_S)


def assert_hil_summary(summary: dict, log: Path) -> None:
    """What a user of the HIL run reads: it passed, and the figures behind it hold."""
    assert summary["passed"], summary["failures"]
    assert summary["path_error_max_m"] <= PATH_BOUND_M
    assert summary["cycles"] >= 0.5 * 12.0 * summary["loop_rate_hz"]
    assert summary["rejected_frames"] == 0
    ids = {m.arbitration_id for m in can.LogReader(log)}  # the candump log replays
    assert {0x080, 0x181, 0x182, 0x201, 0x202, 0x77F} <= ids
    assert_kept_time(summary)
    if "kill" in summary["phases"]:
        assert_stopped_after_kill(summary)


def assert_stopped_after_kill(summary: dict) -> None:
    assert summary["kill_stop_after_ms"] <= kill_bound_ms(summary["kill_speed_mps"])
    assert summary["kill_speed_mps"] >= 0.1  # killed while the tracks were moving
    # the drives' consumers fired (EMCY 0x8130, quick stop) after the timeout, on the log's
    # clock, and by the timeout + margin (the guest once read 469.7 ms for 500 ms: the drives
    # stamped a heartbeat with the start of the simulator's step, before it arrived)
    consumer_ms = 1e3 * load_config(CONFIG).drives.heartbeat.consumer_timeout_s
    assert consumer_ms - CLOCKS_AGREE_MS <= summary["kill_emcy_first_after_last_heartbeat_ms"]
    assert summary["kill_emcy_after_last_heartbeat_ms"] <= consumer_ms + 1e3 * KILL_MARGIN_S


def last_json(path: Path) -> dict:
    return json.loads(path.read_text().splitlines()[-1])


@pytest.fixture(scope="module")
def vcan_somewhere() -> None:
    require_vcan_somewhere()


# Printed in every `make test` (pytest -rs), and expected: measured beside two busy loops on
# 2 cores (fresh clones, tests/ci_under_load.sh). Run in the real-time group, one test after
# another, the guest's run adds ~5.5 min to a make test of 14-17 min. Run beside the
# real-time tests, it does not survive them: with their SCHED_FIFO 1 kHz loops on the host,
# the guest's daemon read cycle compute p50 381 ms of world time at dilation 8 (3 s real;
# 9.6 ms beside the busy loops alone) and stopped on tracking_error (f0da724). `make hil`
# runs it (3 of 3 green beside two busy loops), and so does this file run on its own.
BESIDE_MAKE_TEST = ("the VM run is make hil's (or run this file alone): beside make test's "
                    "real-time tests the TCG guest stalls, after them it passes the 20 min "
                    "budget (issue 12)")


@pytest.mark.skipif("PYTEST_XDIST_WORKER" in os.environ, reason=BESIDE_MAKE_TEST)
@pytest.mark.timeout(VM_TIMEOUT_S + 120)
def test_hil_run_on_vcan0_tracks_in_world_time_and_stops_cleanly(vcan_somewhere: None,
                                                                 tmp_path: Path) -> None:
    """In the emulated guest the world runs at run_in_vm.GUEST_TIME_DILATION, so the host
    namespace run's bounds hold there too: the simulator keeps world time. The tracking
    phase only: the kill -9 phase doubles the guest's process start-ups, which cost minutes
    under emulation; `make hil` runs it in the guest, and the host namespace run below runs
    it here."""
    result = run_in_vm.run([*SCENARIO, "--out", str(tmp_path), "--phase", "track"], tmp_path,
                           timeout_s=VM_TIMEOUT_S, cwd=REPO)
    print(run_in_vm.report(result))
    assert result.status == 0, run_in_vm.explain(result, VM_TIMEOUT_S, 180)
    summary = last_json(tmp_path / "stdout.log")
    assert summary["time_dilation"] == run_in_vm.GUEST_TIME_DILATION
    assert_hil_summary(summary, tmp_path / "can.log")


def assert_kept_time(summary: dict) -> None:
    """The simulator kept its world's time, and so the error against the trajectory in time
    means what it says (hil_scenario's default bounds; its module doc says why)."""
    assert summary["sim_frozen_s"] <= summary["frozen_bound_s"] == 0.5
    assert summary["rms_position_error_m"] <= summary["rms_bound_m"] == 0.3


def multicast_configs(folder: Path) -> tuple[Path, Path]:
    """config/hil.yaml and config/hil-sim.yaml on udp_multicast, scenario paths absolute."""
    bus = {"interface": "udp_multicast", "channel": MULTICAST_GROUP, "bitrate": 1_000_000}
    daemon = yaml.safe_load(CONFIG.read_text())
    daemon["can"] = bus
    daemon["trajectory"]["scenario"] = str(CONFIG.parent / daemon["trajectory"]["scenario"])
    sim = yaml.safe_load(SIM_CONFIG.read_text())
    sim["sim"]["can"] = bus
    sim["sim"]["scenario"] = str(SIM_CONFIG.parent / sim["sim"]["scenario"])
    paths = folder / "hil.yaml", folder / "hil-sim.yaml"
    for path, data in zip(paths, (daemon, sim), strict=True):
        path.write_text(yaml.safe_dump(data))
    return paths


def test_hil_run_across_processes_on_the_host_in_a_loopback_only_namespace(tmp_path: Path
                                                                           ) -> None:
    """The same run on the host, in real time (the shipped HIL config's deadlines)."""
    config, sim_config = multicast_configs(tmp_path)
    cmd = [*SCENARIO, "--out", str(tmp_path), "--config", str(config), "--sim-config",
           str(sim_config)]
    try:
        with private_netns() as netns:
            done = subprocess.run(in_netns(netns, cmd), cwd=REPO, capture_output=True,
                                  text=True, timeout=TIMEOUT_S)
    except NetnsUnavailable as exc:
        unavailable(f"no private network namespace here: {exc}")
    print(done.stdout)
    assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads(done.stdout.splitlines()[-1])
    assert_hil_summary(summary, tmp_path / "can.log")
