"""The paper's simulation in lockstep: the proposed controller compensates slip."""

import json
import math
from pathlib import Path

import pytest

from daemon.cli import main
from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from sim.lockstep.run import run
from sim.plant import terramechanics as tm
from sim.scenario.files import load_scenario

CONFIG = load_config()
TIGHT = load_scenario(config_dir() / "scenarios" / "tight_turn.yaml")


@pytest.fixture(scope="module")
def tight_turn_results():
    return {name: run(TIGHT, name, CONFIG)
            for name in ("proposed", "conventional", "fixed-icr", "pure-pursuit")}


SHIPPED = sorted((config_dir() / "scenarios").glob("*.yaml"))


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_every_shipped_scenario_runs_on_converged_plant_steps(path, tight_turn_results):
    """A plant step accepted above the Newton tolerance no longer solves the model: any one
    fails the scenario (tight_turn: every controller; the others: proposed)."""
    results = tight_turn_results.values() if path.stem == "tight_turn" else \
        [run(load_scenario(path), "proposed", CONFIG)]
    for result in results:
        assert result.newton_unconverged_steps == 0, result.controller
        assert result.newton_worst_residual < tm.NEWTON_TOL


def test_proposed_tracks_within_3cm_and_a_fifth_of_conventional(tight_turn_results):
    proposed = tight_turn_results["proposed"].rms_position_error_m
    conventional = tight_turn_results["conventional"].rms_position_error_m
    assert proposed <= 0.03
    assert proposed <= conventional / 5


@pytest.mark.parametrize("baseline", ["fixed-icr", "pure-pursuit"])
def test_proposed_beats_the_other_baselines(tight_turn_results, baseline):
    assert tight_turn_results["proposed"].rms_position_error_m < \
        tight_turn_results[baseline].rms_position_error_m


def test_conventional_drifts_outside_the_turn(tight_turn_results):
    """Slip makes the ideal model under-steer: the conventional path runs wide."""
    trace = tight_turn_results["conventional"].trace.array()
    col = tight_turn_results["conventional"].trace.columns.index
    worst = trace[:, col("error_m")].argmax()
    # the turn's centre is at (1.5, 0.8): the vehicle is farther from it than the path
    r_vehicle = math.hypot(trace[worst, col("x")] - 1.5, trace[worst, col("y")] - 0.8)
    r_path = math.hypot(trace[worst, col("x_d")] - 1.5, trace[worst, col("y_d")] - 0.8)
    assert r_vehicle > r_path


def test_evaluate_writes_metrics_and_a_figure(tmp_path: Path, capsys):
    text = (config_dir() / "scenarios" / "s_curve.yaml").read_text() + "duration_s: 6\n"
    scenario = tmp_path / "short.yaml"
    scenario.write_text(text)
    out = tmp_path / "out"
    assert main(["evaluate", "--scenario", str(scenario), "--out", str(out), "--quiet"]) == 0
    records = json.loads((out / "metrics.json").read_text())
    assert [r["controller"] for r in records] == ["proposed", "proposed-ff", "conventional"]
    for r in records:
        assert set(r) == {"scenario", "controller", "rms_position_error_m",
                          "max_position_error_m", "rms_heading_error_rad",
                          "final_position_error_m", "realtime_factor",
                          "newton_unconverged_steps", "newton_worst_residual"}
        assert r["newton_unconverged_steps"] == 0
        assert all(math.isfinite(v) for k, v in r.items() if k not in ("scenario", "controller"))
    assert (out / "s_curve.png").stat().st_size > 10_000
    assert "proposed" in capsys.readouterr().out


def test_the_figure_shows_the_model_of_the_law_that_was_run(tmp_path: Path, monkeypatch):
    """`--controller proposed-ff` alone: its model fills the model panel, and matplotlib has
    nothing to warn of (an empty panel's legend did, on every such run's stderr)."""
    import warnings

    import matplotlib.pyplot as plt

    from sim import plots

    path = tmp_path / "short.yaml"
    path.write_text((config_dir() / "scenarios" / "s_curve.yaml").read_text()
                    + "duration_s: 3\n")
    result = run(load_scenario(path), "proposed-ff", load_config())
    drawn = []
    monkeypatch.setattr(plots, "write_png", lambda fig, _path: drawn.append(fig))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plots.plot_scenario([result], tmp_path / "ff.png")
    model_axes = drawn[0].axes[2]
    assert "proposed-ff" in model_axes.get_title()
    assert len(model_axes.get_lines()) == 6  # x_ō, y_ō, T̄: used and true
    plt.close(drawn[0])
