"""Soak (make soak): the demo at 1 kHz for a long run, faults injected at random times.

One daemon + simulated vehicle (tests/fault_suite.py's Rig) follows laps of a circle for the
whole run; an injector picks a random recoverable fault from the fault suite at random times
(seeded) and waits for its recovery. Every interval a sampler records the process's RSS
(/proc/self/status VmRSS; the harness trims its own truth record to the last 20 s first) and
the share of the interval's deadlines that were missed, less those an injected loop overrun
missed on purpose. The sampler takes no heap census while the loop runs (gc.collect() and
gc.get_objects() held the GIL for tens of ms each interval: the loop missed deadlines of the
harness's making); the gc's object count is taken before and after the run.

Report (JSON, stdout and --out): memory growth from the end of the first interval (warm-up:
caches, histograms, the first GNSS anchor) to the end, the miss ratio per interval and its
trend (least-squares slope per interval, and second half vs. first half), and the faults
handled (detected, recovered).

    python -m tests.soak --minutes 30 [--interval-s 60] [--out out/soak/soak.json]
"""

from __future__ import annotations

import argparse
import bisect
import gc
import json
import logging
import math
import random
import sys
import threading
import time
from pathlib import Path

import numpy as np

from tests.fault_suite import Rig, cases, circle_laps, run_case, suite_config

log = logging.getLogger("crawlerd.soak")
TRUTH_KEPT_S = 20.0  # truth the harness keeps for measuring a fault (longer than a case)
SOAK_FAULTS = ("drive_tpdo_stop", "drive_feedback_frozen", "drive_fault_emcy",
               "drive_left_enabled", "can_send_failing", "can_error_frames", "gnss_lost",
               "imu_lost", "imu_frozen", "loop_overrun")


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return math.nan


def trend(values: list[float]) -> float:
    """Least-squares slope per interval (0 for fewer than two points)."""
    if len(values) < 2:
        return 0.0
    x = np.arange(len(values), dtype=float)
    return float(np.polyfit(x, np.asarray(values), 1)[0])


def soak(minutes: float, interval_s: float, seed: int = 5) -> dict:
    duration = minutes * 60.0
    config = suite_config()
    rig = Rig(config, circle_laps(duration + 30.0))
    pool = [c for c in cases(config)[0] if c.name in SOAK_FAULTS]
    rng = random.Random(seed)
    samples: list[dict] = []
    faults: list[dict] = []
    done = threading.Event()

    injected = [0]  # deadlines missed on purpose by finished loop_overrun cases
    overrun_from: list[int | None] = [None]  # stats.deadline_misses when one started
    books = threading.Lock()  # the two above change together

    def own_misses() -> int:
        """Deadline misses so far, less those of injected overruns (one may be running)."""
        with books:
            misses = rig.daemon.stats.deadline_misses
            running = overrun_from[0]
            return misses - injected[0] - (misses - running if running is not None else 0)

    def sample() -> None:
        stats = rig.daemon.stats
        last_cycles, last_misses = stats.cycles, own_misses()
        while not done.wait(interval_s):
            # The harness's truth record is not the daemon's memory: keep its last seconds.
            truth = rig.recorder.samples
            old = bisect.bisect_left(truth, time.monotonic() - TRUTH_KEPT_S,
                                     key=lambda sample: sample.t_s)
            del truth[:old]
            cycles, misses = stats.cycles, own_misses()
            due = (cycles - last_cycles) + (misses - last_misses)
            samples.append({"t_s": round(time.monotonic() - start, 1), "rss_mb": round(rss_mb(), 2),
                            "miss_ratio": round((misses - last_misses) / max(due, 1), 5),
                            "cycles": cycles - last_cycles})
            last_cycles, last_misses = cycles, misses
            log.info("soak sample %s", samples[-1])

    def inject() -> None:
        try:
            while time.monotonic() - start < duration - 10.0:
                if done.wait(rng.uniform(2.0, 12.0)):
                    return
                if time.monotonic() - start >= duration - 10.0:
                    return
                case = rng.choice(pool)
                overrun = case.name == "loop_overrun"
                if overrun:
                    with books:
                        overrun_from[0] = rig.daemon.stats.deadline_misses
                faults.append(run_case(rig, case))
                if overrun:
                    with books:
                        injected[0] += rig.daemon.stats.deadline_misses - overrun_from[0]
                        overrun_from[0] = None
                log.info("soak fault %s", faults[-1])
        finally:
            rest = duration - (time.monotonic() - start)
            if rest > 0:
                done.wait(rest)
            done.set()
            rig.daemon.stop_requested.set()

    try:
        rig.daemon.bring_up()
        rig.daemon.wait_for_sensors()
        gc.collect()
        objects_before = len(gc.get_objects())
        start = time.monotonic()
        threads = [threading.Thread(target=f, daemon=True) for f in (sample, inject)]
        for t in threads:
            t.start()
        rig.daemon.run(rig.on_cycle)
        done.set()
        for t in threads:
            t.join()
        gc.collect()
        objects_growth = len(gc.get_objects()) - objects_before
    finally:
        rig.close()
    return {**report(samples, faults, rig.daemon.summary(), minutes),
            "gc_objects_growth": objects_growth, "deadline_misses_injected": injected[0]}


def report(samples: list[dict], faults: list[dict], summary: dict, minutes: float) -> dict:
    ratios = [s["miss_ratio"] for s in samples]
    half = len(ratios) // 2
    base = samples[0] if samples else None
    handled = [f for f in faults if "error" not in f]
    return {
        "minutes": minutes,
        "intervals": len(samples),
        "rss_first_mb": None if base is None else base["rss_mb"],
        "rss_last_mb": samples[-1]["rss_mb"] if samples else None,
        "rss_growth_mb": round(samples[-1]["rss_mb"] - base["rss_mb"], 2) if base else None,
        "miss_ratio_per_interval": ratios,
        "miss_ratio_slope_per_interval": trend(ratios),
        "miss_ratio_first_half": float(np.mean(ratios[:half])) if half else None,
        "miss_ratio_second_half": float(np.mean(ratios[half:])) if half else None,
        "faults_injected": len(faults),
        "faults_detected": sum(1 for f in handled if f["detected_after_ms"] is not None),
        "faults_recovered": sum(1 for f in handled if f["recovered"] is True),
        "faults_not_started": len(faults) - len(handled),
        "setpoint_violations": sum(f.get("setpoint_violations", 0) for f in handled),
        "by_fault": sorted({f["fault"] for f in faults}),
        "cycles": summary["cycles"],
        "deadline_misses": summary["deadline_misses"],
        "samples": samples,
        "faults": faults,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--interval-s", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path("out/soak/soak.json"))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(relativeCreated)8.0f %(name)s %(message)s")
    sys.setswitchinterval(0.0005)
    result = soak(args.minutes, args.interval_s, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    brief = {k: v for k, v in result.items() if k not in ("samples", "faults")}
    print(json.dumps(brief, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
