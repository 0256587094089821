"""Per-cycle telemetry: every cycle's record into CSV files of bounded size, off the loop thread.

The loop thread only stores a reference to the cycle's record (and its timing) in a
preallocated ring of `buffer_rows` slots: no formatting, no I/O. A writer thread formats the
rows and writes them to a `RotatingCsv`. It formats while the loop sleeps: the loop wakes it
at the end of a cycle every `WAKE_ROWS` rows (an Event, a few µs), and it formats for at most
`DRAIN_BUDGET_S` (and `DRAIN_ROWS` rows), then waits again, so it has let go of the GIL long
before the loop's next deadline. (Woken on a timer instead, it held the GIL at whatever
moment the loop woke: with the simulated vehicle elsewhere, the demo's jitter p99 was 0.5 ms
with a row every cycle and 0.07 ms with one every 100, against a floor of 0.05 ms.) It also
drains every `FLUSH_INTERVAL_S` when no wake-up came (rows every n cycles, a stalled loop).
When the disk is slow or hangs and the ring fills, the loop drops the row and counts it
(`telemetry_dropped`): the loop never waits for the disk.

Single producer (the loop thread), single consumer (the writer): the producer writes a slot,
then advances `_head`; the consumer reads slots up to `_head`, then advances `_tail`. Each
is one attribute store under the GIL, so neither side needs a lock.

File format: CSV, one header line per file, units in the column names (COLUMNS); a field is
empty where the cycle had no value (no desired state before tracking or after the stop, no
estimate before the first encoder sample). Rotation: `telemetry.csv` is written, the older
parts are `telemetry.1.csv` (newest) … `telemetry.<files_kept−1>.csv`; a file at the path
when the log opens (a previous run's, e.g. before a watchdog restart) is rotated, not lost.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from pathlib import Path

from daemon.config.schema import TelemetrySection
from daemon.config.yamlconf import ConfigError
from daemon.runtime.loop import CycleRecord
from daemon.runtime.timebase import REAL_TIME, Timebase
from daemon.telemetry.can_log import CanLog
from daemon.telemetry.rotation import shift_parts
from drivers.ports.geometry import position_error_m, to_body, wrap_angle

log = logging.getLogger("crawlerd.telemetry")

FLUSH_INTERVAL_S = 0.05  # the writer's longest wait: about this much telemetry is lost in a crash
WAKE_ROWS = 2            # rows between the loop's wake-ups of the writer (5× its pace)
DRAIN_BUDGET_S = 0.0002  # the writer's longest GIL hold per wake-up (6–19 µs a row) ...
DRAIN_ROWS = 32          # ... and its most rows: the rows it holds when a write hangs

COLUMNS = (
    "unix_time_s", "t_s", "cycle", "state", "t_traj_s",
    "x_desired_m", "y_desired_m", "theta_desired_rad", "speed_desired_mps",
    "omega_desired_radps",
    "x_m", "y_m", "theta_rad", "vx_mps", "vy_mps", "omega_radps",
    "model_x_m", "model_y_m", "model_tread_m",
    "error_x_m", "error_y_m", "error_theta_rad", "error_m",
    "setpoint_right_mps", "setpoint_left_mps", "track_right_mps", "track_left_mps",
    "lateness_us", "compute_us", "deadlines_missed",
)
HEADER = ",".join(COLUMNS) + "\n"
TYPICAL_ROW_BYTES = 276  # a tracking cycle's row (make bench: telemetry_bytes_per_row)

_DESIRED = ",%.4f,%.6f,%.6f,%.6f,%.6f,%.6f"
_ESTIMATE = ",%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f"
_ERRORS = ",%.6f,%.6f,%.6f,%.6f"
_SETPOINT = ",%.6f,%.6f"
_TRACK = ",%.6f,%.6f"
_TIMING = ",%.1f,%.1f,%d\n"
_NO_DESIRED, _NO_ESTIMATE, _NO_ERRORS, _NO_TRACK = ",,,,,,", "," * 9, ",,,,", ",,"


def body_frame_errors(xd: float, yd: float, thd: float, x: float, y: float,
                      th: float) -> tuple[float, float, float, float]:
    """(e_x, e_y, e_θ, |e|): p_od − p̂ in the vehicle frame Σ_R (along, lateral), heading
    error wrapped to (−π, π], and the distance |p_od − p̂| (Figure 6's position error)."""
    e_x, e_y = to_body(xd - x, yd - y, th)
    return e_x, e_y, wrap_angle(thd - th), position_error_m(xd, yd, x, y)


def format_row(record: CycleRecord, cycle: int, lateness_s: float, compute_s: float,
               missed: int, unix_s: float) -> str:
    """One CSV line (COLUMNS) for one cycle, whose UNIX time is `unix_s`."""
    d, e, sp, tr = record.desired, record.estimate, record.setpoint, record.track
    text = f"{unix_s:.6f},{record.t_s:.6f},{cycle},{record.state}"
    text += _NO_DESIRED if d is None else _DESIRED % (
        d.t_s, d.x_m, d.y_m, d.theta_rad, d.speed_mps, d.omega_radps)
    if e is None:
        text += _NO_ESTIMATE
    else:
        p, b, m = e.pose, e.body, e.model
        text += _ESTIMATE % (p.x_m, p.y_m, p.theta_rad, b.vx_mps, b.vy_mps, b.omega_radps,
                             m.x_m, m.y_m, m.tread_m)
    text += _NO_ERRORS if d is None or e is None else _ERRORS % body_frame_errors(
        d.x_m, d.y_m, d.theta_rad, e.pose.x_m, e.pose.y_m, e.pose.theta_rad)
    text += _SETPOINT % (sp.right_mps, sp.left_mps)
    text += _NO_TRACK if tr is None else _TRACK % (tr.right_speed_mps, tr.left_speed_mps)
    return text + _TIMING % (lateness_s * 1e6, compute_s * 1e6, missed)


class RotatingCsv:
    """A CSV file of at most `max_bytes`, with its header on every part, `files_kept` in all.

    Total size on disk ≤ files_kept × max_bytes (each line is shorter than a file).
    """

    def __init__(self, path: Path, max_bytes: int, files_kept: int,
                 header: str = HEADER) -> None:
        if max_bytes <= 2 * len(header):
            raise ValueError(f"max_bytes {max_bytes} leaves no room for rows after the header")
        self.path = path
        self.max_bytes = max_bytes
        self.files_kept = files_kept
        self.header = header
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists() and path.stat().st_size > 0:
            shift_parts(self.path, self.files_kept)
        self._open()

    def _open(self) -> None:
        """Open the current part: a new one with its header, or (after a failed rotation)
        the one still there, appended to."""
        self._file = open(self.path, "a", encoding="ascii", newline="")  # noqa: SIM115
        self.size = self._file.tell()
        if self.size == 0:
            self._file.write(self.header)
            self.size = len(self.header)

    def rotate(self) -> None:
        self._file.close()
        shift_parts(self.path, self.files_kept)
        self._open()

    def write(self, lines: list[str]) -> None:
        """Append whole lines, starting a new part before a line that would overflow."""
        if self._file.closed:  # a rotation failed (disk full, read-only): try again
            self._open()
        chunk: list[str] = []
        for line in lines:
            if self.size + len(line) > self.max_bytes:
                self._file.write("".join(chunk))
                chunk = []
                self.rotate()
            chunk.append(line)
            self.size += len(line)
        self._file.write("".join(chunk))

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class TelemetryLog:
    """The loop's `append` into a bounded ring; a writer thread into `sink` (a RotatingCsv or
    anything with write(lines), flush() and close()); and the CanLog, if any, to close.

    A row's UNIX time is its cycle's real CLOCK_MONOTONIC time (its world time t_s under the
    run's `world` timebase, daemon/runtime/timebase.py) plus the UNIX − monotonic offset.
    """

    def __init__(self, sink: RotatingCsv, buffer_rows: int = 8192, every_n_cycles: int = 1,
                 can_log: CanLog | None = None, world: Timebase = REAL_TIME) -> None:
        self.sink = sink
        self.can_log = can_log
        self.every_n_cycles = every_n_cycles
        self.world = world
        self.unix_offset_s = time.time() - time.monotonic()
        self._slots: list[tuple | None] = [None] * buffer_rows
        self._size = buffer_rows
        self._head = 0  # written by the loop thread only
        self._tail = 0  # written by the writer thread only
        self.dropped = 0      # ring full: counted by the loop thread
        self.rows_lost = 0    # write failed: counted by the writer thread
        self.rows_written = 0
        self.write_errors = 0
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name="telemetry-writer", daemon=True)
        self._thread.start()

    def append(self, record: CycleRecord, cycle: int, lateness_s: float, compute_s: float,
               missed: int) -> None:
        """Loop thread, each cycle: keep the row for the writer, or count it dropped."""
        if cycle % self.every_n_cycles:
            return
        head = self._head
        if head - self._tail >= self._size:
            self.dropped += 1
            return
        self._slots[head % self._size] = (record, cycle, lateness_s, compute_s, missed)
        self._head = head + 1
        if self._head % WAKE_ROWS == 0:
            self._wake.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(FLUSH_INTERVAL_S)
            self._wake.clear()
            self._drain(DRAIN_BUDGET_S)
        while self._drain(math.inf):
            pass

    def _drain(self, budget_s: float) -> bool:
        """Format and write what the loop has stored, for at most budget_s and DRAIN_ROWS
        rows; whether rows are left."""
        head, tail = self._head, self._tail
        end = min(head, tail + DRAIN_ROWS)
        until = time.perf_counter() + budget_s
        lines = []
        while tail < end and time.perf_counter() < until:
            k = tail % self._size
            row = self._slots[k]
            lines.append(format_row(*row, self.world.real_s(row[0].t_s) + self.unix_offset_s))
            self._slots[k] = None
            tail += 1
        self._tail = tail
        if lines:
            self._write(lines)
        self._write(None)
        return tail < head

    def _write(self, lines: list[str] | None) -> None:
        """Write a block (None: flush); a failing disk loses the block, counted and logged."""
        try:
            if lines is None:
                self.sink.flush()
            else:
                self.sink.write(lines)
                self.rows_written += len(lines)
        except OSError as exc:
            if self.write_errors == 0:
                log.error("telemetry write to %s failed: %s (rows are dropped and counted)",
                          getattr(self.sink, "path", "the sink"), exc)
            self.write_errors += 1
            self.rows_lost += len(lines or ())

    def close(self, timeout_s: float = 2.0) -> None:
        """Write what is buffered and close; gives up after timeout_s on a hung disk."""
        if self.can_log is not None:
            self.can_log.close()
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.error("telemetry writer still blocked after %.1f s: %d rows not written",
                      timeout_s, self._head - self._tail)
            return
        try:
            self.sink.close()
        except OSError as exc:
            log.error("telemetry close failed: %s", exc)

    def counters(self) -> dict[str, int]:
        return {"telemetry_rows": self.rows_written,
                "telemetry_dropped": self.dropped + self.rows_lost,
                "telemetry_write_errors": self.write_errors}


