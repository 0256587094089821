"""The scenario's optional `sensors:` block: presets by name, inline values, strict keys."""

from __future__ import annotations

from pathlib import Path

import pytest

from daemon.config.yamlconf import ConfigError
from sim.scenario.files import load_scenario, shipped_scenarios

BASE = """name: probe
soil: dry_clay
trajectory:
  waypoints: [[0, 0, 0], [1, 0.3, 0], [2, 0.6, 0]]
"""


def _load(tmp_path: Path, sensors: str):
    path = tmp_path / "probe.yaml"
    path.write_text(BASE + sensors)
    return load_scenario(path)


def test_shipped_scenarios_get_the_default_rtk_and_mems_sensors() -> None:
    scenario = load_scenario(shipped_scenarios()[0])
    assert scenario.sensors.gnss.sigma_m == 0.02
    assert scenario.sensors.imu.rate_hz == 200
    assert scenario.sensors.gnss_outages == ()


def test_a_preset_name_alone_picks_the_gnss(tmp_path: Path) -> None:
    assert _load(tmp_path, "sensors: standard\n").sensors.gnss.sigma_m == 1.5


def test_inline_values_and_outages(tmp_path: Path) -> None:
    s = _load(tmp_path, """sensors:
  gnss: {rate_hz: 10, sigma_m: 0.01, sigma_vel_mps: 0.02, latency_s: 0.05}
  gnss_outages: [[1.0, 1.5]]
  seed: 7
""").sensors
    assert (s.gnss.rate_hz, s.gnss.latency_s, s.seed) == (10, 0.05, 7)
    assert s.gnss_outages == ((1.0, 1.5),)
    assert s.imu.rate_hz == 200


def test_unknown_key_inside_inline_values_names_key_and_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, """sensors:
  gnss:
    rate_hz: 10
    sigma_m: 0.01
    sigma_vel_mps: 0.02
    latency_s: 0.05
    sigma_mm: 3
""")
    assert str(err.value).endswith("probe.yaml:11: unknown key 'sensors.gnss.sigma_mm'")


def test_unknown_block_key_and_unknown_preset_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"probe.yaml:6: unknown key 'sensors.gnss_outage'"):
        _load(tmp_path, "sensors:\n  gnss_outage: [[1, 2]]\n")
    with pytest.raises(ConfigError, match=r"sensors.gnss = 'rtk2'.*known presets: "
                                          r"cheap_gnss, realistic_rtk, rtk, standard"):
        _load(tmp_path, "sensors:\n  gnss: rtk2\n")


def test_an_outage_must_end_after_it_starts(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"t_start_s < t_end_s"):
        _load(tmp_path, "sensors:\n  gnss_outages: [[2.0, 1.0]]\n")
