"""`crawlerd demo`: the daemon and the simulated vehicle on one machine, in real time.

The daemon speaks CANopen to the vehicle's emulated drives over a python-can `virtual` bus
channel (in-process; both ends on InProcessBus handles, sim/hardware/inprocess_bus.py, which
skip the virtual bus's deep copy of every frame) and hears its GPS/IMU as MAVLink over UDP
on 127.0.0.1; the vehicle moves by the track–soil model in its own thread. The vehicle's
truth is sampled in its own thread, so scoring never takes a lock on the daemon's loop.

`--vehicle process` runs the vehicle in a process of its own
(sim/commands/vehicle_process.py), CAN over python-can's `udp_multicast` confined to this
host, its truth read back from the trace it writes (sim/hardware/truth_trace.py). The loop
then has its interpreter to itself but pays for the sockets: measured side by side on this
2-core machine (20 s, s_curve), cycle compute p50 274 µs in a thread against 539 µs in a
process, jitter p99 107 against 142 µs. So the thread is the default.

SIGHUP re-reads the config file, as under `crawlerd run` (live tuning: `kill -HUP <pid>`
while the demo drives).
"""

from __future__ import annotations

import json
import logging
import math
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from daemon.config.paths import resolve_config_path
from daemon.config.schema import CrawlerdConfig
from daemon.core.path import PathTrajectory
from daemon.reload.sighup import Reloader
from daemon.runtime.floor import measure_floor
from daemon.runtime.loop import CycleRecord
from daemon.runtime.scheduling import GIL_SWITCH_S, realtime
from daemon.service.daemon import Daemon
from daemon.telemetry.writer import open_telemetry
from sim.commands.sim_process import make_vehicle, newton_figures, step_cpu
from sim.commands.vehicle_process import (
    GROUP,
    VehicleProcess,
    free_udp_port,
    host_bus,
    host_bus_kwargs,
    section_for,
    start_vehicle_process,
)
from sim.hardware.autopilot import MavlinkEmitter
from sim.hardware.bus_monitor import BusMonitor
from sim.hardware.inprocess_bus import InProcessBus
from sim.hardware.realtime import run_realtime
from sim.hardware.shared_bus import split_bus
from sim.hardware.simulated import SimulatedVehicle, VehicleTruth, compile_plant
from sim.hardware.truth_trace import true_errors
from sim.scenario.files import Scenario, load_scenario

log = logging.getLogger("crawlerd.demo")
SAMPLE_EVERY = 10  # cycles between recorded samples (10 ms at 1 kHz)
FLOOR_S = 2.0  # the pre-run measuring the machine's timing floor (daemon/runtime/floor.py)


@dataclass
class TruthRecorder:
    """Steps the vehicle and keeps its truth every SAMPLE_EVERY steps (run in its thread)."""

    vehicle: SimulatedVehicle
    samples: list[VehicleTruth] = field(default_factory=list)
    steps: int = 0

    def step(self, now_s: float) -> None:
        self.vehicle.step(now_s)
        self.steps += 1
        if self.steps % SAMPLE_EVERY == 0:
            self.samples.append(self.vehicle.truth())


MISSION_SLACK_S = 10.0  # a mission's demo: cut off at 2 × its plan + this, in wall time


def score(records: list[CycleRecord], truth: list[VehicleTruth], until_s: float
          ) -> dict[str, float]:
    """RMS and max position error |p_o − p_od| of the true vehicle over the tracking window
    (sim/plots.py true_errors: against the desired pose of each cycle)."""
    errors = [e for _, e in true_errors(records, truth, until_s)]
    if not errors:
        return {"rms_position_error_m": math.nan, "max_position_error_m": math.nan}
    return {"rms_position_error_m": math.sqrt(sum(e * e for e in errors) / len(errors)),
            "max_position_error_m": max(errors)}


def demo_config(config: CrawlerdConfig, separate: bool = False) -> CrawlerdConfig:
    """The config on a fresh in-process bus (`separate`: the host's multicast bus of
    sim/commands/vehicle_process.py) and a kernel-chosen UDP port."""
    can_bus = {"interface": "udp_multicast", "channel": GROUP} if separate else \
        {"interface": "virtual", "channel": f"crawlerd-demo-{uuid.uuid4()}"}
    return config.model_copy(update={
        "can": config.can.model_copy(update=can_bus),
        "mavlink": config.mavlink.model_copy(update={"connection": "udpin:127.0.0.1:0"})})


