"""The machine's timing floor (daemon/runtime/floor.py): the Ticker alone, measured in the
same process and run as the loop it is set beside."""

import pytest

from daemon.runtime.floor import Floor, busy, measure_floor


def test_the_floor_runs_the_ticker_at_the_rate_and_reports_a_positive_jitter():
    floor = measure_floor(0.001, 0.5, work_us=100.0)
    # every period of the half second was run or counted as missed
    assert 450 <= floor.cycles + floor.misses <= 501
    assert floor.jitter_p99_us > 0  # the 1 µs bins' upper edge: a real wake-up is never exact
    assert floor.work_us == 100.0


def test_busy_work_holds_the_cpu_for_its_time():
    readings = [0.0, 0.00004, 0.00009, 0.00011, 0.5]
    busy(0.0001, lambda: readings.pop(0))
    assert readings == [0.5]  # it read the clock until 100 µs had passed, and then stopped


def test_the_loop_is_set_beside_its_floor_as_ratio_and_excess():
    floor = Floor(work_us=200.0, cycles=10_000, jitter_p99_us=70.0, misses=10)
    figures = floor.beside(loop_jitter_p99_us=140.0, loop_miss_ratio=0.0015, key="loop")
    assert figures == {"loop_floor_jitter_p99_us": 70.0, "loop_jitter_ratio": 2.0,
                       "loop_floor_miss_ratio": 0.001,
                       "loop_miss_excess": pytest.approx(0.0005)}
