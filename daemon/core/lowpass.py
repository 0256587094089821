"""Discrete first-order low-pass filter for the observed inputs (§4.3: 10 Hz at 1 kHz)."""

from __future__ import annotations

import math


def lowpass_coefficient(cutoff_hz: float, period_s: float) -> float:
    """a in y ← y + a (x − y): exact discretisation of 1/(τs + 1), τ = 1/(2π f_c)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * period_s)


class LowPass:
    """Filters a fixed-length vector of channels; the first sample initialises the state."""

    def __init__(self, cutoff_hz: float, period_s: float) -> None:
        self.a = lowpass_coefficient(cutoff_hz, period_s)
        self.state: list[float] | None = None

    def update(self, values: tuple[float, ...]) -> list[float]:
        state = self.state
        if state is None:
            self.state = state = list(values)
            return state
        a = self.a
        for i, v in enumerate(values):
            state[i] += a * (v - state[i])
        return state
