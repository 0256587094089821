"""The fault suite (make faults): each fault injected into a running demo, the reaction measured.

The daemon and the simulated vehicle run in one process as in `crawlerd demo` (virtual CAN
bus, MAVLink over UDP on 127.0.0.1), with fault levers on both sides: sim/hardware/fault_bus.py on
every bus handle (failing sends, dropped identifiers, error frames), the SimulatedVehicle's
hooks (sim/hardware/simulated.py), and the daemon's per-cycle hook (a loop that overruns or
freezes).
Cases that recover run one after another in one demo; a case after which recovery is not
allowed gets a demo of its own.

Per case: wait until tracking at speed, inject, hold, clear, wait for recovery. From the
supervisor's transitions: when the fault was detected; from the simulator's truth (sampled
every 10 ms): when both tracks were at rest and how far the vehicle went after the
injection. Writes fault-matrix.json and fault-matrix.md (repo root by default).

    python -m tests.fault_suite [--out-dir .] [--only name,...]
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from daemon.config.paths import config_dir
from daemon.config.schema import CrawlerdConfig, load_config
from daemon.core.trajectory import SplineTrajectory
from daemon.runtime.loop import CycleRecord
from daemon.safety.detectors import Fault
from daemon.safety.states import State
from daemon.service.daemon import Daemon
from drivers.canopen.protocol import COB_HEARTBEAT, COB_TPDO1, COB_TPDO2, EMCY_OVERCURRENT
from sim.commands.demo import demo_config, start_vehicle
from sim.hardware.fault_bus import FaultBus
from sim.hardware.simulated import VehicleTruth
from sim.scenario.files import load_scenario

log = logging.getLogger("crawlerd.faults")
REPO = Path(__file__).resolve().parents[1]
SCENARIO = config_dir() / "scenarios" / "s_curve.yaml"
AT_REST_MPS = 0.01  # both belts below this: the vehicle is stopped
WARMUP_S = 0.8  # tracking at speed before an injection
MIN_SPEED_MPS = 0.2
RADIUS_M = 2.0
SPEED_MPS = 0.3
RAMP_S = 2.0
SUITE_TRAJECTORY_S = 300.0  # longer than any demo of the suite tracks (its clock pauses)


def circle_laps(duration_s: float) -> SplineTrajectory:
    """Laps of a circle through the origin, heading +x at the start, from rest over RAMP_S."""
    rows = []
    for t in np.arange(0.0, duration_s + 5.0, 0.5):
        # arc length with a linear speed ramp: s = v t² / (2 ramp), then v (t − ramp / 2)
        s = SPEED_MPS * t * t / (2 * RAMP_S) if t < RAMP_S else SPEED_MPS * (t - RAMP_S / 2)
        phi = s / RADIUS_M
        rows.append((float(t), RADIUS_M * math.sin(phi), RADIUS_M * (1 - math.cos(phi))))
    return SplineTrajectory(rows)




class Rig:
    """One demo: daemon + simulated vehicle, every bus handle wrapped in a FaultBus."""

    def __init__(self, config: CrawlerdConfig, trajectory: SplineTrajectory | None = None
                 ) -> None:
        self.scenario = load_scenario(SCENARIO)  # its vehicle, soil and sensors
        self.scenario.trajectory = trajectory or circle_laps(SUITE_TRAJECTORY_S)
        self.config = config = demo_config(config)
        self.daemon_bus = FaultBus(can.Bus(interface="virtual", channel=config.can.channel))
        self.daemon = Daemon(config, self.scenario.trajectory, bus=self.daemon_bus)  # type: ignore[arg-type]
        self.drive_buses: list[FaultBus] = []

        def wrap(bus: can.BusABC) -> FaultBus:
            self.drive_buses.append(FaultBus(bus))
            return self.drive_buses[-1]

        self.sim = start_vehicle(config, self.scenario, self.daemon.sensors.local_address[1],
                                 wrap)
        self.recorder = self.sim.recorder
        self.vehicle = self.recorder.vehicle
        self.cycle_sleep_s = 0.0  # the loop overruns by this much every cycle
        self.freeze_until = 0.0  # the loop is frozen (as if killed) until then
        limits = config.limits
        self.max_speed = limits.max_speed_mps
        self.max_step = limits.max_accel_mps2 * config.loop.period_s * (1 + 1e-9)
        self.last_setpoint = (0.0, 0.0)
        self.violations = 0  # setpoints not finite, too fast or changed too much in a period
        self.states_seen: set[str] = set()

    def bus(self, side: str) -> FaultBus:
        return self.drive_buses[0 if side == "left" else 1]

    def node(self, side: str) -> int:
        d = self.config.drives
        return d.left_node_id if side == "left" else d.right_node_id

    def on_cycle(self, record: CycleRecord) -> None:
        sp = record.setpoint
        now = (sp.right_mps, sp.left_mps)
        if not all(math.isfinite(v) and abs(v) <= self.max_speed and abs(v - w) <= self.max_step
                   for v, w in zip(now, self.last_setpoint, strict=True)):
            self.violations += 1
        self.last_setpoint = now
        self.states_seen.add(record.state)
        if self.cycle_sleep_s:
            time.sleep(self.cycle_sleep_s)
        while time.monotonic() < self.freeze_until:
            time.sleep(0.005)

    @property
    def state(self) -> State:
        safety = self.daemon.safety
        return State.INIT if safety is None else safety.state

    def events(self) -> list:
        safety = self.daemon.safety
        return [] if safety is None else list(safety.supervisor.events)

    def truth(self) -> list[VehicleTruth]:
        return list(self.recorder.samples)

    def close(self) -> None:
        self.sim.close_with(self.daemon)

    def run_with(self, side: Callable[[], None], name: str,
                 on_cycle: Callable[[CycleRecord], None] | None = None) -> None:
        """Bring up, then run the loop in this thread while `side` runs in another; the
        loop stops when `side` ends (or raises); the rig is closed after."""
        def wrapped() -> None:
            try:
                side()
            finally:
                self.daemon.stop_requested.set()

        try:
            self.daemon.bring_up()
            self.daemon.wait_for_sensors()
            thread = threading.Thread(target=wrapped, name=name, daemon=True)
            thread.start()
            self.daemon.run(on_cycle or self.on_cycle)
            thread.join()
        finally:
            self.close()


Lever = Callable[[Rig], None]


def _nothing(_rig: Rig) -> None:
    return None


@dataclass(frozen=True)
class Case:
    """One fault: how to inject and clear it, what must be detected, how long to hold it."""

    name: str
    inject: Lever
    clear: Lever
    expect: frozenset[Fault]
    deadline_ms: float  # detection after the injection (the configured deadline + slack)
    hold_s: float = 0.6
    recovery: bool | str = True  # True: must recover; "not allowed": must stay stopped
    stops: bool = True  # the vehicle must come to rest (False: only degrades)
    during: Lever = field(default=_nothing)  # called every 1 ms while held


def _error_frames(rig: Rig) -> None:
    rig.bus("left").send_error_frame()


def _set(attr: str, value: object, target: str = "rig") -> Lever:
    def lever(rig: Rig) -> None:
        setattr(rig.daemon_bus if target == "daemon_bus" else rig, attr, value)
    return lever


def _block(side: str, bases: tuple[int, ...], on: bool) -> Lever:
    def lever(rig: Rig) -> None:
        ids = {base + rig.node(side) for base in bases}
        blocked = rig.bus(side).blocked
        blocked.update(ids) if on else blocked.difference_update(ids)
    return lever


def _freeze_loop(seconds: float) -> Lever:
    def lever(rig: Rig) -> None:
        rig.freeze_until = time.monotonic() + seconds
    return lever


def cases(config: CrawlerdConfig) -> tuple[list[Case], list[Case]]:
    """(recoverable cases, run in one demo; cases after which recovery is not allowed)."""
    s = config.safety
    slack_ms = 15.0  # two cycles, the simulator's step and the GIL hand-over (switch interval)
    recoverable = [
        Case("drive_tpdo_stop", _block("left", (COB_TPDO1, COB_TPDO2), True),
             _block("left", (COB_TPDO1, COB_TPDO2), False), frozenset({Fault.DRIVE_FEEDBACK_LOST}),
             s.feedback_timeout_s * 1e3 + slack_ms),
        Case("drive_feedback_frozen", lambda r: r.vehicle.freeze_feedback("right"),
             lambda r: r.vehicle.freeze_feedback("right", False),
             frozenset({Fault.DRIVE_FEEDBACK_FROZEN}), s.feedback_frozen_s * 1e3 + slack_ms),
        Case("drive_heartbeat_stop", _block("right", (COB_HEARTBEAT,), True),
             _block("right", (COB_HEARTBEAT,), False), frozenset({Fault.DRIVE_HEARTBEAT_LOST}),
             s.drive_heartbeat_timeout_s * 1e3 + slack_ms),
        Case("drive_fault_emcy", lambda r: r.vehicle.inject_drive_fault("left", EMCY_OVERCURRENT),
             _nothing, frozenset({Fault.DRIVE_FAULT}), slack_ms, hold_s=0.2),
        Case("drive_left_enabled", lambda r: r.vehicle.drop_enable("right"), _nothing,
             frozenset({Fault.DRIVE_DISABLED, Fault.DRIVE_FAULT}), 10.0 + slack_ms, hold_s=0.2),
        Case("can_send_failing", _set("failing", True, "daemon_bus"),
             _set("failing", False, "daemon_bus"), frozenset({Fault.CAN_SEND_FAILED}),
             s.can_send_fail_s * 1e3 + slack_ms),
        Case("can_error_frames", _nothing, _nothing, frozenset({Fault.CAN_ERROR_FRAMES}),
             s.can_error_frames_max + slack_ms, hold_s=0.2, during=_error_frames),
        Case("gnss_lost", lambda r: r.vehicle.set_gnss_output(False),
             lambda r: r.vehicle.set_gnss_output(True), frozenset({Fault.GNSS_LOST}),
             s.gnss_timeout_s * 1e3 + slack_ms, hold_s=s.degraded_max_s + 0.8),
        Case("imu_lost", lambda r: r.vehicle.set_imu_output(False),
             lambda r: r.vehicle.set_imu_output(True), frozenset({Fault.IMU_LOST}),
             s.imu_timeout_s * 1e3 + slack_ms, hold_s=1.0, stops=False),
        Case("imu_frozen", lambda r: r.vehicle.freeze_imu(True),
             lambda r: r.vehicle.freeze_imu(False), frozenset({Fault.IMU_FROZEN}),
             (s.imu_frozen_samples + 1) * 5 + slack_ms, hold_s=1.0, stops=False),
        Case("mavlink_silent", lambda r: r.vehicle.set_mavlink_output(False),
             lambda r: r.vehicle.set_mavlink_output(True),
             frozenset({Fault.IMU_LOST, Fault.GNSS_LOST, Fault.MAVLINK_LOST}),
             s.imu_timeout_s * 1e3 + slack_ms, hold_s=s.mavlink_timeout_s + 0.5),
        Case("loop_overrun", _set("cycle_sleep_s", 0.004), _set("cycle_sleep_s", 0.0),
             frozenset({Fault.LOOP_OVERRUN}), 6.0 * s.overruns_max + slack_ms,
             hold_s=1.0),
        Case("daemon_frozen", _freeze_loop(1.0), _nothing,
             frozenset({Fault.DRIVE_DISABLED, Fault.LOOP_OVERRUN, Fault.DRIVE_FAULT}),
             1000.0 + slack_ms, hold_s=1.3),  # held past the freeze: the loop is back
    ]
    final = [
        Case("gnss_jump", lambda r: r.vehicle.set_gnss_offset(3.0, -2.0),
             lambda r: r.vehicle.set_gnss_offset(0.0, 0.0), frozenset({Fault.GNSS_JUMP}),
             (s.gnss_jump_rejections + 1) * 200 + 100 + slack_ms, hold_s=1.2,
             recovery="not allowed"),
        Case("track_slipping", lambda r: r.vehicle.set_track_efficiency("left", 0.15),
             lambda r: r.vehicle.set_track_efficiency("left", 1.0),
             frozenset({Fault.TRACKING_ERROR}), 6000.0, hold_s=6.0, recovery="not allowed"),
    ]
    return recoverable, final


def _wait(predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.005) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()


def _moving(rig: Rig) -> bool:
    samples = rig.recorder.samples
    if not samples:
        return False
    t = samples[-1]
    return rig.state is State.TRACKING and max(abs(t.left_speed_mps),
                                              abs(t.right_speed_mps)) >= MIN_SPEED_MPS


def _hold(rig: Rig, case: Case) -> None:
    end = time.monotonic() + case.hold_s
    while time.monotonic() < end:
        case.during(rig)
        time.sleep(0.001)


def run_case(rig: Rig, case: Case) -> dict:
    """Inject, hold, clear, wait for the reaction; the matrix record."""
    ok = _wait(lambda: _moving(rig), 10.0)
    time.sleep(WARMUP_S)
    ok = ok and _wait(lambda: _moving(rig), 5.0)
    record: dict = {"fault": case.name}
    if not ok:
        active = sorted({d.fault.value for d in rig.daemon.safety.last}) if rig.daemon.safety \
            else []
        return {**record, "error": f"not tracking at speed before injection ({rig.state}, "
                f"active: {', '.join(active)})", "active_before": active}
    # Earlier truth is not needed: a long list would only lengthen the gc's full collections,
    # which stall the loop and the simulator alike.
    del rig.recorder.samples[:-100]
    t0 = time.monotonic()
    violations = rig.violations
    case.inject(rig)
    _hold(rig, case)
    case.clear(rig)
    if case.recovery is True:
        _wait(lambda: rig.state is State.TRACKING, 8.0)
    else:
        time.sleep(1.0)
    return {**record, **measure(rig, case, t0),
            "setpoint_violations": rig.violations - violations,
            "states_seen": sorted(rig.states_seen)}


def measure(rig: Rig, case: Case, t0: float) -> dict:
    events = [e for e in rig.events() if e.t_s >= t0]
    hit = next((e for e in events if set(e.faults) & case.expect), None)
    first = next((e for e in events if e.faults), None)
    detected_s = None if hit is None else hit.t_s
    truth = [s for s in rig.truth() if s.t_s >= t0]
    stopped = None
    if detected_s is not None:
        stopped = next((s for s in truth if s.t_s >= detected_s
                        and abs(s.left_speed_mps) < AT_REST_MPS
                        and abs(s.right_speed_mps) < AT_REST_MPS), None)
    end_s = stopped.t_s if stopped is not None else (truth[-1].t_s if truth else t0)
    path = [s.pose for s in truth if s.t_s <= end_s]
    distance = sum(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in itertools.pairwise(path))
    resumed = hit is not None and any(e.t_s >= hit.t_s and e.target is State.TRACKING
                                      for e in events)
    sup = rig.daemon.safety.supervisor if rig.daemon.safety else None
    if resumed:
        recovered: bool | str = True
    elif sup is not None and sup.state is State.FAULT and not sup.recoverable:
        recovered = "not allowed"
    else:
        recovered = False
    cycles = rig.daemon.stats.cycles
    time.sleep(0.05)
    return {
        "detected_after_ms": None if detected_s is None else round((detected_s - t0) * 1e3, 1),
        "detected_as": None if hit is None else [f.value for f in hit.faults],
        "first_reaction": None if first is None else f"{first.target}: {first.cause}",
        "deadline_ms": round(case.deadline_ms, 1),
        "vehicle_stopped_after_ms": None if stopped is None else round(
            (stopped.t_s - t0) * 1e3, 1),
        "distance_after_fault_m": round(distance, 3),
        "recovered": recovered,
        "expected_recovery": case.recovery,
        "must_stop": case.stops,
        "daemon_running": rig.daemon.stats.cycles > cycles,
        "state_after": str(rig.state),
        "active_after": sorted({d.fault.value for d in rig.daemon.safety.last})
        if rig.daemon.safety else [],
        "latched_after": sorted(f.value for f in sup.latched) if sup else [],
    }


def run_rig(config: CrawlerdConfig, batch: list[Case]) -> list[dict]:
    """One demo running the cases in order; the daemon runs in this thread."""
    rig = Rig(config)
    results: list[dict] = []

    def inject_all() -> None:
        for case in batch:
            results.append(run_case(rig, case))
            log.info("fault %s: %s", case.name, results[-1])

    rig.run_with(inject_all, "fault-injector")
    return results


def suite_config(**safety: object) -> CrawlerdConfig:
    """The shipped default config (config/default.yaml): the deadlines under test; only the
    limit on recoveries per run is lifted, since the suite injects a dozen faults per run.
    `safety`: other safety settings of a test's own (keys of the safety section)."""
    config = load_config()
    return config.model_copy(update={"safety": config.safety.model_copy(
        update={"max_recoveries": 10_000, **safety})})


