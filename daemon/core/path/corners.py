"""Corner blends: a symmetric pair of clothoids (curvature linear in arc length, rising from
0 to κ_p and back), so curvature is continuous along the path and the turn acceleration
dω/dt = κ a + V² dκ/ds stays bounded at a blend's ends, where an arc would make it jump.

For a deflection δ and clothoid length L_c each: κ_p = δ/L_c, θ(u) = κ_p u²/(2 L_c) on the
entry half (u ∈ [0, L_c]), mirrored on the exit half. The shape scales with L_c, so the
tangent distance d (vertex to blend entry) and the apex offset h (vertex to the blend's
midpoint) are computed once for L_c = 1 and scaled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Blend:
    """One blended corner in its own frame (entry at the origin, heading 0), scaled."""

    deflection_rad: float
    clothoid_m: float
    tangent_m: float  # vertex to the blend's entry (and, by symmetry, to its exit)
    apex_offset_m: float  # vertex to the blend's midpoint


def unit_shape(deflection_rad: float) -> tuple[float, float]:
    """(d, h) for L_c = 1. The apex A of the entry clothoid, A_x = ∫₀¹ cos(δu²/2) du and
    A_y = ∫₀¹ sin(δu²/2) du, by their power series (|δ|/2 ≤ π/2: 12 terms reach 1e-12);
    the vertex lies on the normal at A (the bisector), so d = A_x + A_y tan(δ/2) and
    h = A_y / cos(δ/2)."""
    half = deflection_rad / 2.0
    ax = ay = 0.0
    term = 1.0  # (δ/2)^n / n!
    for n in range(24):
        sign = -1.0 if (n // 2) % 2 else 1.0
        if n % 2 == 0:
            ax += sign * term / (2 * n + 1)
        else:
            ay += sign * term / (2 * n + 1)
        term *= half / (n + 1)
    return ax + ay * math.tan(half), abs(ay / math.cos(half))


def fit_blend(deflection_rad: float, room_m: float, acceptance_radius_m: float) -> Blend:
    """The largest blend whose entry and exit fit in `room_m` of each leg and whose apex
    passes within `acceptance_radius_m` of the waypoint."""
    d1, h1 = unit_shape(deflection_rad)
    length = min(room_m / d1, acceptance_radius_m / h1) if h1 > 0 else room_m / d1
    return Blend(deflection_rad, length, d1 * length, h1 * length)


def sample_blend(blend: Blend, samples: int) -> list[tuple[float, float, float, float, float]]:
    """(s, x, y, θ, κ) along the blend in its own frame, `samples` intervals per clothoid;
    each step moves along the heading at the interval's middle, the rule `Run.at` uses
    between the points, so the two agree."""
    lc, delta = blend.clothoid_m, blend.deflection_rad
    kp = delta / lc
    step = lc / samples
    out = [(0.0, 0.0, 0.0, 0.0, 0.0)]
    x = y = 0.0
    for i in range(1, 2 * samples + 1):
        s = i * step
        mid = s - step / 2.0
        x += step * math.cos(_heading(mid, lc, kp, delta))
        y += step * math.sin(_heading(mid, lc, kp, delta))
        out.append((s, x, y, _heading(s, lc, kp, delta), kp * min(s, 2.0 * lc - s) / lc))
    return out


def _heading(s: float, lc: float, kp: float, delta: float) -> float:
    """θ(s) on the blend: κ_p s²/(2 L_c) on the entry clothoid, mirrored on the exit one."""
    if s <= lc:
        return kp * s * s / (2.0 * lc)
    return delta - kp * (2.0 * lc - s) ** 2 / (2.0 * lc)
