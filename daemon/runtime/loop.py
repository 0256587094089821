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

from daemon.core.controllers import Controller, ControllerTuning
from daemon.core.limiter import SetpointLimiter, SetpointLimits
from daemon.core.path import PathTrajectory
from daemon.core.trajectory import DesiredState, SplineTrajectory
from daemon.estimation.interface import Estimate, StateEstimator
from daemon.estimation.tuning import EstimatorTuning
from daemon.runtime.gc_slack import SlackCollector
from daemon.runtime.orders import Order
from daemon.runtime.stats import LoopStats
from daemon.runtime.ticker import Ticker
from daemon.safety.monitor import SafetyMonitor, ramp_down
from daemon.safety.states import MOVING, State
from drivers.ports.drives import TrackDrives
from drivers.ports.samples import CrawlerSetpoint, GnssFix, ImuSample, TrackSample
from drivers.ports.sensors import SensorSource

ZERO = CrawlerSetpoint(left_mps=0.0, right_mps=0.0)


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
                 controller: Controller, trajectory: SplineTrajectory | PathTrajectory,
                 limiter: SetpointLimiter,
                 stats: LoopStats, start_s: float, safety: SafetyMonitor | None = None
                 ) -> None:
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
        self.stop_cause = "stop requested"
        self.safety = safety
        # The trajectory's clock runs only while tracking (at the reduced speed's rate while
        # degraded), so after a stop and a recovery tracking resumes where it stopped.
        self.elapsed_s = 0.0
        self._last_now = start_s
        # Under a ground station (gcs.autostart false, daemon/runtime/orders.py): the run
        # never ends by itself, and `holding` stops the vehicle until an order with a path.
        self.endless = False
        self.holding = False
        self.order: Order | None = None

    def obey(self) -> None:
        """From now on orders say what to drive: hold at rest until one comes."""
        self.endless = self.holding = True

    def follow(self, order: Order, elapsed_s: float) -> None:
        """Between two cycles (OrderSlot.apply): follow the order's trajectory from
        `elapsed_s` into it, or stop. Controllers that look along the path (pure pursuit,
        rover-pivot) are given it too."""
        traj = order.trajectory
        if traj is not None:
            self.trajectory = traj
            self.elapsed_s = elapsed_s
            if hasattr(self.controller, "trajectory"):
                self.controller.trajectory = traj
        self.holding = traj is None
        self.order = order

    def retune(self, *, controller: ControllerTuning | None = None,
               estimator: EstimatorTuning | None = None,
               limits: SetpointLimits | None = None) -> None:
        """A live reload's new settings (daemon/reload/rules.py), between two cycles: each
        component given one takes its part; the keywords are the config's live sections."""
        if controller is not None:
            self.controller.retune(controller)
        if estimator is not None:
            self.estimator.retune(estimator)
        if limits is not None:
            self.limiter.retune(limits)

    def trajectory_time(self, now: float) -> float:
        return self.trajectory.start_s + self.elapsed_s

    def finished(self, now: float) -> bool:
        """The trajectory is done and the run may end (never while obeying a GCS)."""
        return not self.endless and self.trajectory_time(now) >= self.trajectory.end_s

    def _drain_sensors(self) -> tuple[ImuSample | None, bool]:
        imu = None
        fix_arrived = False
        for sample in self.sensors.poll():
            if isinstance(sample, ImuSample):
                imu = sample
            elif isinstance(sample, GnssFix):
                self.fixes.append(sample)
                fix_arrived = True
        return imu, fix_arrived

    def _advance_clock(self, now: float, state: State) -> None:
        dt = max(0.0, now - self._last_now)
        self._last_now = now
        if state is State.TRACKING:
            self.elapsed_s += dt
        elif state is State.DEGRADED and self.safety is not None:
            self.elapsed_s += dt * self.safety.settings.degraded_speed_ratio

    def cycle(self, now: float) -> CycleRecord:
        """One period's work; returns what it did."""
        track = self.drives.poll()
        if track is None:
            self.stats.count("track_samples_missing")
        else:
            self.track = track
        # The filter takes a fix in a cycle after the one that decoded it: decoding (~40 µs)
        # and fusing one (~100 µs) never add up in one cycle, and the fix enters at its time
        # of validity, not of arrival, so the period it waits costs the estimate nothing.
        queued = bool(self.fixes)
        imu, fix_arrived = self._drain_sensors()
        safety = self.safety
        state = State.TRACKING if safety is None else safety.state
        enabled = state is State.READY and safety is not None and self.drives.recover_step()
        self._advance_clock(now, state)
        estimate = desired = fix = None
        if self.track is not None:
            fix = self.fixes.popleft() if queued else None
            estimate = self.estimator.step(now, self.track, imu, fix)
            if state in MOVING and not self.stopping and not self.holding \
                    and not self.finished(now):
                desired = self.trajectory.at(self.trajectory_time(now))
        if safety is not None:
            if self.stopping:
                safety.supervisor.request_stop(now, self.stop_cause)
            before = state
            state = safety.step(now, imu, fix_arrived, self.estimator, estimate, desired,
                                self.limiter.last, self.stats.deadline_misses, enabled)
            self._on_transition(before, state)
        setpoint = self.limiter.apply(self._command(state, desired, estimate))
        self.drives.send(setpoint)
        self.drives.sync()
        self.drives.heartbeat(now)
        if state is State.TRACKING and self.stopping:
            state = State.STOPPING
        return CycleRecord(now, desired if state in MOVING else None, estimate, setpoint,
                           track, str(state))

    def _command(self, state: State, desired: DesiredState | None,
                 estimate: Estimate | None) -> CrawlerSetpoint:
        """This cycle's command before the limiter, by the supervisor's state."""
        if self.stopping and self.safety is None:
            return ZERO
        if self.safety is not None and (state is State.STOPPING or self.holding):
            step = self.safety.settings.stop_decel_mps2 * self.stats.period_s
            return ramp_down(self.limiter.last, step)
        if state not in MOVING or desired is None or estimate is None or self.stopping:
            return ZERO
        command = self.controller.command(desired.t_s, desired, estimate.pose, estimate.model)
        if state is State.DEGRADED and self.safety is not None:
            k = self.safety.settings.degraded_speed_ratio
            command = CrawlerSetpoint(left_mps=command.left_mps * k,
                                      right_mps=command.right_mps * k)
        return command

    def _on_transition(self, before: State, after: State) -> None:
        """Drive commands that go with a state change: quick stop once the ramp reached
        zero; a fresh start for the rate limiter when tracking resumes."""
        if before is after:
            return
        if after is State.FAULT:
            self.drives.quick_stop()
        elif after is State.TRACKING and before is State.READY:
            self.limiter.reset()