def run_suite(config: CrawlerdConfig | None = None, only: set[str] | None = None) -> list[dict]:
    """Every case; a case that could not start (the vehicle was not tracking at speed), whose
    fault was never seen, or whose first reaction was to another fault (another stop came
    first, and the fault was seen late or cleared meanwhile: on a loaded machine a starved
    in-process simulator stops its TPDOs for real) is run once more in a fresh demo; its
    record then says `"attempt": 2` and keeps what the first
    attempt saw in `first_attempt`, with the `cause` it names (None: it names none, and
    tests/test_fault_matrix.py fails)."""
    config = config or suite_config()
    sys.setswitchinterval(0.0005)
    recoverable, final = cases(config)
    results = _run_batches(config, recoverable, final, only)

    def failed(r: dict) -> bool:
        return "error" in r or r["detected_after_ms"] is None or preempted(r)

    again = {r["fault"] for r in results if failed(r)}
    if again:
        log.warning("running again in a fresh demo: %s", ", ".join(sorted(again)))
        first = {r["fault"]: first_attempt(r) for r in results if failed(r)}
        retried = {r["fault"]: {**r, "attempt": 2, "first_attempt": first[r["fault"]]}
                   for r in _run_batches(config, recoverable, final, again)}
        results = [retried.get(r["fault"], r) if failed(r) else r for r in results]
    return results


