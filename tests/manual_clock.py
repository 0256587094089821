"""A clock the test steps, or that follows real time from where it stands (blocking bring-up)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager


class ManualClock:
    """Stepped by the test, or following real time from where it stands (bring-up)."""

    def __init__(self, start_s: float = 100.0) -> None:
        self.now_s = start_s
        self._real_from: tuple[float, float] | None = None

    def __call__(self) -> float:
        if self._real_from is None:
            return self.now_s
        real_s, sim_s = self._real_from
        return sim_s + (time.monotonic() - real_s)

    @contextmanager
    def real_time(self) -> Iterator[None]:
        self._real_from = (time.monotonic(), self.now_s)
        try:
            yield
        finally:
            self.now_s = round(self(), 6)
            self._real_from = None
