"""`crawlerd sim`: the simulated vehicle as its own process, on a CAN bus and a MAVLink link.

The imperative shell around sim/hardware/simulated.py: open the CAN bus (one handle, shared by the
two
drives so that both see each frame in the same step: sim/hardware/shared_bus.py) and the MAVLink
connection from the `sim:` config section, build the vehicle from a scenario and
its sensor setup, pace it with sim/hardware/realtime.py in a worker thread, log a status line every
`status_period_s`, and stop on SIGTERM or SIGINT (exit 0). With a truth file, the vehicle's
true pose, belt speeds and drive states go there as CSV (sim/hardware/truth_trace.py).
"""

from __future__ import annotations

import json
import logging
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np

from daemon import exit_codes
from daemon.config.paths import config_dir
from daemon.config.yamlconf import ConfigError
from daemon.runtime.scheduling import realtime
from daemon.runtime.stats import LoopStats
from drivers.can.bus import UnconfinedTransportError, open_can_bus
from sim.commands.sim_config import SimSection
from sim.hardware.autopilot import MavlinkEmitter
from sim.hardware.drive_emulator import DriveEmulator
from sim.hardware.realtime import run_realtime
from sim.hardware.shared_bus import split_bus
from sim.hardware.simulated import SimulatedVehicle, compile_plant, drive_units
from sim.hardware.truth_trace import TruthTrace
from sim.plant.vehicle import TrackedVehicle
from sim.scenario.files import Scenario, load_scenario
from sim.scenario.sensors import SensorSetup, SensorSuite

log = logging.getLogger("crawlerd.sim")

DEFAULT_SCENARIO = "scenarios/s_curve.yaml"


def make_vehicle(scenario: Scenario, sensors: SensorSetup, left_bus: can.BusABC,
                 right_bus: can.BusABC, t0_s: float, *, left_node_id: int = 1,
                 right_node_id: int = 2, invert_left: bool = False,
                 invert_right: bool = False, emitter: MavlinkEmitter | None = None,
                 seed: int | None = None, attitude_rate_hz: float = 0.0,
                 clock: Callable[[], float] | None = None) -> SimulatedVehicle:
    """The scenario's vehicle on its ground (soil and `soil_regions`) at the origin, its
    drives' encoders those of the
    sensor setup, noise from `seed` (default: the setup's own seed), the scenario's GNSS
    outages counted from t0_s (the vehicle's start) as lockstep counts them from the
    trajectory's start. `clock`: the real-time
    clock the vehicle is stepped on, read by the drives when they take a frame off the bus
    (None in lockstep, where a step takes no time on its clock)."""
    if scenario.start is not None or scenario.pushes:
        log.warning("%s: start and pushes are lockstep events (crawlerd evaluate); the "
                    "real-time vehicle starts at rest at the origin, unpushed", scenario.name)
    rng = np.random.default_rng(sensors.seed if seed is None else seed)
    # the scenario's outages are in its trajectory's time (lockstep); here, from t0_s on
    shift = t0_s - scenario.trajectory.start_s
    sensors = sensors.model_copy(update={"gnss_outages": tuple(
        (start + shift, end + shift) for start, end in sensors.gnss_outages)})
    suite = SensorSuite(sensors, 0.001, t0_s, rng)
    left = DriveEmulator(left_bus, left_node_id, drive_units(sensors.encoders, invert_left),
                         clock)
    right = DriveEmulator(right_bus, right_node_id,
                          drive_units(sensors.encoders, invert_right), clock)
    return SimulatedVehicle(
        TrackedVehicle(scenario.vehicle, scenario.soil, regions=scenario.regions), left,
        right, t0_s, emitter=emitter,
        imu=suite.imu, gnss=suite.gnss,
        attitude_period_s=1.0 / attitude_rate_hz if attitude_rate_hz > 0 else None)


def status_line(vehicle: SimulatedVehicle, stats: LoopStats) -> str:
    truth = vehicle.truth()
    p, c = truth.pose, vehicle.counters
    drives = " ".join(f"{side}={vehicle.drive(side).state}" for side in ("left", "right"))
    return (f"t={truth.t_s:.3f} pose=({p.x_m:.3f} m, {p.y_m:.3f} m, {p.theta_rad:.3f} rad) "
            f"belts=({truth.left_speed_mps:.3f}, {truth.right_speed_mps:.3f}) m/s {drives} "
            f"imu_sent={c.imu_sent} gnss_sent={c.gnss_sent} cycles={stats.cycles} "
            f"late_p99_us={stats.jitter.percentile(0.99):.0f} "
            f"late_max_us={stats.jitter.max_us:.0f} "
            f"step_p99_us={stats.compute.percentile(0.99):.0f} "
            f"misses={stats.deadline_misses} skipped_s={c.skipped_s:.3f}")


