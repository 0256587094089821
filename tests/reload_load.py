"""Live reloads under load: a real-time demo run (daemon + simulated vehicle in one process)
while the config file flips between two gain sets and SIGHUP comes every `every_s`.

Each reload goes the whole way: SIGHUP → reload thread → checker process → plan → the loop
applies it between two cycles → the log lines. A cycle is "near a reload" when it starts
while this process works on that reload (from 1 ms before its plan was ready to the last
log line) or within 2 ms after; the child's parse before that runs in another process, at low
priority. Deadline misses and lateness near reloads are compared with those elsewhere.

    python -m tests.reload_load [--duration 30] [--every 0.025] [--without]

prints the figures as JSON (`--without`: the same run with no reload, for comparison).
"""

from __future__ import annotations

import argparse
import bisect
import json
import logging
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

from daemon.config import load_config
from daemon.demo import demo_config, start_vehicle
from daemon.paths import config_dir
from daemon.reloader import Reloader
from daemon.service import Daemon
from sim.scenario import load_scenario

SCENARIO = config_dir() / "scenarios" / "s_curve.yaml"
AFTER_S = 0.002  # cycles starting this soon after a reload's last line count as near it
BEFORE_S = 0.001  # ... and this soon before the checker's answer was planned


def _configs(folder: Path) -> tuple[Path, Path, Path]:
    """Two files that differ in the gains only, and the path the daemon reads (a symlink
    that is flipped atomically between them)."""
    text = (config_dir() / "default.yaml").read_text().replace(
        "scenario: scenarios/s_curve.yaml", f"scenario: {SCENARIO}").replace(
        # a busy machine must not quick-stop the drives mid-run: that ends the run
        "consumer_timeout_s: 0.1 ", "consumer_timeout_s: 2.0 ")
    a, b = folder / "a.yaml", folder / "b.yaml"
    a.write_text(text)
    b.write_text(text.replace("kx: 1.0 ", "kx: 1.5 ").replace("ky: 1.0\n", "ky: 1.4\n")
                 .replace("ktheta: 0.81", "ktheta: 1.2"))
    path = folder / "crawlerd.yaml"
    path.symlink_to(a)
    return a, b, path


def _point_at(path: Path, target: Path) -> None:
    tmp = path.with_suffix(".next")
    tmp.unlink(missing_ok=True)
    tmp.symlink_to(target)
    os.replace(tmp, path)


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return 0.0
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def analyse(cycles: list[tuple[float, float, int]], windows: list[tuple[float, float]],
            sighup_to_applied: list[tuple[float, float]]) -> dict[str, float | int]:
    """Deadline misses and lateness of the cycles near a reload vs. the others.

    cycles: (start, lateness, deadlines missed); windows: (answered, logged) per reload.
    """
    starts = [w[0] for w in windows]
    near: list[tuple[float, int]] = []
    away: list[tuple[float, int]] = []
    for start_s, late_s, missed in cycles:
        i = bisect.bisect_right(starts, start_s) - 1
        hit = i >= 0 and start_s <= windows[i][1] + AFTER_S
        if not hit and i + 1 < len(windows):  # just before the next one's answer: its plan
            hit = start_s >= windows[i + 1][0] - BEFORE_S
        (near if hit else away).append((abs(late_s) * 1e6, missed))
    latency = [(applied - sent) * 1e3 for sent, applied in sighup_to_applied]
    out: dict[str, float | int] = {
        "cycles": len(cycles), "deadline_misses": sum(m for _, _, m in cycles),
        "cycles_near_reload": len(near),
        "miss_rate_near_reload": round(sum(m for _, m in near) / max(1, len(near)), 4),
        "miss_rate_elsewhere": round(sum(m for _, m in away) / max(1, len(away)), 4),
        "deadline_misses_near_reload": sum(m for _, m in near),
        "deadline_misses_elsewhere": sum(m for _, m in away),
        "lateness_p99_us_near_reload": round(_percentile([v for v, _ in near], 0.99), 1),
        "lateness_p99_us_elsewhere": round(_percentile([v for v, _ in away], 0.99), 1),
        "lateness_max_us_near_reload": round(max((v for v, _ in near), default=0.0), 1),
        "lateness_max_us_elsewhere": round(max((v for v, _ in away), default=0.0), 1),
        "reload_latency_ms_p50": round(_percentile(latency, 0.5), 2),
        "reload_latency_ms_p99": round(_percentile(latency, 0.99), 2),
        "reload_latency_ms_max": round(max(latency, default=0.0), 2)}
    return out


