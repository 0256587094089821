"""The loop's CPU account (loop_work_cpu_us_per_cycle): run_fixed_rate sums its thread's CPU
time from each deadline to the next wait, the ticker's wait left out."""

from daemon.runtime.loop import ZERO, CycleRecord, run_fixed_rate
from daemon.runtime.stats import LoopStats
from drivers.ports.samples import CrawlerSetpoint


class ThreeCycles:
    """A loop that drives for two cycles and stops at rest in the third."""

    def __init__(self) -> None:
        self.stats = LoopStats(0.001)
        self.stopping = False
        self.cycles = 0

    def cycle(self, now: float) -> CycleRecord:
        self.cycles += 1
        setpoint = ZERO if self.cycles >= 3 else CrawlerSetpoint(left_mps=0.1, right_mps=0.1)
        return CycleRecord(now, None, None, setpoint, None)

    def finished(self, now: float) -> bool:
        return self.cycles >= 3


class Ticks:
    def __init__(self) -> None:
        self.now = 0.0

    def wait(self) -> tuple[float, float, int]:
        self.now += 0.001
        return self.now, 0.0, 0


def test_work_cpu_counts_each_cycle_from_its_deadline_to_the_next_wait():
    cpu = iter(x * 1e-6 for x in (0, 40, 100, 130, 200, 260))  # two readings per cycle
    loop = ThreeCycles()
    run_fixed_rate(loop, Ticks(), lambda: False, clock=lambda: 0.0,  # type: ignore[arg-type]
                   cpu_clock=lambda: next(cpu))
    assert loop.cycles == loop.stats.cycles == 3
    assert abs(loop.stats.work_cpu_s - 130e-6) < 1e-12  # 40 + 30 + 60 µs; the waits' 100 not
