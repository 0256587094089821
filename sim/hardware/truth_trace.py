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

import csv
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TextIO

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
