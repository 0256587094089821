"""Missions driven: the law through stops and pivots, path scenarios, closed loop on the
simulator and the daemon in real time (issue 13)."""

import json
import math
from pathlib import Path

import pytest

from daemon.cli import main
from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.config.yamlconf import ConfigError
from daemon.core.controllers import VirtualRobotController
from daemon.core.kinematics import VirtualModel
from daemon.core.law import Gains, RestSettings, VirtualRobotLaw
from daemon.core.path import Mission, PathTrajectory, Waypoint
from daemon.core.trajectory import DesiredState
from drivers.ports.samples import Pose
from sim.lockstep.run import run
from sim.scenario.files import load_scenario

SCENARIOS = config_dir() / "scenarios"


def test_a_pivot_on_the_ideal_unicycle_ends_on_target_without_overshoot():
    """Eq. 15r on a plant that is its own model (no lag: τ_a = 0): a 120° pivot."""
    path = PathTrajectory(Mission((Waypoint(0, 0), Waypoint(-1, 1.7320508)), 0.5,
                                  start_heading_rad=0.0))
    pivot = path.pivots[0]
    tread = 0.34
    ctl = VirtualRobotController(Gains(1, 1, 0.81), VirtualModel.ideal(tread),
                                 RestSettings(actuator_lag_s=0.0))
    pose = Pose(x_m=0.0, y_m=0.0, theta_rad=-0.1)  # starts 5.7° behind the plan
    dt, past = 0.001, 0.0
    for k in range(round((pivot.end_s + 1.0) / dt)):
        t = k * dt
        sp = ctl.command(t, path.at(min(t, pivot.end_s)), pose, VirtualModel.ideal(tread))
        v, omega = (sp.right_mps + sp.left_mps) / 2.0, (sp.right_mps - sp.left_mps) / tread  # eq. 5
        th = pose.theta_rad + omega * dt
        pose = Pose(x_m=pose.x_m + v * math.cos(th) * dt, y_m=pose.y_m + v * math.sin(th) * dt,
                    theta_rad=th)
        past = max(past, pose.theta_rad - pivot.target_rad)
        if abs(t - pivot.end_s) < dt / 2:
            assert abs(math.degrees(pose.theta_rad - pivot.target_rad)) < 0.5
    # none beyond what a 1 ms zero-order hold adds: ½ dt Δω = 0.03° over the final ramp
    assert math.degrees(past) < 0.03
    assert math.hypot(pose.x_m, pose.y_m) < 1e-3  # a pivot in place


def test_a_pivot_commands_belts_with_the_virtual_tread_and_no_y_offset():
    """Eq. 15r: on target, turning at ω_d, belts at ±T̄ ω_d/2 whatever y_ō is estimated."""
    law = VirtualRobotLaw(Gains(1, 1, 0.81))
    pivot = DesiredState(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    setpoint, _ = law.command(Pose(x_m=0.0, y_m=0.0, theta_rad=0.0),
                              VirtualModel(0.0, 0.05, 0.55), pivot)
    assert (setpoint.right_mps, setpoint.left_mps) == pytest.approx((0.275, -0.275))


def test_scenario_path_block_is_strict_and_errors_name_the_line(tmp_path: Path):
    good = (SCENARIOS / "square_pivots.yaml").read_text()
    cases = {
        "typo": (good.replace("cruise_speed_mps", "cruise_speed"),
                 "unknown key 'path.cruise_speed'"),
        "nan": (good.replace("- [4, 4]", "- [4, .nan]"), "waypoint 2: y_m = nan"),
        "neg": (good.replace("- [4, 4]", "- {x_m: 4, y_m: 4, hold_s: -1}"),
                "path.waypoints.2.hold_s = -1"),
        "both": (good + "trajectory: {waypoints: [[0, 0, 0], [1, 1, 0]]}\n", "not both"),
    }
    for name, (text, message) in cases.items():
        f = tmp_path / f"{name}.yaml"
        f.write_text(text)
        with pytest.raises(ConfigError, match=message.replace("[", r"\[")) as err:
            load_scenario(f)
        assert str(f) in str(err.value)
    lines = cases["nan"][0].splitlines()
    f = tmp_path / "nan.yaml"
    with pytest.raises(ConfigError) as err:
        load_scenario(f)
    line = next(i for i, t in enumerate(lines, 1) if ".nan" in t)
    assert f"{f}:{line}:" in str(err.value)


@pytest.fixture(scope="module")
def square(tmp_path_factory):
    """The shipped square's mission at 1.5 m a side (a third of the time to simulate)."""
    text = (SCENARIOS / "square_pivots.yaml").read_text()
    for a, b in (("[4, 0]", "[1.5, 0]"), ("[4, 4]", "[1.5, 1.5]"), ("[0, 4]", "[0, 1.5]"),
                 ("duration_s: 47", "duration_s: 24")):
        text = text.replace(a, b)
    path = tmp_path_factory.mktemp("square") / "square.yaml"
    path.write_text(text)
    scenario = load_scenario(path)
    return {name: run(scenario, name, load_config()).mission
            for name in ("proposed", "rover-pivot")}


def test_square_proposed_beats_rover_pivot_on_overshoot(square):
    proposed, rover = square["proposed"], square["rover-pivot"]
    assert proposed["pivot_heading_overshoot_deg"] <= 2.0
    assert proposed["pivot_heading_overshoot_deg"] < rover["pivot_heading_overshoot_deg"] / 2
    assert proposed["pivot_centre_drift_m"] <= 0.02
    assert proposed["stop_position_error_m"] <= 0.02
    assert proposed["cross_track_rms_m"] <= 0.02
    assert proposed["time_to_complete_s"] <= 1.1 * rover["time_to_complete_s"]


def test_demo_follows_a_path_and_stops_on_its_last_waypoint(tmp_path: Path):
    mission = tmp_path / "mission.yaml"
    mission.write_text("name: short_mission\nsoil: dry_clay\npath:\n  cruise_speed_mps: 0.4\n"
                       "  waypoints: [[0, 0], [1.2, 0], [1.2, 0.8]]\n")
    config = tmp_path / "crawlerd.yaml"
    config.write_text((config_dir() / "default.yaml").read_text().replace(
        "scenarios/s_curve.yaml", str(mission)))
    out = tmp_path / "summary.json"
    assert main(["demo", "--config", str(config), "--json", str(out), "--out", str(tmp_path),
                 "--quiet"]) == 0
    s = json.loads(out.read_text())
    assert s["failure"] is None
    assert s["stop_position_error_m"] <= 0.02
