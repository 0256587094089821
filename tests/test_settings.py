"""Each setting defined once: every shipped daemon config passes `crawlerd check-config`, and
every runtime settings type is filled, field for field, by its section's one converter
(no defaults of its own to drift from the schema's)."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest
import yaml

from daemon.cli import main
from daemon.config.paths import config_dir
from daemon.config.schema import (
    CrawlerdConfig,
    DirectGains,
    DirectSection,
    FilterSection,
    HeartbeatSection,
    ImuNoiseSection,
    LimitsSection,
    PurePursuitSection,
    RampsSection,
    SafetySection,
)

REPO = config_dir().parent
NAMED = {config_dir() / "default.yaml", config_dir() / "vehicle.example.yaml",
         config_dir() / "hil.yaml", REPO / "tests" / "systemd" / "crawlerd.yaml"}


def _is_daemon_config(path: Path) -> bool:
    """A daemon config's top-level keys are sections of CrawlerdConfig (the simulator's
    files have `sim:`, the catalogues and scenarios keys of their own)."""
    data = yaml.safe_load(path.read_text())
    return isinstance(data, dict) and bool(data) and \
        set(data) <= set(CrawlerdConfig.model_fields)


SHIPPED = sorted({p for p in config_dir().glob("*.yaml") if _is_daemon_config(p)} | NAMED)


def test_the_shipped_daemon_configs_are_found():
    assert set(SHIPPED) >= NAMED
    assert not any(_is_daemon_config(p) for p in (config_dir() / "sim.yaml",
                                                  config_dir() / "soils.yaml"))


def _installed(path: Path, etc: Path) -> Path:
    """Where the file is read from: the shipped configs in place; the systemd test's as the
    container binds it, at /etc/crawlerd/crawlerd.yaml with the scenarios beside it (as
    `make install` puts them)."""
    if path.parent == config_dir():
        return path
    shutil.copytree(config_dir() / "scenarios", etc / "scenarios")
    return Path(shutil.copy(path, etc / "crawlerd.yaml"))


@pytest.mark.parametrize("shipped", SHIPPED, ids=lambda p: str(p.relative_to(REPO)))
def test_every_shipped_daemon_config_passes_check_config(shipped, tmp_path, capsys):
    path = _installed(shipped, tmp_path)
    assert main(["check-config", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"# {path}: valid")
    assert "#   controller.gains: " in out  # the live keys, with their reason


SECTIONS = [DirectGains, PurePursuitSection, LimitsSection, FilterSection, ImuNoiseSection,
            DirectSection, SafetySection, HeartbeatSection, RampsSection]


@pytest.mark.parametrize("section", SECTIONS, ids=lambda s: s.__name__)
def test_each_section_fills_its_runtime_type_field_for_field_without_a_default_there(section):
    value = section().resolve()
    fields = dataclasses.fields(value)
    assert [f.name for f in fields] == list(section.model_fields)
    assert all(f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
               for f in fields), f"{type(value).__name__} has a default of its own"
    assert dataclasses.asdict(value) == section().model_dump()


def test_the_daemons_heartbeat_consumer_default_is_ten_producer_periods():
    """Settled on 0.1 s (the schema's since a loop stall stopped parked drives): a gap the
    loop's stall detector rides out must not quick-stop the drives either."""
    from daemon.safety.detectors import LOOP_STALL_S

    hb = HeartbeatSection()
    assert hb.consumer_timeout_s == pytest.approx(10 * hb.producer_period_s)
    assert hb.consumer_timeout_s == LOOP_STALL_S