def run(duration_s: float = 30.0, every_s: float = 0.025, reloads: bool = True) -> dict:
    """One real-time run; the figures (see the module's docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        return _run(Path(tmp), duration_s, every_s, reloads)


def _run(folder: Path, duration_s: float, every_s: float, reloads: bool) -> dict:
    a, b, path = _configs(folder)
    started = load_config(path)
    config = demo_config(started)
    scenario = load_scenario(SCENARIO)
    sys.setswitchinterval(0.0005)  # as crawlerd demo: two busy threads share the GIL
    daemon = Daemon(config, scenario.trajectory)
    stop_vehicle = threading.Event()
    _, thread, closers = start_vehicle(config, scenario, daemon.sensors.local_address[1],
                                       stop_vehicle)
    reloader = Reloader(path, started, daemon.tuning)
    logger = logging.getLogger("crawlerd")
    journal = logging.FileHandler(folder / "journal.log")
    logger.addHandler(journal)
    level = logger.level
    logger.setLevel(logging.INFO)  # the reload lines are written, as in the field
    old_hup = signal.signal(signal.SIGHUP, lambda _n, _f: reloader.request())
    cycles: list[tuple[float, float, int]] = []
    record_cycle = daemon.stats.record_cycle

    def record(late_s: float, compute_s: float, missed: int) -> None:
        record_cycle(late_s, compute_s, missed)
        cycles.append((time.monotonic() - compute_s, late_s, missed))

    daemon.stats.record_cycle = record  # type: ignore[method-assign]
    windows: list[tuple[float, float]] = []
    latencies: list[tuple[float, float]] = []

    def flip() -> None:
        """SIGHUP every `every_s`, each after the previous reload completed."""
        while not daemon.stop_requested.is_set():
            _point_at(path, b if len(windows) % 2 == 0 else a)
            sent = time.monotonic()
            os.kill(os.getpid(), signal.SIGHUP)
            if not reloader.wait_completed(len(windows) + 1, 5.0) or reloader.last_times is None:
                return
            answered, applied, logged = reloader.last_times
            windows.append((answered, logged))
            latencies.append((sent, applied))
            time.sleep(max(0.0, sent + every_s - time.monotonic()))

    try:
        reloader.start()
        reloader.checker.load(path)  # the checker process is up (its imports take seconds)
        daemon.bring_up()
        daemon.wait_for_sensors()
        timer = threading.Timer(duration_s, daemon.stop_requested.set)
        timer.start()
        flipper = threading.Thread(target=flip, name="reload-flipper", daemon=True)
        if reloads:
            flipper.start()
        daemon.run()
        timer.cancel()
        if reloads:
            flipper.join()
    finally:
        signal.signal(signal.SIGHUP, old_hup)
        logger.removeHandler(journal)
        logger.setLevel(level)
        journal.close()
        reloader.close()
        stop_vehicle.set()
        thread.join()
        daemon.close()
        for close in closers:
            close()
    lines = (folder / "journal.log").read_text().splitlines()
    return {"duration_s": duration_s, "reload_every_s": every_s,
            "reloads_applied": reloader.accepted, "reloads_refused": reloader.refused,
            "reload_log_lines": sum(line.startswith("reload: controller.gains") for line in lines),
            **analyse(cycles, windows, latencies), "failure": daemon.failure}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--every", type=float, default=0.025)
    parser.add_argument("--without", action="store_true", help="no reloads (comparison)")
    args = parser.parse_args()
    print(json.dumps(run(args.duration, args.every, not args.without), indent=2))


if __name__ == "__main__":
    main()