@dataclass
class DemoVehicle:
    """The simulated vehicle of an in-process run: its truth, its real-time thread, and the
    bus handles and MAVLink socket it holds."""

    recorder: TruthRecorder
    thread: threading.Thread
    stop: threading.Event
    closers: list[Callable[[], None]]
    cpu_s: list[float] = field(default_factory=list)  # its thread's CPU time, once stopped

    def truth(self) -> list[VehicleTruth]:
        return self.recorder.samples

    def figures(self) -> dict[str, float]:
        """The plant's convergence, and the vehicle thread's CPU time per step (1 ms): what
        it takes from the loop's interpreter."""
        return newton_figures(self.recorder.vehicle.plant) | step_cpu(self.cpu_s,
                                                                      self.recorder.steps)

    def close_with(self, daemon: Daemon) -> None:
        """The end of a run: the vehicle's thread stops, the daemon closes (its last frames
        still have a bus to go to), then the vehicle's handles."""
        self.stop.set()
        self.thread.join()
        daemon.close()
        for close in self.closers:
            close()


def start_vehicle(config: CrawlerdConfig, scenario: Scenario, port: int,
                  wrap_bus: Callable[[can.BusABC], Any] | None = None) -> DemoVehicle:
    """The simulated vehicle in its real-time thread. `wrap_bus` wraps each drive's bus
    handle (fault injection: sim/hardware/fault_bus.py)."""
    bus = InProcessBus(config.can.channel)
    buses = [*split_bus(bus, 2), bus]  # one handle: both drives see a SYNC in one step
    compile_plant(scenario.vehicle, scenario.soil)
    t0 = time.monotonic()
    origin = config.mavlink.origin() or (0.0, 0.0, 0.0)
    emitter = MavlinkEmitter(f"udpout:127.0.0.1:{port}", origin=origin, boot_time_s=t0)
    d = config.drives
    wrap = wrap_bus or (lambda bus: bus)
    vehicle = make_vehicle(scenario, scenario.sensors, wrap(buses[0]), wrap(buses[1]), t0,
                           left_node_id=d.left_node_id, right_node_id=d.right_node_id,
                           invert_left=d.invert_left, invert_right=d.invert_right,
                           emitter=emitter, clock=time.monotonic)
    recorder = TruthRecorder(vehicle)
    priority = max(0, config.loop.realtime_priority - 1)  # the hardware, just below the loop
    stop = threading.Event()
    cpu_s: list[float] = []

    def pace() -> None:
        started = time.thread_time()
        try:
            with realtime(priority, lock_memory=False):
                run_realtime(recorder, stop, 1000.0)
        finally:
            cpu_s.append(time.thread_time() - started)

    thread = threading.Thread(target=pace, name="simulated-vehicle", daemon=True)
    thread.start()
    return DemoVehicle(recorder, thread, stop, [emitter.close, *(b.shutdown for b in buses)],
                       cpu_s)


