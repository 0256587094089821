"""The last gate before a setpoint leaves the daemon: finite, saturated, rate-limited."""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.ports.samples import CrawlerSetpoint


@dataclass(frozen=True, slots=True)
class SetpointLimits:
    """Belt speed and acceleration bounds of the drives: config `limits`."""

    max_speed_mps: float
    max_accel_mps2: float


class SetpointLimiter:
    """Saturates keeping the right/left ratio (so the commanded curvature survives), then
    limits each track's change per period. A non-finite command is replaced by a stop ramp
    and counted: nothing the controller computes can leave unchecked.
    """

    def __init__(self, limits: SetpointLimits, period_s: float) -> None:
        self.limits = limits
        self.period_s = period_s
        self.step_mps = limits.max_accel_mps2 * period_s
        self.last = CrawlerSetpoint(left_mps=0.0, right_mps=0.0)
        self.rejected = 0

    def retune(self, limits: SetpointLimits) -> None:
        """New bounds from the next setpoint on (a live reload), rate limited from the last."""
        self.limits = limits
        self.step_mps = limits.max_accel_mps2 * self.period_s

    def apply(self, command: CrawlerSetpoint) -> CrawlerSetpoint:
        left, right = command.left_mps, command.right_mps
        if not (math.isfinite(left) and math.isfinite(right)):
            self.rejected += 1
            left = right = 0.0
        vmax = self.limits.max_speed_mps
        peak = max(abs(left), abs(right))
        if peak > vmax:
            left *= vmax / peak
            right *= vmax / peak
        step = self.step_mps
        last = self.last
        left = min(max(left, last.left_mps - step), last.left_mps + step)
        right = min(max(right, last.right_mps - step), last.right_mps + step)
        self.last = CrawlerSetpoint(left_mps=left, right_mps=right)
        return self.last

    def reset(self, setpoint: CrawlerSetpoint | None = None) -> None:
        """Start rate limiting from a known setpoint (e.g. the measured track speeds)."""
        self.last = setpoint or CrawlerSetpoint(left_mps=0.0, right_mps=0.0)
