"""The pieces of a planned path in time: a run (rest to rest along a curve), a hold (at
rest) and a pivot (turning in place). Each gives the desired state at a time inside it."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from daemon.core.path.pivot import PivotProfile
from daemon.core.trajectory import DesiredState


class Run:
    """Arc-length grid (s, x, y, θ, κ) with speeds V and times t from the profile.

    Inside interval j the acceleration is constant, a = (V_j+1² − V_j²)/(2 Δs), so
    σ = V_j τ + a τ²/2 into it; θ and κ follow the clothoid (κ linear in s), and the point
    moves from p_j along the heading at the middle of [s_j, s_j + σ] (the rule the grid was
    built with, corners.py, so it reaches p_j+1 at σ = Δs)."""

    def __init__(self, t0_s: float, s: list[float], x: list[float], y: list[float],
                 theta: list[float], kappa: list[float], v: list[float],
                 t: list[float]) -> None:
        self.start_s = t0_s
        self.end_s = t0_s + t[-1]
        self.xy = np.column_stack((x, y))
        self._t = [t0_s + ti for ti in t]
        sa, va, ka = np.asarray(s), np.asarray(v), np.asarray(kappa)
        ds = np.diff(sa)
        self._rows = list(zip(x[:-1], y[:-1], ds.tolist(), theta[:-1], kappa[:-1],
                              (np.diff(ka) / ds).tolist(), v[:-1],
                              (np.diff(va * va) / (2.0 * ds)).tolist(), strict=True))

    @property
    def times_s(self) -> list[float]:
        """The time at each grid point (rows of `xy`)."""
        return self._t

    def nearest(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(time, distance) of the point of the run's polyline nearest (x, y)."""
        a, b = self.xy[:-1], self.xy[1:]
        ab = b - a
        f = np.clip(np.einsum("ij,ij->i", np.array([x_m, y_m]) - a, ab)
                    / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0.0, 1.0)
        gap = a + f[:, None] * ab - (x_m, y_m)
        d2 = np.einsum("ij,ij->i", gap, gap)
        j = int(np.argmin(d2))
        _, _, ds, _, _, _, v0, acc = self._rows[j]
        sigma = float(f[j]) * ds
        # σ = V_j τ + a τ²/2 for τ
        tau = (sigma / v0 if abs(acc) < 1e-12 else
               (math.sqrt(max(v0 * v0 + 2.0 * acc * sigma, 0.0)) - v0) / acc)
        return self._t[j] + min(tau, self._t[j + 1] - self._t[j]), math.sqrt(float(d2[j]))

    def at(self, t: float) -> DesiredState:
        j = min(max(bisect.bisect_right(self._t, t) - 1, 0), len(self._rows) - 1)
        x, y, ds, theta, kappa, dk, v0, a = self._rows[j]
        tau = min(max(t - self._t[j], 0.0), self._t[j + 1] - self._t[j])
        v = max(v0 + a * tau, 0.0)
        sigma = min(max(v0 * tau + a * tau * tau / 2.0, 0.0), ds)
        k = kappa + dk * sigma
        half = sigma / 2.0
        mid = theta + kappa * half + dk * half * half / 2.0
        return DesiredState(t, x + sigma * math.cos(mid), y + sigma * math.sin(mid),
                            theta + kappa * sigma + dk * sigma * sigma / 2.0, v, v * k, a,
                            k * a + v * v * dk)


@dataclass(frozen=True, slots=True)
class Hold:
    """At rest at (x, y) heading θ, for `end_s − start_s` (also a pivot's stop)."""

    start_s: float
    end_s: float
    x_m: float
    y_m: float
    theta_rad: float

    def at(self, t: float) -> DesiredState:
        return DesiredState(t, self.x_m, self.y_m, self.theta_rad, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Pivot:
    """Turning in place about the desired centre (x, y): V_od = 0, θ_od(t) from the profile."""

    start_s: float
    end_s: float
    x_m: float
    y_m: float
    profile: PivotProfile

    @property
    def target_rad(self) -> float:
        return self.profile.start_rad + self.profile.turn_rad

    def at(self, t: float) -> DesiredState:
        theta, omega, omega_dot = self.profile.at(t - self.start_s)
        return DesiredState(t, self.x_m, self.y_m, theta, 0.0, omega, 0.0, omega_dot)


Segment = Run | Hold | Pivot

