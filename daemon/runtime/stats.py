"""Loop statistics in bounded memory: streaming histograms for jitter and compute time.

A 30-minute run at 1 kHz is 1.8 million cycles; percentiles come from fixed 1 µs bins
(up to 20 ms, then an overflow bin), so memory does not grow with the run.
"""

from __future__ import annotations

from dataclasses import dataclass, field


class Histogram:
    """Counts of values in [0, limit_us) with 1 µs bins, plus an overflow count and the max."""

    def __init__(self, limit_us: int = 20_000) -> None:
        self.bins = [0] * limit_us
        self.overflow = 0
        self.count = 0
        self.max_us = 0.0

    def add(self, value_us: float) -> None:
        self.count += 1
        if value_us > self.max_us:
            self.max_us = value_us
        i = int(value_us) if value_us > 0 else 0
        if i < len(self.bins):
            self.bins[i] += 1
        else:
            self.overflow += 1

    def percentile(self, q: float) -> float:
        """Upper edge of the bin holding the q-quantile (µs); max for the overflow."""
        if self.count == 0:
            return 0.0
        rank = q * self.count
        seen = 0
        for i, n in enumerate(self.bins):
            seen += n
            if seen >= rank:
                return float(i + 1)
        return self.max_us


@dataclass
class LoopStats:
    """What the fixed-rate loop reports: timing, deadline misses and frame counters."""

    period_s: float
    cycles: int = 0
    deadline_misses: int = 0
    jitter: Histogram = field(default_factory=Histogram)
    compute: Histogram = field(default_factory=Histogram)
    counters: dict[str, int] = field(default_factory=dict)
    last_lateness_s: float = 0.0  # the last cycle's, for the per-cycle telemetry row
    last_compute_s: float = 0.0
    last_missed: int = 0
    work_cpu_s: float = 0.0  # the loop thread's CPU time from each deadline to the next wait

    def record_cycle(self, lateness_s: float, compute_s: float, missed: int) -> None:
        """One cycle: how late it started, how long its work took, deadlines it skipped."""
        self.cycles += 1
        self.last_lateness_s, self.last_compute_s, self.last_missed = lateness_s, compute_s, missed
        self.deadline_misses += missed
        self.jitter.add(abs(lateness_s) * 1e6)
        self.compute.add(compute_s * 1e6)

    def count(self, name: str, n: int = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + n

    def summary(self) -> dict[str, float | int]:
        return {
            "cycles": self.cycles,
            "loop_rate_hz": round(1.0 / self.period_s, 3),
            "period_jitter_p99_us": self.jitter.percentile(0.99),
            "period_jitter_max_us": round(self.jitter.max_us, 1),
            "cycle_compute_p50_us": self.compute.percentile(0.5),
            "cycle_compute_p99_us": self.compute.percentile(0.99),
            "deadline_misses": self.deadline_misses,
            **self.counters,
        }
