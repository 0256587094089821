"""One run of a sweep, where it executes (a Dask worker, or the sweep's own process).

It raises only when the worker's code is not the sweep's (its result would be stored under
a key it does not belong to). A scenario or config the simulator refuses, a simulation that
diverges (a non-finite error) and any exception are results with a status and a reason, so
one bad corner of a sweep never ends it.
"""

from __future__ import annotations

import math
import os
import socket
import time
import traceback

from daemon.config.schema import CrawlerdConfig
from daemon.config.yamlconf import ConfigError, validate
from sim.lockstep.run import run
from sim.scenario.files import ScenarioSpec, load_soils, resolve
from sim.sweep.keys import code_version

OK, REFUSED, DIVERGED, FAILED = "ok", "refused", "diverged", "failed"


def flatten(metrics: dict) -> dict[str, float | str | None]:
    """metrics.json's record as flat columns (nested dicts joined with `_`)."""
    out: dict[str, float | str | None] = {}
    for key, value in metrics.items():
        if isinstance(value, dict):
            out |= {f"{key}_{k}": v for k, v in flatten(value).items()}
        else:
            out[key] = value
    return out


def execute(inputs: dict, expected_code: str) -> dict:
    """Run one task's inputs (RunTask.inputs()) on code of version `expected_code`; return
    its record: status, reason, metrics, wall time and where it ran."""
    if code_version() != expected_code:  # raised, not a row: the run is not stored
        raise RuntimeError(f"worker runs crawlerd {code_version()}, the sweep "
                           f"{expected_code}: install the same code on every worker")
    started = time.perf_counter()
    record: dict = {"status": OK, "reason": "", "metrics": {},
                    "worker": f"{socket.gethostname()}:{os.getpid()}"}
    try:
        scenario, config = _inputs(inputs)
        result = run(scenario, inputs["controller"], config, state=inputs["state"],
                     estimator=inputs["estimator"])
        record["metrics"] = flatten(result.metrics())
        bad = [k for k, v in record["metrics"].items()
               if isinstance(v, float) and not math.isfinite(v)]
        if bad:
            record |= {"status": DIVERGED, "reason": f"not finite: {', '.join(bad)}"}
    except ConfigError as exc:
        record |= {"status": REFUSED, "reason": str(exc)}
    except Exception as exc:  # a failed run is a row: the sweep goes on
        where = traceback.extract_tb(exc.__traceback__)[-1]
        record |= {"status": FAILED, "reason": f"{type(exc).__name__}: {exc} "
                                               f"({os.path.basename(where.filename)}:"
                                               f"{where.lineno})"}
    record["wall_s"] = time.perf_counter() - started
    return record


def _inputs(inputs: dict):
    source = f"scenario {inputs['scenario'].get('name', '?')}"
    spec = validate(ScenarioSpec, inputs["scenario"], source, {})
    scenario = resolve(spec, load_soils(), source, {})
    config = validate(CrawlerdConfig, inputs["config"], "config", {})
    return scenario, config
