"""Mission metrics of a run on a path (issue 13), from the recorded trace of the true pose:

- cross_track_rms_m: RMS distance of the vehicle centre to the path (the polyline of the
  runs' grids, not a timed point), from the start until the mission is complete;
- stop_position_error_m: the worst, over the stops (the last waypoint included), distance
  of the centre from the stop when the plan leaves it (the hold's end; the run's end for
  the last waypoint);
- pivot_heading_overshoot_deg: the worst heading past a pivot's target, in its turning
  direction, from its start until 3 s after its end or until the desired heading leaves
  the target (a blend on the next leg), whichever comes first;
- pivot_centre_drift_m: the worst distance of the centre from the pivot's point (where the
  plan puts it) at the pivot's planned end;
- time_to_complete_s: the first time the centre is within COMPLETE_RADIUS_M of the last
  waypoint at under COMPLETE_SPEED_MPS (None: never in the run);
- path_speed_ratio: the profile's duration over time_to_complete_s (1: as fast as planned).
"""

from __future__ import annotations

import math

import numpy as np

from daemon.core.path import PathTrajectory
from drivers.ports.geometry import wrap_angle

COMPLETE_RADIUS_M = 0.05
COMPLETE_SPEED_MPS = 0.02
OVERSHOOT_WINDOW_S = 3.0
TARGET_LEFT_RAD = math.radians(0.5)


def distance_to_polyline(points: np.ndarray, line: np.ndarray, chunk: int = 512) -> np.ndarray:
    """Each point's distance to the nearest segment of `line` (n × 2)."""
    a, ab = line[:-1], np.diff(line, axis=0)
    ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    out = np.empty(len(points))
    for k in range(0, len(points), chunk):
        p = points[k:k + chunk, None, :]
        f = np.clip(np.einsum("mnj,nj->mn", p - a, ab) / ab2, 0.0, 1.0)
        gap = a + f[..., None] * ab - p
        out[k:k + chunk] = np.sqrt(np.min(np.einsum("mnj,mnj->mn", gap, gap), axis=1))
    return out


def mission_metrics(path: PathTrajectory, t: np.ndarray, x: np.ndarray, y: np.ndarray,
                    theta: np.ndarray) -> dict[str, float | None]:
    """The metrics above from rows (t, x, y, θ) of a run."""
    done = _completion(path, t, x, y)
    until = t <= (done if done is not None else t[-1])
    cross = distance_to_polyline(np.column_stack((x[until], y[until])), path.path_xy())
    heading = np.unwrap(theta)
    stops = []
    for hold in path.stops:
        at = hold.end_s if hold is not path.stops[-1] else t[-1]
        i = min(int(np.searchsorted(t, at)), len(t) - 1)
        stops.append(math.hypot(x[i] - hold.x_m, y[i] - hold.y_m))
    overshoot, drift = [], []
    for pivot in path.pivots:
        overshoot.append(_overshoot(path, pivot, t, heading))
        i = min(int(np.searchsorted(t, pivot.end_s)), len(t) - 1)
        drift.append(math.hypot(x[i] - pivot.x_m, y[i] - pivot.y_m))
    planned = path.end_s - path.start_s
    return {
        "cross_track_rms_m": float(np.sqrt(np.mean(cross ** 2))),
        "stop_position_error_m": max(stops),
        "pivot_heading_overshoot_deg": max(overshoot) if overshoot else None,
        "pivot_centre_drift_m": max(drift) if drift else None,
        "time_to_complete_s": done,
        "path_speed_ratio": planned / done if done else None,
    }


def _completion(path: PathTrajectory, t: np.ndarray, x: np.ndarray,
                y: np.ndarray) -> float | None:
    end = path.at(path.end_s)
    speed = np.hypot(np.gradient(x, t), np.gradient(y, t))
    near = np.hypot(x - end.x_m, y - end.y_m) <= COMPLETE_RADIUS_M
    ok = near & (speed < COMPLETE_SPEED_MPS) & (t >= path.runs[-1].start_s)
    return float(t[np.argmax(ok)] - path.start_s) if ok.any() else None


def _overshoot(path: PathTrajectory, pivot, t: np.ndarray, heading: np.ndarray) -> float:
    target, turn = pivot.target_rad, pivot.profile.turn_rad
    start = int(np.searchsorted(t, pivot.start_s))
    stop = int(np.searchsorted(t, pivot.end_s + OVERSHOOT_WINDOW_S))
    for k in range(int(np.searchsorted(t, pivot.end_s)), stop):
        if abs(wrap_angle(path.at(t[k]).theta_rad - target)) > TARGET_LEFT_RAD:
            stop = k
            break
    if stop <= start:
        return 0.0
    window = heading[start:stop]
    # the recorded heading near the pivot's start, on the same turn as its plan
    shift = math.tau * round((pivot.profile.start_rad - window[0]) / math.tau)
    past = math.copysign(1.0, turn) * (window + shift - target)
    return math.degrees(max(0.0, float(np.max(past))))
