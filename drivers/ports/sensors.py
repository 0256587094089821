"""What the real-time loop needs from the GPS/IMU link, whatever protocol brings it."""

from __future__ import annotations

from typing import Protocol


class SensorSource(Protocol):
    def poll(self) -> list[object]:
        """Everything that arrived since the last call, decoded; never raises."""
        ...
