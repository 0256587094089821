"""`crawlerd run` under a service manager: the start-up sequence told over sd_notify.

READY=1 goes out only once both drives are in operation enabled and a GNSS fix and an IMU
sample have come (Daemon.bring_up, Daemon.wait_for_sensors): `systemctl start` returns, and
units ordered after crawlerd start, only when the vehicle is under control. WATCHDOG=1 goes
out from the loop thread, from the per-cycle hook, so a loop that stops completing cycles
stops the pings and systemd's WatchdogSec= restarts the service. STOPPING=1 goes out when a
stop is requested, before the ramp to zero. SIGHUP re-reads the config file
(daemon/reload/sighup.py): live settings change between two cycles, a refused file changes nothing.

Test hook: SIGUSR1 makes the loop sleep once for $CRAWLERD_TEST_STALL_S seconds (default 5),
inside a cycle, as a hung loop would; the drives' heartbeat consumer quick-stops them and the
watchdog fires. It exists to test the watchdog under a real systemd (make systemd-test).
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time

from daemon.reload.sighup import Reloader
from daemon.runtime.loop import CycleRecord
from daemon.runtime.stats import LoopStats
from daemon.runtime.timebase import REAL_TIME, Timebase
from daemon.safety.monitor import tracking_error_m
from daemon.service.daemon import Daemon, install_signal_handlers
from daemon.service.notify import SdNotify

log = logging.getLogger("crawlerd")

STATUS_INTERVAL_S = 1.0  # STATUS= refresh when systemd set no watchdog
STALL_ENV = "CRAWLERD_TEST_STALL_S"


class LoopWatchdog:
    """run_fixed_rate's on_cycle hook: WATCHDOG=1 (or only STATUS=) every ping interval.

    Per cycle it costs one comparison of the cycle's time with the next ping's; `wake()`
    (from a signal handler) zeroes that time so the next cycle takes the slow path at once.
    The interval is real time (systemd's WatchdogSec=), the cycle's time is world time: under
    a time dilation D the hook pings every interval / D world seconds.
    """

    def __init__(self, notify: SdNotify, daemon: Daemon, stall_s: float = 5.0,
                 world: Timebase = REAL_TIME) -> None:
        self.notify = notify
        self.daemon = daemon
        self.interval_s = notify.ping_interval_s or STATUS_INTERVAL_S
        self.interval_world_s = world.world_s(self.interval_s)
        self.stall_s = stall_s
        self.next_s = 0.0
        self.stall_requested = False
        self.stopping_sent = False
        self.pings = 0

    def wake(self) -> None:
        self.next_s = 0.0

    def request_stall(self) -> None:
        self.stall_requested = True
        self.wake()

    def on_cycle(self, record: CycleRecord) -> None:
        if record.t_s < self.next_s:
            return
        self.next_s = record.t_s + self.interval_world_s
        if self.stall_requested:
            self.stall_requested = False
            log.warning("test hook (SIGUSR1): stalling the loop for %.1f s", self.stall_s)
            time.sleep(self.stall_s)
            return
        status = self.status(record)
        if self.daemon.stop_requested.is_set() and not self.stopping_sent:
            self.stopping_sent = True
            self.notify.stopping(status)
        elif self.notify.watchdog_s is not None:
            self.notify.watchdog(status)
            self.pings += 1
        else:
            self.notify.status(status)

    def status(self, record: CycleRecord) -> str:
        safety = self.daemon.safety
        state = record.state if safety is None else safety.status()
        e = tracking_error_m(record.desired, record.estimate)
        error = "n/a" if e is None else f"{e:.3f} m"
        s = self.daemon.stats
        return f"{state}, cycles {s.cycles}, |e| {error}, deadline misses {s.deadline_misses}"


def _install_handlers(daemon: Daemon, hook: LoopWatchdog) -> dict[int, object]:
    """The daemon's stop handlers, chained with hook.wake (STOPPING=1 within a cycle), and
    SIGUSR1 → the stall hook. Returns the handlers they replaced."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1,
                                               signal.SIGHUP)}
    install_signal_handlers(daemon)
    for signum in (signal.SIGTERM, signal.SIGINT):
        stop = signal.getsignal(signum)

        def chained(num: int, frame: object, stop=stop) -> None:
            stop(num, frame)
            hook.wake()

        signal.signal(signum, chained)
    signal.signal(signal.SIGUSR1, lambda _n, _f: hook.request_stall())
    return saved


def serve(daemon: Daemon, notify: SdNotify, duration_s: float | None = None,
          stall_s: float | None = None, reloader: Reloader | None = None,
          world: Timebase = REAL_TIME) -> LoopStats:
    """Bring up, wait for the sensors, READY=1, track until stopped; STOPPING=1 at the end.
    With a reloader, SIGHUP re-reads the config file (live tuning, daemon/reload/sighup.py).
    `world` is the run's timebase, which the daemon's clock keeps; `duration_s` is real time.

    Raises StartError (daemon/service/daemon.py) when the drives or sensors do not come;
    call from the main thread (it installs the signal handlers, and restores the old ones on
    return).
    """
    if stall_s is None:
        stall_s = float(os.environ.get(STALL_ENV, "5"))
    hook = LoopWatchdog(notify, daemon, stall_s, world)
    saved = _install_handlers(daemon, hook)
    timer = None
    if reloader is not None:
        reloader.start()
        signal.signal(signal.SIGHUP, lambda _n, _f: reloader.request())
    try:
        notify.status("bringing up drives")
        daemon.bring_up()
        notify.status("drives enabled, waiting for GNSS and IMU")
        daemon.wait_for_sensors()
        notify.ready("disarmed, waiting for the GCS" if daemon.obeys_gcs else "tracking")
        if notify.watchdog_s is not None:
            log.info("watchdog: %.3f s, pinging every %.3f s", notify.watchdog_s,
                     hook.interval_s)
        if duration_s:
            def stop() -> None:
                daemon.stop_requested.set()
                hook.wake()

            timer = threading.Timer(duration_s, stop)
            timer.start()
        return daemon.run(hook.on_cycle)
    finally:
        if timer is not None:
            timer.cancel()
        if not hook.stopping_sent:
            notify.stopping()
        if reloader is not None:
            reloader.close()
        for signum, handler in saved.items():
            signal.signal(signum, handler)