def preempted(record: dict) -> bool:
    """The daemon's first reaction after the injection was to a fault other than the one
    injected (not one of the detectors that saw it): its timing measures that other fault."""
    reaction = record.get("first_reaction") or ""
    return bool(reaction) and not any(name in reaction for name in record["detected_as"])


def first_attempt(record: dict) -> dict:
    """What a failed first attempt saw and the cause it names: the faults active when the
    vehicle was not tracking at speed, or the reaction to another fault that came first.
    None when it names none (not tracking with nothing active, or the fault simply unseen)."""
    if "error" in record:
        cause = ", ".join(record.get("active_before", [])) or None
    else:
        cause = record["first_reaction"]
    keys = ("error", "first_reaction", "state_after", "active_after", "latched_after")
    return {k: record[k] for k in keys if k in record} | {"cause": cause}


def _run_batches(config: CrawlerdConfig, recoverable: list[Case], final: list[Case],
                 only: set[str] | None) -> list[dict]:
    pick = [c for c in recoverable if only is None or c.name in only]
    results = run_rig(config, pick) if pick else []
    for case in final:
        if only is None or case.name in only:
            results += run_rig(config, [case])
    return results


def kill_record(out: Path) -> dict:
    """kill -9 of `crawlerd run` as its own process (tests/hil/hil_scenario.py --phase kill,
    python-can udp_multicast in a private loopback-only network namespace): the drives stop
    on their own heartbeat consumer timeout. Needs root and iproute2."""
    import subprocess

    from sim.hardware.truth_trace import read_truth
    from tests.netns import NetnsUnavailable, in_netns, private_netns
    from tests.test_hil_run import multicast_configs

    out.mkdir(parents=True, exist_ok=True)
    daemon_config, sim_config = multicast_configs(out)
    cmd = [sys.executable, "tests/hil/hil_scenario.py", "--phase", "kill", "--out", str(out),
           "--config", str(daemon_config), "--sim-config", str(sim_config)]
    record: dict = {"fault": "daemon_kill_9"}
    try:
        with private_netns() as netns:
            done = subprocess.run(in_netns(netns, cmd), cwd=REPO, capture_output=True,
                                  text=True, timeout=300)
    except NetnsUnavailable as exc:
        return {**record, "error": f"no private network namespace: {exc}"}
    try:
        summary = json.loads(done.stdout.splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return {**record, "error": f"hil_scenario exited {done.returncode}: {done.stderr[-300:]}"}
    truth = read_truth(out / "truth-kill.csv")
    stop_ms = summary.get("kill_stop_after_ms")
    distance = None
    if stop_ms is not None:
        moving = [r.t_s for r in truth if max(abs(r.left_mps), abs(r.right_mps)) >= AT_REST_MPS]
        rest_s = moving[-1] if moving else truth[-1].t_s
        killed_s = rest_s - stop_ms / 1e3
        path = [r for r in truth if killed_s <= r.t_s <= rest_s]
        distance = round(sum(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
                             for a, b in itertools.pairwise(path)), 3)
    return {**record, "detected_after_ms": None, "detected_as": ["drive heartbeat consumer"],
            "deadline_ms": summary.get("kill_stop_bound_ms"),  # consumer timeout + ramp + margin
            "vehicle_stopped_after_ms": stop_ms, "distance_after_fault_m": distance,
            "recovered": False, "daemon_running": False,
            "kill_speed_mps": summary.get("kill_speed_mps"),
            "quick_stop_after_last_heartbeat_ms": summary.get("kill_emcy_after_last_heartbeat_ms"),
            "passed": summary.get("passed")}


def markdown(results: list[dict]) -> str:
    keys = ("fault", "detected_after_ms", "deadline_ms", "vehicle_stopped_after_ms",
            "distance_after_fault_m", "recovered", "daemon_running", "detected_as", "attempt",
            "first_attempt_cause")
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in results:
        if "error" in r:
            lines.append(f"| {r['fault']} | {r['error']} |" + " |" * (len(keys) - 2))
            continue
        cells = []
        for k in keys:
            v = r.get("first_attempt", {}).get("cause") if k == "first_attempt_cause" else \
                r.get(k, 1 if k == "attempt" else None)
            cells.append(", ".join(v) if isinstance(v, list) else ("–" if v is None else str(v)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", type=Path, default=REPO)
    parser.add_argument("--only", default=None, help="comma-separated case names")
    parser.add_argument("--with-kill", action="store_true",
                        help="also kill -9 a crawlerd run process (network namespace, root)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(relativeCreated)8.0f %(name)s %(message)s")
    only = set(args.only.split(",")) if args.only else None
    results = run_suite(only=only)
    if args.with_kill:
        results.append(kill_record(REPO / "out" / "faults-kill"))
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "fault-matrix.json").write_text(json.dumps(results, indent=2) + "\n")
    (args.out_dir / "fault-matrix.md").write_text(markdown(results))
    print(markdown(results), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
