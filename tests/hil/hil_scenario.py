"""The HIL run: `crawlerd run` and `crawlerd sim` as separate processes on one CAN bus.

Run where the daemon config's bus exists: SocketCAN vcan0 inside the VM of run_in_vm.py
(or on a host with vcan), or, with configs naming `udp_multicast`, inside a loopback-only
network namespace (tests/netns.py). python-can's logger records the bus for the whole run
(candump format, OUT/can.log).

Phase "track": crawlerd sim (truth into OUT/truth-track.csv) and crawlerd run for --duration
s, which stops on its own: ramp to zero, drives disabled, exit 0. Checks: the daemon's exit
status; the tracks at rest and both drives disabled at the end, with no quick stop or fault
on the way; over the tracking window, the largest distance of the true position from the
desired path at most --max-path-error, the RMS of |truth − trajectory(t − start_s)| at
most --max-rms (the daemon's start_s is on the world clock, which the processes share; that
error is rms_position_error_m, scored as crawlerd demo scores), and the world time the
simulator skipped (sim_frozen_s) at most --max-frozen.

Phase "kill": a fresh simulator and daemon; --kill-after s into tracking, SIGKILL the
daemon. The truth (OUT/truth-kill.csv) must show both tracks moving at the kill, then at
rest, in quick stop, within the drives' consumer heartbeat timeout + the quick-stop ramp
from the speed at the kill + --kill-margin; kill_stop_after_ms is the figure.

At the end the candump log must replay with can.LogReader and hold the RPDOs, TPDO1s,
SYNC and the daemon's heartbeat of the configured nodes (and, after a kill, the drives'
heartbeat-lost EMCY: kill_emcy_after_last_heartbeat_ms, from the daemon's last heartbeat on
the bus to the later of the two, is when the drives' consumers fired and began their quick
stops, the consumer timeout + their detection latency; kill_emcy_first_after_last_heartbeat_ms,
to the earlier, must not be below the consumer timeout: the emulated drive stamps a heartbeat
when it takes it off the bus, never before it arrived). The last stdout line is the summary
as JSON; exit 0 only if all passed.

Under emulation a process needs ~20 s for its imports, so the children start before this
script imports anything heavy, and each phase starts the simulator and the daemon together:
the daemon is `crawlerd run` (daemon.cli.main, what the console script calls) in an
interpreter that has done its imports and waits for a go line on stdin, given once the
simulator is up (``--daemon`` below). The plant's numba kernels load from the cache
`setup_vm.sh` built on the host for a generic CPU (tests/hil/numba_cache.py); without it
the first simulator compiles them (~2 min under TCG) into the guest's HOME.

Time dilation (--time-dilation D, daemon/runtime/timebase.py): both processes run their
world D times slower than real time, and every figure here is in world seconds (the candump
log's real times are divided by D). Under TCG the plant steps 1.5-5x slower than real time,
so at D = 1 the simulator froze its world for much of the run (sim_frozen_s) and the vehicle
lagged along the path (rms_position_error_m 0.15-0.9 m); run_in_vm.py's guest runs at
GUEST_TIME_DILATION, where the simulator keeps world time (sim_frozen_s 0, RMS 7 mm).

The path bound checks that the vehicle follows the path, whatever its lag in time: 0.5 m is
above every run of this config seen (0.01-0.31 m, the largest at D = 1 in the guest) and
below what a vehicle that drives straight (0.84 m) or turns the wrong way (1.63 m) reaches
in 12 s. The error in time, --max-rms, 0.3 m (a lockstep evaluation of the config: 1.1 cm;
live on a shared 2-core host: 0.5-17 cm, the EKF drifting when the host is loaded), and
--max-frozen, 0.5 s: a run whose simulator fell behind says nothing about tracking in time.

    python tests/hil/hil_scenario.py --out DIR [--config config/hil.yaml]
        [--sim-config config/hil-sim.yaml] [--duration 12] [--phase all|track|kill]
        [--max-rms M] [--max-frozen S] [--time-dilation D]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if not __package__:  # run as a script: make the `tests.hil` package importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from daemon.runtime.timebase import REAL_TIME, Timebase
from tests.hil import numba_cache
from tests.hil.run_in_vm import DILATION_ENV

if TYPE_CHECKING:
    from daemon.config.schema import CrawlerdConfig
    from daemon.core.trajectory import SplineTrajectory
    from sim.hardware.truth_trace import TruthRow

REPO = Path(__file__).resolve().parents[2]
CRAWLERD = str(Path(sys.executable).parent / "crawlerd")
START_TIMEOUT_S = 240.0  # a process importing numpy/scipy/numba takes 20-40 s under TCG
STOP_TIMEOUT_S = 60.0
POLL_S = 0.05
AT_REST_MPS = 1e-3  # belt speed below this is standing (an encoder count is 4.6 µm)
REST_HELD_S = 0.5  # "at rest" must hold this long to the end of the trace
SETTLE_S = 1.5  # the simulator's steps, standing, take up to ~0.6 s in the guest
MIN_KILL_SPEED_MPS = 0.1  # the tracks must be moving when the daemon is killed
SIM_READY = "crawlerd.sim: running"
DAEMON_ROLE = "--daemon"  # argv[1] of the preloaded daemon process
PRELOADED = "hil: daemon preloaded"
DAEMON_TRACKING = "tracking at"
LOGGER_READY = "Can Logger"
ENABLED = "operation enabled"
DISABLED = "switch on disabled"
QUICK_STOP = "quick stop active"
# The log's timestamps (the kernel's CLOCK_REALTIME) against the drives' clock (the simulator's
# CLOCK_MONOTONIC): NTP slews them apart by at most 500 ppm, 0.25 ms over a 0.5 s timeout.
CLOCKS_AGREE_MS = 0.5
DAEMON_FIGURES = ("loop_rate_hz", "period_jitter_p99_us", "deadline_misses", "cycles",
                  "can_frames_rx", "can_frames_tx", "rejected_frames", "cycle_compute_p99_us")


class PhaseError(RuntimeError):
    """A process did not start, stop or report as it should."""


@dataclass
class Child:
    """A process of the run, its stdout and stderr in OUT/<name>.log."""

    name: str
    proc: subprocess.Popen
    log: Path

    def wait_for(self, needle: str, timeout_s: float = START_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while needle not in self.log.read_text(errors="replace"):
            if self.proc.poll() is not None:
                raise PhaseError(f"{self.name} exited {self.proc.returncode} before "
                                 f"{needle!r} (see {self.log})")
            if time.monotonic() > deadline:
                raise PhaseError(f"{self.name}: no {needle!r} within {timeout_s:g} s")
            time.sleep(POLL_S)

    def go(self) -> None:
        """Let a preloaded daemon start (it waits for this line on stdin)."""
        self.proc.stdin.write(b"go\n")
        self.proc.stdin.close()

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = STOP_TIMEOUT_S) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise PhaseError(f"{self.name} did not stop within {timeout_s:g} s") from None

    def end(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def spawn(name: str, argv: list[str], out: Path, env: dict[str, str], stdin: int | None = None
          ) -> Child:
    log = out / f"{name}.log"
    with log.open("wb") as f:
        proc = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, env=env, cwd=REPO,
                                stdin=subprocess.DEVNULL if stdin is None else stdin)
    return Child(name, proc, log)


def preloaded_daemon(argv: list[str]) -> int:
    """`crawlerd ARGV`, with the modules `crawlerd run` imports loaded before the go line."""
    from daemon import cli
    from daemon.service import daemon  # noqa: F401
    from sim.scenario import files  # noqa: F401

    print(PRELOADED, flush=True)
    if sys.stdin.readline().strip() != "go":
        return 2
    return cli.main(argv)


@dataclass(frozen=True)
class Bounds:
    """The tracking phase's pass bounds (module doc)."""

    path_m: float
    rms_m: float
    frozen_s: float


