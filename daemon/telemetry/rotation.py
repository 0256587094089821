"""Numbered parts of a rotated log: `name.ext` is written, `name.1.ext` is the newest older
part, up to `name.<kept−1>.ext`. The extension stays last, so a tool that picks its reader by
it (PlotJuggler, candump's canplayer, pandas by habit) opens every part."""

from __future__ import annotations

from pathlib import Path


def part_path(base: Path, index: int) -> Path:
    """The index-th older part: telemetry.csv → telemetry.<index>.csv (0: base itself)."""
    return base if index == 0 else base.with_name(f"{base.stem}.{index}{base.suffix}")


def log_parts(path: Path) -> list[Path]:
    """The parts of a rotated log that exist, oldest first, ending with `path` itself."""
    older = []
    i = 1
    while part_path(path, i).exists():
        older.append(part_path(path, i))
        i += 1
    return [*reversed(older), path]


def shift_parts(base: Path, files_kept: int) -> None:
    """Drop the oldest part; every other part moves one up; `base` becomes part 1."""
    part_path(base, files_kept - 1).unlink(missing_ok=True)
    for i in range(files_kept - 2, -1, -1):
        if part_path(base, i).exists():
            part_path(base, i).rename(part_path(base, i + 1))
