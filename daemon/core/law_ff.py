"""`proposed-ff`: the virtual-robot law with the posture alteration's rate fed forward, gains
by design, and a bounded approach for large errors (issue 15). `proposed` (daemon/core/law.py)
stays the paper's law.

The paper's eq. 10 gives the heading offset α = asin(x_ō ω_d / V_od) that lets the centre
follow the path with the virtual centre Ō on the nonslip line; but its eq. 15 feeds forward
ω_d, the rate of θ_od, not of θ_ōd = θ_od + α. Wherever the curvature changes α changes, and
the law leaves α̇ to its feedback (a ~1 cm residual on a kinematic unicycle with
x_ō = −4 cm). Here the heading offset is the one the nonslip line itself demands. Ō has no
sideways velocity, so a vehicle whose centre follows p_od at heading θ_od + α needs
−V_od sin α + θ̇ x_ō = 0 with θ̇ = ω_d + α̇:

    α̇ = V_od sin α / x_ō − ω_d,   ω_ōd = ω_d + α̇ = V_od sin α / x_ō         (10s)

eq. 10 is its rest point (α̇ dropped). For x_ō < 0 (Ō behind the centre, a trailer behind
its hitch) 10s is stable forward in time: α relaxes onto eq. 10's α* with the time constant
τ = −x_ō / (V_od cos α*), 4 cm of travel at x_ō = −4 cm. The law integrates it from cycle to
cycle, exponentially with this cycle's α* and τ (stable for any step):

    α ← α* + (α − α*) e^(−dt/τ)                                               (10e)

so θ_ōd is the heading of the exact kinematic vehicle on the path, whatever the path's
higher derivatives (a cubic spline's ω̇ jumps at every waypoint). Where a run starts, after
a stop, or after a gap in the cycles, there is no α to go on from, and it starts at α*
(from rest the vehicle heads along the path). For x_ō ≥ 0 10s is unstable forward (a
jack-knife: the consistent heading depends on the path ahead); there α is the series of 10s
to first order, with x_ō held between cycles (the model is slow beside the path):

    α̇ = x_ō (ω̇_d V_od − ω_d V̇_od) / (V_od² cos α)          (10d, 0 where eq. 10 clamps)
    ω_ōd = ω_d + α̇                                            (rate of θ_ōd)
    α' = asin(x_ō ω_ōd / V_od)                                 (10')

which leaves a residual of the next order at the waypoints (with x_ō = −4 cm on a kinematic
unicycle, 1.15 mm at tight_turn's turn entry and exit, against 0.08 mm with 10e:
tests/test_law_ff.py). Then

    V_ōd = V_od cos α − ω_ōd y_ō                              (11', p_ōd's speed along θ_ōd)

the velocity of p_ōd = p_od + R(θ_od + α)[x_ō, y_ō]ᵀ along θ_ōd: ṗ_od is V_od at −α to it,
the rotation adds ω_ōd × [x_ō, y_ō]ᵀ; the paper's V_od − y_ō ω_d drops cos α and α̇ y_ō.

Errors as eq. 14; the law

    V_ref = V_ōd cos θ_e + K_x x_e                                               (15a)
    ω_ref = ω_ōd + V_ōd K_θ (sin θ_e + c_max tanh((K_y / K_θ) y_e / c_max))       (15b)

is Kanayama's (15) for small errors (tanh u ≈ u); for a large lateral error the lateral
term saturates at c_max = sin(approach angle): the heading the error is corrected at is
bounded (45° by default), so a vehicle 1 m off does not drive at the path square-on and
overshoot it. Gains come from a design at a nominal speed V_n (the linearisation of
DESIGN.md §1): K_x = 1/τ, K_y = (ω_n/V_n)², K_θ = 2ζω_n/V_n. The default, τ = 0.5 s,
ζ = 1 (a double pole: no overshoot of the lateral error), ω_n = 1.5 rad/s at 0.5 m/s
(K = 2, 9, 6): a critically damped lateral error falls from 0.33 m to 2 cm in
(1 + ω_n t) e^(−ω_n t) = 0.06, t ≈ 3 s, inside issue 15's 4 s for a 0.3 m, 30° start.
The gains are fixed, so the lateral dynamics are fixed in distance travelled: ω_n = V√K_y
grows with the speed. At V_od = 0 the law is eq. 15r, as `proposed`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from daemon.core.kinematics import VirtualModel, crawler_speeds, virtual_centre
from daemon.core.law import (
    Gains,
    RestSettings,
    TrackingErrors,
    at_rest,
    posture_alteration,
    tracking_error,
)
from daemon.core.trajectory import DesiredState
from drivers.ports.samples import CrawlerSetpoint, Pose

MIN_COS_ALPHA = 0.2  # eq. 10d's 1/cos α is held below 5 (α near ±90° is a clamped eq. 10)
MAX_STEP_S = 0.1  # a longer gap between two cycles restarts α at α* (a new run or plan)


@dataclass(frozen=True, slots=True)
class FeedForwardSettings:
    """The gains of eq. 15a/b and the approach angle that bounds the lateral term."""

    gains: Gains
    max_approach_rad: float = math.radians(45.0)


def alteration_and_rate(model: VirtualModel, desired: DesiredState) -> tuple[float, float]:
    """α of eq. 10 and α̇ of eq. 10d; (0, 0) at rest."""
    v = desired.speed_mps
    alpha = posture_alteration(model, desired)
    if v <= 0.0 or abs(model.x_m * desired.omega_radps / v) >= 1.0:
        return alpha, 0.0  # at rest, or eq. 10 clamped
    rate = model.x_m * (desired.omega_dot_radps2 * v - desired.omega_radps * desired.accel_mps2)
    return alpha, rate / (v * v * max(math.cos(alpha), MIN_COS_ALPHA))


def series_alteration(model: VirtualModel, desired: DesiredState) -> tuple[float, float]:
    """(α', ω_ōd) of 10d and 10' while moving."""
    omega = desired.omega_radps + alteration_and_rate(model, desired)[1]
    arg = model.x_m * omega / desired.speed_mps
    return math.asin(min(1.0, max(-1.0, arg))), omega


def relaxed_alteration(model: VirtualModel, desired: DesiredState, alpha: float | None,
                       dt: float) -> tuple[float, float] | None:
    """(α, ω_ōd) of 10e and 10s from the last cycle's α, dt before (None: from eq. 10's α*,
    at which α̇ = 0); None where 10s is not stable forward (x_ō ≥ 0) or eq. 10 clamps."""
    v = desired.speed_mps
    arg = model.x_m * desired.omega_radps / v
    if model.x_m >= 0.0 or abs(arg) >= 1.0:
        return None
    rest = math.asin(arg)
    if alpha is None:
        return rest, desired.omega_radps
    decay = math.exp(dt * v * math.cos(rest) / model.x_m)  # e^(−dt/τ), x_ō < 0
    alpha = rest + (alpha - rest) * decay
    return alpha, v * math.sin(alpha) / model.x_m


class FeedForwardLaw:
    """Eqs. 10s/10e (10d, 10' where they do not hold), 11', 13, 14, 15a/b (15r at rest) and
    the inverse of eq. 5. Keeps the last moving cycle's (t, α) for 10e."""

    def __init__(self, settings: FeedForwardSettings, rest: RestSettings | None = None) -> None:
        self.settings = settings
        self.rest = rest or RestSettings()
        self._last: tuple[float, float] | None = None

    def alteration(self, model: VirtualModel, desired: DesiredState) -> tuple[float, float]:
        """(α, ω_ōd) while moving: 10e from the last cycle's α if it was moving, less than
        MAX_STEP_S before, else from eq. 10's α (a start from rest: the series 10d's ω̇_d/V²
        misleads at low speed); 10' where 10s is unstable."""
        last, t = self._last, desired.t_s
        if last is not None and 0.0 < t - last[0] <= MAX_STEP_S:
            relaxed = relaxed_alteration(model, desired, last[1], t - last[0])
        else:
            relaxed = relaxed_alteration(model, desired, None, 0.0)
        alpha, omega = relaxed or series_alteration(model, desired)
        # a non-finite model (the limiter stops that cycle's setpoint) must not stay in α
        self._last = (t, alpha) if math.isfinite(alpha) else None
        return alpha, omega

    def retune(self, _gains: Gains, rest: RestSettings,
               feed_forward: FeedForwardSettings | None) -> None:
        """A live reload: the designed gains (not eq. 15's `controller.gains`) and eq. 15r's."""
        if feed_forward is not None:
            self.settings = feed_forward
        self.rest = rest

    @property
    def gains(self) -> Gains:
        return self.settings.gains

    def command(self, pose: Pose, model: VirtualModel,
                desired: DesiredState) -> tuple[CrawlerSetpoint, TrackingErrors]:
        g = self.settings.gains
        moving = desired.speed_mps > 0.0
        if moving:
            alpha, omega_d = self.alteration(model, desired)
        else:
            model, alpha, omega_d, self._last = at_rest(model), 0.0, desired.omega_radps, None
        theta_d = desired.theta_rad + alpha
        v_d = desired.speed_mps * math.cos(alpha) - omega_d * model.y_m
        xd, yd = virtual_centre(desired.x_m, desired.y_m, theta_d, model)
        x_e, y_e, theta_e = tracking_error(pose, model, xd, yd, theta_d)
        v_ref = v_d * math.cos(theta_e) + g.kx * x_e
        if moving:
            c_max = math.sin(self.settings.max_approach_rad)
            lateral = c_max * math.tanh(g.ky / g.ktheta * y_e / c_max)
            omega_ref = omega_d + v_d * g.ktheta * (math.sin(theta_e) + lateral)
        else:  # eq. 15r
            omega_ref = self.rest.omega(desired, theta_e)
        return crawler_speeds(v_ref, omega_ref, model), TrackingErrors(
            x_e, y_e, theta_e, v_ref, omega_ref)
