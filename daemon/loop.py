"""One cycle of the real-time loop, and the fixed-rate driver around it.

`ControlLoop.cycle(now)` is the whole per-period work: drain the drives and the sensors
without blocking, run the estimator and the controller, and send the setpoint. It never
sleeps and never raises on what the drives or sensors deliver; it takes the clock's reading
as an argument, so a test runs it in lockstep with a simulator.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from daemon.estimate import Estimate, StateEstimator
from daemon.kinematics import VirtualModel
from daemon.limits import SetpointLimiter
from daemon.samples import CrawlerSetpoint, GnssFix, ImuSample, Pose, TrackSample
from daemon.stats import LoopStats
from daemon.ticker import Ticker
from daemon.trajectory import DesiredState, SplineTrajectory
from drivers.drive_interface import TrackDrives

ZERO = CrawlerSetpoint(0.0, 0.0)


class SensorSource(Protocol):
    def poll(self) -> list[object]:
        """Everything that arrived since the last call, decoded; never raises."""
        ...


class Controller(Protocol):
    fixed_model: VirtualModel | None

    def command(self, t: float, desired: DesiredState, pose: Pose,
                model: VirtualModel) -> CrawlerSetpoint: ...


@dataclass(frozen=True, slots=True)
class CycleRecord:
    """What one cycle saw and did, for telemetry and scoring."""

    t_s: float
    desired: DesiredState | None
    estimate: Estimate | None
    setpoint: CrawlerSetpoint
    track: TrackSample | None
    state: str = "tracking"  # the daemon's state this cycle, for telemetry and STATUS=


class ControlLoop:
    """Estimator + controller between the drives and the sensors (DESIGN.md §1, §3)."""

    def __init__(self, drives: TrackDrives, sensors: SensorSource, estimator: StateEstimator,
                 controller: Controller, trajectory: SplineTrajectory, limiter: SetpointLimiter,
                 stats: LoopStats, start_s: float) -> None:
        self.drives = drives
        self.sensors = sensors
        self.estimator = estimator
        self.controller = controller
        self.trajectory = trajectory
        self.limiter = limiter
        self.stats = stats
        self.start_s = start_s
        self.track: TrackSample | None = None
        self.fixes: deque[GnssFix] = deque(maxlen=8)
        self.stopping = False

    def trajectory_time(self, now: float) -> float:
        return self.trajectory.start_s + now - self.start_s

    def finished(self, now: float) -> bool:
        return self.trajectory_time(now) >= self.trajectory.end_s

    def _drain_sensors(self) -> ImuSample | None:
        imu = None
        for sample in self.sensors.poll():
            if isinstance(sample, ImuSample):
                imu = sample
            elif isinstance(sample, GnssFix):
                self.fixes.append(sample)
        return imu

    def cycle(self, now: float) -> CycleRecord:
        """One period's work; returns what it did."""
        track = self.drives.poll()
        if track is None:
            self.stats.count("track_samples_missing")
        else:
            self.track = track
        imu = self._drain_sensors()
        estimate = desired = None
        command = ZERO
        if self.track is not None:
            fix = self.fixes.popleft() if self.fixes else None
            estimate = self.estimator.step(now, self.track, imu, fix)
            if not self.stopping and not self.finished(now):
                desired = self.trajectory.at(self.trajectory_time(now))
                command = self.controller.command(desired.t_s, desired, estimate.pose,
                                                  estimate.model)
        setpoint = self.limiter.apply(command)
        self.drives.send(setpoint)
        self.drives.sync()
        self.drives.heartbeat(now)
        return CycleRecord(now, desired, estimate, setpoint, track,
                           "stopping" if self.stopping else "tracking")


def run_fixed_rate(loop: ControlLoop, ticker: Ticker, should_stop: Callable[[], bool],
                   on_cycle: Callable[[CycleRecord], None] | None = None,
                   clock: Callable[[], float] = time.monotonic) -> None:
    """Run cycles on the ticker's deadlines until `should_stop()`; statistics into loop.stats.

    After `should_stop()` turns true the loop keeps cycling, commanding zero through the
    limiter's deceleration, until both tracks' setpoints are zero.
    """
    stats = loop.stats
    while True:
        now, late, missed = ticker.wait()
        record = loop.cycle(now)
        stats.record_cycle(late, clock() - now, missed)
        if on_cycle is not None:
            on_cycle(record)
        if should_stop() or loop.finished(now):
            loop.stopping = True
        sp = record.setpoint
        if loop.stopping and sp.right_mps == 0.0 and sp.left_mps == 0.0:
            return
