"""crawlerd sweep and tune (issue 17): a real Dask LocalCluster of 2 worker processes, the same
results serially, a worker killed mid-sweep, a resumed sweep, failed runs as rows, spec errors
naming file, line and key, and a run redone alone by the printed `crawlerd evaluate`.

Scenarios are cut to 0.5 or 1 s of simulated time: the runs take seconds, the cluster's
start most of the time."""

from __future__ import annotations

import json
import os
import shlex
import signal
import textwrap
import time
from pathlib import Path
from typing import get_args

import pandas as pd
import pytest

from daemon import cli
from daemon.config.yamlconf import ConfigError
from sim.sweep import job
from sim.sweep.execute import FAILED, OK, REFUSED, execute, flatten
from sim.sweep.keys import code_version
from sim.sweep.runner import dask_client, run_tasks
from sim.sweep.spec import Metric, load_spec
from sim.sweep.store import ResultStore
from sim.sweep.tuner import tune

SPEC = """\
scenarios: [scenarios/lane_change.yaml]
soils: [loose_sand]
state: estimated
seeds: 2
duration_s: 0.5
grid:
  controller.gains.kx: [1.0, 2.0]
"""
RUNS = 2 * 2
TIMING = ["wall_s", "worker", "realtime_factor"]  # how long and where: not results


def spec_file(folder: Path, text: str = SPEC) -> Path:
    path = folder / "spec.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def results(outcome: job.SweepOutcome) -> pd.DataFrame:
    return outcome.table.drop(columns=TIMING).sort_values("key").reset_index(drop=True)


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2, dashboard_address=":0") as c:
        c.wait_for_workers(2)
        yield c


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> job.SweepOutcome:
    folder = tmp_path_factory.mktemp("serial")
    return job.sweep(load_spec(spec_file(folder)), folder / "out", show_progress=False)


def test_a_sweep_on_two_worker_processes_equals_the_same_sweep_run_serially(
        client, serial, tmp_path):
    outcome = job.sweep(load_spec(spec_file(tmp_path)), tmp_path / "out", client,
                        show_progress=False)
    assert outcome.stats.ran == RUNS and outcome.stats.lost == 0
    assert (outcome.table["status"] == OK).all()
    assert outcome.table["worker"].nunique() == 2
    pd.testing.assert_frame_equal(results(outcome), results(serial), check_exact=True)
    table = pd.read_parquet(tmp_path / "out" / "results.parquet")
    assert len(table) == RUNS
    assert {"soil", "seed", "param.controller.gains.kx", "kx", "rms_position_error_m",
            "rms_estimate_position_error_m", "status", "reason"} <= set(table.columns)
    by_seed = table.pivot_table(index=["config_id", "soil"], columns="seed",
                                values="rms_estimate_position_error_m")
    assert (by_seed[0] != by_seed[1]).all()  # each seed its own noise draw
    assert len(outcome.summary) == 2
    produced = set(flatten(json.loads((tmp_path / "out" / "runs" / f"{table['key'][0]}.json")
                                      .read_text())["metrics"]))
    assert produced - {"scenario", "controller", "state", "estimator"} <= set(
        get_args(Metric))
    assert (outcome.summary["rms_position_error_m_worst"]
            >= outcome.summary["rms_position_error_m_p90"]).all()


def test_a_worker_killed_mid_sweep_leaves_a_complete_table(client, serial, tmp_path):
    killed: list[int] = []

    def kill_a_busy_worker(key: str, record: dict) -> None:
        if killed:
            return
        pids = client.run(os.getpid)
        for _ in range(100):  # a worker may be between two tasks: wait for one at work
            busy = [w for w, keys in client.processing().items() if keys and w in pids]
            if busy:
                break
            time.sleep(0.02)
        killed.append(pids[busy[0]])
        os.kill(killed[0], signal.SIGKILL)

    outcome = job.sweep(load_spec(spec_file(tmp_path)), tmp_path / "out", client,
                        show_progress=False, on_stored=kill_a_busy_worker)
    assert killed and killed[0] not in client.run(os.getpid).values()
    assert (outcome.stats.lost, outcome.stats.ran) == (0, RUNS), outcome.stats.line()
    assert len(outcome.table) == RUNS and outcome.table["key"].is_unique
    pd.testing.assert_frame_equal(results(outcome), results(serial), check_exact=True)


