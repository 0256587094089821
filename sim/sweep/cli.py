"""`crawlerd sweep` and `crawlerd tune`, registered through the `crawlerd.commands` entry
point group (pyproject.toml) like the simulator's other commands (sim/commands/cli.py)."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

Subparsers = argparse._SubParsersAction  # what add_subparsers() returns


@contextlib.contextmanager
def _client(args: argparse.Namespace):
    """None (serial, in this process), or a Dask client: of --scheduler, else of a local
    cluster of --workers processes; prints the dashboard's address when it is served."""
    if args.serial:
        yield None
        return
    from sim.sweep.runner import dashboard, dask_client

    with dask_client(args.scheduler, args.workers) as client:
        workers = len(client.scheduler_info()["workers"])
        link = dashboard(client)
        print(f"dask: {workers} worker(s) at {client.scheduler.address}"
              + (f", dashboard {link}" if link else ""), flush=True)
        yield client


def _sweep(args: argparse.Namespace) -> int:
    from sim.sweep import job, summary
    from sim.sweep.spec import load_spec

    loaded = load_spec(args.spec)
    if args.reproduce:
        return _reproduce(args.out, args.reproduce)
    job.plan(loaded)  # spec errors before a cluster starts
    with _client(args) as client:
        try:
            outcome = job.sweep(loaded, args.out, client, show_progress=not args.quiet)
        except KeyboardInterrupt:
            print(f"interrupted: every result received is in {args.out / 'runs'}; "
                  "run the same command again to complete the sweep")
            return 1
    print(outcome.stats.line())
    if len(outcome.summary):
        print(summary.text(outcome.summary))
    print(f"wrote {args.out / 'results.parquet'}, summary.csv and summary.png in {args.out}")
    for label, command in outcome.reproduce.items():
        print(f"worst run of {label}:\n  {command}")
    return 0 if outcome.stats.lost == 0 else 1


def _reproduce(out: Path, key: str) -> int:
    from sim.sweep import summary
    from sim.sweep.store import ResultStore

    store = ResultStore(out)
    if not store.has(key):
        print(f"crawlerd sweep: no run {key} in {store.runs}", file=sys.stderr)
        return 1
    print(summary.reproduce(store, key, out / "reproduce" / key))
    return 0


def _tune(args: argparse.Namespace) -> int:
    from sim.sweep.spec import load_spec
    from sim.sweep.tuner import tune

    loaded = load_spec(args.spec)
    with _client(args) as client:
        outcome = tune(loaded, args.out, client, show_progress=not args.quiet)
    print(outcome.held_out.to_string(index=False))
    print("tuned:\n" + outcome.files[0].read_text())
    print(f"wrote {', '.join(p.name for p in outcome.files)} in {args.out}")
    return 0


def _cluster_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", type=Path, metavar="SPEC.yaml", help="the sweep spec")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="output folder; results already in it are not run again")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="a running Dask scheduler (tcp://host:8786); default: a local "
                             "cluster")
    parser.add_argument("--workers", type=int, metavar="N",
                        help="local cluster: worker processes (default: one per core)")
    parser.add_argument("--serial", action="store_true",
                        help="no cluster: every run in this process, one after the other")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def register_sweep(sub: Subparsers) -> None:
    sweep = sub.add_parser(
        "sweep", help="run configurations over soils x paths x sensor draws, on Dask",
        description="Run every configuration of the spec (controllers x grid x random draws) "
                    "in every environment (scenarios x soils x vehicles x sensors x seeds), "
                    "each run a Dask task; write DIR/results.parquet (every input and metric "
                    "as columns), DIR/summary.csv and DIR/summary.png (median, p90 and worst "
                    "per configuration) and the crawlerd evaluate command that redoes each "
                    "configuration's worst run. Runs stored in DIR are not run again.")
    _cluster_options(sweep)
    sweep.add_argument("--reproduce", metavar="KEY",
                       help="run nothing: write the files for the stored run KEY (the "
                            "table's key column) and print the crawlerd evaluate command "
                            "that redoes it")
    sweep.set_defaults(func=_sweep)


def register_tune(sub: Subparsers) -> None:
    tune = sub.add_parser(
        "tune", help="search the gains for the best robust objective, on Dask",
        description="Search the spec's tune.search keys (gains, filter settings) with "
                    "optuna's TPE sampler for the lowest tune.objective (default: p90 of the "
                    "RMS position error) over the spec's runs, trials in parallel as Dask "
                    "tasks; report the tuned and the config's gains on held-out paths and "
                    "soils. Writes DIR/tuned.yaml (config snippet), trials.csv, held_out.csv, "
                    "convergence.png and report.md.")
    _cluster_options(tune)
    tune.set_defaults(func=_tune)
