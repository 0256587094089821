"""Where the shipped configuration lives: $CRAWLERD_CONFIG_DIR, else the checkout's config/."""

from __future__ import annotations

import os
from pathlib import Path


def config_dir() -> Path:
    env = os.environ.get("CRAWLERD_CONFIG_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "config"
