"""One scenario with one controller in lockstep: the truth or the estimated run."""

from __future__ import annotations

from collections.abc import Callable

from daemon.config.schema import CrawlerdConfig
from sim.lockstep.estimated import run_estimated
from sim.lockstep.results import RunResult
from sim.lockstep.truth import run_truth
from sim.scenario.files import Scenario


def run(scenario: Scenario, controller_name: str, config: CrawlerdConfig,
        progress: Callable[[float], None] | None = None, state: str = "truth",
        estimator: str | None = None) -> RunResult:
    """Run one scenario in lockstep at the config's control period; the simulator steps
    once per control period (1 ms by default).

    state="truth": the controller sees the simulator's true motion through the §4.3 filter
    (the paper's setting). state="estimated": it sees what an estimator (`filter`, the
    config's default, or `direct`) makes of the scenario's sensor models
    (sim/lockstep/estimated.py).
    """
    if state == "estimated":
        return run_estimated(scenario, controller_name, config,
                             estimator or config.estimator.kind, progress)
    if state != "truth":
        raise ValueError(f"unknown state source {state!r}: truth or estimated")
    return run_truth(scenario, controller_name, config, progress)
