"""Fixed-rate ticker and loop statistics, on a fake clock."""

import pytest

from daemon.runtime.stats import Histogram, LoopStats
from daemon.runtime.ticker import Ticker


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        self.now += 1e-6  # reading the clock takes a microsecond
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds + (20e-6 if seconds > 0 else 2e-6)  # the kernel overshoots


def test_ticker_keeps_absolute_deadlines():
    clock = FakeClock()
    ticker = Ticker(0.001, clock, clock.sleep)
    start = clock.now
    for _k in range(1, 501):
        now, late, missed = ticker.wait()
        assert missed == 0
        assert 0 <= late < 5e-6
        clock.now += 0.0004  # the cycle's work
    assert now - start == pytest.approx(0.5, abs=1e-5)


def test_overrun_skips_and_counts_missed_deadlines():
    clock = FakeClock()
    ticker = Ticker(0.001, clock, clock.sleep)
    ticker.wait()
    clock.now += 0.0035  # a cycle that took 3.5 periods
    now, _late, missed = ticker.wait()
    assert missed == 2
    now2, _late2, missed2 = ticker.wait()
    assert missed2 == 0
    assert now2 - now == pytest.approx(0.0005, abs=1e-5)


def test_histogram_percentiles_in_bounded_memory():
    h = Histogram(limit_us=1000)
    for v in range(1000):
        h.add(float(v))
    for _ in range(10):
        h.add(5000.0)
    assert h.percentile(0.5) == pytest.approx(505, abs=1)  # 1010 values, median 504.5
    assert h.percentile(0.999) == 5000.0
    assert len(h.bins) == 1000


def test_stats_summary():
    s = LoopStats(period_s=0.001)
    for i in range(100):
        s.record_cycle(lateness_s=i * 1e-6, compute_s=50e-6, missed=1 if i == 99 else 0)
    s.count("can_frames_rx", 3)
    out = s.summary()
    assert out["cycles"] == 100
    assert out["deadline_misses"] == 1
    assert out["period_jitter_p99_us"] == 99.0
    assert out["cycle_compute_p99_us"] == 51.0
    assert out["can_frames_rx"] == 3
    assert out["loop_rate_hz"] == 1000.0


class OneStep:
    """A simulated vehicle that records its first step and stops the pacer."""

    def __init__(self) -> None:
        import threading

        self.stop = threading.Event()
        self.steps: list[float] = []

    def step(self, now_s: float) -> None:
        self.steps.append(now_s)
        self.stop.set()


def test_daemon_and_vehicle_deadlines_are_half_a_period_apart():
    """The daemon's ticker runs on the k·period grid of the clock and the simulated
    vehicle's pacer half a period after it, whenever each starts: in one interpreter the
    vehicle steps while the daemon's loop sleeps."""
    from sim.hardware.realtime import run_realtime

    for start in (100.0000004, 100.0003, 100.00095):
        clock = FakeClock()
        clock.now = start
        now, _late, _missed = Ticker(0.001, clock, clock.sleep).wait()
        assert (now % 0.001) < 5e-6 or (now % 0.001) > 0.001 - 5e-6
        assert 0.0001 <= now - start <= 0.0011

        clock.now = start
        vehicle = OneStep()
        run_realtime(vehicle, vehicle.stop, 1000.0, clock, sleep=clock.sleep)
        assert abs(vehicle.steps[0] % 0.001 - 0.0005) < 3e-5
