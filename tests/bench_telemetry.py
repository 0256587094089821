"""Telemetry's cost on the loop thread: `python -m tests.bench_telemetry` prints JSON.

A 1 kHz loop on the daemon's Ticker hands each cycle's record to TelemetryLog.append exactly
as Daemon.run does, while the writer thread formats and writes them to a file; the time of
the append call is the per-cycle cost (target ≤ 10 % of the 1 ms budget: 100 µs at p99). The
loop's start lateness is measured with the writer and, for comparison, without telemetry,
since the writer's share of the GIL shows up there rather than in the call. The switch
interval is Python's default, as under `crawlerd run`. The CAN log's cost to the loop is
its bus.send on the virtual bus with and without the log's extra handle and Notifier.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import can

from daemon.core.kinematics import VirtualModel
from daemon.core.trajectory import DesiredState
from daemon.estimation.interface import Estimate
from daemon.runtime.loop import CycleRecord
from daemon.runtime.stats import Histogram, LoopStats
from daemon.runtime.ticker import Ticker
from daemon.telemetry.can_log import CanLog
from daemon.telemetry.writer import RotatingCsv, TelemetryLog
from drivers.ports.samples import BodyVelocity, CrawlerSetpoint, Pose, TrackSample

PERIOD_S = 1e-3


def make_record(t: float) -> CycleRecord:
    """A tracking cycle's record, built as the loop builds one (new objects each cycle)."""
    return CycleRecord(
        t, DesiredState(t, 0.5 * t, 0.1, 0.2, 0.5, 0.05, 0.0, 0.0),
        Estimate(t, Pose(x_m=0.5 * t, y_m=0.11, theta_rad=0.21),
                 BodyVelocity(vx_mps=0.5, vy_mps=0.01, omega_radps=0.05),
                 VirtualModel(0.01, -0.02, 0.45)),
        CrawlerSetpoint(left_mps=0.48, right_mps=0.52),
        TrackSample(t_s=t, left_speed_mps=0.47, right_speed_mps=0.51), "tracking")


def run_loop(seconds: float, log: TelemetryLog | None) -> tuple[Histogram, LoopStats]:
    """(append cost histogram, loop stats) of a 1 kHz loop of `seconds`."""
    stats = LoopStats(PERIOD_S)
    cost = Histogram()
    ticker = Ticker(PERIOD_S)
    end = time.monotonic() + seconds
    now = 0.0
    while now < end:
        now, late, missed = ticker.wait()
        record = make_record(now)
        stats.record_cycle(late, time.monotonic() - now, missed)
        if log is not None:
            t0 = time.perf_counter()
            s = stats
            log.append(record, s.cycles, s.last_lateness_s, s.last_compute_s, s.last_missed)
            cost.add((time.perf_counter() - t0) * 1e6)
    return cost, stats


def send_cost(seconds: float, can_log: Path | None) -> Histogram:
    """The loop's bus.send of 3 frames a cycle at 1 kHz on a virtual bus with a drive-side
    handle, and with `can_log` also the CAN log's handle and its Notifier writing it."""
    channel = f"bench-telemetry-{can_log is not None}"
    loop_bus = can.Bus(interface="virtual", channel=channel)
    drive_bus = can.Bus(interface="virtual", channel=channel)
    traffic = CanLog({"interface": "virtual", "channel": channel}, can_log, 50_000_000,
                     2) if can_log else None
    frames = [can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False)
              for i in (0x201, 0x202, 0x80)]
    cost = Histogram()
    ticker = Ticker(PERIOD_S)
    end = time.monotonic() + seconds
    while ticker.wait()[0] < end:
        for frame in frames:
            t0 = time.perf_counter()
            loop_bus.send(frame)
            cost.add((time.perf_counter() - t0) * 1e6)
        while drive_bus.recv(0) is not None:
            pass
    if traffic is not None:
        traffic.close()
    loop_bus.shutdown()
    drive_bus.shutdown()
    return cost


def telemetry_cost(seconds: float = 10.0) -> dict[str, float | int]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "telemetry.csv"
        log = TelemetryLog(RotatingCsv(path, 50_000_000, 2))
        cost, stats = run_loop(seconds, log)
        log.close()
        size = path.stat().st_size
    _, base = run_loop(seconds, None)
    with tempfile.TemporaryDirectory() as tmp:
        with_log = send_cost(seconds / 2, Path(tmp) / "can.log")
    without = send_cost(seconds / 2, None)
    return {
        "telemetry_cost_us_p99": cost.percentile(0.99),
        "telemetry_cost_us_max": round(cost.max_us, 1),
        "telemetry_loop_jitter_p99_us": stats.jitter.percentile(0.99),
        "no_telemetry_loop_jitter_p99_us": base.jitter.percentile(0.99),
        "telemetry_rows": log.rows_written,
        "telemetry_dropped": log.dropped,
        "telemetry_bytes_per_row": round(size / max(1, log.rows_written), 1),
        "can_log_send_cost_us_p99": with_log.percentile(0.99),
        "no_can_log_send_cost_us_p99": without.percentile(0.99),
    }


if __name__ == "__main__":
    print(json.dumps(telemetry_cost(), indent=2))
