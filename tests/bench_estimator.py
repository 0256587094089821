"""Estimator benchmarks: per-cycle cost of the EKF, the EKF/UKF comparison, and the table of the
direct method against the filter at GNSS 1, 5 and 10 Hz.

    python -m tests.bench_estimator            # estimator_step_p99_us (what `make bench` reads)
    python -m tests.bench_estimator --ukf      # EKF vs filterpy's UKF: cost and accuracy
    python -m tests.bench_estimator --table    # direct vs filter, GNSS 1/5/10 Hz (closed loop)
    python -m tests.bench_estimator --targets  # the issue's RMS targets, scenarios × soils
    python -m tests.bench_estimator --outages  # drift through a 10 s GNSS outage, per scenario

The step benchmark replays a recorded sensor stream (encoders at 1 kHz, IMU, delayed RTK
fixes) from a turning run, so it times the estimator alone: one call per loop cycle, the
amortised corrections included in the cycles they land in.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import time

import numpy as np

from daemon.config.schema import CrawlerdConfig, load_config
from drivers.ports.samples import CrawlerSetpoint, Pose
from sim.lockstep.estimated import make_estimator, record_truth, sense
from sim.scenario.files import load_scenario, shipped_scenarios


def turning_setpoints(t: float) -> CrawlerSetpoint:
    """Straight, then turns of changing sign and radius: every measurement path runs."""
    if t < 2.0:
        return CrawlerSetpoint(left_mps=0.4, right_mps=0.4)
    turn = 0.08 * math.sin(0.4 * (t - 2.0))
    return CrawlerSetpoint(left_mps=0.4 - turn, right_mps=0.4 + turn)


def estimator_step_cost(config: CrawlerdConfig | None = None, repeats: int = 3) -> dict:
    """p50/p99/max of one `VirtualModelFilter.step` per loop cycle, in µs."""
    config = config or load_config()
    scenario = load_scenario(shipped_scenarios()[0])
    dt = config.loop.period_s
    stream = sense(record_truth(scenario, turning_setpoints, 10.0, dt), scenario.sensors, dt)
    costs = []
    clock = time.perf_counter_ns
    for _ in range(repeats):
        est = make_estimator("filter", scenario, config, 0.0, Pose(x_m=0.0, y_m=0.0, theta_rad=0.0))
        gc.collect()
        for f in stream:
            start = clock()
            est.step(f.t_s, f.track, f.imu, f.fix)
            costs.append(clock() - start)
    us = np.asarray(costs) / 1e3
    return {"estimator_step_p50_us": float(np.percentile(us, 50)),
            "estimator_step_p99_us": float(np.percentile(us, 99)),
            "estimator_step_max_us": float(us.max()),
            "estimator_step_mean_us": float(us.mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ukf", action="store_true", help="EKF vs UKF, cost and accuracy")
    parser.add_argument("--table", action="store_true", help="direct vs filter table")
    parser.add_argument("--targets", action="store_true",
                        help="the issue's RMS targets per scenario and soil")
    parser.add_argument("--outages", action="store_true",
                        help="dead-reckoning drift through a 10 s GNSS outage per scenario")
    parser.add_argument("--scenario", action="append",
                        help="with --table/--targets/--outages: only this shipped scenario "
                             "(repeatable)")
    args = parser.parse_args()
    if args.ukf:
        from tests.compare_ukf import compare
        print(json.dumps(compare(), indent=2))
    elif args.table:
        from tests.estimator_table import print_table
        print_table(args.scenario)
    elif args.targets:
        from tests.estimator_table import print_targets
        print_targets(args.scenario)
    elif args.outages:
        from tests.estimator_table import print_outages
        print_outages(args.scenario)
    else:
        print(json.dumps(estimator_step_cost(), indent=2))


if __name__ == "__main__":
    main()
