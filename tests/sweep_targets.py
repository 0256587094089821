"""Issue 17's 200-run target: config/sweeps/paths_soils_seeds.yaml (the shipped 5 scenarios x
4 soils x 10 sensor seeds, estimated state) as one `crawlerd sweep` on a local cluster, its
wall time against its runs' own time per worker, and its table against the same runs done
one by one by `crawlerd evaluate` (the function behind it, on the files the sweep writes to
redo a run).

    python -m tests.sweep_targets --out out/sweep-targets [--workers 2] [--check 200]

Minutes on an idle 2-core machine (the sweep, then as many serial runs as --check says).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from sim.commands.evaluate import evaluate
from sim.scenario.files import load_scenario
from sim.sweep import job, summary
from sim.sweep.execute import flatten
from sim.sweep.runner import dask_client
from sim.sweep.spec import load_spec
from sim.sweep.store import ResultStore

SPEC = config_dir() / "sweeps" / "paths_soils_seeds.yaml"
COMPARED = ("rms_position_error_m", "max_position_error_m", "rms_heading_error_rad",
            "final_position_error_m", "rms_estimate_position_error_m")


def serial_difference(store: ResultStore, keys: list[str], folder: Path) -> float:
    """The largest |sweep − evaluate| over the compared metrics of these runs."""
    worst = 0.0
    for key in keys:
        summary.reproduce(store, key, folder / key)
        inputs = store.get(key)["inputs"]
        (result,) = evaluate([load_scenario(folder / key / "scenario.yaml")],
                             [inputs["controller"]], load_config(folder / key / "config.yaml"),
                             folder / key / "evaluate", show_progress=False,
                             state=inputs["state"], estimator=inputs["estimator"])
        redone, stored = flatten(result.metrics()), store.get(key)["metrics"]
        worst = max([worst, *(abs(redone[m] - stored[m]) for m in COMPARED)])
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--check", type=int, default=200, help="runs redone serially")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    loaded = load_spec(SPEC)
    with dask_client(workers=args.workers, dashboard_address=":0") as client:
        client.wait_for_workers(args.workers)
        started = time.perf_counter()
        outcome = job.sweep(loaded, args.out / "sweep", client)
        wall = time.perf_counter() - started
    stats = outcome.stats
    keys = list(outcome.table["key"])[: args.check]
    figures = {"runs": stats.total, "ran": stats.ran, "not_ok": stats.failed,
               "sweep_wall_s": round(wall, 1), "runs_s_summed": round(stats.run_s, 1),
               "ideal_wall_s": round(stats.run_s / args.workers, 1),
               "overhead_pct": round(100 * (1 - stats.run_s / (args.workers * wall)), 2)}
    diff = serial_difference(ResultStore(args.out / "sweep"), keys, args.out / "serial")
    figures |= {"serial_checked": len(keys), "max_abs_difference": diff,
                "matches_1e-12": bool(math.isfinite(diff) and diff <= 1e-12)}
    (args.out / "targets.json").write_text(json.dumps(figures, indent=2) + "\n")
    for k, v in figures.items():
        print(f"{k:24s} {v}")


if __name__ == "__main__":
    main()
