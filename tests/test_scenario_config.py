"""Every scenario and config error path names the file, the line, the key and the value."""

import re
import textwrap
from pathlib import Path

import pytest

from daemon import exit_codes
from daemon.cli import main
from daemon.config.schema import load_config
from daemon.config.yamlconf import ConfigError
from sim.scenario.files import load_scenario, shipped_scenarios

GOOD = """\
name: test
soil: dry_clay
vehicle: {}
trajectory:
  waypoints: [[0, 0, 0], [4, 2, 0], [8, 4, 1], [12, 5, 3]]
"""


def write(tmp_path: Path, text: str, name="s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def refused(path: Path, loader=load_scenario) -> str:
    with pytest.raises(ConfigError) as info:
        loader(path)
    return str(info.value)


def test_good_scenario_loads(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    assert s.soil.name == "dry_clay"
    assert s.duration_s == 12


@pytest.mark.parametrize("path", shipped_scenarios(), ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    assert load_scenario(path).duration_s > 10


@pytest.mark.parametrize(("text", "expected"), [
    (GOOD + "speed: 3\n", r"s.yaml:6: unknown key 'speed'"),
    (GOOD.replace("vehicle: {}", "vehicle: {mass: 40}"), r":3: unknown key 'vehicle.mass'"),
    (GOOD.replace("vehicle: {}", "vehicle: {mass_kg: -4}"),
     r":3: vehicle.mass_kg = -4: Input should be greater than 0"),
    (GOOD.replace("vehicle: {}", "vehicle: {tread_m: wide}"), r"vehicle.tread_m = 'wide'"),
    (GOOD.replace("name: test\n", ""), r"missing key 'name'"),
    (GOOD.replace("soil: dry_clay", "soil: mud"), r":2: soil = 'mud': not in the soil catalogue"),
    (GOOD.replace("soil: dry_clay", "soil: {cohesion_kpa: 4, friction_angle_deg: 95, "
                  "shear_modulus_m: 0.01}"), r"soil.SoilSpec.friction_angle_deg = 95"),
    (GOOD + "duration_s: 20\n", r":6: duration_s = 20.0: longer than the trajectory"),
    (GOOD + "duration_s: .nan\n", r"duration_s = nan"),
    (GOOD.replace("[4, 2, 0], [8, 4, 1]", "[4, 2, 0], [4, 4, 1]"),
     r":5: trajectory.waypoints: waypoint times must increase strictly"),
    (GOOD.replace("[[0, 0, 0], [4, 2, 0], [8, 4, 1], [12, 5, 3]]",
                  "[[0, 0, 0], [2, 1, 0], [4, 1, 0], [6, 2, 0]]"),
     r"trajectory.waypoints: desired speed V_od = .* the tracking law needs V_od > 0"),
    (GOOD.replace("[12, 5, 3]", "[12, 5]"), r"trajectory.waypoints.3"),
    (GOOD + "name: again\n", r":6: key 'name' appears twice"),
    ("name: [unclosed\n", r"not valid YAML"),
])
def test_bad_scenarios_are_explained(tmp_path, text, expected):
    msg = refused(write(tmp_path, text))
    assert re.search(expected, msg), msg


def test_inline_soil(tmp_path):
    text = GOOD.replace("soil: dry_clay", "soil: {cohesion_kpa: 2, friction_angle_deg: 30, "
                        "shear_modulus_m: 0.02}")
    s = load_scenario(write(tmp_path, text))
    assert s.soil.cohesion_pa == 2000


def test_missing_file_is_explained(tmp_path):
    assert "cannot read" in refused(tmp_path / "nope.yaml")


def test_shipped_config_loads_with_paper_gains():
    g = load_config().controller.gains.resolve()
    assert (g.kx, g.ky, g.ktheta) == (1.0, 1.0, 0.81)


def test_gains_given_as_dynamics(tmp_path):
    path = write(tmp_path, """\
        controller:
          gains: {time_constant_s: 0.5, damping: 0.9, natural_frequency_radps: 0.5,
                  nominal_speed_mps: 0.5}
        """, "c.yaml")
    g = load_config(path).controller.gains.resolve()
    assert (g.kx, g.ky, g.ktheta) == pytest.approx((2.0, 1.0, 1.8))


@pytest.mark.parametrize(("text", "expected"), [
    ("controller:\n  gains: {kx: 0}\n", r"c.yaml:2: controller.gains"),
    ("controller:\n  kind: magic\n", r"c.yaml:2: controller.kind = 'magic'"),
    ("limits:\n  max_speed_mps: .inf\n", r"c.yaml:2: limits.max_speed_mps = inf"),
    ("loop:\n  rate_hz: 1\n", r"c.yaml:2: loop.rate_hz = 1: Input should be greater than or"),
    ("lop:\n  rate_hz: 100\n", r"c.yaml:1: unknown key 'lop'"),
    ("can:\n  interface: sockcan\n", r"c.yaml:2: can.interface = 'sockcan': .*socketcan"),
    ("drives:\n  heartbeat: {producer_period_s: 0.1, consumer_timeout_s: 0.05}\n",
     r"c.yaml:2: drives.heartbeat = .*consumer_timeout_s \(0.05\) must be longer than "
     r"producer_period_s \(0.1\)"),
    ("drives:\n  left_node_id: 2\n", r"c.yaml:1: drives = .*three different CANopen node ids"),
    ("mavlink:\n  origin_lat_deg: 45\n", r"give both origin_lat_deg and origin_lon_deg"),
    ("drives:\n  right_node_id: 300\n", r"c.yaml:2: drives.right_node_id = 300"),
])
def test_bad_config_is_explained(tmp_path, text, expected):
    msg = refused(write(tmp_path, text, "c.yaml"), load_config)
    assert re.search(expected, msg), msg


def test_cli_refuses_bad_scenario_with_exit_78(tmp_path, capsys):
    bad = write(tmp_path, GOOD + "speed: 3\n")
    code = main(["evaluate", "--scenario", str(bad), "--out", str(tmp_path / "o"), "--quiet"])
    assert code == exit_codes.CONFIG
    assert "unknown key 'speed'" in capsys.readouterr().err
    assert not (tmp_path / "o" / "metrics.json").exists()
