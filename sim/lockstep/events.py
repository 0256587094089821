"""The scenario's events in a lockstep run, and what they are scored by.

Building the plant: the start (`start:` off the path, at speed) and the soil regions; the
pushes during the run (`pushes:`). Scoring from the recorded trace (every 10 ms):

- per terrain change (the soil under the vehicle centre O changes, at t_c):
  `reconvergence_s`, the turning time from t_c until the model the controller uses stays
  within 10 % of its new steady value (issue 15's definition): the median of the model over
  2 s ending 1 s before the next change (or the run's end: the track's front meets the next
  soil before the centre does), |ΔT̄| ≤ 0.1 T̄ and
  |Δx_ō| ≤ max(0.1 |x_ō|, 5 mm) (x_ō is a few cm or less; 5 mm of it is a heading offset
  of 5 mrad per m⁻¹ of curvature; y_ō is left out, as the filter's y_ō leaves out eq. 6's
  straight-slip term). Turning: |ω| ≥ 0.02 rad/s and ≥ 0.05 |V| per m. None when the span
  is under 4 s (no steady value) or the last turning sample is still out of the band.
  `model_error_after_m`: how far that steady x_ō, T̄ is from the truth's (eq. 6 on the true
  motion, median over the same samples): max(|Δx_ō|, |ΔT̄|). `peak_error_3s_m` and
  `rms_error_3s_m`: the position error |p_o − p_od| over [t_c, t_c + 3 s].
- per recovery (a start off the path, at t = 0, and each push): `recovery_s`, the time
  from the event until |p_o − p_od| is under 2 cm to stay (up to the next event; None if
  never), and `recovery_overshoot_m`, how far the vehicle passes to the other side of the
  path: with e_lat the signed offset left of the desired pose and s its sign at the largest
  |e_lat| after the event, max(0, max −s e_lat) after that peak.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.ports.samples import Pose
from sim.plant.vehicle import TrackedVehicle
from sim.scenario.files import Scenario

MODEL_TOLERANCE = 0.10  # of T̄ and of x_ō
OFFSET_FLOOR_M = 0.005  # the least |Δx_ō| tolerated
STEADY_S = 2.0  # the new steady value: the model's median over this long before the span ends
GUARD_S = 1.0  # ... which ends this long before the next change (or the run's end)
WINDOW_S = 3.0
RECOVERED_M = 0.02
TURNING_MIN_OMEGA_RADPS = 0.02
TURNING_MIN_CURVATURE_PER_M = 0.05


def make_plant(scenario: Scenario) -> TrackedVehicle:
    """The scenario's vehicle at its start, on its ground."""
    (x, y, theta), speed = scenario.start_state()
    pose = Pose(x_m=x, y_m=y, theta_rad=theta) if scenario.start is not None else None
    return TrackedVehicle(scenario.vehicle, scenario.soil, pose=pose, speed_mps=speed,
                          regions=scenario.regions)


class Pushes:
    """Applies the scenario's pushes at their times (from the run's start)."""

    def __init__(self, scenario: Scenario) -> None:
        self.pending = list(scenario.pushes)
        self.inertia = scenario.vehicle.yaw_inertia_kgm2

    def apply(self, elapsed_s: float, plant: TrackedVehicle) -> None:
        while self.pending and elapsed_s >= self.pending[0].t_s - 1e-9:
            p = self.pending.pop(0)
            th = plant.pose.theta_rad
            plant.displace(-math.sin(th) * p.lateral_m, math.cos(th) * p.lateral_m,
                           domega_radps=p.yaw_impulse_nms / self.inertia)


def _turning(t, x, y, theta) -> np.ndarray:
    dt = np.gradient(t)
    w = np.abs(np.gradient(np.unwrap(theta)) / dt)
    v = np.hypot(np.gradient(x), np.gradient(y)) / dt
    return (w >= TURNING_MIN_OMEGA_RADPS) & (w >= TURNING_MIN_CURVATURE_PER_M * v)


