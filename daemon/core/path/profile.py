"""Speed along a run (rest to rest) by forward and backward passes over an arc-length grid.

Between grid points V² is linear in s (constant acceleration), so a limit that holds at both
ends of an interval holds inside it. Per interval j, with κ_j the larger |κ| at its ends and
κ'_j = dκ/ds:

- speed caps at the points: V ≤ cruise, V² |κ| ≤ a_lat, V |κ| ≤ ω_max, V² |κ'| ≤ α_max/2;
- acceleration a_j ≤ min(a_max, α_max/(2 κ_j)), deceleration likewise with d_max;

so the turn acceleration dω/dt = κ a + V² κ' is at most α_max/2 + α_max/2.
"""

from __future__ import annotations

import numpy as np

from daemon.core.path.mission import PathLimits


def speed_profile(s: list[float], kappa: list[float], cruise_mps: list[float],
                  limits: PathLimits, start_mps: float = 0.0) -> list[float]:
    """V at each grid point, zero at the end and `start_mps` (capped) at the start."""
    sa, k = np.asarray(s), np.abs(np.asarray(kappa))
    ds = np.diff(sa)
    kmax = np.maximum(k[1:], k[:-1])
    dk = np.abs(np.diff(np.asarray(kappa))) / ds
    turn = limits.turn_accel_radps2
    with np.errstate(divide="ignore"):
        per_interval = np.minimum(np.minimum(limits.lateral_accel_mps2 / kmax,
                                             (limits.turn_rate_radps / kmax) ** 2),
                                  turn / (2.0 * dk))
        turn_share = turn / (2.0 * kmax)
    cap2 = np.asarray(cruise_mps, dtype=float) ** 2
    cap2[:-1] = np.minimum(cap2[:-1], per_interval)
    cap2[1:] = np.minimum(cap2[1:], per_interval)
    up = (2.0 * np.minimum(limits.accel_mps2, turn_share) * ds).tolist()
    down = (2.0 * np.minimum(limits.decel_mps2, turn_share) * ds).tolist()
    w2 = cap2.tolist()
    w2[0], w2[-1] = min(w2[0], start_mps * start_mps), 0.0
    for j in range(len(w2) - 1):
        w2[j + 1] = min(w2[j + 1], w2[j] + up[j])
    for j in range(len(w2) - 2, -1, -1):
        w2[j] = min(w2[j], w2[j + 1] + down[j])
    return np.sqrt(w2).tolist()


def grid_times(s: list[float], v: list[float]) -> list[float]:
    """Time at each grid point: dt = 2 ds/(V_i + V_i+1), exact for constant acceleration."""
    out, t = [0.0], 0.0
    for j in range(len(s) - 1):
        t += 2.0 * (s[j + 1] - s[j]) / (v[j] + v[j + 1])
        out.append(t)
    return out
