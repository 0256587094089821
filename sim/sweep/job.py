"""`crawlerd sweep` from end to end: plan the spec's runs, run what is not stored yet, write
the table, the summary and its plot, and the commands that redo each configuration's worst
run alone."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from sim.sweep import expand, summary
from sim.sweep.keys import code_version
from sim.sweep.runner import Keyed, SweepStats, run_tasks, unique
from sim.sweep.spec import LoadedSpec
from sim.sweep.store import ResultStore


@dataclass
class SweepOutcome:
    table: pd.DataFrame
    summary: pd.DataFrame
    stats: SweepStats
    reproduce: dict[str, str]   # configuration → the evaluate command of its worst run


def plan(loaded: LoadedSpec) -> Keyed:
    """Every run of the spec with its key (spec errors raise ConfigError here)."""
    base = expand.base_config(loaded)
    tasks = expand.tasks(loaded, expand.configurations(loaded, base),
                         expand.environments(loaded))
    code = code_version()
    return [(t.key(code), t) for t in tasks]


def sweep(loaded: LoadedSpec, out: Path, client=None, show_progress: bool = True,
          on_stored=None) -> SweepOutcome:
    keyed = plan(loaded)
    store = ResultStore(out)
    stats = run_tasks(keyed, store, code_version(), client, show_progress, on_stored)
    return report(loaded, keyed, store, stats)


def report(loaded: LoadedSpec, keyed: Keyed, store: ResultStore,
           stats: SweepStats) -> SweepOutcome:
    table = store.table(unique(keyed), loaded.spec.metrics)
    store.write_table(table)
    summ = summary.summarise(table) if len(table) else pd.DataFrame()
    repro: dict[str, str] = {}
    if len(summ):
        summ.to_csv(store.folder / "summary.csv", index=False)
        summary.plot(table, store.folder / "summary.png")
        repro = {label: summary.reproduce(store, key, store.folder / "reproduce" / key)
                 for label, key in summary.worst_runs(table).items()}
    return SweepOutcome(table, summ, stats, repro)
