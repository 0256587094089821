"""Running a sweep's tasks: on a Dask cluster (a local one by default, one worker process per
core with one thread each: the simulator is CPU-bound Python), or serially in this process.

Each run is one Dask task keyed by its run key; the client stores each result as it arrives.
A worker that dies has its task rescheduled by Dask; a task that kills workers too often is
reported as lost and left unstored, so the next run of the same spec does it again.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from tqdm import tqdm

from sim.sweep.execute import OK, execute
from sim.sweep.keys import RunTask
from sim.sweep.store import ResultStore

Keyed = list[tuple[str, RunTask]]


@dataclass
class SweepStats:
    total: int = 0
    skipped: int = 0      # done before (stored under the same key)
    ran: int = 0          # stored by this sweep
    failed: int = 0       # ran, with a status other than ok (a row with its reason)
    lost: int = 0         # the cluster could not run it (workers killed): not stored
    wall_s: float = 0.0
    run_s: float = 0.0    # the runs' own time, summed

    def line(self) -> str:
        return (f"{self.total} runs: {self.skipped} done before, {self.ran} ran "
                f"({self.failed} not ok), {self.lost} lost, {self.wall_s:.1f} s")


def unique(keyed: Keyed) -> Keyed:
    """One task per key: the same run listed twice is run and counted once."""
    seen: dict[str, RunTask] = {}
    for key, task in keyed:
        seen.setdefault(key, task)
    return list(seen.items())


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                dashboard_address: str = ":8787") -> Iterator:
    """A client of the given scheduler, or of a LocalCluster with `workers` processes (one
    per core by default), one thread each."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    with LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                      processes=True, dashboard_address=dashboard_address,
                      silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        yield client


def dashboard(client) -> str | None:
    """The dashboard's address when the scheduler serves one (it needs bokeh)."""
    return client.dashboard_link if "dashboard" in client.scheduler_info().get(
        "services", {}) else None


def run_tasks(keyed: Keyed, store: ResultStore, code: str, client=None,
              show_progress: bool = True,
              on_stored: Callable[[str, dict], None] | None = None) -> SweepStats:
    """Run every task whose key has no stored result; store each result as it comes."""
    keyed = unique(keyed)
    todo = [(k, t) for k, t in keyed if not store.has(k)]
    stats = SweepStats(total=len(keyed), skipped=len(keyed) - len(todo))
    started = time.perf_counter()
    with tqdm(total=len(todo), unit="run", disable=not show_progress, smoothing=0.1) as bar:
        def stored(key: str, task: RunTask, record: dict) -> None:
            store.put(key, code, task, record)
            stats.ran += 1
            stats.failed += record["status"] != OK
            stats.run_s += record["wall_s"]
            bar.update(1)
            if on_stored:
                on_stored(key, record)

        if client is None:
            for key, task in todo:
                bar.set_postfix(running=1, failed=stats.failed)
                stored(key, task, execute(task.inputs(), code))
        else:
            _on_cluster(todo, code, client, stored, bar, stats)
    stats.wall_s = time.perf_counter() - started
    return stats


def _on_cluster(todo: Keyed, code: str, client, stored, bar, stats: SweepStats) -> None:
    from dask.distributed import as_completed

    tasks = dict(todo)
    futures = [client.submit(execute, task.inputs(), code, key=f"crawlerd-run-{key}",
                             retries=1) for key, task in todo]
    threads = sum(client.nthreads().values())
    bar.set_postfix(running=min(len(todo), threads), failed=0, lost=0)
    for future, result in as_completed(futures, with_results=True, raise_errors=False):
        key = future.key.removeprefix("crawlerd-run-")
        if future.status == "error":  # result: (type, exception, traceback)
            stats.lost += 1
            bar.write(f"lost {key}: {result[0].__name__}: {result[1]}", file=sys.stderr)
        else:
            stored(key, tasks[key], result)
        future.release()
        remaining = len(todo) - stats.ran - stats.lost
        bar.set_postfix(running=min(remaining, threads), failed=stats.failed, lost=stats.lost)
