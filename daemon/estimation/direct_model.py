"""The paper's direct method: eq. 6 on low-pass-filtered measured motion (§4.3).

Given body velocities and track speeds (from the simulator's truth in the paper's
reproduction), filter them at the configured cut-off and derive the virtual model, holding
it through straight motion.
"""

from __future__ import annotations

from daemon.core.kinematics import ModelLimits, VirtualModel, VirtualModelObserver
from daemon.core.lowpass import LowPass
from drivers.ports.samples import BodyVelocity


class DirectModelEstimator:
    """LPF on (v_ox, v_oy, ω, v_r, v_l), then eq. 6 with hold and the §4.3 limits."""

    def __init__(self, limits: ModelLimits, cutoff_hz: float, period_s: float,
                 min_omega_radps: float, min_curvature_per_m: float,
                 initial: VirtualModel | None = None) -> None:
        self.filter = LowPass(cutoff_hz, period_s)
        self.observer = VirtualModelObserver(
            limits, initial or VirtualModel.ideal(limits.tread_m), min_omega_radps,
            min_curvature_per_m)

    def update(self, body: BodyVelocity, *, left_mps: float, right_mps: float) -> VirtualModel:
        vx, vy, w, vr, vl = self.filter.update(
            (body.vx_mps, body.vy_mps, body.omega_radps, right_mps, left_mps))
        return self.observer.update(BodyVelocity(vx_mps=vx, vy_mps=vy, omega_radps=w),
                                    left_mps=vl, right_mps=vr)