def terrain_changes(a: np.ndarray, col) -> list[dict]:
    """One record per change of the soil under O (module docstring)."""
    soil = a[:, col("soil")]
    changes = np.flatnonzero(np.diff(soil) != 0) + 1
    if changes.size == 0:
        return []
    t, e = a[:, col("t_s")], a[:, col("error_m")]
    turning = _turning(t, a[:, col("x")], a[:, col("y")], a[:, col("theta")])
    dt = np.gradient(t)
    mx, mt = a[:, col("model_x")], a[:, col("model_tread")]
    out = []
    ends = [*changes[1:], len(t)]
    for k, end in zip(changes, ends, strict=True):
        reconv: float | None = None
        model_error: float | None = None
        # the span ends GUARD_S before the next change: the track's front reaches the next
        # soil before the centre does
        stop = k + int(np.searchsorted(t[k:end], t[end - 1] - GUARD_S))
        index = np.arange(len(t))
        tail = np.flatnonzero((t >= t[stop - 1] - STEADY_S) & (index >= k) & (index < stop)
                              & turning) if stop > k else np.array([], dtype=int)
        if t[stop - 1] - t[k] >= 2 * STEADY_S and tail.size:
            xs, ts = float(np.median(mx[tail])), float(np.median(mt[tail]))
            end = stop
            span = np.arange(k, end)
            bad = ((np.abs(mt[span] - ts) > MODEL_TOLERANCE * ts)
                   | (np.abs(mx[span] - xs) > max(MODEL_TOLERANCE * abs(xs), OFFSET_FLOOR_M)))
            out_of_band = span[bad & turning[span]]
            if out_of_band.size == 0:
                reconv = 0.0
            elif turning[out_of_band[-1] + 1:end].any():
                last = out_of_band[-1]
                reconv = float(np.sum(dt[k:last + 1][turning[k:last + 1]]))
            tx, tt = a[tail, col("true_x")], a[tail, col("true_tread")]
            if np.isfinite(tt).any():
                model_error = float(max(abs(xs - np.nanmedian(tx)), abs(ts - np.nanmedian(tt))))
        window = (t >= t[k]) & (t <= t[k] + WINDOW_S)
        out.append({"t_s": float(t[k] - t[0]), "from_soil": int(soil[k - 1]),
                    "to_soil": int(soil[k]), "reconvergence_s": reconv,
                    "model_error_after_m": model_error,
                    "peak_error_3s_m": float(np.max(e[window])),
                    "rms_error_3s_m": float(np.sqrt(np.mean(e[window] ** 2)))})
    return out


def recoveries(a: np.ndarray, col, scenario: Scenario) -> list[dict]:
    """One record per start off the path and per push (module docstring)."""
    times = ([0.0] if scenario.start is not None else []) + [p.t_s for p in scenario.pushes]
    if not times:
        return []
    t = a[:, col("t_s")] - a[0, col("t_s")]
    e = a[:, col("error_m")]
    traj = scenario.trajectory
    th = np.array([traj.at(s).theta_rad for s in a[:, col("t_s")]])
    e_lat = (-np.sin(th) * (a[:, col("x")] - a[:, col("x_d")])
             + np.cos(th) * (a[:, col("y")] - a[:, col("y_d")]))
    out = []
    for i, t0 in enumerate(times):
        t1 = times[i + 1] if i + 1 < len(times) else math.inf
        span = np.flatnonzero((t >= t0 - 1e-9) & (t < t1))
        above = span[e[span] >= RECOVERED_M]
        if above.size == 0:
            rec: float | None = 0.0
        elif above[-1] == span[-1]:
            rec = None
        else:
            rec = float(t[above[-1] + 1] - t0)
        peak = span[np.argmax(np.abs(e_lat[span]))]
        sign = math.copysign(1.0, e_lat[peak])
        after = span[span >= peak]
        out.append({"t_s": t0, "recovery_s": rec,
                    "recovery_overshoot_m": float(max(0.0, np.max(-sign * e_lat[after])))})
    return out
