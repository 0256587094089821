"""Live reloads under load: a real-time demo run (daemon + simulated vehicle in one process)
while the config file flips between two gain sets and SIGHUP comes every `every_s`.

Each reload goes the whole way: SIGHUP → reload thread → checker process → plan → the loop
applies it between two cycles → the log lines. The run alternates `block_s` with reloads
and `quiet_s` without: deadline misses and lateness per cycle in the reloading blocks are
compared with the quiet ones of the same run, so the machine's other load (on a shared
machine it misses deadlines too) falls on both alike. Also compared: the cycles "near a
reload", starting while this process works on one (from 1 ms before its plan was ready to
2 ms after its last log line; the parse before runs in the checker process, at low
priority), with the others; a stalled loop stretches that window, so it leans towards the
machine's stalls.

    python -m tests.reload_load [--duration 36] [--every 0.020] [--block 1.5] [--quiet 0.5]
                                [--without]

prints the figures as JSON (`--without`: the same run with no reload, for comparison).
"""

from __future__ import annotations

import argparse
import bisect
import json
import logging
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.reload.sighup import Reloader
from daemon.service.daemon import Daemon
from sim.commands.demo import demo_config, start_vehicle
from sim.scenario.files import load_scenario

SCENARIO = config_dir() / "scenarios" / "s_curve.yaml"
AFTER_S = 0.002  # cycles starting this soon after a reload's last line count as near it
BEFORE_S = 0.001  # ... and this soon before the checker's answer was planned


def _scenario(folder: Path, duration_s: float) -> Path:
    """The shipped S-curve, slowed down in time to last `duration_s` plus a margin."""
    data = yaml.safe_load(SCENARIO.read_text())
    points = data["trajectory"]["waypoints"]
    scale = max(1.0, (duration_s + 2.0) / points[-1][0])
    data["trajectory"]["waypoints"] = [[t * scale, x, y] for t, x, y in points]
    path = folder / "long_s_curve.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _configs(folder: Path, scenario: Path) -> tuple[Path, Path, Path]:
    """Two files that differ in the gains only, and the path the daemon reads (a symlink
    that is flipped atomically between them)."""
    text = (config_dir() / "default.yaml").read_text().replace(
        "scenario: scenarios/s_curve.yaml", f"scenario: {scenario}").replace(
        # a busy machine must not quick-stop the drives mid-run: that ends the run
        "consumer_timeout_s: 0.3 ", "consumer_timeout_s: 2.0 ")
    # nor stop the run on the in-process simulator's TPDO1 gaps: with two busy processes
    # beside it, one of 18-19 ms now and then ended it (drive_feedback_lost, 18 ms default)
    assert "\nsafety:" not in text
    text += "safety:\n  feedback_timeout_s: 0.1\n"
    a, b = folder / "a.yaml", folder / "b.yaml"
    a.write_text(text)
    b.write_text(text.replace("kx: 1.0 ", "kx: 1.5 ").replace("ky: 1.0\n", "ky: 1.4\n")
                 .replace("ktheta: 0.81", "ktheta: 1.2"))
    path = folder / "crawlerd.yaml"
    path.symlink_to(a)
    return a, b, path


FLIPPER = """
import os, signal, sys, time
path, a, b = sys.argv[1:4]
t0, duration, every, block, quiet = map(float, sys.argv[4:9])
parent = int(sys.argv[9])
k = 0
while (now := time.monotonic()) < t0 + duration:
    into = (now - t0) % (block + quiet)
    if into >= block:
        time.sleep(block + quiet - into)
        continue
    tmp = path + ".next"
    if os.path.lexists(tmp):
        os.unlink(tmp)
    os.symlink(b if k % 2 == 0 else a, tmp)
    os.replace(tmp, path)
    os.kill(parent, signal.SIGHUP)
    k += 1
    time.sleep(every)
"""


def _flipper(path: Path, a: Path, b: Path, t0: float, duration_s: float, every_s: float,
             block_s: float, quiet_s: float) -> subprocess.Popen:
    """Another process flips the file and sends SIGHUP every `every_s` in the reloading
    blocks, as an operator's `systemctl reload` would: no thread of the harness shares the
    daemon's interpreter. A SIGHUP during a reload merges into the next one."""
    args = [str(path), str(b), str(a), *(str(v) for v in (t0, duration_s, every_s, block_s,
                                                         quiet_s)), str(os.getpid())]
    return subprocess.Popen([sys.executable, "-c", FLIPPER, *args])


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return 0.0
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def _rates(group: list[tuple[float, int]], name: str) -> dict[str, float | int]:
    """Deadlines missed per cycle, and cycles that came after a miss (one per stall, however
    long: one stall of the machine of 0.1 s is 100 misses, and decides a count of misses)."""
    return {f"cycles_{name}": len(group),
            f"deadline_misses_{name}": sum(m for _, m in group),
            f"miss_rate_{name}": round(sum(m for _, m in group) / max(1, len(group)), 4),
            f"stall_rate_{name}": round(sum(m > 0 for _, m in group) / max(1, len(group)), 5),
            f"lateness_p99_us_{name}": round(_percentile([v for v, _ in group], 0.99), 1),
            f"lateness_max_us_{name}": round(max((v for v, _ in group), default=0.0), 1)}


