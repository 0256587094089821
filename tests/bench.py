"""`make bench`: speed figures, printed and written to bench-results.json (or --out).

Figures, not pass/fail: the targets live in the issues. Run on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import random
import signal
import subprocess
import tempfile
import time
from pathlib import Path

from daemon.config.schema import CrawlerdConfig, load_config
from daemon.core.path import Mission, PathTrajectory, Waypoint
from daemon.core.trajectory import SplineTrajectory
from daemon.runtime.floor import measure_floor
from sim.commands.demo import run_demo
from sim.lockstep.run import run
from sim.plant.params import VehicleParams
from sim.scenario.files import Scenario, load_soils
from tests.bench_estimator import estimator_step_cost
from tests.bench_sim_vehicle import compare as sim_vehicle_cost
from tests.bench_telemetry import telemetry_cost
from tests.netns import NetnsUnavailable, in_netns, private_netns
from tests.reload_load import run as run_reloads

ROOT = Path(__file__).resolve().parent.parent
FLOOR_S = 10.0  # the Ticker alone, after each loop run


def figure_eight_waypoints() -> list[list[float]]:
    """Two laps of a figure-eight (Gerono lemniscate, a = 2.5 m) in 60 s: [t_s, x_m, y_m]."""
    a, rot = 2.5, -math.pi / 4
    c, s = math.cos(rot), math.sin(rot)
    waypoints = []
    for i in range(121):
        t = 0.5 * i
        p = 2 * math.pi * t / 30
        x, y = a * math.sin(p), a * math.sin(p) * math.cos(p)
        waypoints.append([t, c * x - s * y, s * x + c * y])
    return waypoints


def sixty_second_scenario() -> Scenario:
    """The 60 s figure-eight on dry clay."""
    return Scenario("bench_figure_eight_60s", load_soils()["dry_clay"], VehicleParams(),
                    SplineTrajectory(figure_eight_waypoints()), 60.0, None)


SWEEP_SOILS = ("dry_clay", "loose_sand", "sandy_loam_15", "clayey_soil_55")


def sweep_scaling(folder: Path) -> dict[str, float]:
    """crawlerd sweep (issue 17): runs per second of one spec (the 60 s figure-eight on 4 soils
    with 2 controllers: 8 runs) with 2 worker processes over that with 1, one after the other;
    and the scheduling overhead, 1 - (the runs' own time) / (workers x the sweep's wall time).
    Each cluster is started and each worker warmed up (imports, numba's cache) beforehand."""
    from sim.sweep import job
    from sim.sweep.execute import execute
    from sim.sweep.keys import code_version
    from sim.sweep.runner import dask_client, run_tasks
    from sim.sweep.spec import load_spec
    from sim.sweep.store import ResultStore

    scenario = folder / "figure_eight_60s.yaml"
    scenario.write_text(json.dumps({"name": "figure_eight_60s", "soil": "dry_clay",
                                    "trajectory": {"waypoints": figure_eight_waypoints()}}))
    spec = folder / "sweep.yaml"
    spec.write_text(json.dumps({"scenarios": [scenario.name], "soils": list(SWEEP_SOILS),
                                "controllers": ["proposed", "conventional"]}))
    keyed, code = job.plan(load_spec(spec)), code_version()
    short = keyed[0][1].inputs() | {"scenario": keyed[0][1].scenario | {"duration_s": 1.0}}
    figures: dict[str, float] = {}
    for workers in (1, 2):
        with dask_client(workers=workers, dashboard_address=":0") as client:
            client.wait_for_workers(workers)
            client.run(execute, short, code)
            stats = run_tasks(keyed, ResultStore(folder / f"{workers}w"), code, client,
                              show_progress=False)
        figures[f"sweep_runs_per_s_{workers}w"] = round(stats.ran / stats.wall_s, 4)
        figures[f"sweep_overhead_{workers}w_pct"] = round(
            100 * (1 - stats.run_s / (workers * stats.wall_s)), 2)
    figures["sweep_scaling_2w"] = round(figures["sweep_runs_per_s_2w"]
                                        / figures["sweep_runs_per_s_1w"], 3)
    return figures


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


LOCKSTEP_SEEDS = (0, 1, 2, 3, 4)


def lockstep_estimated(seeds: tuple[int, ...] = LOCKSTEP_SEEDS) -> dict[str, object]:
    """The demo's baseline: the same 60 s scenario in lockstep with the estimator on the same
    sensors (the default preset), one run per noise seed. The demo tracks on estimates: the
    truth-fed lockstep figure beside it (`sim_60s_rms_position_error_m`) lacks the
    estimator's own error, so the real-time cost is the demo over this one's median."""
    config = load_config()
    scenario = sixty_second_scenario()
    rms = sorted(run(scenario.with_sensors(scenario.sensors.model_copy(update={"seed": seed})),
                     "proposed", config, state="estimated").rms_position_error_m
                 for seed in seeds)
    return {"sim_60s_estimated_rms_position_error_m": [round(v, 5) for v in
                                                       (rms[0], rms[len(rms) // 2], rms[-1])]}


def tracking_ratios(results: dict[str, object]) -> dict[str, float]:
    """The real-time demo's RMS over the lockstep runs': the estimated ones' median (like for
    like: what real time costs) and the truth-fed one (real time and the estimator)."""
    demo = results["demo_60s_rms_position_error_m"]
    low, median, high = results["sim_60s_estimated_rms_position_error_m"]
    return {"demo_tracking_ratio": round(demo / median, 3),
            "demo_tracking_ratio_seed_range": [round(demo / high, 3), round(demo / low, 3)],
            "demo_tracking_ratio_to_truth": round(demo / results["sim_60s_rms_position_error_m"],
                                                  3)}


def two_hundred_waypoints() -> Mission:
    """A seeded random walk of 200 waypoints, legs 1-5 m, turns up to ±100°: blended
    corners and pivots both, 0.5 m/s."""
    rng = random.Random(13)
    x = y = heading = 0.0
    points = [Waypoint(x, y)]
    for _ in range(199):
        heading += math.radians(rng.uniform(-100.0, 100.0))
        leg = rng.uniform(1.0, 5.0)
        x, y = x + leg * math.cos(heading), y + leg * math.sin(heading)
        points.append(Waypoint(x, y))
    return Mission(tuple(points), 0.5)


def path_plan_200_ms(repeats: int = 5) -> dict[str, float]:
    """Planning a 200-waypoint mission (issue 13: ≤ 50 ms, to replan while the vehicle
    waits): wall ms, best of `repeats`. Alone: python -c 'from tests.bench import *;
    print(path_plan_200_ms())'."""
    mission = two_hundred_waypoints()
    best = math.inf
    for _ in range(repeats):
        started = time.perf_counter()
        PathTrajectory(mission)
        best = min(best, time.perf_counter() - started)
    return {"path_plan_200_ms": round(best * 1e3, 2)}


def sixty_second_config(folder: Path) -> Path:
    """config/default.yaml following the 60 s figure-eight, as files a daemon reads."""
    scenario = sixty_second_scenario()
    lines = [f"name: {scenario.name}", "soil: dry_clay", "trajectory:", "  waypoints:"]
    for t in range(121):
        d = scenario.trajectory.derivatives(0.5 * t)
        lines.append(f"    - [{0.5 * t}, {d[0]:.6f}, {d[4]:.6f}]")
    (folder / "bench_60s.yaml").write_text("\n".join(lines) + "\n")
    text = (ROOT / "config" / "default.yaml").read_text().replace(
        "scenario: scenarios/s_curve.yaml", f"scenario: {folder / 'bench_60s.yaml'}")
    path = folder / "bench.yaml"
    path.write_text(text)
    return path


def loop_in_process(config_path: Path, folder: Path) -> dict[str, object]:
    """crawlerd demo for 60 s (daemon and simulated vehicle share the interpreter), then a
    15 s run with a listening node on the bus for load and feedback-to-setpoint latency."""
    config = load_config(config_path)
    s = run_demo(config, config_path, 60.0, None, folder, quiet=True)
    m = run_demo(config, config_path, 15.0, None, folder, monitor_bus=True, quiet=True)
    return {
        **loop_figures(config, s, ""),
        "loop_floor_idle_jitter_p99_us": s["loop_floor_jitter_p99_us"],
        "demo_60s_rms_position_error_m": round(s["rms_position_error_m"], 5),
        "demo_sim_vehicle_cpu_us_per_step": s.get("sim_vehicle_cpu_us_per_step"),
        "demo_process_cpu_us_per_cycle": s["process_cpu_us_per_cycle"],
        "can_bus_load_pct": m["can_bus_load_pct"],
        "encoder_to_setpoint_p99_us": m["encoder_to_setpoint_p99_us"],
    }


def loop_vehicle_process(config_path: Path, folder: Path) -> dict[str, object]:
    """crawlerd demo --vehicle process for 60 s: the vehicle in its own process, CAN over
    udp_multicast confined to the host (sim/commands/vehicle_process.py), beside the
    in-process run above."""
    config = load_config(config_path)
    s = run_demo(config, config_path, 60.0, None, folder / "process", quiet=True,
                 separate=True)
    return {
        **loop_figures(config, s, "vehicle_process_"),
        "vehicle_process_rms_position_error_m": round(s["rms_position_error_m"], 5),
        "vehicle_process_sim_cpu_us_per_step": s.get("sim_vehicle_cpu_us_per_step"),
    }


def loop_figures(config: CrawlerdConfig, summary: dict, prefix: str) -> dict[str, object]:
    """A run's loop figures under `prefix` ("": the in-process demo), beside the floor."""
    return {
        f"{prefix}loop_period_jitter_p99_us": summary["period_jitter_p99_us"],
        f"{prefix}loop_deadline_miss_ratio": round(summary["deadline_misses"]
                                                   / summary["cycles"], 5),
        f"{prefix}cycle_compute_p50_us": summary["cycle_compute_p50_us"],
        f"{prefix}cycle_compute_p99_us": summary["cycle_compute_p99_us"],
        f"{prefix}loop_work_cpu_us_per_cycle": summary["loop_work_cpu_us_per_cycle"],
        **beside_floor(config, summary, prefix.rstrip("_") or "loop")}


def beside_floor(config: CrawlerdConfig, summary: dict, key: str) -> dict[str, float]:
    """The loop's figures against the Ticker alone in this process, at the loop's rate and
    priority, each cycle busy for the loop's median compute (daemon/runtime/floor.py)."""
    floor = measure_floor(config.loop.period_s, FLOOR_S, config.loop.realtime_priority,
                          summary["cycle_compute_p50_us"])
    return floor.beside(summary["period_jitter_p99_us"],
                        summary["deadline_misses"] / summary["cycles"], key)


MULTICAST_BUS = "{interface: udp_multicast, channel: 239.74.163.2, bitrate: 1000000}"


def loop_cross_process(config_path: Path, folder: Path) -> dict[str, object]:
    """The daemon (`crawlerd run`) and the simulated vehicle (`crawlerd sim`) as two processes,
    CAN over python-can udp_multicast inside a private network namespace holding only
    loopback (outside one it would go onto the LAN), 60 s."""
    daemon_cfg = folder / "cross.yaml"
    text = config_path.read_text()
    daemon_cfg.write_text(text.replace("interface: virtual", "interface: udp_multicast")
                          .replace("channel: crawlerd", "channel: 239.74.163.2"))
    scenario = load_config(config_path).trajectory.scenario
    sim_cfg = folder / "cross-sim.yaml"
    sim_cfg.write_text(f"sim:\n  scenario: {scenario}\n  can: {MULTICAST_BUS}\n"
                       "  mavlink_connection: udpout:127.0.0.1:14550\n  realtime_priority: 49\n")
    stats = folder / "cross.json"
    crawlerd = str(ROOT / ".venv" / "bin" / "crawlerd")
    try:
        with private_netns("crawlerd-bench") as ns:
            sim = subprocess.Popen(in_netns(ns, [crawlerd, "sim", "--config", str(sim_cfg)]),
                                   stderr=subprocess.DEVNULL)
            try:
                run = subprocess.run(in_netns(ns, [crawlerd, "run", "--config", str(daemon_cfg),
                                                   "--duration", "60", "--json", str(stats)]),
                                     stderr=subprocess.PIPE, text=True, timeout=180)
            finally:
                sim.send_signal(signal.SIGTERM)
                sim.wait(timeout=30)
    except NetnsUnavailable as exc:
        return {"cross_process": f"not measured: {exc}"}
    if run.returncode != 0:
        tail = run.stderr.strip().splitlines()[-3:]
        return {"cross_process": f"crawlerd run exited {run.returncode}: {' | '.join(tail)}"}
    s = json.loads(stats.read_text())
    return loop_figures(load_config(daemon_cfg), s, "cross_process_")


def reload_under_load() -> dict[str, object]:
    """Live reloads every 20 ms in 1.5 s blocks between 0.5 s quiet ones, 36 s of the demo
    (tests/reload_load.py): how often the reloading blocks stall (miss one or more
    deadlines) against the quiet blocks of the same run. The quiet blocks' stalls are few
    (a handful in 9,000 cycles, often none), so the ratio's noise is the count's: its 95 %
    interval is given beside it; the lateness p99 of the two rests on every cycle."""
    figures = run_reloads(duration_s=36.0, every_s=0.020, block_s=1.5, quiet_s=0.5)
    loud, quiet = figures["stall_rate_reloading_blocks"], figures["stall_rate_quiet_blocks"]
    late_loud = figures["lateness_p99_us_reloading_blocks"]
    late_quiet = figures["lateness_p99_us_quiet_blocks"]
    stalls = (round(loud * figures["cycles_reloading_blocks"]),
              round(quiet * figures["cycles_quiet_blocks"]))
    return {"reload_stall_rate_reloading": loud, "reload_stall_rate_quiet": quiet,
            "reload_stall_ratio": round(loud / quiet, 3) if quiet else
            (1.0 if loud == 0 else math.inf),
            "reload_stall_ratio_ci95": rate_ratio_interval(
                *stalls, figures["cycles_reloading_blocks"], figures["cycles_quiet_blocks"]),
            "reload_stalls_reloading_blocks": stalls[0],
            "reload_stalls_quiet_blocks": stalls[1],
            "reload_lateness_p99_us_reloading": late_loud,
            "reload_lateness_p99_us_quiet": late_quiet,
            "reload_lateness_p99_ratio": round(late_loud / late_quiet, 3) if late_quiet else
            math.inf,
            "reload_apply_cpu_max_us": figures["apply_cpu_max_us"],
            "reloads_applied": figures["reloads_applied"]}


def rate_ratio_interval(k1: int, k2: int, n1: int, n2: int) -> list[float]:
    """95 % interval of the ratio of two Poisson rates, k1 in n1 over k2 in n2: given
    k1 + k2 events, k1 is binomial with p = ρ n1 / (ρ n1 + n2); Clopper–Pearson on p,
    mapped to ρ. [0, inf] when there is no event at all."""
    from scipy.stats import beta

    k = k1 + k2
    lo = beta.ppf(0.025, k1, k2 + 1) if k1 > 0 else 0.0
    hi = beta.ppf(0.975, k1 + 1, k2) if k2 > 0 else 1.0

    def ratio(p: float) -> float:
        return math.inf if p >= 1.0 else p / (1.0 - p) * n2 / n1

    return [0.0, math.inf] if k == 0 else [round(float(ratio(lo)), 3),
                                            round(float(ratio(hi)), 3)]


def gcs_attached() -> dict[str, object]:
    """The loop with a GCS attached against without, side by side (tests/bench_gcs.py)."""
    from tests.bench_gcs import compare
    return compare(20.0)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m tests.bench", description=__doc__.split("\n\n")[0],
        epilog="It takes about 8 minutes on 2 cores: the simulator's speed, path planning, "
               "the estimator's step, telemetry, the in-process and cross-process loops each "
               "beside the machine's floor (the Ticker alone), sweep scaling, the reload's "
               "stall ratio and the GCS's cost, each beside its baseline.")
    parser.add_argument("--out", type=Path, default=ROOT / "bench-results.json",
                        help="where the figures go as JSON (default: %(default)s)")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    started = time.perf_counter()
    results: dict[str, object] = {"python": platform.python_version(),
                                  "machine": platform.machine()}
    results.update(sim_realtime_factor())
    results.update(path_plan_200_ms())
    results["estimator_step_p99_us"] = estimator_step_cost()["estimator_step_p99_us"]
    results.update(telemetry_cost())
    # the in-process vehicle's CPU per simulated ms, the old path (its baseline) beside the new
    results.update(sim_vehicle_cost())
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        config_path = sixty_second_config(folder)
        results.update(loop_in_process(config_path, folder))
        results.update(loop_vehicle_process(config_path, folder))
        results.update(loop_cross_process(config_path, folder))
        results.update(sweep_scaling(folder))
    results.update(lockstep_estimated())
    results.update(tracking_ratios(results))
    results.update(reload_under_load())
    results.update(gcs_attached())
    results["bench_wall_s"] = round(time.perf_counter() - started, 1)
    path = args.out
    path.write_text(json.dumps(results, indent=2) + "\n")
    for key, value in results.items():
        print(f"{key:36s} {value}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
