"""`crawlerd evaluate`: scenarios × controllers in lockstep, metrics.json and Figure 6 PNGs."""

from __future__ import annotations

import json
from pathlib import Path

from tqdm import tqdm

from daemon.config.schema import CrawlerdConfig
from sim.lockstep.results import RunResult
from sim.lockstep.run import run
from sim.plots import plot_scenario
from sim.scenario.files import Scenario

DEFAULT_CONTROLLERS = ("proposed", "proposed-ff", "conventional")


def evaluate(scenarios: list[Scenario], controllers: list[str], config: CrawlerdConfig,
             out: Path, show_progress: bool = True, state: str = "truth",
             estimator: str | None = None) -> list[RunResult]:
    """Run every pair, write DIR/metrics.json and DIR/<scenario>.png, return the results.

    state="estimated" runs each controller on an estimator's (`estimator`, default the
    config's) view of the scenario's sensors instead of the truth (sim/lockstep/estimated.py)."""
    out.mkdir(parents=True, exist_ok=True)
    total = sum(s.duration_s for s in scenarios) * len(controllers)
    results: list[RunResult] = []
    with tqdm(total=round(total), unit="sim-s", disable=not show_progress,
              bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} sim-s [{elapsed}<{remaining}]") as bar:
        for scenario in scenarios:
            per_scenario = []
            for name in controllers:
                bar.set_description(f"{scenario.name}/{name}")
                done = [0.0]

                def progress(t: float, done: list[float] = done) -> None:
                    bar.update(round(t) - round(done[0]))
                    done[0] = t

                result = run(scenario, name, config, progress, state, estimator)
                bar.update(round(scenario.duration_s) - round(done[0]))
                per_scenario.append(result)
            plot_scenario(per_scenario, out / f"{scenario.name}.png",
                          getattr(scenario.trajectory, "pivots", ()))
            results.extend(per_scenario)
    records = [r.metrics() for r in results]
    (out / "metrics.json").write_text(json.dumps(records, indent=2) + "\n")
    return results


def table(results: list[RunResult]) -> str:
    """Plain-text summary, one line per run; estimated runs add the estimate's columns."""
    estimated = any(r.estimation for r in results)
    w = max([16, *(len(r.scenario) + 2 for r in results)])
    head = f"{'scenario':<{w}}{'controller':<14}{'rms cm':>8}{'max cm':>8}{'final cm':>9}" \
           f"{'rms hdg °':>10}{'rt factor':>10}{'unconv':>7}"
    if estimated:
        head += f"{'estimator':>10}{'est cm':>8}{'rejected':>9}{'drift %':>8}"
    lines = [head, "-" * len(head)]
    for r in results:
        line = (f"{r.scenario:<{w}}{r.controller:<14}{r.rms_position_error_m * 100:>8.2f}"
                f"{r.max_position_error_m * 100:>8.2f}{r.final_position_error_m * 100:>9.2f}"
                f"{r.rms_heading_error_rad * 57.29578:>10.2f}{r.realtime_factor:>10.1f}"
                f"{r.newton_unconverged_steps:>7d}")
        if r.estimation:
            line += _estimate_columns(r.estimation)
        lines.append(line)
    return "\n".join(lines)


def mission_table(results: list[RunResult]) -> str:
    """The path runs' mission metrics (sim/lockstep/mission_score.py), one line per run."""
    runs = [r for r in results if r.mission]
    if not runs:
        return ""
    w = max(16, *(len(r.scenario) + 2 for r in runs))
    head = (f"{'mission':<{w}}{'controller':<14}{'xtrack cm':>10}{'stop cm':>9}{'over °':>8}"
            f"{'drift cm':>9}{'done s':>8}{'speed':>7}")
    lines = [head, "-" * len(head)]

    def cell(value: float | None, scale: float, width: int) -> str:
        return f"{'-':>{width}}" if value is None else f"{value * scale:>{width}.2f}"

    for r in runs:
        m = r.mission
        lines.append(f"{r.scenario:<{w}}{r.controller:<14}"
                     f"{cell(m['cross_track_rms_m'], 100, 10)}"
                     f"{cell(m['stop_position_error_m'], 100, 9)}"
                     f"{cell(m['pivot_heading_overshoot_deg'], 1, 8)}"
                     f"{cell(m['pivot_centre_drift_m'], 100, 9)}"
                     f"{cell(m['time_to_complete_s'], 1, 8)}{cell(m['path_speed_ratio'], 1, 7)}")
    return "\n".join(lines)


def _estimate_columns(e: dict) -> str:
    drift = (f"{100 * e['outage_drift_m'] / e['outage_distance_m']:>8.2f}"
             if e.get("outage_distance_m") else f"{'-':>8}")
    return (f"{e['estimator']:>10}{e['rms_estimate_position_error_m'] * 100:>8.2f}"
            f"{e['gnss_rejected']:>9d}{drift}")
