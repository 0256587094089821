"""Virtual wheeled robot kinematics (DESIGN.md §1, eqs. 5, 6 and 16).

A tracked vehicle that slips behaves, at each instant, like a non-slipping wheeled robot
whose centre Ō lies on the nonslip line at (x_ō, y_ō) in Σ_R and whose tread is T̄. These
functions map between track speeds, body velocities and that virtual model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.ports.geometry import to_ground
from drivers.ports.samples import BodyVelocity, CrawlerSetpoint


@dataclass(frozen=True, slots=True)
class VirtualModel:
    """(x_ō, y_ō, T̄): the virtual robot's centre in Σ_R and its tread."""

    x_m: float
    y_m: float
    tread_m: float

    @staticmethod
    def ideal(tread_m: float) -> VirtualModel:
        """The no-slip model: centre at O, tread T (the conventional controller's)."""
        return VirtualModel(0.0, 0.0, tread_m)


@dataclass(frozen=True, slots=True)
class ModelLimits:
    """Practical limits of §4.3: the ellipse of eq. 16 and T/2 ≤ T̄ ≤ 4T."""

    tread_m: float
    track_length_m: float
    min_tread_ratio: float = 0.5
    max_tread_ratio: float = 4.0

    def apply(self, model: VirtualModel) -> VirtualModel:
        """Scale (x_ō, y_ō) onto the ellipse along its own direction; clamp T̄."""
        ax = self.track_length_m / 2.0
        ay = self.tread_m / 2.0
        r2 = (model.x_m / ax) ** 2 + (model.y_m / ay) ** 2
        scale = 1.0 / math.sqrt(r2) if r2 > 1.0 else 1.0
        tread = min(max(model.tread_m, self.min_tread_ratio * self.tread_m),
                    self.max_tread_ratio * self.tread_m)
        return VirtualModel(model.x_m * scale, model.y_m * scale, tread)


def virtual_model_from_motion(body: BodyVelocity, *, left_mps: float, right_mps: float
                              ) -> VirtualModel:
    """Eq. 6: the virtual model that reproduces a measured body motion with these track speeds.

    Singular at ω = 0; callers go through `VirtualModelObserver`, which never divides by a
    small ω.
    """
    w = body.omega_radps
    mean = (right_mps + left_mps) / 2.0
    return VirtualModel(-body.vy_mps / w, (body.vx_mps - mean) / w, (right_mps - left_mps) / w)


def crawler_speeds(v_ref: float, omega_ref: float, model: VirtualModel) -> CrawlerSetpoint:
    """Inverse of eq. 5: v_r = V + T̄ω/2, v_l = V − T̄ω/2."""
    half = model.tread_m * omega_ref / 2.0
    return CrawlerSetpoint(left_mps=v_ref - half, right_mps=v_ref + half)


def virtual_centre(x_m: float, y_m: float, theta: float,
                   model: VirtualModel) -> tuple[float, float]:
    """Eq. 13: p_ō = p_o + R(θ) [x_ō, y_ō]ᵀ."""
    return to_ground(model.x_m, model.y_m, theta, origin_east_m=x_m, origin_north_m=y_m)


class VirtualModelObserver:
    """Eq. 6 made safe: holds the last valid model while |ω| is too small to divide by.

    The hold threshold scales with speed: below `min_omega_radps`, or when the yaw rate is
    less than `min_curvature_per_m` times the mean track speed, the motion is straight and
    carries no information about the nonslip line, so the previous model is kept.
    """

    def __init__(self, limits: ModelLimits, initial: VirtualModel,
                 min_omega_radps: float, min_curvature_per_m: float) -> None:
        self.limits = limits
        self.model = limits.apply(initial)
        self.min_omega_radps = min_omega_radps
        self.min_curvature_per_m = min_curvature_per_m

    def update(self, body: BodyVelocity, *, left_mps: float, right_mps: float) -> VirtualModel:
        """Return the current model, recomputed from eq. 6 when the motion is a turn."""
        w = abs(body.omega_radps)
        mean = abs(right_mps + left_mps) / 2.0
        if w >= self.min_omega_radps and w >= self.min_curvature_per_m * mean:
            raw = virtual_model_from_motion(body, left_mps=left_mps, right_mps=right_mps)
            if math.isfinite(raw.x_m) and math.isfinite(raw.y_m) and math.isfinite(raw.tread_m):
                self.model = self.limits.apply(raw)
        return self.model