@dataclass(frozen=True)
class Setup:
    out: Path
    config_path: Path
    sim_config: Path
    duration_s: float
    env: dict[str, str]
    world: Timebase  # the processes' world time (--time-dilation)

    @property
    def report(self) -> Path:
        return self.out / "daemon.json"

    def start(self, phase: str) -> tuple[Child, Child]:
        """The simulator and a preloaded daemon of one phase, importing side by side."""
        truth = self.out / f"truth-{phase}.csv"
        dilation = ("--time-dilation", f"{self.world.dilation:g}")
        sim = spawn(f"sim-{phase}", [CRAWLERD, "sim", "--config", str(self.sim_config),
                                     "--truth", str(truth), *dilation], self.out, self.env)
        extra = ("--duration", f"{self.duration_s:g}", "--json", str(self.report)) \
            if phase == "track" else ()
        daemon = spawn(f"daemon-{phase}",
                       [sys.executable, "-u", str(Path(__file__).resolve()), DAEMON_ROLE, "run",
                        "--config", str(self.config_path), *dilation, *extra],
                       self.out, self.env, stdin=subprocess.PIPE)
        return sim, daemon

    def logger(self, config: CrawlerdConfig) -> Child:
        c = config.can
        return spawn("can-logger", [sys.executable, "-u", "-m", "can.logger", "-i", c.interface,
                                    "-c", c.channel, "-f", str(self.out / "can.log")],
                     self.out, self.env)