def run_fixed_rate(loop: ControlLoop, ticker: Ticker, should_stop: Callable[[], bool],
                   on_cycle: Callable[[CycleRecord], None] | None = None,
                   clock: Callable[[], float] = time.monotonic,
                   gc_slack: SlackCollector | None = None,
                   cpu_clock: Callable[[], float] = time.thread_time) -> None:
    """Run cycles on the ticker's deadlines until `should_stop()`; statistics into loop.stats.

    After `should_stop()` turns true the loop keeps cycling, commanding zero through the
    limiter's deceleration, until both tracks' setpoints are zero. With `gc_slack` (its
    block entered before the ticker was made), Python's garbage collector runs between
    cycles only. stats.work_cpu_s sums `cpu_clock` (the thread's CPU time) from each
    deadline to the next wait: the work of the cycles without the ticker's sleep and spin,
    and without the time the thread waited for the GIL or was preempted.
    """
    stats = loop.stats
    while True:
        now, late, missed = ticker.wait()
        cpu_s = cpu_clock()
        record = loop.cycle(now)
        stats.record_cycle(late, clock() - now, missed)
        if on_cycle is not None:
            on_cycle(record)
        if should_stop() or loop.finished(now):
            loop.stopping = True
        sp = record.setpoint
        done = loop.stopping and sp.right_mps == 0.0 and sp.left_mps == 0.0
        if gc_slack is not None and not done:
            gc_slack.after_cycle(now)
        stats.work_cpu_s += cpu_clock() - cpu_s
        if done:
            return