def test_an_interrupted_sweep_resumed_runs_only_the_missing_runs(client, serial, tmp_path):
    spec, out = load_spec(spec_file(tmp_path)), tmp_path / "out"

    def interrupt(key: str, record: dict, stored: list[str] = []) -> None:  # noqa: B006
        stored.append(key)
        if len(stored) == 2:
            raise KeyboardInterrupt  # what Ctrl-C does to `crawlerd sweep`

    with pytest.raises(KeyboardInterrupt):
        job.sweep(spec, out, client, show_progress=False, on_stored=interrupt)
    assert len(list((out / "runs").glob("*.json"))) == 2
    again = job.sweep(spec, out, client, show_progress=False)
    assert (again.stats.ran, again.stats.skipped, again.stats.lost) == (RUNS - 2, 2, 0)
    pd.testing.assert_frame_equal(results(again), results(serial), check_exact=True)
    assert job.sweep(spec, out, show_progress=False).stats.ran == 0


def test_runs_a_worker_cannot_do_are_lost_not_stored(client, tmp_path, capsys):
    keyed = job.plan(load_spec(spec_file(tmp_path)))
    store = ResultStore(tmp_path / "out")
    stats = run_tasks(keyed, store, "0.0.0+other", client, show_progress=True)
    assert (stats.lost, stats.ran) == (RUNS, 0)
    assert not store.runs.exists()
    assert "RuntimeError: worker runs crawlerd" in capsys.readouterr().err


def test_a_refused_scenario_is_a_row_with_its_reason(tmp_path):
    (tmp_path / "stops.yaml").write_text(textwrap.dedent("""\
        name: stops
        soil: dry_clay
        trajectory:
          waypoints: [[0, 0, 0], [1, 1, 0], [2, 1, 0], [3, 2, 0]]
        """))
    path = spec_file(tmp_path, "scenarios: [stops.yaml, scenarios/s_curve.yaml]\n"
                               "duration_s: 0.5\n")
    outcome = job.sweep(load_spec(path), tmp_path / "out", show_progress=False)
    rows = outcome.table.set_index("scenario")
    assert rows.loc["s_curve", "status"] == OK
    assert rows.loc["stops", "status"] == REFUSED
    assert "trajectory.waypoints" in rows.loc["stops", "reason"]


def test_an_unknown_identification_soil_is_a_refused_row_naming_the_key(tmp_path):
    path = spec_file(tmp_path, """\
        scenarios: [scenarios/s_curve.yaml]
        controllers: [fixed-icr]
        duration_s: 0.5
        grid:
          controller.fixed_icr.identified_on: [moon_dust]
        """)
    outcome = job.sweep(load_spec(path), tmp_path / "out", show_progress=False)
    (row,) = outcome.table.itertuples()
    assert row.status == REFUSED
    assert row.reason.startswith("controller.fixed_icr.identified_on: 'moon_dust'")


def test_a_run_that_raises_is_a_row_with_its_reason(tmp_path):
    """What a worker gets is plain data: a run that raises (here, a controller no spec
    would pass) is a row with the exception and where it was raised, not a dead worker."""
    ((_key, task),) = job.plan(load_spec(spec_file(tmp_path, """\
        scenarios: [scenarios/s_curve.yaml]
        controllers: [proposed]
        duration_s: 0.5
        """)))
    record = execute(task.inputs() | {"controller": "no-such-law"}, code_version())
    assert record["status"] == FAILED
    assert record["reason"].startswith("ValueError: unknown controller 'no-such-law'")