def go_when_ready(sim: Child, daemon: Child) -> None:
    sim.wait_for(SIM_READY)
    daemon.wait_for(PRELOADED)
    daemon.go()


def speed(row: TruthRow) -> float:
    return max(abs(row.left_mps), abs(row.right_mps))


# ---- phase "track" ------------------------------------------------------------------------

def path_errors(trajectory: SplineTrajectory, window: list[TruthRow]) -> list[float]:
    """Distance of each true position from the desired path (sampled every 20 ms, 8 mm
    apart at 0.4 m/s): the cross-track error, whatever the vehicle's lag along the path."""
    import numpy as np

    times = np.arange(trajectory.start_s, trajectory.end_s, 0.02)
    path = np.array([(d.x_m, d.y_m) for d in map(trajectory.at, times)])
    errors = []
    for row in window:
        errors.append(float(np.hypot(path[:, 0] - row.x_m, path[:, 1] - row.y_m).min()))
    return errors


def rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else math.nan


def tracking_errors(trajectory: SplineTrajectory, window: list[TruthRow], start_s: float
                    ) -> list[float]:
    """|p_o − p_od(t − start_s)| at each truth row of the window (as crawlerd demo scores)."""
    errors = []
    for row in window:
        t = trajectory.start_s + row.t_s - start_s
        if t <= trajectory.end_s:
            d = trajectory.at(t)
            errors.append(math.hypot(d.x_m - row.x_m, d.y_m - row.y_m))
    return errors


def run_track(setup: Setup, sim: Child, daemon: Child, trajectory: SplineTrajectory,
              bounds: Bounds) -> tuple[dict, list[str]]:
    from sim.hardware.truth_trace import read_truth

    go_when_ready(sim, daemon)
    world = setup.world
    status = daemon.proc.wait(timeout=world.real_s(setup.duration_s) + 2 * START_TIMEOUT_S)
    time.sleep(world.real_s(SETTLE_S))  # the truth records the tracks standing after the exit
    sim_status = sim.stop()
    failures = [] if status == 0 else [f"daemon exited {status} (see {daemon.log})"]
    if sim_status != 0:
        failures.append(f"simulator exited {sim_status} (see {sim.log})")
    if status != 0:
        return {}, failures
    stats = json.loads(setup.report.read_text())
    truth = read_truth(setup.out / "truth-track.csv")
    start = stats["start_s"]
    window = [r for r in truth if start <= r.t_s <= start + setup.duration_s]
    errors = tracking_errors(trajectory, window, start)
    off_path = path_errors(trajectory, window)
    if not max(off_path, default=math.nan) <= bounds.path_m:
        failures.append(f"{max(off_path, default=math.nan):.4f} m from the path at most, over "
                        f"{len(off_path)} samples, bound {bounds.path_m} m")
    if not rms(errors) <= bounds.rms_m:
        failures.append(f"RMS position error {rms(errors):.4f} m over {len(errors)} samples, "
                        f"bound {bounds.rms_m} m")
    frozen = window[-1].frozen_s - window[0].frozen_s if window else math.nan
    if not frozen <= bounds.frozen_s:
        failures.append(f"the simulator froze its world for {frozen:.3f} s of the tracking "
                        f"run, bound {bounds.frozen_s} s: it fell behind real time (raise "
                        "--time-dilation)")
    failures += clean_stop_problems(truth)
    achieved = stats["loop_rate_hz"] * stats["cycles"] / max(
        1, stats["cycles"] + stats["deadline_misses"])
    return {"rms_position_error_m": round(rms(errors), 4),
            "max_position_error_m": round(max(errors, default=math.nan), 4),
            "rms_bound_m": bounds.rms_m, "path_error_rms_m": round(rms(off_path), 4),
            "path_error_max_m": round(max(off_path, default=math.nan), 4),
            "path_bound_m": bounds.path_m, **{k: stats[k] for k in DAEMON_FIGURES},
            "loop_rate_achieved_hz": round(achieved, 2), "sim_frozen_s": round(frozen, 3),
            "frozen_bound_s": bounds.frozen_s}, failures


