"""Controller and simulated vehicle in lockstep on one clock: the paper's simulation.

The controller sees the simulator's true motion through the §4.3 low-pass filter (the
paper's setting); the same controller objects run in the daemon.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from daemon.config.schema import CrawlerdConfig
from daemon.service import assembly
from sim.lockstep.events import Pushes, make_plant
from sim.lockstep.results import (
    RECORD_EVERY,
    RunResult,
    Trace,
    TrackingScore,
    make_controller,
    row,
)
from sim.scenario.files import Scenario


def run_truth(scenario: Scenario, controller_name: str, config: CrawlerdConfig,
              progress: Callable[[float], None] | None) -> RunResult:
    dt = config.loop.period_s
    vehicle = scenario.vehicle
    plant = make_plant(scenario)
    pushes = Pushes(scenario)
    controller = make_controller(controller_name, scenario, config)
    limits = assembly.model_limits(config, vehicle.tread_m, vehicle.track_length_m)
    estimator = assembly.build_direct_model(config, limits)
    limiter = assembly.build_limiter(config)
    traj = scenario.trajectory
    steps = round(scenario.duration_s / dt)
    trace = Trace()
    score = TrackingScore()
    started = time.perf_counter()
    for k in range(steps + 1):
        t = traj.start_s + k * dt
        if pushes.pending:
            pushes.apply(k * dt, plant)
        pose = plant.pose
        desired = traj.at(t)
        e = score.add(desired, pose)
        if k == steps:
            break
        speeds = plant.track_speeds
        model = estimator.update(plant.body_velocity, left_mps=speeds.left, right_mps=speeds.right)
        setpoint = limiter.apply(controller.command(t, desired, pose, model))
        if k % RECORD_EVERY == 0:
            trace.rows.append(row(t, desired, pose, e, controller, model, plant, setpoint))
            if progress is not None and k % 1000 == 0:
                progress(t - traj.start_s)
        plant.step(dt, setpoint)
    wall = time.perf_counter() - started
    return score.result(scenario.name, controller_name, scenario.duration_s / wall, trace,
                        plant, trajectory=traj, events_of=scenario)
