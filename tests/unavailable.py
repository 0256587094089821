"""A test whose environment is missing: skipped with the reason on a developer's machine,
failed under CI (CI sets CI=true), where `make test` provides everything it needs."""

from __future__ import annotations

import os
from typing import NoReturn

import pytest


def unavailable(reason: str) -> NoReturn:
    """Skip with `reason`; under CI, fail with it instead."""
    if os.environ.get("CI"):
        pytest.fail(f"CI must run this test, but: {reason}")
    pytest.skip(reason=reason)