def clean_stop_problems(truth: list[TruthRow]) -> list[str]:
    """The daemon's own stop: both tracks at rest and disabled at the end, and the drives
    never quick-stopped or faulted (that would be the heartbeat consumer or a fault)."""
    if not truth:
        return ["the simulator wrote no truth"]
    last = truth[-1]
    problems = []
    if speed(last) >= AT_REST_MPS:
        problems.append(f"tracks still moving at the end: {last}")
    if (last.left_state, last.right_state) != (DISABLED, DISABLED):
        problems.append(f"drives not disabled at the end: {last.left_state}, "
                        f"{last.right_state}")
    states = {s for row in truth for s in (row.left_state, row.right_state)}
    if ENABLED not in states:
        problems.append("the drives were never enabled")
    if states & {QUICK_STOP, "fault", "fault reaction active"}:
        problems.append(f"drive states seen during the tracking run: {sorted(states)}")
    return problems


# ---- phase "kill" -------------------------------------------------------------------------

def kill_bound_s(config: CrawlerdConfig, speed_mps: float, margin_s: float) -> float:
    """Heartbeat consumer timeout, then the quick-stop ramp (0x6085) from `speed_mps`."""
    d = config.drives
    return d.heartbeat.consumer_timeout_s + speed_mps / d.ramps.quick_stop_decel_mps2 + margin_s


def run_kill(setup: Setup, config: CrawlerdConfig, sim: Child, daemon: Child,
             kill_after_s: float, margin_s: float) -> tuple[dict, list[str]]:
    from sim.hardware.truth_trace import read_truth

    go_when_ready(sim, daemon)
    daemon.wait_for(DAEMON_TRACKING)
    time.sleep(setup.world.real_s(kill_after_s))
    killed_s = setup.world.clock()
    daemon.proc.kill()
    daemon.proc.wait(timeout=STOP_TIMEOUT_S)
    time.sleep(setup.world.real_s(kill_bound_s(config, config.limits.max_speed_mps, margin_s)
                                  + REST_HELD_S + SETTLE_S))
    sim_status = sim.stop()
    failures = [] if sim_status == 0 else [f"simulator exited {sim_status} (see {sim.log})"]
    truth = read_truth(setup.out / "truth-kill.csv")
    figures, problems = stop_after_kill(truth, killed_s, config, margin_s)
    return figures, failures + problems


def stop_after_kill(truth: list[TruthRow], killed_s: float, config: CrawlerdConfig,
                    margin_s: float) -> tuple[dict, list[str]]:
    """How long after the kill both tracks came to rest for good, against the bound."""
    before = [r for r in truth if r.t_s <= killed_s]
    if not before or truth[-1].t_s <= killed_s:
        return {}, ["the truth does not cover the kill"]
    at_kill = speed(before[-1])
    rest_s = None
    for row in reversed(truth):  # back from the end, to the last row still moving
        if speed(row) >= AT_REST_MPS:
            break
        rest_s = row.t_s
    bound = kill_bound_s(config, at_kill, margin_s)
    figures = {"kill_speed_mps": round(at_kill, 3), "kill_stop_bound_ms": round(bound * 1e3, 1)}
    problems = []
    if at_kill < MIN_KILL_SPEED_MPS:
        problems.append(f"the tracks were not moving at the kill ({at_kill:.3f} m/s)")
    if rest_s is None or truth[-1].t_s - rest_s < REST_HELD_S:
        return figures, [*problems, "the tracks did not come to rest after the kill"]
    figures["kill_stop_after_ms"] = round((rest_s - killed_s) * 1e3, 1)
    if rest_s - killed_s > bound:
        problems.append(f"tracks at rest {rest_s - killed_s:.3f} s after the kill, bound "
                        f"{bound:.3f} s")
    last = truth[-1]
    if (last.left_state, last.right_state) != (QUICK_STOP, QUICK_STOP):
        problems.append(f"drives not in quick stop after the kill: {last.left_state}, "
                        f"{last.right_state}")
    return figures, problems