def run_demo(config: CrawlerdConfig, config_path: Path, duration_s: float | None,
             json_path: Path | None, out_dir: Path, monitor_bus: bool = False,
             quiet: bool = False, separate: bool = False) -> dict:
    """Follow the config's scenario for `duration_s` (default: all of it); the summary.

    Writes the per-cycle telemetry to out_dir/telemetry.csv (the config's telemetry settings
    but for the paths), the CAN traffic to out_dir/can.log if the config logs it, and the
    run's plot beside them.

    `separate`: the simulated vehicle in its own process (sim/commands/vehicle_process.py),
    else in a thread of this one. `monitor_bus`: a listening node measures bus load and
    feedback-to-setpoint latency on the wire (it costs the process a thread, so it is for
    benchmarks).
    """
    scenario_path = resolve_config_path(config.trajectory.scenario, config_path)
    scenario = load_scenario(scenario_path)
    started, config = config, demo_config(config, separate)
    can_port = free_udp_port()

    def bus_handle() -> can.BusABC:
        return host_bus(can_port) if separate else InProcessBus(config.can.channel)

    monitor = notifier = None
    if monitor_bus:
        monitor_handle = bus_handle()
        monitor = BusMonitor((config.drives.left_node_id, config.drives.right_node_id))
        notifier = can.Notifier(monitor_handle, [monitor], timeout=0.1)
    # two busy threads from the bring-up on (the loop's own hand-over: daemon/runtime/scheduling.py)
    sys.setswitchinterval(GIL_SWITCH_S)
    # the machine's floor first, the ticker alone at the loop's rate and priority
    floor = measure_floor(config.loop.period_s, FLOOR_S, config.loop.realtime_priority)
    telemetry_path = out_dir / "telemetry.csv"
    can_log = out_dir / "can.log" if config.telemetry.can_log else None
    telemetry = open_telemetry(config.telemetry, telemetry_path, can_log,
                               host_bus_kwargs(can_port) if separate else config.can.bus_kwargs())
    daemon = Daemon(config, scenario.trajectory, bus=bus_handle(), telemetry=telemetry,
                    config_dir=config_path.parent)
    mavlink_port = daemon.sensors.local_address[1]
    vehicle: VehicleProcess | DemoVehicle = start_vehicle_process(
        section_for(config, scenario_path, mavlink_port), can_port, out_dir) if separate \
        else start_vehicle(config, scenario, mavlink_port)
    estimates: list[CycleRecord] = []
    reloader = Reloader(config_path, started, daemon.tuning)
    reloader.start()
    old_hup = signal.signal(signal.SIGHUP, lambda _n, _f: reloader.request())
    try:
        daemon.bring_up()
        daemon.wait_for_sensors()
        span = scenario.trajectory.end_s - scenario.trajectory.start_s
        duration = min(duration_s or span, span)
        # a mission runs until the daemon ends it at rest on the last waypoint, though
        # degraded stretches (the trajectory's clock runs slower) make it take longer;
        # a fault it does not recover from is cut off at twice the plan and 10 s
        to_the_end = duration_s is None and isinstance(scenario.trajectory, PathTrajectory)
        wall = 2.0 * span + MISSION_SLACK_S if to_the_end else duration
        timer = threading.Timer(wall, daemon.stop_requested.set)
        timer.start()
        until = time.monotonic() + wall  # scored up to the stop, not through the ramp

        def on_cycle(record: CycleRecord) -> None:
            if daemon.stats.cycles % SAMPLE_EVERY == 0:
                estimates.append(record)

        cpu_started = time.process_time()
        daemon.run(on_cycle)
        process_cpu_s = time.process_time() - cpu_started
        timer.cancel()
    finally:
        signal.signal(signal.SIGHUP, old_hup)
        reloader.close()
        vehicle.close_with(daemon)
        if notifier is not None:
            notifier.stop()
            monitor_handle.shutdown()
    truth = vehicle.truth()
    summary = {"scenario": scenario.name, "duration_s": round(duration, 3),
               **score(estimates, truth, until), **daemon.summary(),
               "reloads_applied": reloader.accepted, "reloads_refused": reloader.refused,
               "vehicle": "process" if separate else "thread", **vehicle.figures(),
               # every thread of the process, per loop cycle: the loop, the vehicle if it is
               # a thread, the rest
               "process_cpu_us_per_cycle": round(
                   process_cpu_s / max(1, daemon.stats.cycles) * 1e6, 1),
               "failure": daemon.failure, "telemetry": str(telemetry_path)}
    summary.update(floor.beside(summary["period_jitter_p99_us"],
                                summary["deadline_misses"] / max(1, summary["cycles"]), "loop"))
    if isinstance(scenario.trajectory, PathTrajectory) and truth:
        end, last = scenario.trajectory.at(scenario.trajectory.end_s), truth[-1]
        # a mission ends at rest on its last waypoint: where the true vehicle came to rest
        summary["stop_position_error_m"] = math.hypot(last.pose.x_m - end.x_m,
                                                      last.pose.y_m - end.y_m)
    if monitor is not None:
        summary.update(monitor.summary(config.can.bitrate))
    out_dir.mkdir(parents=True, exist_ok=True)
    from sim.plots import plot_demo

    plot_demo(daemon, truth, estimates, out_dir / f"demo-{scenario.name}.png")
    text = json.dumps(summary, indent=2) + "\n"
    if json_path is not None:
        json_path.write_text(text)
    if not quiet:
        print(text, end="")
    return summary
