"""Kanayama tracking law applied to the virtual robot (DESIGN.md §1, eqs. 10, 11, 13–15).

`VirtualRobotLaw.command` is the whole per-cycle computation of the proposed method given a
pose and a virtual model; the conventional controller is the same law with the ideal model.

Stops and pivots (a path's V_od = 0 segments, daemon/core/path). Eq. 15's feedback is
scaled by V_ōd and eq. 10 divides by V_od; the law is defined there as follows.

- V_od → 0⁺ (braking into a stop, starting from one): eqs. 10–15 unchanged. A path reaches
  V_od = 0 only on a straight stretch (its blends lie inside runs, away from their ends),
  where ω_d = 0, so α = asin(x_ō ω_d/V_od) = 0 and nothing is divided by a vanishing V_od;
  the lateral and heading feedback fade with V_ōd: at walking pace nothing can be steered
  back onto the path that the next metres will not correct better.
- V_od = 0 (at rest, holding, pivoting): α = 0 (eq. 10 has no limit for ω_d ≠ 0, and a
  centre that does not travel needs no heading offset). Eq. 11 still places the virtual
  desired centre at p_ōd = p_od + R(θ_od)[x_ō, 0]ᵀ, with y_ō = 0 (`at_rest`: Ō is then
  the centre of rotation, on the body's x axis), and V_ōd = 0. At the end of a pivot
  about the desired centre p_od, p_ōd = p_od + R(θ_end)[x_ō, 0]ᵀ: the point Ō must
  be at for the vehicle centre to sit on p_od, the start of the next leg, at the final
  heading; so the pivot is planned about Ō (the point that does not move when V_ō = 0),
  not about O, which swings on a circle of radius |x_ō| around Ō. The law at rest:

      V_ref = V_ōd cos θ_e + K_x x_e                                 (15, unchanged)
      ω_ref = ω_d + τ_a ω̇_d + K_ψ sin θ_e                            (15r)

  with K_ψ [1/s] the rest heading gain: a vehicle that cannot move sideways cannot reduce
  y_e, so only heading is fed back, at a rate that does not vanish with the speed. τ_a is
  the drives' velocity-loop lag: a pivot's rate ramps are led by it, or the vehicle turns
  on by τ_a Δω past the pivot's end (1.1° for 20 ms at 1 rad/s), and the heading error
  left then is too small for the soil to let the tracks correct it at rest. The belt
  speeds come from the inverse of eq. 5 with the virtual model's T̄: v_r,l = V_ref ± T̄ ω_ref/2,
  so a pivot asked at ω_d turns at ω_d, where the ideal tread T turns at T/T̄ of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from daemon.core.kinematics import VirtualModel, crawler_speeds, virtual_centre
from daemon.core.trajectory import DesiredState
from drivers.ports.geometry import to_body, wrap_angle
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


def at_rest(model: VirtualModel) -> VirtualModel:
    """The model with y_ō = 0: at rest and in a pivot in place (v_r = −v_l) V_ō = 0, so Ō
    is the centre of rotation, and with v_ox = 0 eq. 6 gives y_ō = v_ox/ω = 0; an estimate
    of it there is the estimator's v_ox noise over ω, which V_ōd = −y_ō ω_d would turn
    into a drift along the heading through the whole pivot."""
    return VirtualModel(model.x_m, 0.0, model.tread_m)


def posture_alteration(model: VirtualModel, desired: DesiredState) -> float:
    """Eq. 10: α = asin(x_ō ω_d / V_od), argument clamped to [−1, 1]; α = 0 at rest."""
    if desired.speed_mps <= 0.0:
        return 0.0
    arg = model.x_m * desired.omega_radps / desired.speed_mps
    return math.asin(min(1.0, max(-1.0, arg)))


def virtual_desired(model: VirtualModel,
                    desired: DesiredState) -> tuple[float, float, float, float]:
    """Eq. 11: p_ōd = p_od + R(θ_od + α)[x_ō, y_ō]ᵀ, θ_ōd = θ_od + α, V_ōd = V_od − y_ō ω_d."""
    theta = desired.theta_rad + posture_alteration(model, desired)
    x, y = virtual_centre(desired.x_m, desired.y_m, theta, model)
    return x, y, theta, desired.speed_mps - model.y_m * desired.omega_radps


def tracking_error(pose: Pose, model: VirtualModel, xd: float, yd: float,
                   theta_d: float) -> tuple[float, float, float]:
    """Eq. 14: (x_e, y_e, θ_e), the virtual desired pose p_ōd, θ_ōd in the frame of the
    virtual robot Ō of `pose` (eq. 13)."""
    xo, yo = virtual_centre(pose.x_m, pose.y_m, pose.theta_rad, model)
    x_e, y_e = to_body(xd - xo, yd - yo, pose.theta_rad)
    return x_e, y_e, wrap_angle(theta_d - pose.theta_rad)


@dataclass(frozen=True, slots=True)
class RestSettings:
    """K_ψ [1/s] and τ_a [s] of eq. 15r (`controller.at_rest`)."""

    heading_gain_per_s: float = 4.0
    actuator_lag_s: float = 0.02

    def omega(self, desired: DesiredState, theta_e: float) -> float:
        """ω_ref = ω_d + τ_a ω̇_d + K_ψ sin θ_e."""
        return (desired.omega_radps + self.actuator_lag_s * desired.omega_dot_radps2
                + self.heading_gain_per_s * math.sin(theta_e))


class VirtualRobotLaw:
    """Eqs. 13–15 (15r at rest) and the inverse of eq. 5, for any virtual model (ideal =
    conventional)."""

    def __init__(self, gains: Gains, rest: RestSettings | None = None) -> None:
        self.gains = gains
        self.rest = rest or RestSettings()

    def retune(self, gains: Gains, rest: RestSettings, _feed_forward: object = None) -> None:
        """A live reload: eq. 15's gains and eq. 15r's (`proposed-ff`'s design is not ours)."""
        self.gains = gains
        self.rest = rest

    def command(self, pose: Pose, model: VirtualModel,
                desired: DesiredState) -> tuple[CrawlerSetpoint, TrackingErrors]:
        """Crawler speed setpoints that drive the virtual robot onto the virtual trajectory."""
        g = self.gains
        if desired.speed_mps <= 0.0:
            model = at_rest(model)
        xd, yd, theta_d, v_d = virtual_desired(model, desired)
        x_e, y_e, theta_e = tracking_error(pose, model, xd, yd, theta_d)
        v_ref = v_d * math.cos(theta_e) + g.kx * x_e
        if desired.speed_mps > 0.0:
            omega_ref = desired.omega_radps + v_d * (g.ky * y_e + g.ktheta * math.sin(theta_e))
        else:  # eq. 15r
            omega_ref = self.rest.omega(desired, theta_e)
        errors = TrackingErrors(x_e, y_e, theta_e, v_ref, omega_ref)
        return crawler_speeds(v_ref, omega_ref, model), errors