# ---- the candump log ----------------------------------------------------------------------

def log_problems(path: Path, config: CrawlerdConfig, min_sync: int, killed: bool,
                 world: Timebase = REAL_TIME) -> tuple[dict, list[str]]:
    """Replay the candump log; count the frames the run must have put on the bus. The log's
    times are real ones: `world` turns them into world seconds."""
    import can

    from drivers.canopen.protocol import (
        COB_EMCY,
        COB_HEARTBEAT,
        COB_RPDO1,
        COB_SYNC,
        COB_TPDO1,
        EMCY_HEARTBEAT_LOST,
    )
    heartbeat_lost = EMCY_HEARTBEAT_LOST.to_bytes(2, "little")  # the EMCY frame's first bytes

    counts: Counter[int] = Counter()
    emcy_lost: dict[int, float] = {}  # node → its heartbeat-lost EMCY after the last heartbeat
    d = config.drives
    nodes = (d.left_node_id, d.right_node_id)
    heartbeat = COB_HEARTBEAT + d.heartbeat.daemon_node_id
    last_heartbeat = None
    for msg in can.LogReader(path):
        counts[msg.arbitration_id] += 1
        node = msg.arbitration_id - COB_EMCY
        if msg.arbitration_id == heartbeat:
            last_heartbeat = msg.timestamp
        elif (node in nodes and node not in emcy_lost and last_heartbeat is not None
              and bytes(msg.data[:2]) == heartbeat_lost):
            emcy_lost[node] = world.world_s(msg.timestamp - last_heartbeat)
    wanted = {"sync": COB_SYNC, "heartbeat": heartbeat}
    for side, node in zip(("left", "right"), nodes, strict=True):
        wanted[f"rpdo_{side}"] = COB_RPDO1 + node
        wanted[f"tpdo1_{side}"] = COB_TPDO1 + node
    found = {f"{name}_0x{cob:03X}": counts[cob] for name, cob in wanted.items()}
    problems = [f"no {name} frames in {path}" for name, n in found.items() if n == 0]
    if counts[COB_SYNC] < min_sync:
        problems.append(f"{counts[COB_SYNC]} SYNC frames in the log, the daemon sent {min_sync}")
    figures = {"log_frames": sum(counts.values()), **found}
    if killed and set(emcy_lost) != set(nodes):
        problems.append(f"heartbeat-lost EMCY (0x8130) from nodes {sorted(emcy_lost)}, "
                        f"expected {list(nodes)}")
    elif killed:
        # when the drives' consumers fired (and their quick stops began), on the bus's clock
        figures["kill_emcy_after_last_heartbeat_ms"] = round(max(emcy_lost.values()) * 1e3, 1)
        first_ms = figures["kill_emcy_first_after_last_heartbeat_ms"] = round(
            min(emcy_lost.values()) * 1e3, 1)
        consumer_ms = 1e3 * d.heartbeat.consumer_timeout_s
        if first_ms < consumer_ms - CLOCKS_AGREE_MS:
            problems.append(f"a drive's consumer fired {first_ms} ms after the daemon's last "
                            f"heartbeat, before its {consumer_ms:g} ms timeout")
    return figures, problems


# ---- the run ------------------------------------------------------------------------------

