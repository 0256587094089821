"""Telemetry: per-cycle CSV with bounded size and rotation, a loop that never waits for the
disk, the `telemetry:` config section, and `crawlerd plot` on a log from a real run."""

import csv
import json
import math
import re
import textwrap
import threading
import time
from dataclasses import replace

import can
import pytest

from daemon import exit_codes
from daemon.cli import main
from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.config.yamlconf import ConfigError
from daemon.core.kinematics import VirtualModel
from daemon.core.trajectory import DesiredState
from daemon.estimation.interface import Estimate
from daemon.runtime.loop import CycleRecord
from daemon.runtime.timebase import Timebase
from daemon.telemetry.plot import draw_telemetry
from daemon.telemetry.reader import read_log
from daemon.telemetry.writer import (
    COLUMNS,
    DRAIN_ROWS,
    HEADER,
    TYPICAL_ROW_BYTES,
    RotatingCsv,
    TelemetryLog,
    format_row,
    open_telemetry,
)
from drivers.ports.samples import BodyVelocity, CrawlerSetpoint, Pose, TrackSample


def record(i: int) -> CycleRecord:
    """Cycle i of a vehicle driving along x at 0.5 m/s, 1 ms apart."""
    t = 100.0 + i * 1e-3
    x = 0.5 * i * 1e-3
    desired = DesiredState(i * 1e-3, x + 0.01, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
    estimate = Estimate(t, Pose(x_m=x, y_m=0.002, theta_rad=0.01),
                        BodyVelocity(vx_mps=0.5, vy_mps=0.0, omega_radps=0.0),
                        VirtualModel(0.01, -0.02, 0.4))
    return CycleRecord(t, desired, estimate, CrawlerSetpoint(left_mps=0.49, right_mps=0.51),
                       TrackSample(t_s=t, left_speed_mps=0.49, right_speed_mps=0.5), "tracking")


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def fill(log: TelemetryLog, n: int, first: int = 1) -> None:
    for i in range(first, first + n):
        log.append(record(i), i, 20e-6, 150e-6, 0)


def test_a_row_has_every_column_with_its_unit_and_empty_fields_for_what_the_cycle_lacked():
    line = format_row(CycleRecord(5.0, None, None, CrawlerSetpoint(left_mps=0.0, right_mps=0.0),
                                  None, "stopping"),
                      7, 12e-6, 300e-6, 1, 1005.0)
    fields = dict(zip(COLUMNS, line.rstrip("\n").split(","), strict=True))
    assert fields["unix_time_s"] == "1005.000000" and fields["cycle"] == "7"
    assert fields["state"] == "stopping"
    assert fields["x_desired_m"] == fields["x_m"] == fields["error_m"] == ""
    assert fields["track_left_mps"] == ""
    assert (fields["lateness_us"], fields["compute_us"], fields["deadlines_missed"]) == \
        ("12.0", "300.0", "1")


@pytest.mark.parametrize("dilation", [1.0, 4.0])
def test_the_unix_time_column_is_the_wall_clock_of_the_cycle_under_any_time_dilation(
        tmp_path, dilation):
    world = Timebase(dilation)
    log = TelemetryLog(RotatingCsv(tmp_path / "t.csv", 10_000_000, 1), world=world)
    wall_s = time.time()
    log.append(replace(record(1), t_s=world.clock()), 1, 0.0, 0.0, 0)
    log.close()
    (row,) = rows_of(tmp_path / "t.csv")
    assert abs(float(row["unix_time_s"]) - wall_s) < 0.05


def test_errors_are_in_the_vehicle_frame():
    # heading +90°, desired 1 m ahead of it (at +y): all along-track error, no lateral
    r = CycleRecord(0.0, DesiredState(0.0, 0.0, 1.0, math.pi / 2 + 0.1, 0.5, 0, 0, 0),
                    Estimate(0.0, Pose(x_m=0.0, y_m=0.0, theta_rad=math.pi / 2),
                             BodyVelocity(vx_mps=0, vy_mps=0, omega_radps=0),
                             VirtualModel(0, 0, 0.34)),
                    CrawlerSetpoint(left_mps=0, right_mps=0), None)
    fields = dict(zip(COLUMNS, format_row(r, 1, 0, 0, 0, 0).split(","), strict=True))
    assert float(fields["error_x_m"]) == pytest.approx(1.0)
    assert float(fields["error_y_m"]) == pytest.approx(0.0, abs=1e-6)
    assert float(fields["error_theta_rad"]) == pytest.approx(0.1)
    assert float(fields["error_m"]) == pytest.approx(1.0)


def test_rotation_bounds_the_size_keeps_n_files_each_with_its_header(tmp_path):
    path = tmp_path / "telemetry.csv"
    log = TelemetryLog(RotatingCsv(path, 20_000, 3), buffer_rows=4096)
    fill(log, 3000)
    log.close()
    files = sorted(tmp_path.iterdir())
    assert [f.name for f in files] == ["telemetry.1.csv", "telemetry.2.csv", "telemetry.csv"]
    for f in files:
        assert f.stat().st_size <= 20_000
        assert f.read_text().startswith(HEADER)
    kept = [int(r["cycle"]) for f in (files[1], files[0], files[2]) for r in rows_of(f)]
    assert kept == list(range(3001 - len(kept), 3001))  # oldest dropped, the rest in order
    assert log.counters() == {"telemetry_rows": 3000, "telemetry_dropped": 0,
                              "telemetry_write_errors": 0}


def test_a_previous_runs_log_is_kept_as_part_one_and_plot_reads_the_last_run(tmp_path):
    path = tmp_path / "telemetry.csv"
    for n in (500, 300):  # two runs: a restart begins again at cycle 1
        log = TelemetryLog(RotatingCsv(path, 10_000_000, 4))
        fill(log, n)
        log.close()
    assert len(rows_of(tmp_path / "telemetry.1.csv")) == 500
    run = read_log(path)
    assert (len(run), run.runs_in_files, len(run.files)) == (300, 2, 2)
    assert run.columns["cycle"][0] == 1 and run.columns["cycle"][-1] == 300


def test_plot_reads_every_rotated_part_in_order(tmp_path):
    path = tmp_path / "telemetry.csv"
    log = TelemetryLog(RotatingCsv(path, 50_000, 10))
    fill(log, 1000)
    log.close()
    run = read_log(path)
    assert len(run.files) > 3
    assert list(run.columns["cycle"]) == list(range(1, 1001))
    assert run.states[0] == "tracking"


def test_every_nth_cycle(tmp_path):
    log = TelemetryLog(RotatingCsv(tmp_path / "t.csv", 10_000_000, 1), every_n_cycles=10)
    fill(log, 1000)
    log.close()
    assert [int(r["cycle"]) for r in rows_of(tmp_path / "t.csv")] == list(range(10, 1001, 10))


class HungDisk(RotatingCsv):
    """A disk whose writes hang until `release` is set (an NFS mount gone, a dying card)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.release = threading.Event()
        self.entered = threading.Event()

    def write(self, lines):
        self.entered.set()
        self.release.wait()
        super().write(lines)


def test_a_hung_disk_never_blocks_the_loop_rows_are_dropped_and_counted(tmp_path):
    sink = HungDisk(tmp_path / "t.csv", 10_000_000, 1)
    log = TelemetryLog(sink, buffer_rows=256)
    fill(log, 10)
    assert sink.entered.wait(10)  # the writer is stuck in a write
    fill(log, 5000, first=11)  # the loop goes on: were it waiting for the disk, this would hang
    stuck = log.counters()
    assert 5010 - 256 - DRAIN_ROWS <= stuck["telemetry_dropped"] <= 5010 - 256
    sink.release.set()
    log.close()
    c = log.counters()
    assert c["telemetry_rows"] + c["telemetry_dropped"] == 5010
    assert len(rows_of(tmp_path / "t.csv")) == c["telemetry_rows"]


class FullDisk(RotatingCsv):
    def write(self, lines):
        raise OSError(28, "No space left on device")


def test_a_full_disk_is_counted_not_raised(tmp_path):
    log = TelemetryLog(FullDisk(tmp_path / "t.csv", 10_000_000, 1))
    fill(log, 100)
    log.close()
    c = log.counters()
    assert c["telemetry_dropped"] == 100 and c["telemetry_write_errors"] >= 1


def config_with(tmp_path, telemetry: str):
    """config/default.yaml with its telemetry section replaced."""
    text = (config_dir() / "default.yaml").read_text().replace(
        "scenarios/s_curve.yaml", str(config_dir() / "scenarios" / "s_curve.yaml"))
    text = text[:text.index("\ntelemetry:") + 1]
    path = tmp_path / "c.yaml"
    path.write_text(text + textwrap.dedent(telemetry))
    return path


@pytest.mark.parametrize(("telemetry", "expected"), [
    ("telemetry:\n  files_kept: 0\n", r"c.yaml:\d+: telemetry.files_kept = 0: .*greater than"),
    ("telemetry:\n  max_mb: 5\n", r"c.yaml:\d+: unknown key 'telemetry.max_mb'"),
    ("telemetry:\n  max_file_mb: .inf\n", r"telemetry.max_file_mb = inf"),
    ("telemetry:\n  every_n_cycles: 0.5\n", r"telemetry.every_n_cycles = 0.5"),
    ("telemetry:\n  buffer_rows: 8\n", r"telemetry.buffer_rows = 8: .*greater than or equal"),
    ("telemetry:\n  path: ''\n", r"telemetry.path = '': .*a file path, or null"),
    ("telemetry:\n  path: t.log\n  can_log: t.log\n", r"same file \(.t.log.\)"),
    ("telemetry:\n  can_log: can.log\n", r"can_log is written with the per-cycle log"),
    ("telemetry:\n  path: t.csv\n  can_log: can.txt\n",
     r"telemetry.can_log = .can.txt.: .*\*.log"),
])
def test_bad_telemetry_settings_are_explained(tmp_path, telemetry, expected):
    with pytest.raises(ConfigError) as info:
        load_config(config_with(tmp_path, telemetry))
    assert re.search(expected, str(info.value)), str(info.value)


def test_a_telemetry_path_that_cannot_be_written_refuses_the_start(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    path = config_with(tmp_path, f"telemetry:\n  path: {tmp_path / 'file' / 't.csv'}\n")
    with pytest.raises(ConfigError, match=r"telemetry.path .*cannot write"):
        open_telemetry(load_config(path).telemetry, tmp_path / "file" / "t.csv")
    assert main(["run", "--config", str(path), "--duration", "1"]) == exit_codes.CONFIG
    assert "telemetry.path" in capsys.readouterr().err


def test_plot_refuses_a_missing_or_garbled_log(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "none.csv"), "--quiet"]) == exit_codes.NOINPUT
    bad = tmp_path / "bad.csv"
    bad.write_text(HEADER + format_row(record(1), 1, 0, 0, 0, 0) + "1,2,3\n"
                   + format_row(record(2), 2, 0, 0, 0, 0))
    assert main(["plot", str(bad), "--quiet"]) == exit_codes.DATAERR
    assert "bad.csv:3: 3 fields, expected 30" in capsys.readouterr().err
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    assert main(["plot", str(tmp_path / "other.csv"), "--quiet"]) == exit_codes.DATAERR
    assert "not a crawlerd telemetry log" in capsys.readouterr().err


def test_a_last_line_cut_short_by_a_kill_is_skipped(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text(HEADER + "".join(format_row(record(i), i, 0, 0, 0, 0) for i in (1, 2))
                    + format_row(record(3), 3, 0, 0, 0, 0)[:40])
    run = read_log(path)
    assert (len(run), run.skipped_lines) == (2, 1)


@pytest.mark.slow
def test_plot_from_the_log_of_a_real_demo_run(tmp_path, capsys):
    summary = tmp_path / "summary.json"
    config = config_with(tmp_path, "telemetry:\n  path: t.csv\n  can_log: can.log\n")
    assert main(["demo", "--config", str(config), "--duration", "3", "--out", str(tmp_path),
                 "--json", str(summary), "--quiet"]) == 0
    s = json.loads(summary.read_text())
    frames = [m.arbitration_id for m in can.LogReader(tmp_path / "can.log")]
    # both directions: the drives' TPDO1 and the daemon's RPDO1 and heartbeat (node 127)
    assert {0x181, 0x182, 0x201, 0x202, 0x77F} <= set(frames)
    log = tmp_path / "telemetry.csv"
    rows = rows_of(log)
    assert len(rows) == s["telemetry_rows"] == s["cycles"] - s["telemetry_dropped"]
    cycles = [int(r["cycle"]) for r in rows]
    assert cycles == list(range(1, s["cycles"] + 1))  # every cycle, in order (none dropped)
    assert any(r["x_desired_m"] and r["x_m"] for r in rows)  # it tracked (a loaded machine
    # may make the drives quick-stop early: the log is then of that shorter run)
    capsys.readouterr()
    assert main(["plot", str(log), "--out", str(tmp_path / "p.png"), "--quiet"]) == 0
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "rows from 1 file(s)" in capsys.readouterr().out
    run = read_log(log)
    fig = draw_telemetry(run.columns, "demo")
    desired, estimated = fig.axes[0].get_lines()[:2]
    xs = [float(r["x_m"]) if r["x_m"] else math.nan for r in rows]
    assert estimated.get_xdata() == pytest.approx(xs, nan_ok=True)
    assert desired.get_ydata() == pytest.approx(
        [float(r["y_desired_m"]) if r["y_desired_m"] else math.nan for r in rows], nan_ok=True)


def test_check_config_tells_the_disk_rate_and_how_far_back_the_files_reach(tmp_path, capsys):
    assert abs(len(format_row(record(1000), 1000, 20e-6, 150e-6, 0, 1.8e9))
               - TYPICAL_ROW_BYTES) < 0.1 * TYPICAL_ROW_BYTES
    path = config_with(tmp_path, "telemetry:\n  path: t.csv\n  max_file_mb: 10\n"
                                 "  files_kept: 3\n  every_n_cycles: 10\n  buffer_rows: 500\n")
    assert main(["check-config", str(path)]) == 0
    out = capsys.readouterr().out
    mb_per_s = 100 * TYPICAL_ROW_BYTES / 1e6
    assert f"telemetry_mb_per_s: {round(mb_per_s, 3)}" in out
    assert f"telemetry_history_min: {round(30 / mb_per_s / 60, 1)}" in out
    assert "telemetry_buffer_s: 5.0" in out  # 500 rows at 100 rows/s
