"""The simulated vehicle's truth as a CSV trace, to score a run from outside its process.

`crawlerd sim --truth FILE` writes a row at most every `period_s` of the vehicle's time:

    t_s,x_m,y_m,theta_rad,left_mps,right_mps,left_state,right_state,frozen_s

`t_s` is the simulator's clock, time.monotonic (CLOCK_MONOTONIC), which all processes of
one machine share: a daemon's tracking start, read on its own clock, scores against it.
The states are the emulated drives' CiA 402 states, so the trace also shows how the drives
stopped (disabled by the daemon, or quick-stopped by their heartbeat consumer). `frozen_s`
is the world time the simulator has skipped so far because it fell behind real time
(sim/hardware/simulated.py MAX_CATCH_UP_S): over a window, how far it was from keeping real time.
"""

from __future__ import annotations

import bisect
import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TextIO

from drivers.ports.geometry import position_error_m
from drivers.ports.samples import Pose
from sim.hardware.simulated import SimulatedVehicle

DEFAULT_PERIOD_S = 0.01


@dataclass(frozen=True, slots=True)
class TruthRow:
    t_s: float
    x_m: float
    y_m: float
    theta_rad: float
    left_mps: float
    right_mps: float
    left_state: str
    right_state: str
    frozen_s: float

    @property
    def pose(self) -> Pose:
        """As VehicleTruth's, so a trace scores and plots as the in-process truth does."""
        return Pose(x_m=self.x_m, y_m=self.y_m, theta_rad=self.theta_rad)


COLUMNS = tuple(f.name for f in fields(TruthRow))


class TruthTrace:
    """Steps the vehicle for the real-time pacer and writes its truth on a `period_s` grid
    (the first step in each slot writes: a late step does not shift the later rows)."""

    def __init__(self, vehicle: SimulatedVehicle, out: TextIO,
                 period_s: float = DEFAULT_PERIOD_S) -> None:
        if not period_s > 0:
            raise ValueError("period_s must be > 0")
        self.vehicle = vehicle
        self.period_s = period_s
        self._writer = csv.writer(out, lineterminator="\n")
        self._writer.writerow(COLUMNS)
        self._next_s = -math.inf

    def step(self, now_s: float) -> None:
        self.vehicle.step(now_s)
        if now_s < self._next_s:
            return
        truth, v = self.vehicle.truth(), self.vehicle
        p = truth.pose
        self._writer.writerow((
            f"{truth.t_s:.6f}", f"{p.x_m:.6f}", f"{p.y_m:.6f}", f"{p.theta_rad:.6f}",
            f"{truth.left_speed_mps:.6f}", f"{truth.right_speed_mps:.6f}",
            v.drive("left").state, v.drive("right").state, f"{v.counters.skipped_s:.3f}"))
        self._next_s = (math.floor(now_s / self.period_s) + 1) * self.period_s


def read_truth(path: Path) -> list[TruthRow]:
    """The rows of a trace written by TruthTrace."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return [TruthRow(*(float(r[c]) for c in COLUMNS[:6]), r["left_state"], r["right_state"],
                         float(r["frozen_s"])) for r in reader]


def true_errors(records: Sequence, truth: Sequence, until_s: float) -> list[tuple[float, float]]:
    """(cycle time, |p_o − p_od|) of the true vehicle for each recorded cycle with a desired
    pose, up to until_s: against the pose the loop commanded at that cycle, since the
    trajectory's clock pauses while the vehicle is stopped and runs slower while degraded
    (a GNSS gap), so the wall clock's desired pose is not the one the vehicle was told to
    be at (against it, every degraded spell left a lasting step in the plotted error). The
    truth is interpolated to the cycle's time."""
    times = [s.t_s for s in truth]
    out = []
    for r in records:
        d = r.desired
        i = bisect.bisect_left(times, r.t_s)
        if d is None or r.t_s > until_s or not 0 < i < len(truth):
            continue
        a, b = truth[i - 1], truth[i]
        w = (r.t_s - a.t_s) / (b.t_s - a.t_s) if b.t_s > a.t_s else 1.0
        x = a.pose.x_m + w * (b.pose.x_m - a.pose.x_m)
        y = a.pose.y_m + w * (b.pose.y_m - a.pose.y_m)
        out.append((r.t_s, position_error_m(d.x_m, d.y_m, x, y)))
    return out
