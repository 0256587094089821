"""Closed loop on estimated state: `crawlerd evaluate --state estimated` end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from daemon.cli import main
from daemon.config.schema import load_config
from sim.lockstep.run import run
from sim.scenario.files import load_scenario, shipped_scenarios
from sim.scenario.sensors import load_sensor_presets

TIGHT_TURN = next(p for p in shipped_scenarios() if p.stem == "tight_turn")
TRUTH_KEYS = {"scenario", "controller", "rms_position_error_m", "max_position_error_m",
              "rms_heading_error_rad", "final_position_error_m", "realtime_factor",
              "newton_unconverged_steps", "newton_worst_residual"}


@pytest.fixture(scope="module")
def estimated_records(tmp_path_factory) -> dict[str, dict]:
    """tight_turn with an RTK outage of 2 s inside the turn, both controllers, the EKF."""
    tmp = tmp_path_factory.mktemp("estimated")
    scenario = tmp / "tight_turn_outage.yaml"
    scenario.write_text(TIGHT_TURN.read_text().replace(
        "vehicle: {}", "vehicle: {}\nsensors: {gnss: rtk, gnss_outages: [[12.0, 14.0]]}"))
    out = tmp / "out"
    code = main(["evaluate", "--quiet", "--state", "estimated", "--estimator", "filter",
                 "--scenario", str(scenario), "--controller", "proposed",
                 "--controller", "conventional", "--out", str(out)])
    assert code == 0
    return {r["controller"]: r for r in json.loads((out / "metrics.json").read_text())}


def test_proposed_on_estimated_state_keeps_a_third_of_conventional_s_error(
        estimated_records) -> None:
    proposed, conventional = estimated_records["proposed"], estimated_records["conventional"]
    assert proposed["rms_position_error_m"] <= conventional["rms_position_error_m"] / 3


def test_estimated_records_score_the_estimate(estimated_records) -> None:
    r = estimated_records["proposed"]
    assert (r["state"], r["estimator"]) == ("estimated", "filter")
    assert 0 < r["rms_estimate_position_error_m"] < 0.05
    assert set(r["rms_virtual_model_error"]) == {"x_m", "y_m", "tread_m"}
    assert r["rms_virtual_model_error"]["tread_m"] < 0.02
    # the fixes are RTK white noise of the σ they report, the gate's probability 0.999: a
    # consistent filter refuses about one in a thousand, also just after the outage
    gnss = load_sensor_presets().gnss["rtk"]
    fixes = gnss.rate_hz * (load_scenario(TIGHT_TURN).duration_s - 2.0)
    assert r["gnss_rejected"] <= 0.01 * fixes
    assert 0 < r["outage_distance_m"] < 1.0
    assert 0 <= r["outage_drift_m"] < 0.05
    assert math.isfinite(r["nees_pose_mean"])


def test_the_truth_record_is_unchanged(tmp_path: Path) -> None:
    code = main(["evaluate", "--quiet", "--scenario", str(TIGHT_TURN), "--controller",
                 "proposed", "--out", str(tmp_path)])
    (record,) = json.loads((tmp_path / "metrics.json").read_text())
    assert code == 0
    assert set(record) == TRUTH_KEYS


def test_the_direct_method_runs_behind_the_same_interface() -> None:
    result = run(load_scenario(TIGHT_TURN), "proposed", load_config(), state="estimated",
                 estimator="direct")
    m = result.metrics()
    assert m["estimator"] == "direct"
    assert math.isfinite(m["rms_position_error_m"])
    assert m["rms_estimate_position_error_m"] < 0.5


def test_an_unknown_state_source_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown state source"):
        run(load_scenario(TIGHT_TURN), "proposed", load_config(), state="dreamed")
