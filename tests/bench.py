"""`make bench`: speed figures, printed and written to bench-results.json at the repo root.

Figures, not pass/fail: the targets live in the issues. Run on an otherwise idle machine.
"""

from __future__ import annotations

import json
import math
import platform
import time
from pathlib import Path

from daemon.config import load_config
from daemon.trajectory import SplineTrajectory
from sim.lockstep import run
from sim.scenario import Scenario, load_soils
from sim.vehicle import VehicleParams

ROOT = Path(__file__).resolve().parent.parent


def sixty_second_scenario() -> Scenario:
    """Two laps of a figure-eight (Gerono lemniscate, a = 2.5 m) in 60 s on dry clay."""
    a, rot = 2.5, -math.pi / 4
    c, s = math.cos(rot), math.sin(rot)
    waypoints = []
    for i in range(121):
        t = 0.5 * i
        p = 2 * math.pi * t / 30
        x, y = a * math.sin(p), a * math.sin(p) * math.cos(p)
        waypoints.append([t, c * x - s * y, s * x + c * y])
    return Scenario("bench_figure_eight_60s", load_soils()["dry_clay"], VehicleParams(),
                    SplineTrajectory(waypoints), 60.0, None)


def sim_realtime_factor(repeats: int = 3) -> dict[str, float]:
    """Proposed controller + simulator in lockstep at 1 ms: simulated s per wall s (best of)."""
    config = load_config()
    scenario = sixty_second_scenario()
    run(scenario, "proposed", config)  # warm-up: numba's compiled kernel is loaded once
    best = 0.0
    for _ in range(repeats):
        result = run(scenario, "proposed", config)
        best = max(best, result.realtime_factor)
    return {"sim_realtime_factor": round(best, 2),
            "sim_60s_scenario_wall_s": round(60.0 / best, 3),
            "sim_60s_rms_position_error_m": round(result.rms_position_error_m, 5)}


def main() -> None:
    started = time.perf_counter()
    results: dict[str, object] = {"python": platform.python_version(),
                                  "machine": platform.machine()}
    results.update(sim_realtime_factor())
    results["bench_wall_s"] = round(time.perf_counter() - started, 1)
    path = ROOT / "bench-results.json"
    path.write_text(json.dumps(results, indent=2) + "\n")
    for key, value in results.items():
        print(f"{key:36s} {value}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
