"""Kanayama tracking law applied to the virtual robot (DESIGN.md §1, eqs. 10, 11, 13–15).

`VirtualRobotLaw.command` is the whole per-cycle computation of the proposed method given a
pose and a virtual model; the conventional controller is the same law with the ideal model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from daemon.core.kinematics import VirtualModel, crawler_speeds, virtual_centre
from daemon.core.trajectory import DesiredState
from drivers.ports.samples import CrawlerSetpoint, Pose


@dataclass(frozen=True, slots=True)
class Gains:
    """K_x [1/s], K_y [1/m²], K_θ [1/m] of eq. 15."""

    kx: float
    ky: float
    ktheta: float

    @staticmethod
    def from_dynamics(time_constant_s: float, damping: float, natural_frequency_radps: float,
                      nominal_speed_mps: float) -> Gains:
        """Invert the linearisation about zero error (ω_d = 0, V_ōd = V):

        pole −K_x, and s² + V K_θ s + V² K_y, so ω_n = V√K_y and ζ = K_θ/(2√K_y).
        """
        ky = (natural_frequency_radps / nominal_speed_mps) ** 2
        return Gains(1.0 / time_constant_s, ky, 2.0 * damping * math.sqrt(ky))

    def dynamics(self, nominal_speed_mps: float) -> tuple[float, float, float]:
        """(time constant s, damping, natural frequency rad/s) of these gains at a speed."""
        root = math.sqrt(self.ky)
        return 1.0 / self.kx, self.ktheta / (2.0 * root), nominal_speed_mps * root


@dataclass(frozen=True, slots=True)
class TrackingErrors:
    """Errors of eq. 14 in the virtual robot's frame, and the law's outputs (eq. 15)."""

    x_e: float
    y_e: float
    theta_e: float
    v_ref: float
    omega_ref: float


def posture_alteration(model: VirtualModel, desired: DesiredState) -> float:
    """Eq. 10: α = asin(x_ō ω_d / V_od), argument clamped to [−1, 1]."""
    arg = model.x_m * desired.omega_radps / desired.speed_mps
    return math.asin(min(1.0, max(-1.0, arg)))


def virtual_desired(model: VirtualModel,
                    desired: DesiredState) -> tuple[float, float, float, float]:
    """Eq. 11: p_ōd = p_od + R(θ_od + α)[x_ō, y_ō]ᵀ, θ_ōd = θ_od + α, V_ōd = V_od − y_ō ω_d."""
    theta = desired.theta_rad + posture_alteration(model, desired)
    x, y = virtual_centre(desired.x_m, desired.y_m, theta, model)
    return x, y, theta, desired.speed_mps - model.y_m * desired.omega_radps


class VirtualRobotLaw:
    """Eqs. 13–15 and the inverse of eq. 5, for any virtual model (ideal = conventional)."""

    def __init__(self, gains: Gains) -> None:
        self.gains = gains

    def command(self, pose: Pose, model: VirtualModel,
                desired: DesiredState) -> tuple[CrawlerSetpoint, TrackingErrors]:
        """Crawler speed setpoints that drive the virtual robot onto the virtual trajectory."""
        g = self.gains
        xd, yd, theta_d, v_d = virtual_desired(model, desired)
        xo, yo = virtual_centre(pose.x_m, pose.y_m, pose.theta_rad, model)
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        dx, dy = xd - xo, yd - yo
        x_e = c * dx + s * dy
        y_e = -s * dx + c * dy
        theta_e = math.remainder(theta_d - pose.theta_rad, math.tau)
        v_ref = v_d * math.cos(theta_e) + g.kx * x_e
        omega_ref = desired.omega_radps + v_d * (g.ky * y_e + g.ktheta * math.sin(theta_e))
        errors = TrackingErrors(x_e, y_e, theta_e, v_ref, omega_ref)
        return crawler_speeds(v_ref, omega_ref, model), errors
