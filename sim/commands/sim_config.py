"""The `sim:` section of a config file: how `crawlerd sim` presents the simulated vehicle.

Only the `sim:` section is read (other top-level sections belong to the daemon and are left
to its own loader), strictly: unknown keys and bad values are errors naming file, line, key.
A relative `scenario` path is taken from the config file's folder.

    sim:
      scenario: scenarios/s_curve.yaml
      can: {interface: udp_multicast, channel: 239.74.163.2, bitrate: 1000000}
      left_node_id: 1
      right_node_id: 2
      mavlink_connection: udpout:127.0.0.1:14550
      seed: 7
      rate_hz: 1000
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from daemon.config.paths import resolve_config_path
from daemon.config.schema import CanSection
from daemon.config.yamlconf import ConfigError, Strict, parse_yaml, validate

NodeId = Annotated[int, Field(ge=1, le=127)]


class SimSection(Strict):
    scenario: Path | None = None  # None: the shipped s_curve
    can: CanSection = CanSection()
    left_node_id: NodeId = 1
    right_node_id: NodeId = 2
    invert_left: bool = False  # motor mounted mirrored: counts run against the belt
    invert_right: bool = False
    mavlink_connection: str = "udpout:127.0.0.1:14550"
    mavlink_system_id: Annotated[int, Field(ge=1, le=255)] = 1
    imu_message: Literal["highres_imu", "scaled_imu", "raw_imu"] = "highres_imu"
    attitude_rate_hz: Annotated[float, Field(ge=0, le=1000, allow_inf_nan=False)] = 0.0
    # Where the simulated world's ENU origin is on the globe (config/default.yaml's origin).
    origin_lat_deg: Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False)] = 45.5017
    origin_lon_deg: Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False)] = -73.5673
    origin_alt_m: Annotated[float, Field(ge=-500, le=9000, allow_inf_nan=False)] = 0.0
    seed: Annotated[int, Field(ge=0)] | None = None  # None: the scenario's sensor seed
    rate_hz: Annotated[float, Field(gt=0, le=10_000, allow_inf_nan=False)] = 1000.0
    realtime_priority: Annotated[int, Field(ge=0, le=99)] = 0  # SCHED_FIFO for the stepping
    status_period_s: Annotated[float, Field(gt=0, allow_inf_nan=False)] = 10.0

    @model_validator(mode="after")
    def _distinct_nodes(self) -> SimSection:
        if self.left_node_id == self.right_node_id:
            raise ValueError("left_node_id and right_node_id must differ")
        return self


class _File(Strict):
    """The file as far as this loader is concerned: its `sim:` section."""

    sim: SimSection = SimSection()


def load_sim_config(path: Path) -> SimSection:
    """Read the `sim:` section of `path`, its scenario path resolved against the file's folder."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from exc
    data, lines = parse_yaml(text, str(path))
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping with a 'sim:' section")
    section = validate(_File, {"sim": data.get("sim") or {}}, str(path), lines).sim
    if section.scenario is None:
        return section
    return section.model_copy(update={"scenario": resolve_config_path(section.scenario, path)})