def open_telemetry(section: TelemetrySection, path: Path | None, can_log: Path | None = None,
                   bus_kwargs: dict[str, object] | None = None,
                   world: Timebase = REAL_TIME) -> TelemetryLog | None:
    """The configured log at `path` (None: off), writer started, and with `can_log` the CAN
    traffic of the bus `bus_kwargs` names; `world` is the run's timebase. A path that cannot
    be created is a ConfigError naming it: the daemon refuses to start (exit 78) rather than
    run blind."""
    if path is None:
        return None
    max_bytes = int(section.max_file_mb * 1e6)
    try:
        sink = RotatingCsv(path, max_bytes, section.files_kept)
    except OSError as exc:
        raise ConfigError(f"telemetry.path {str(path)!r}: cannot write: {exc.strerror}") from exc
    traffic = None
    if can_log is not None:
        try:
            traffic = CanLog(bus_kwargs or {}, can_log, max_bytes, section.files_kept)
        except OSError as exc:
            sink.close()
            raise ConfigError(f"telemetry.can_log {str(can_log)!r}: cannot write: "
                              f"{exc.strerror}") from exc
    log.info("telemetry to %s (%.0f MB × %d files, every %d cycle(s))", path,
             section.max_file_mb, section.files_kept, section.every_n_cycles)
    return TelemetryLog(sink, section.buffer_rows, section.every_n_cycles, can_log=traffic,
                        world=world)
