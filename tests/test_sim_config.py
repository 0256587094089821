"""The `sim:` config section: strict, line-numbered errors, paths from the file's folder."""

from __future__ import annotations

import pytest

from daemon.config.yamlconf import ConfigError
from sim.commands.sim_config import load_sim_config


def write(tmp_path, text: str):
    path = tmp_path / "vehicle.yaml"
    path.write_text(text)
    return path


def test_reads_only_the_sim_section_and_resolves_the_scenario_beside_the_file(tmp_path):
    path = write(tmp_path, (
        "loop: {rate_hz: 500}\n"  # the daemon's: not this loader's business
        "sim:\n"
        "  scenario: scenarios/x.yaml\n"
        "  can: {interface: udp_multicast, channel: 239.74.163.2}\n"
        "  seed: 4\n"))
    section = load_sim_config(path)
    assert section.scenario == tmp_path / "scenarios" / "x.yaml"
    assert section.can.interface == "udp_multicast" and section.can.bitrate == 1_000_000
    assert section.seed == 4 and section.rate_hz == 1000.0


def test_unknown_keys_and_bad_values_name_the_line(tmp_path):
    path = write(tmp_path, "sim:\n  left_node_id: 1\n  rate_hz: -5\n  mavlink_conection: x\n")
    with pytest.raises(ConfigError) as caught:
        load_sim_config(path)
    text = str(caught.value)
    assert f"{path}:3: sim.rate_hz = -5" in text
    assert f"{path}:4: unknown key 'sim.mavlink_conection'" in text


@pytest.mark.parametrize("body, expected", [
    ("  left_node_id: 2\n  right_node_id: 2\n", "must differ"),
    ("  can: {interface: nosuchbus}\n", "not a python-can interface"),
    ("  right_node_id: 128\n", "sim.right_node_id = 128"),
])
def test_refused_settings(tmp_path, body, expected):
    with pytest.raises(ConfigError, match=expected):
        load_sim_config(write(tmp_path, "sim:\n" + body))
