"""`crawlerd run`: the daemon on the vehicle. The imperative shell around ControlLoop.

Start: open the CAN bus, bring both drives to operation enabled, wait until the GPS/IMU link
delivers, then track. Stop (SIGTERM/SIGINT, or the trajectory's end): ramp both tracks to
zero within the configured deceleration, disable the drives, exit 0.

Under a ground station (`gcs.autostart: false`) the loop runs from the same start but
drives nothing until the GCS arms it and gives it a mode: it waits disarmed (drives enabled
at zero), follows the orders the GCS thread hands it between cycles (daemon/runtime/
orders.py), and ends only on SIGTERM/SIGINT, never when a mission does.
"""

from __future__ import annotations

import gc
import logging
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import can

from daemon.config.schema import CrawlerdConfig
from daemon.core.path import PathTrajectory
from daemon.core.trajectory import SplineTrajectory
from daemon.gcs.observe import LoopView
from daemon.gcs.runner import Boundary
from daemon.reload.rules import Plan
from daemon.reload.sighup import Pending, TuningSlot
from daemon.runtime.gc_slack import SlackCollector
from daemon.runtime.loop import ZERO, ControlLoop, CycleRecord, run_fixed_rate
from daemon.runtime.orders import OrderSlot
from daemon.runtime.scheduling import realtime
from daemon.runtime.stats import LoopStats
from daemon.runtime.ticker import Ticker
from daemon.safety.monitor import SafetyMonitor, ramp_down
from daemon.safety.states import State
from daemon.service import assembly
from daemon.telemetry.writer import TelemetryLog
from drivers.can.bus import open_can_bus
from drivers.mavlink.decode import REJECTION_KEYS
from drivers.ports.drives import DriveError
from drivers.ports.geometry import position_error_m
from drivers.ports.samples import CrawlerSetpoint, GnssFix, ImuSample, Pose

log = logging.getLogger("crawlerd")

AT_START_M = 0.1  # a first fix this close to the trajectory's start (or 3 σ) starts there
RELEASE_TIMEOUT_S = 1.0  # after the stop: how long the drives may take to report at rest
AT_REST_MPS = 5e-4  # a belt slower than this is at rest: the drives may be disabled
SETTLE_TIMEOUT_S = 1.0  # how long zero is held for the belts to come to rest before that


class StartError(RuntimeError):
    """The daemon could not start tracking; the vehicle has not moved."""


