"""A turn in place: θ(t) from θ_0 by Δθ with the turn rate and turn acceleration limits, a
trapezoid in ω (a triangle when Δθ is too small to reach ω_max), ending at rest: no
overshoot by construction."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PivotProfile:
    start_rad: float
    turn_rad: float  # signed Δθ, positive counter-clockwise
    rate_radps: float  # peak |ω|
    accel_radps2: float
    ramp_s: float  # accelerating (and decelerating) time
    duration_s: float

    @staticmethod
    def plan(start_rad: float, turn_rad: float, rate_radps: float,
             accel_radps2: float) -> PivotProfile:
        angle = abs(turn_rad)
        if angle * accel_radps2 < rate_radps ** 2:  # triangle
            ramp = math.sqrt(angle / accel_radps2)
            return PivotProfile(start_rad, turn_rad, accel_radps2 * ramp, accel_radps2, ramp,
                                2.0 * ramp)
        ramp = rate_radps / accel_radps2
        return PivotProfile(start_rad, turn_rad, rate_radps, accel_radps2, ramp,
                            2.0 * ramp + (angle - rate_radps * ramp) / rate_radps)

    def at(self, tau_s: float) -> tuple[float, float, float]:
        """(θ, ω, ω̇) at `tau_s` after the pivot's start."""
        sign = 1.0 if self.turn_rad >= 0 else -1.0
        a, w, r, T = self.accel_radps2, self.rate_radps, self.ramp_s, self.duration_s
        tau = min(max(tau_s, 0.0), T)
        if tau < r:
            angle, rate, acc = a * tau * tau / 2.0, a * tau, a
        elif tau <= T - r:
            angle, rate, acc = w * r / 2.0 + w * (tau - r), w, 0.0
        else:
            left = T - tau
            angle, rate, acc = abs(self.turn_rad) - a * left * left / 2.0, a * left, -a
        if tau_s >= T:
            acc = 0.0
        return self.start_rad + sign * angle, sign * rate, sign * acc
