"""Reading a telemetry log back (daemon/telemetry/writer.py's CSV): every rotated part, oldest
first.

Parts written by one run continue each other; a restarted daemon begins again at cycle 1, so
a drop in the `cycle` column is where one run ends and the next begins. A part whose last
line was cut short (the daemon was killed mid-write, e.g. by the watchdog) loses that line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from daemon import exit_codes
from daemon.telemetry.rotation import log_parts
from daemon.telemetry.writer import COLUMNS, HEADER

STATE = COLUMNS.index("state")
NUMERIC = tuple(c for c in COLUMNS if c != "state")
CHUNK_ROWS = 50_000


class TelemetryLogError(ValueError):
    """A log that cannot be plotted; str() says which file and line, exit_code which sysexit."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


@dataclass
class TelemetryRun:
    """One run's rows: numeric columns as float arrays (NaN where the field was empty)."""

    columns: dict[str, np.ndarray]
    states: list[str]
    files: list[Path]
    runs_in_files: int
    skipped_lines: int

    def __len__(self) -> int:
        return len(self.states)


def _parse_file(path: Path, bar: tqdm) -> tuple[list[np.ndarray], list[str], int]:
    try:
        handle = open(path, encoding="ascii", errors="replace", newline="")  # noqa: SIM115
    except OSError as exc:
        raise TelemetryLogError(f"{path}: cannot read: {exc.strerror}", exit_codes.NOINPUT) from exc
    chunks, states, rows, skipped = [], [], [], 0
    with handle:
        try:
            lines = handle.readlines()
        except OSError as exc:
            raise TelemetryLogError(f"{path}: cannot read: {exc.strerror}",
                                    exit_codes.NOINPUT) from exc
        if not lines or lines[0] != HEADER:
            raise TelemetryLogError(
                f"{path}:1: not a crawlerd telemetry log: the header is not "
                f"'{HEADER[:40]}…' ({len(COLUMNS)} columns)", exit_codes.DATAERR)
        for n, line in enumerate(lines[1:], start=2):
            bar.update(len(line))
            fields = line.rstrip("\n").split(",")
            if len(fields) != len(COLUMNS) or not line.endswith("\n"):
                if n == len(lines):
                    skipped += 1  # cut short by a kill mid-write (the end of a run)
                    continue
                raise TelemetryLogError(f"{path}:{n}: {len(fields)} fields, expected "
                                        f"{len(COLUMNS)}", exit_codes.DATAERR)
            states.append(fields.pop(STATE))
            try:
                rows.append([float(f) if f else math.nan for f in fields])
            except ValueError as exc:
                raise TelemetryLogError(f"{path}:{n}: {exc}", exit_codes.DATAERR) from exc
            if len(rows) == CHUNK_ROWS:
                chunks.append(np.array(rows))
                rows = []
    if rows:
        chunks.append(np.array(rows))
    return chunks, states, skipped


def read_log(path: Path, show_progress: bool = False) -> TelemetryRun:
    """The last run in the log at `path` and its rotated parts (telemetry.N.csv …)."""
    if not path.is_file():
        raise TelemetryLogError(f"{path}: no such telemetry log", exit_codes.NOINPUT)
    files = log_parts(path)
    chunks, states, skipped = [], [], 0
    total = sum(f.stat().st_size for f in files)
    with tqdm(total=total, unit="B", unit_scale=True, disable=not show_progress,
              desc=f"reading {len(files)} file(s)") as bar:
        for f in files:
            c, s, k = _parse_file(f, bar)
            chunks += c
            states += s
            skipped += k
    if not states:
        raise TelemetryLogError(f"{path}: the log has a header but no rows", exit_codes.DATAERR)
    data = np.concatenate(chunks)
    cycle = data[:, NUMERIC.index("cycle")]
    starts = np.flatnonzero(np.diff(cycle) < 0) + 1
    first = int(starts[-1]) if starts.size else 0
    columns = {name: data[first:, i] for i, name in enumerate(NUMERIC)}
    return TelemetryRun(columns, states[first:], files, int(starts.size) + 1, skipped)