class Daemon:
    """Owns the bus, the drives, the sensor link and the loop for one run."""

    def __init__(self, config: CrawlerdConfig, trajectory: SplineTrajectory | PathTrajectory,
                 clock: Callable[[], float] = time.monotonic,
                 bus: can.BusABC | None = None, telemetry: TelemetryLog | None = None,
                 config_dir: Path = Path(),
                 sleep: Callable[[float], None] = time.sleep) -> None:
        """Every part is built here, before a drive is enabled (daemon/service/assembly.py):
        what fails to build fails before the vehicle can move. `clock` and `sleep` are the
        run's timebase (daemon/runtime/timebase.py): the loop's ticks sleep on `sleep`."""
        self.config = config
        self.telemetry = telemetry
        self.trajectory = trajectory
        self.clock = clock
        self.sleep = sleep
        self.controller = assembly.build_control(config, trajectory)
        self.bus = bus or open_can_bus(**config.can.bus_kwargs())
        self.stats = LoopStats(config.loop.period_s)
        self.drives = assembly.build_drives(config, self.bus, clock)
        self.sensors = assembly.build_sensors(config, clock)
        self.stop_requested = threading.Event()
        self.tuning = TuningSlot()  # live reloads (daemon/reload/sighup.py), applied between cycles
        self.start_s: float | None = None
        self.failure: str | None = None
        self.safety: SafetyMonitor | None = None
        self.loop: ControlLoop | None = None
        self.gc_slack: SlackCollector | None = None
        self.resume: tuple[float, Pose] | None = None  # start_point(): trajectory time, pose
        self.loop_cpu_s: float | None = None  # the loop thread's CPU time over run()'s loop
        self.last_record: CycleRecord | None = None  # the GCS thread's view of the loop
        self.cycle_ends = Boundary()
        self.param_offers: deque[tuple[int, Pending]] = deque(maxlen=16)
        self.orders = OrderSlot()  # the GCS's modes, applied between cycles
        self.obeys_gcs = config.gcs.connection is not None and not config.gcs.autostart
        self.gcs = assembly.build_gcs(config, config_dir, clock, self.loop_view,
                                      self._offer_plan, self.cycle_ends, self.orders.offer)
        if self.gcs is not None:
            self.gcs.start()

    def loop_view(self) -> LoopView:
        """The loop's state for the GCS thread: references, no copies (daemon/gcs/observe.py)."""
        left, right, _ = self.drives.health()
        loop = self.loop
        fix = loop.fixes[-1] if loop is not None and loop.fixes else None
        order = None if loop is None else loop.order  # before its clock: observe.LoopView
        return LoopView(self.last_record, self.safety, self.sensors.frame,
                        left.enabled and right.enabled and not (left.fault or right.fault),
                        fix, order,
                        0.0 if loop is None else loop.elapsed_s)

    def _offer_plan(self, plan: Plan) -> None:
        """A PARAM_SET's plan goes to the loop as a reload's does; kept with the loop's cycle
        count at its acceptance, for how soon the loop applied it (`Pending.done`)."""
        pending = Pending(plan)
        self.param_offers.append((self.stats.cycles, pending))
        self.tuning.offer(pending)

    def mavlink_heartbeat_s(self) -> float | None:
        """Arrival of the latest MAVLink HEARTBEAT from any system (None before one)."""
        return self.sensors.last_heartbeat_s

    def bring_up(self) -> None:
        # Everything allocated so far (libraries, config, buffers) lives for the run: out of the
        # collector's sight, a full collection no longer walks it (gen-2 collections of up to
        # 0.5 s were measured in the demo without). Done here because no drive watches the
        # daemon's heartbeat yet: a collection later would starve it.
        gc.collect()
        gc.freeze()
        log.info("bringing up drives %d (left) and %d (right)", self.config.drives.left_node_id,
                 self.config.drives.right_node_id)
        try:
            self.drives.bring_up(self.config.drives.bring_up_timeout_s)
        except DriveError as exc:
            raise StartError(f"drives did not enable: {exc}") from exc
        self.drives.heartbeat(self.clock())
        log.info("drives enabled")

    def wait_for_sensors(self) -> tuple[GnssFix, ImuSample]:
        """Block (keeping the drives' heartbeat alive) until a GNSS fix and an IMU sample came.
        The drives are enabled by now: if the sensors do not come, they are disabled again
        before StartError leaves."""
        try:
            return self._wait_for_sensors()
        except BaseException:
            self.release_drives()
            raise

    def _wait_for_sensors(self) -> tuple[GnssFix, ImuSample]:
        deadline = self.clock() + self.config.mavlink.sensor_timeout_s
        fix = imu = None
        while fix is None or imu is None:
            now = self.clock()
            if now > deadline:
                raise StartError(
                    f"no {'GNSS fix' if fix is None else 'IMU sample'} on "
                    f"{self.config.mavlink.connection} within "
                    f"{self.config.mavlink.sensor_timeout_s} s")
            for sample in self.sensors.poll():
                if isinstance(sample, GnssFix):
                    fix = sample
                elif isinstance(sample, ImuSample):
                    imu = sample
            self.drives.poll()
            self.drives.send(ZERO)
            self.drives.heartbeat(now)
            time.sleep(0.005)
        log.info("sensors live: GNSS fix at (%.2f, %.2f) m, σ %.2f m", fix.east_m, fix.north_m,
                 fix.sigma_m)
        self.resume = self.start_point(fix)
        return fix, imu

    def start_point(self, fix: GnssFix) -> tuple[float, Pose]:
        """Where tracking starts: the trajectory's start if the first fix puts the vehicle
        there; else (after a restart mid-run, say) the trajectory time nearest the vehicle,
        with the estimator at the fix and the path's heading there. A vehicle off the path
        by more than safety.max_tracking_error_m does not start (StartError)."""
        traj = self.trajectory
        d = traj.at(traj.start_s)
        off = position_error_m(d.x_m, d.y_m, fix.east_m, fix.north_m)
        if off <= max(AT_START_M, 3.0 * fix.sigma_m):
            return traj.start_s, Pose(x_m=d.x_m, y_m=d.y_m, theta_rad=d.theta_rad)
        if self.obeys_gcs:  # the path is the GCS's: the config's only says the heading
            log.info("waiting for the GCS at (%.2f, %.2f) m, heading %.1f° (the trajectory's "
                     "start heading)", fix.east_m, fix.north_m, math.degrees(d.theta_rad))
            return traj.start_s, Pose(x_m=fix.east_m, y_m=fix.north_m, theta_rad=d.theta_rad)
        t, dist = traj.nearest(fix.east_m, fix.north_m)
        bound = self.config.safety.max_tracking_error_m
        if dist > bound:
            raise StartError(f"the vehicle is at ({fix.east_m:.2f}, {fix.north_m:.2f}) m, "
                             f"{dist:.2f} m from the trajectory (safety.max_tracking_error_m "
                             f"= {bound} m): place it on the path")
        d = traj.at(t)
        log.warning("the vehicle is %.2f m from the trajectory's start, %.2f m from its path at "
                    "t = %.2f s: resuming there", off, dist, t)
        return t, Pose(x_m=fix.east_m, y_m=fix.north_m, theta_rad=d.theta_rad)

    def start_pose(self) -> Pose:
        """The trajectory's start pose (a run that skipped wait_for_sensors: tests)."""
        d = self.trajectory.at(self.trajectory.start_s)
        return Pose(x_m=d.x_m, y_m=d.y_m, theta_rad=d.theta_rad)

    def run(self, on_cycle: Callable[[CycleRecord], None] | None = None) -> LoopStats:
        """Track until stopped or the trajectory ends, then ramp to zero and disable.

        Faults on the way are the supervisor's (daemon/safety/states.py): it stops the vehicle,
        keeps the loop running and resumes where safe. `failure` is set when the run ends
        with the vehicle stopped by a fault it did not recover from.
        """
        c = self.config
        self.start_s = start_s = self.clock()
        self.safety = safety = assembly.build_safety(c, self.drives, self.mavlink_heartbeat_s,
                                                     start_s)
        safety.supervisor.ready(start_s)
        resume_t, pose = self.resume or (self.trajectory.start_s, self.start_pose())
        loop = ControlLoop(
            self.drives, self.sensors, assembly.build_estimator(c, start_s, pose),
            self.controller, self.trajectory, assembly.build_limiter(c), self.stats, start_s,
            safety)
        loop.elapsed_s = resume_t - self.trajectory.start_s
        if self.obeys_gcs:
            loop.obey()
        self.loop = loop
        log.info("%s at %.0f Hz", "waiting disarmed for the GCS" if self.obeys_gcs
                 else "tracking", self.config.loop.rate_hz)

        def each_cycle(record: CycleRecord) -> None:
            self.last_record = record
            self.cycle_ends.notify()
            self.tuning.apply(loop, record.t_s)
            self.orders.apply(loop, record.t_s)
            if self.telemetry is not None:
                s = self.stats
                self.telemetry.append(record, s.cycles, s.last_lateness_s, s.last_compute_s,
                                      s.last_missed)
            if on_cycle is not None:
                on_cycle(record)

        safety.supervisor.start(self.clock())
        error = None
        cpu_started = time.thread_time()
        try:
            with realtime(c.loop.realtime_priority, c.loop.lock_memory), \
                    SlackCollector(self.clock()) as self.gc_slack:
                run_fixed_rate(loop, Ticker(self.config.loop.period_s, self.clock, self.sleep),
                               self.stop_requested.is_set, each_cycle, self.clock,
                               self.gc_slack)
                self.loop_cpu_s = time.thread_time() - cpu_started
        except Exception as exc:  # a bug must not leave the tracks driving: ramp, disable
            log.critical("the loop raised %s: ramping the tracks to zero and disabling the "
                         "drives", type(exc).__name__, exc_info=True)
            error = f"internal error: {type(exc).__name__}: {exc}"
            self.ramp_to_zero(loop.limiter.last)
        finally:
            self.release_drives()
            self.failure = error or self.unrecovered_fault()
            log.info("stopped: %s", self.stats.summary())
        return self.stats

    def ramp_to_zero(self, last: CrawlerSetpoint) -> None:
        """From `last` to rest at safety.stop_decel_mps2, one setpoint per loop period, on
        the drives alone (the loop is what failed). A drive that raises ends the ramp: the
        disable comes next, and the drives' consumer heartbeat backs it."""
        c = self.config
        period = c.loop.period_s
        ticker = Ticker(period, self.clock, self.sleep)
        setpoint = last
        while setpoint.right_mps != 0.0 or setpoint.left_mps != 0.0:
            now, _, _ = ticker.wait()
            setpoint = ramp_down(setpoint, c.safety.stop_decel_mps2 * period)
            try:
                self.drives.poll()
                self._drives_alone(now, setpoint)
            except Exception:
                log.critical("the stop ramp failed: disabling the drives", exc_info=True)
                return

    def release_drives(self) -> None:
        """Hold zero until the belts are at rest, disable both drives, then stop them
        watching the daemon's heartbeat. A disabled power stage lets its belt coast
        (0x605C/0x605E): disabled while still turning, the vehicle would roll on."""
        self.hold_until_at_rest()
        self.drives.disable()
        for kept in self.drives.release(RELEASE_TIMEOUT_S):
            log.warning("%s", kept)

    def hold_until_at_rest(self) -> None:
        """Zero setpoints, one per loop period, until both drives report a belt speed under
        AT_REST_MPS or SETTLE_TIMEOUT_S passed (a drive that stopped reporting is not
        waited for past it). Never raises: the disable comes next whatever happens here."""
        period = self.config.loop.period_s
        ticker = Ticker(period, self.clock, self.sleep)
        deadline = self.clock() + SETTLE_TIMEOUT_S
        try:
            while True:
                now, _, _ = ticker.wait()
                sample = self.drives.poll()
                if sample is not None and max(abs(sample.left_speed_mps),
                                              abs(sample.right_speed_mps)) < AT_REST_MPS:
                    return
                if now > deadline:
                    log.warning("the belts did not come to rest within %.1f s of the stop: "
                                "disabling them moving", SETTLE_TIMEOUT_S)
                    return
                self._drives_alone(now, ZERO)
        except Exception:
            log.critical("holding the stop failed: disabling the drives", exc_info=True)

    def _drives_alone(self, now: float, setpoint: CrawlerSetpoint) -> None:
        """One period on the drives without the loop: the setpoint, SYNC, our heartbeat."""
        self.drives.send(setpoint)
        self.drives.sync()
        self.drives.heartbeat(now)

    def unrecovered_fault(self) -> str | None:
        """The cause of the last fault stop if tracking never resumed after it and it could
        not have: a stop request that came while a recoverable fault was being waited out is
        a clean stop (exit 0, not a failed unit)."""
        if self.safety is None or self.safety.supervisor.could_recover:
            return None
        for event in reversed(self.safety.supervisor.events):
            if event.target is State.TRACKING:
                return None
            if event.target is State.STOPPING and event.faults:
                return event.cause
        return None

    def summary(self) -> dict[str, float | int | None]:
        """Loop statistics, the drives' frame counters, and `start_s`: when tracking began on
        the daemon's clock (time.monotonic for `crawlerd run`, which the processes of one
        machine share, so another process's record of the vehicle scores against it)."""
        status = self.drives.status()
        drives = (status.left, status.right)
        sup = self.safety.supervisor if self.safety is not None else None
        return {**self.stats.summary(),
                "state": None if sup is None else str(sup.state),
                "estimator": None if self.loop is None else type(self.loop.estimator).__name__,
                "transitions": 0 if sup is None else len(sup.events),
                "recoveries": 0 if sup is None else sup.recoveries,
                "can_frames_rx": sum(d.frames_rx for d in drives),
                "can_frames_tx": sum(d.frames_tx for d in drives),
                "rejected_frames": sum(d.rejected for d in drives),
                "position_jumps": sum(d.position_jumps for d in drives),
                **self.loop_cpu(),
                **self.rejections(),
                **self.gc_counts(),
                **(self.telemetry.counters() if self.telemetry is not None else {}),
                **(self.gcs.link.counters() if self.gcs is not None else {}),
                "start_s": self.start_s}

    def loop_cpu(self) -> dict[str, float | None]:
        """The loop thread's CPU time (time.thread_time) per cycle, µs, which does not count
        the time the thread waited for the GIL or was preempted, so a busy machine inflates
        it far less than cycle_compute_*: `loop_cpu_us_per_cycle` all of it (the ticker's
        spin before each deadline too), `loop_work_cpu_us_per_cycle` from each deadline to
        the next wait (the cycle, its telemetry hand-over, a collection between cycles).
        None before a run ended its loop."""
        cycles = self.stats.cycles
        if self.loop_cpu_s is None or cycles == 0:
            return {"loop_cpu_us_per_cycle": None, "loop_work_cpu_us_per_cycle": None}
        return {"loop_cpu_us_per_cycle": round(self.loop_cpu_s / cycles * 1e6, 1),
                "loop_work_cpu_us_per_cycle": round(self.stats.work_cpu_s / cycles * 1e6, 1)}

    def gc_counts(self) -> dict[str, int]:
        """Garbage collections the loop ran between its cycles, by generation."""
        counts = self.gc_slack.collections if self.gc_slack is not None else [0, 0, 0]
        return dict(zip(("gc_young", "gc_middle", "gc_full"), counts, strict=True))

    def rejections(self) -> dict[str, int]:
        """What the daemon refused from outside, by where, besides the drives' frames: MAVLink
        bytes and messages (by reason, drivers/mavlink/decode.py), samples the estimator
        would not take, GNSS fixes its gate rejected, gyro samples whose interval's belt
        travel it did not believe (a track spinning), fixes whose position it took only
        relative to their float spell's start, and controller outputs the limiter
        replaced by a stop (non-finite)."""
        mavlink = self.sensors.stats
        out = {f"mavlink_{k}": mavlink.get(k, 0) for k in REJECTION_KEYS}
        if self.loop is not None:
            estimator = self.loop.estimator
            out["estimator_inputs_rejected"] = getattr(estimator, "inputs_rejected", 0)
            out["gnss_rejected"] = estimator.gnss_rejected
            out["imu_repeats"] = getattr(estimator, "gyro_repeats", 0)  # not fused: frozen IMU?
            out["track_spins"] = getattr(estimator, "gyro_spins", 0)  # heading from the gyro
            # fused less their spell's offset: an RTK float after a fixed solution
            out["gnss_downgraded"] = getattr(estimator, "gnss_downgraded", 0)
            out["setpoints_rejected"] = self.loop.limiter.rejected
        return out

    def close(self) -> None:
        if self.gcs is not None:
            self.gcs.close()
        if self.telemetry is not None:
            self.telemetry.close()
        self.sensors.close()
        self.bus.shutdown()


def install_signal_handlers(daemon: Daemon) -> None:
    """SIGTERM and SIGINT request the controlled stop; the loop finishes it."""
    def request(signum: int, _frame: object) -> None:
        log.info("%s received: stopping", signal.Signals(signum).name)
        daemon.stop_requested.set()

    signal.signal(signal.SIGTERM, request)
    signal.signal(signal.SIGINT, request)
