"""A declared time dilation (daemon/runtime/timebase.py): world time is CLOCK_MONOTONIC / D in
every process of a run, a world second of sleep is D real ones, and a real vehicle's bus
refuses it. (The dilated HIL run itself: tests/test_hil_run.py.)"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from daemon import exit_codes
from daemon.runtime.ticker import Ticker
from daemon.runtime.timebase import Timebase, simulated_bus

REPO = Path(__file__).resolve().parents[1]
CRAWLERD = str(Path(sys.executable).parent / "crawlerd")


def test_world_time_is_the_shared_clock_divided_by_the_dilation() -> None:
    world = Timebase(4.0)
    before = time.monotonic()
    now = world.clock()
    after = time.monotonic()
    assert before / 4.0 <= now <= after / 4.0  # another process computes the same reading
    assert Timebase().clock is time.monotonic and Timebase().sleep is time.sleep


def test_a_world_period_takes_dilation_times_as_long_in_real_time() -> None:
    """A 20 ms world tick at D = 5 is 100 ms of real time, slept, not spun: the lower bound
    is exact; the upper one allows a busy machine 2 s of scheduling delay."""
    world = Timebase(5.0)
    ticker = Ticker(0.02, world.clock, world.sleep)
    first = ticker.next_s  # world time of the first deadline
    began, cpu = time.monotonic(), time.process_time()
    for _ in range(4):
        ticker.wait()
    ended, spent = time.monotonic(), time.process_time() - cpu
    assert ended >= (first + 3 * 0.02) * 5.0  # the fourth deadline, in real time
    assert ended - began <= 4 * 0.1 + 2.0
    assert spent < 0.5 * (ended - began)  # the spin is 150 µs of world time, not a period


@pytest.mark.parametrize("dilation", [0.5, 0.0, -1.0, 101.0, float("nan"), float("inf")])
def test_a_dilation_outside_one_to_a_hundred_is_refused(dilation: float) -> None:
    with pytest.raises(ValueError, match="time dilation"):
        Timebase(dilation)


def test_only_a_simulators_bus_takes_a_dilation() -> None:
    assert simulated_bus("virtual", "crawlerd")
    assert simulated_bus("udp_multicast", "239.74.163.2")
    assert simulated_bus("socketcan", "vcan0")
    assert not simulated_bus("socketcan", "can0")
    assert not simulated_bus("pcan", "PCAN_USBBUS1")


def test_crawlerd_run_refuses_a_dilation_on_a_real_vehicles_bus() -> None:
    """Exit 78 (config) before a bus is opened: the drives would quick-stop on a heartbeat D
    times too slow, or worse, follow setpoints of a loop D times too slow."""
    done = subprocess.run([CRAWLERD, "run", "--config", "config/vehicle.example.yaml",
                           "--time-dilation", "4"], cwd=REPO, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == exit_codes.CONFIG, done.stderr
    assert "--time-dilation 4: can is socketcan can0" in done.stderr
    bad = subprocess.run([CRAWLERD, "run", "--config", "config/hil.yaml", "--time-dilation",
                          "0.5"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert bad.returncode == exit_codes.USAGE and "outside [1, 100]" in bad.stderr


def test_crawlerd_sim_refuses_a_dilation_on_a_bus_that_is_not_a_simulators(tmp_path: Path
                                                                          ) -> None:
    config = tmp_path / "sim.yaml"
    text = (REPO / "config" / "hil-sim.yaml").read_text()
    config.write_text(text.replace("channel: vcan0", "channel: can0"))
    done = subprocess.run([CRAWLERD, "sim", "--config", str(config), "--time-dilation", "8"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == exit_codes.CONFIG, done.stderr
    assert "sim.can is socketcan can0" in done.stderr
