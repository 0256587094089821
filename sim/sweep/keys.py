"""A sweep's unit of work, and the key its result is stored under.

A run's key is the SHA-256 of its inputs (the validated scenario and config, the controller,
the state source and the estimator, as canonical JSON) and of the code's version, so the same
run is never done twice and a change of code or of a catalogue invalidates every result.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import lru_cache
from importlib.metadata import version
from pathlib import Path

from daemon.config.paths import config_dir

PACKAGES = ("daemon", "drivers", "sim")
CATALOGUES = ("soils.yaml", "sensors.yaml")  # named soils and sensor presets resolve in these


@lru_cache(maxsize=1)
def code_version() -> str:
    """crawlerd's version and a hash of its source and of the catalogues a run reads."""
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    files = sorted(p for pkg in PACKAGES for p in (root / pkg).rglob("*.py"))
    files += [config_dir() / name for name in CATALOGUES]
    for path in files:
        digest.update(str(path.relative_to(root) if path.is_relative_to(root)
                          else path.name).encode())
        digest.update(path.read_bytes())
    return f"{version('crawlerd')}+{digest.hexdigest()[:16]}"


def canonical(value: object) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


@dataclass(frozen=True)
class RunTask:
    """One closed-loop run: its inputs (plain data, so it hashes and travels to a worker) and
    the labels it gets in the table (which configuration, which environment)."""

    scenario: dict
    config: dict
    controller: str
    state: str
    estimator: str | None
    labels: dict = field(default_factory=dict, compare=False)

    def inputs(self) -> dict:
        return {"scenario": self.scenario, "config": self.config, "controller": self.controller,
                "state": self.state, "estimator": self.estimator}

    def key(self, code: str) -> str:
        text = canonical({"inputs": self.inputs(), "code": code})
        return hashlib.sha256(text.encode()).hexdigest()[:24]
