"""CAN bus load from frames: worst-case bit stuffing on classic 11-bit frames."""

from __future__ import annotations

from dataclasses import dataclass


def frame_bits(dlc: int) -> int:
    """Bits of a standard data frame with `dlc` bytes, worst-case stuffing, with the 3-bit
    interframe space: 47 fixed + 8·dlc data + one stuff bit per 4 of the 34 + 8·dlc stuffable
    bits (55 bits empty, 135 with 8 bytes)."""
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


@dataclass(frozen=True, slots=True)
class Traffic:
    """A periodic frame: how many per second, of which length."""

    name: str
    per_s: float
    dlc: int


def load_pct(traffic: list[Traffic], bitrate: int) -> float:
    """Share of the bus's bit time the traffic occupies, in %."""
    return 100.0 * sum(t.per_s * frame_bits(t.dlc) for t in traffic) / bitrate
