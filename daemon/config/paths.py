"""Where the shipped configuration lives: $CRAWLERD_CONFIG_DIR, else the checkout's config/."""

from __future__ import annotations

import os
from pathlib import Path


def config_dir() -> Path:
    env = os.environ.get("CRAWLERD_CONFIG_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "config"


def resolve_config_path(path: str | Path, config_path: Path) -> Path:
    """A path a config file names, relative to that file's folder; an absolute one as is
    (pathlib's `/` keeps an absolute right-hand side)."""
    return config_path.parent / path