@pytest.mark.parametrize(("text", "line", "key"), [
    ("scenarios: [scenarios/s_curve.yaml]\nsoils: [dry_clay]\nseed: 3\n", 3, "seed"),
    ("scenarios: [scenarios/s_curve.yaml]\ngrid:\n  controller.gains.kz: [1]\n", 3,
     "controller.gains.kz"),
    ("scenarios: [scenarios/s_curve.yaml]\nsoils:\n  - dry_clay\n  - moon_dust\n", 4,
     "soils[1]"),
    ("scenarios: [scenarios/s_curve.yaml]\ngrid:\n  controller.gains.ky: [-1.0]\n", 3,
     "controller.gains.ky"),
    ("scenarios: [scenarios/s_curve.yaml]\nmetrics:\n  - rms_position_error_m\n  - rms_cm\n",
     4, "metrics.1"),
    ("scenarios: [scenarios/s_curve.yaml]\ntune:\n  search:\n"
     "    controller.gains.kx: {low: 0.2, high: 10}\n"
     "  objective: {metric: path_speed_ratio}\n", 5, "tune.objective.metric"),
])
def test_a_spec_error_names_the_file_the_line_and_the_key(tmp_path, text, line, key):
    path = spec_file(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        job.plan(load_spec(path))
    assert f"{path}:{line}:" in str(err.value) and key in str(err.value)


def test_the_summary_takes_p90_and_worst_from_each_metrics_bad_end():
    """An error's worst is its largest value; path_speed_ratio's (1: as fast as planned) is
    its smallest, and its p90 the value 90 % of the runs beat."""
    from sim.sweep.summary import summarise

    table = pd.DataFrame({"key": list("abcdefghij"), "config_id": "c", "configuration": "c",
                          "status": OK, "rms_position_error_m": [0.01 * k for k in range(1, 11)],
                          "path_speed_ratio": [1.0 - 0.05 * k for k in range(10)]})
    (row,) = summarise(table).to_dict("records")
    assert row["rms_position_error_m_worst"] == pytest.approx(0.10)
    assert row["rms_position_error_m_p90"] == pytest.approx(0.091)
    assert row["path_speed_ratio_worst"] == pytest.approx(0.55)
    assert row["path_speed_ratio_p90"] == pytest.approx(0.595)
    assert row["path_speed_ratio_median"] == pytest.approx(0.775)


def test_the_printed_evaluate_command_redoes_the_run_exactly(serial, tmp_path, capsys):
    label, command = next(iter(serial.reproduce.items()))
    args = shlex.split(command)
    out = Path(args[args.index("--out") + 1])
    assert cli.main([*args[1:], "--quiet"]) == 0
    redone = flatten(pd.read_json(out / "metrics.json").iloc[0].to_dict())
    row = serial.table.set_index("key").loc[out.parent.name]
    assert row["configuration"] == label
    for metric in ("rms_position_error_m", "max_position_error_m",
                   "rms_estimate_position_error_m", "final_position_error_m"):
        assert redone[metric] == pytest.approx(row[metric], rel=0, abs=1e-12)


def test_tune_reports_tuned_and_baseline_gains_on_held_out_runs(tmp_path):
    path = spec_file(tmp_path, """\
        scenarios: [scenarios/s_curve.yaml, scenarios/lane_change.yaml]
        soils: [dry_clay, loose_sand]
        duration_s: 0.5
        tune:
          trials: 2
          holdout: {paths: 0.5, soils: 0.5}
          search:
            controller.gains.kx: {low: 0.5, high: 4.0, log: true}
            controller.gains.ky: {low: 0.5, high: 4.0, log: true}
        """)
    outcome = tune(load_spec(path), tmp_path / "out", show_progress=False)
    assert len(outcome.trials) == 2
    assert set(outcome.held_out["gains"]) == {"tuned", "baseline"}
    assert set(outcome.held_out["runs"]) == {"training", "held out"}
    snippet = (tmp_path / "out" / "tuned.yaml").read_text()
    assert snippet.startswith("controller:\n  gains:\n    kx: ")
    assert all(p.exists() for p in outcome.files)


def test_crawlerd_sweep_runs_serially_and_refuses_a_bad_spec_with_exit_78(tmp_path, capsys):
    path = spec_file(tmp_path, "scenarios: [scenarios/s_curve.yaml]\nduration_s: 0.5\n")
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"), "--serial",
                     "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "1 runs: 0 done before, 1 ran (0 not ok), 0 lost" in printed
    assert "worst run of proposed:\n  crawlerd evaluate --scenario" in printed
    (key,) = pd.read_parquet(tmp_path / "out" / "results.parquet")["key"]
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"), "--reproduce",
                     key]) == 0
    assert capsys.readouterr().out.startswith("crawlerd evaluate --scenario ")
    spec_file(tmp_path, "scenarios: [scenarios/s_curve.yaml]\nduration: 0.5\n")
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"), "--serial"]) == 78
    assert f"{path}:2: unknown key 'duration'" in capsys.readouterr().err