def run(args: argparse.Namespace) -> dict:
    from tests.hil.can_pingpong import wait_drained

    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    setup = Setup(out, args.config.resolve(), args.sim_config.resolve(), args.duration,
                  numba_cache.seed(dict(os.environ)), Timebase(args.time_dilation))
    phases = ("track", "kill") if args.phase == "all" else (args.phase,)
    began = time.monotonic()
    sim, daemon = setup.start(phases[0])  # before this process's own slow imports
    children = [sim, daemon]
    summary: dict = {"phases": list(phases), "time_dilation": setup.world.dilation}
    failures: list[str] = []
    try:
        from daemon.config.paths import resolve_config_path
        from daemon.config.schema import load_config
        from sim.scenario.files import load_scenario

        config = load_config(setup.config_path)
        logger = setup.logger(config)
        children.append(logger)
        logger.wait_for(LOGGER_READY)
        if "track" in phases:
            trajectory = load_scenario(resolve_config_path(config.trajectory.scenario,
                                                          setup.config_path))
            figures, problems = run_track(setup, sim, daemon, trajectory.trajectory,
                                          Bounds(args.max_path_error, args.max_rms,
                                                 args.max_frozen))
            summary.update(figures)
            failures += problems
            summary["track_phase_s"] = round(time.monotonic() - began, 1)
        if "kill" in phases:
            if "track" in phases:
                sim, daemon = setup.start("kill")
                children += [sim, daemon]
            figures, problems = run_kill(setup, config, sim, daemon, args.kill_after,
                                         args.kill_margin)
            summary.update(figures)
            failures += problems
        wait_drained(logger.proc, STOP_TIMEOUT_S)
        logger.stop(signal.SIGINT)  # the logger closes its file on Ctrl-C
        figures, problems = log_problems(out / "can.log", config, summary.get("cycles", 1),
                                         "kill" in phases, setup.world)
        summary.update(figures)
        failures += problems
    except (PhaseError, subprocess.TimeoutExpired) as exc:
        failures.append(str(exc))
    finally:
        for child in children:
            child.end()
    summary["total_s"] = round(time.monotonic() - began, 1)
    summary["failures"] = failures
    summary["passed"] = not failures
    return summary


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == [DAEMON_ROLE]:
        return preloaded_daemon(argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for logs and traces")
    parser.add_argument("--config", type=Path, default=REPO / "config" / "hil.yaml")
    parser.add_argument("--sim-config", type=Path, default=REPO / "config" / "hil-sim.yaml")
    parser.add_argument("--phase", choices=("all", "track", "kill"), default="all")
    parser.add_argument("--duration", type=float, default=12.0, help="tracking run, s")
    parser.add_argument("--max-path-error", type=float, default=0.5,
                        help="bound on the largest distance from the path, m (module doc)")
    parser.add_argument("--max-rms", type=float, default=0.3,
                        help="bound on rms_position_error_m, m (module doc)")
    parser.add_argument("--max-frozen", type=float, default=0.5,
                        help="bound on sim_frozen_s, the world time the simulator skipped "
                             "because it fell behind, s")
    parser.add_argument("--kill-after", type=float, default=3.0,
                        help="s of tracking before the kill (the s-curve is at speed by 2 s)")
    parser.add_argument("--kill-margin", type=float, default=0.3,
                        help="s allowed beyond heartbeat timeout + quick-stop ramp")
    parser.add_argument("--time-dilation", type=float, metavar="D",
                        default=float(os.environ.get(DILATION_ENV, "1")),
                        help="run both processes' world D times slower than real time "
                             "(daemon/runtime/timebase.py); every figure is in world s. "
                             f"Default: ${DILATION_ENV}, which run_in_vm.py sets in its "
                             "emulated guest, else 1")
    args = parser.parse_args(argv)
    # The logger stops on SIGINT (it closes its file on Ctrl-C). A run started in the
    # background of a script (`make test &`: SIGINT ignored, as POSIX has it for
    # asynchronous lists) hands SIG_IGN down through every exec, Python then installs no
    # KeyboardInterrupt, and the logger never stopped. A handled SIGINT is reset to the
    # default in each child at exec, where Python turns it into KeyboardInterrupt.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    summary = run(args)
    for failure in summary["failures"]:
        print(f"FAIL: {failure}")
    print("hil: PASSED" if summary["passed"] else "hil: FAILED")
    print(json.dumps(summary))
    return 0 if summary["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