def reloading_at(t_s: float, t0: float, block_s: float, quiet_s: float) -> bool:
    """From t0 on: `block_s` with reloads, then `quiet_s` without, and so on."""
    return (t_s - t0) % (block_s + quiet_s) < block_s


def by_block(cycles: list[tuple[float, float, int]], t0: float, block_s: float,
             quiet_s: float) -> dict[str, float | int]:
    """The cycles of the reloading blocks vs. the quiet ones."""
    loud: list[tuple[float, int]] = []
    quiet: list[tuple[float, int]] = []
    for start_s, late_s, missed in cycles:
        if start_s >= t0:
            group = loud if reloading_at(start_s, t0, block_s, quiet_s) else quiet
            group.append((abs(late_s) * 1e6, missed))
    return {**_rates(loud, "reloading_blocks"), **_rates(quiet, "quiet_blocks")}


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
        **_rates(near, "near_reload"), **_rates(away, "elsewhere"),
        "reload_latency_ms_p50": round(_percentile(latency, 0.5), 2),
        "reload_latency_ms_p99": round(_percentile(latency, 0.99), 2),
        "reload_latency_ms_max": round(max(latency, default=0.0), 2)}
    return out


def run(duration_s: float = 36.0, every_s: float = 0.020, block_s: float = 1.5,
        quiet_s: float = 0.5, reloads: bool = True) -> dict:
    """One real-time run; the figures (see the module's docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        return _run(Path(tmp), duration_s, every_s, block_s, quiet_s, reloads)


def _run(folder: Path, duration_s: float, every_s: float, block_s: float, quiet_s: float,
         reloads: bool) -> dict:
    scenario_path = _scenario(folder, duration_s)
    a, b, path = _configs(folder, scenario_path)
    started = load_config(path)
    config = demo_config(started)
    scenario = load_scenario(scenario_path)
    sys.setswitchinterval(0.0005)  # as crawlerd demo: two busy threads share the GIL
    daemon = Daemon(config, scenario.trajectory)
    vehicle = start_vehicle(config, scenario, daemon.sensors.local_address[1])
    reloader = Reloader(path, started, daemon.tuning)
    logger = logging.getLogger("crawlerd")
    journal = logging.FileHandler(folder / "journal.log")
    logger.addHandler(journal)
    level = logger.level
    logger.setLevel(logging.INFO)  # the reload lines are written, as in the field
    cycles: list[tuple[float, float, int]] = []
    record_cycle = daemon.stats.record_cycle

    def record(late_s: float, compute_s: float, missed: int) -> None:
        record_cycle(late_s, compute_s, missed)
        cycles.append((time.monotonic() - compute_s, late_s, missed))

    daemon.stats.record_cycle = record  # type: ignore[method-assign]
    windows: list[tuple[float, float]] = []
    latencies: list[tuple[float, float]] = []

    sent: list[float] = []
    plain_reload = reloader.reload

    def reload_and_note() -> object:
        """The reload thread's reload, noting its window (answer → last log line)."""
        accepted = reloader.accepted
        outcome = plain_reload()
        if reloader.accepted > accepted and reloader.last_times is not None:
            answered, applied, logged = reloader.last_times
            windows.append((answered, logged))
            i = bisect.bisect_right(sent, answered)
            if i:
                latencies.append((sent[i - 1], applied))
        return outcome

    reloader.reload = reload_and_note  # type: ignore[method-assign]

    def on_sighup(_n: int, _f: object) -> None:
        sent.append(time.monotonic())
        reloader.request()

    old_hup = signal.signal(signal.SIGHUP, on_sighup)
    try:
        reloader.start()
        reloader.checker.plan(path)  # the checker process is up (its imports take seconds)
        daemon.bring_up()
        daemon.wait_for_sensors()
        timer = threading.Timer(duration_s, daemon.stop_requested.set)
        timer.start()
        t0 = time.monotonic()
        flipper = _flipper(path, a, b, t0, duration_s, every_s, block_s, quiet_s) \
            if reloads else None
        daemon.run()
        timer.cancel()
        if flipper is not None:
            flipper.wait(timeout=10)
    finally:
        signal.signal(signal.SIGHUP, old_hup)
        logger.removeHandler(journal)
        logger.setLevel(level)
        journal.close()
        reloader.close()
        vehicle.close_with(daemon)
    lines = (folder / "journal.log").read_text().splitlines()
    return {"duration_s": duration_s, "reload_every_s": every_s, "block_s": block_s,
            "quiet_s": quiet_s,
            "reloads_applied": reloader.accepted, "reloads_refused": reloader.refused,
            "reload_log_lines": sum(line.startswith("reload: controller.gains") for line in lines),
            **by_block(cycles, t0, block_s, quiet_s), **analyse(cycles, windows, latencies),
            "apply_cpu_max_us": round(daemon.tuning.apply_cpu_max_us, 1),
            "failure": daemon.failure}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=36.0)
    parser.add_argument("--every", type=float, default=0.020)
    parser.add_argument("--block", type=float, default=1.5, help="s with reloads, then")
    parser.add_argument("--quiet", type=float, default=0.5, help="s without")
    parser.add_argument("--without", action="store_true", help="no reloads (comparison)")
    args = parser.parse_args()
    figures = run(args.duration, args.every, args.block, args.quiet, not args.without)
    print(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
