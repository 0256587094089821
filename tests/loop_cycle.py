"""One daemon loop cycle on the drive port, for rigs that step the daemon's side by hand."""

from __future__ import annotations

from drivers.ports.drives import TrackDrives
from drivers.ports.samples import CrawlerSetpoint, TrackSample
from tests.manual_clock import ManualClock


def drive_cycle(drives: TrackDrives, clock: ManualClock, period_s: float,
                setpoint: CrawlerSetpoint, *, heartbeat: bool = True
                ) -> tuple[float, TrackSample | None]:
    """Step the clock one period, then poll → (heartbeat) → send → sync, the calls the
    control loop makes each cycle (drivers/ports/drives.py); the time and the sample."""
    clock.now_s = round(clock.now_s + period_s, 9)
    now = clock()
    sample = drives.poll()
    if heartbeat:
        drives.heartbeat(now)
    drives.send(setpoint)
    drives.sync()
    return now, sample