def run_sim(section: SimSection, scenario_path: Path | None = None,
            clock: Callable[[], float] = time.monotonic, truth_path: Path | None = None, *,
            bus: can.BusABC | None = None, ready: Callable[[], None] | None = None,
            summary_path: Path | None = None,
            sleep: Callable[[float], None] = time.sleep) -> int:
    """Run until SIGTERM / SIGINT; 0 on a clean stop, 1 if a bus could not be opened.
    `truth_path`: write the vehicle's truth there every 10 ms (sim/hardware/truth_trace.py).
    `bus`: a bus already open (the demo's own, sim/commands/vehicle_process.py) instead of
    the section's; `ready` is called once the vehicle steps; `summary_path` gets, at the
    end, what only this process knows (vehicle_summary). `clock` and `sleep`: the run's
    timebase (daemon/runtime/timebase.py), the pacing's."""
    path = scenario_path or section.scenario or config_dir() / DEFAULT_SCENARIO
    scenario = load_scenario(path)
    bus_settings = section.can
    try:
        bus = bus or open_can_bus(bus_settings.interface, bus_settings.channel,
                                  bus_settings.bitrate)
    except UnconfinedTransportError as exc:
        raise ConfigError(f"sim.can.interface: {exc}") from None
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        log.error("cannot open CAN bus %s %s: %s", bus_settings.interface,
                  bus_settings.channel, exc)
        return exit_codes.FAILED
    buses = [*split_bus(bus, 2), bus]  # left's view, right's view; shut down in this order
    compile_plant(scenario.vehicle, scenario.soil)  # before t0: the first step is on time
    t0 = clock()
    emitter = MavlinkEmitter(
        section.mavlink_connection, section.mavlink_system_id,
        origin=(section.origin_lat_deg, section.origin_lon_deg, section.origin_alt_m),
        boot_time_s=t0, imu_message=section.imu_message)
    vehicle = make_vehicle(
        scenario, scenario.sensors, buses[0], buses[1], t0,
        left_node_id=section.left_node_id, right_node_id=section.right_node_id,
        invert_left=section.invert_left, invert_right=section.invert_right, emitter=emitter,
        seed=section.seed, attitude_rate_hz=section.attitude_rate_hz, clock=clock)
    log.info("scenario %s on %s; CAN %s %s, drives left=%d right=%d; MAVLink %s; %g Hz",
             scenario.name, scenario.soil.name, bus_settings.interface, bus_settings.channel,
             section.left_node_id, section.right_node_id, section.mavlink_connection,
             section.rate_hz)
    stop = threading.Event()
    stats = LoopStats(1.0 / section.rate_hz)
    failed: list[BaseException] = []
    truth_file = truth_path.open("w", encoding="utf-8") if truth_path else None
    stepped = TruthTrace(vehicle, truth_file) if truth_file else vehicle

    cpu_s: list[float] = []

    def pace() -> None:
        started = time.thread_time()
        try:
            with realtime(section.realtime_priority, lock_memory=False):
                run_realtime(stepped, stop, section.rate_hz, clock, stats=stats,
                             sleep=sleep)
        except Exception as exc:  # the vehicle is dead: say why and end the process
            failed.append(exc)
            log.exception("simulation stopped by an error")
        finally:
            cpu_s.append(time.thread_time() - started)
            stop.set()

    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGTERM, signal.SIGINT)}
    worker = threading.Thread(target=pace, name="sim-realtime")
    try:
        worker.start()
        log.info("running")
        if ready is not None:
            ready()
        while not stop.wait(section.status_period_s):
            log.info(status_line(vehicle, stats))
    finally:
        stop.set()
        worker.join()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        emitter.close()
        _shutdown(buses)
        if truth_file:
            truth_file.close()
    log.info("stopped: %s", status_line(vehicle, stats))
    if summary_path is not None:
        summary_path.write_text(json.dumps(vehicle_summary(vehicle, stats, cpu_s)) + "\n")
    return exit_codes.FAILED if failed else exit_codes.OK


def vehicle_summary(vehicle: SimulatedVehicle, stats: LoopStats, cpu_s: list[float]
                    ) -> dict[str, float]:
    """The plant's convergence (newton_figures), the pacing, and what the vehicle's
    stepping thread cost per step."""
    figures = {**newton_figures(vehicle.plant), "sim_steps": stats.cycles,
               "sim_deadline_misses": stats.deadline_misses,
               "sim_skipped_s": round(vehicle.counters.skipped_s, 3)}
    return figures | step_cpu(cpu_s, stats.cycles)


def step_cpu(cpu_s: list[float], steps: int) -> dict[str, float]:
    """The stepping thread's CPU time per step, once it stopped (`cpu_s` holds it): what
    the vehicle costs its interpreter, independent of how busy the machine is."""
    if not cpu_s or not steps:
        return {}
    return {"sim_vehicle_cpu_us_per_step": round(cpu_s[0] / steps * 1e6, 1)}


def _shutdown(buses: list[can.BusABC]) -> None:
    for bus in buses:
        bus.shutdown()


def newton_figures(plant: TrackedVehicle) -> dict[str, float]:
    """Whether the plant's implicit steps converged: a step accepted above the Newton
    tolerance is a simulation that no longer solves its own equations."""
    return {"newton_unconverged_steps": plant.unconverged_steps,
            "newton_worst_residual": plant.worst_residual}
