"""Cost of the simulated vehicle's 1 ms step, and how late its real-time cycles run.

Run: .venv/bin/python -m tests.bench_hardware [--bus udp_multicast] [--seconds S]
(prints, asserts nothing; udp_multicast only inside a loopback-only namespace, see
tests/netns.py: `ip netns exec NS .venv/bin/python -m tests.bench_hardware --bus ...`).

1. step: thread CPU time of SimulatedVehicle.step per 1 ms of simulated time, in lockstep
   with CanopenTrackDrives after a real bring-up (RPDO1 ×2 + SYNC in, TPDO1 ×2 out per
   cycle, IMU at its rate and GNSS over MAVLink to a MavlinkSensors on 127.0.0.1), and the
   plant's share of it.
2. realtime: run_realtime paces the vehicle in one thread while a daemon-like loop (poll,
   heartbeat, send, sync, MAVLink poll; time.sleep to the next 1 ms) runs in another of the
   same process, as in the in-process demo: lateness of the vehicle's cycles (p50, p99,
   max), deadline misses, step time p99.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
import uuid

import can

from daemon.config.paths import config_dir
from daemon.config.schema import DrivesSection, HeartbeatSection
from daemon.runtime.stats import LoopStats
from drivers.can.bus import open_can_bus
from drivers.canopen.drives import CanopenTrackDrives
from drivers.mavlink.source import MavlinkSensors
from drivers.ports.samples import CrawlerSetpoint
from sim.hardware.autopilot import MavlinkEmitter
from sim.hardware.drive_emulator import DriveEmulator
from sim.hardware.realtime import run_realtime
from sim.hardware.simulated import SimulatedVehicle, drive_units
from sim.plant.vehicle import TrackedVehicle
from sim.scenario.files import load_scenario
from sim.scenario.sensors import SensorSuite
from tests.netns import MULTICAST_GROUP

ENCODER = type("Encoder", (), {"counts_per_rev": 4096, "gear_ratio": 20.0,
                               "sprocket_radius_m": 0.06})
TURN = CrawlerSetpoint(right_mps=0.5, left_mps=0.3)


def brought_up_drives(bus: can.BusABC, units, vehicle: SimulatedVehicle) -> CanopenTrackDrives:
    """The daemon's CAN driver on `bus`, brought up against `vehicle` paced in real time;
    the benchmarks then step both in lockstep."""
    drives = CanopenTrackDrives(
        bus, 1, 2, units, units, time.monotonic,
        heartbeat=HeartbeatSection(consumer_timeout_s=1.0).resolve(),
        ramps=DrivesSection().ramps.resolve(), sdo_timeout_s=1.0,
        step_timeout_s=DrivesSection().step_timeout_s)
    stop = threading.Event()
    pacer = threading.Thread(target=run_realtime, args=(vehicle, stop))
    pacer.start()
    try:
        drives.bring_up(timeout_s=10.0)
    finally:
        stop.set()
        pacer.join()
    return drives


class Setup:
    def __init__(self, bus_kind: str) -> None:
        if bus_kind == "virtual":
            channel = f"bench-{uuid.uuid4()}"
            self.buses = [can.Bus(interface="virtual", channel=channel) for _ in range(3)]
        else:
            self.buses = [open_can_bus("udp_multicast", MULTICAST_GROUP, 1_000_000)
                          for _ in range(3)]
        self.now = time.monotonic()
        scenario = load_scenario(config_dir() / "scenarios" / "s_curve.yaml")
        suite = SensorSuite(scenario.sensors, 0.001, self.now)
        imu, gnss = suite.imu, suite.gnss
        self.sensors = MavlinkSensors("udpin:127.0.0.1:0", time.monotonic)
        self.emitter = MavlinkEmitter(f"udpout:127.0.0.1:{self.sensors.local_address[1]}",
                                      boot_time_s=self.now)
        self.vehicle = SimulatedVehicle(
            TrackedVehicle(scenario.vehicle, scenario.soil),
            DriveEmulator(self.buses[0], 1, drive_units(ENCODER)),
            DriveEmulator(self.buses[1], 2, drive_units(ENCODER)), self.now,
            emitter=self.emitter, imu=imu, gnss=gnss)
        self.drives = brought_up_drives(self.buses[2], drive_units(ENCODER), self.vehicle)

    def daemon_cycle(self, now: float) -> None:
        self.drives.poll()
        self.drives.heartbeat(now)
        self.drives.send(TURN)
        self.drives.sync()
        self.sensors.poll()

    def close(self) -> None:
        for bus in self.buses:
            bus.shutdown()
        self.sensors.close()
        self.emitter.close()


def step_cost(setup: Setup, cycles: int) -> dict[str, float]:
    """Lockstep on a clock advanced 1 ms per cycle; CPU time of the vehicle's step only."""
    spent = 0.0
    now = setup.vehicle.t_s
    for _ in range(cycles):
        now += 0.001
        setup.daemon_cycle(now)
        started = time.thread_time()
        setup.vehicle.step(now)
        spent += time.thread_time() - started
    plant = TrackedVehicle(setup.vehicle.plant.vehicle, setup.vehicle.plant.soil)
    started = time.thread_time()
    for _ in range(cycles):
        plant.step(0.001, TURN)
    plant_s = time.thread_time() - started
    return {"sim_step_us_per_ms": round(spent / cycles * 1e6, 1),
            "plant_step_us_per_ms": round(plant_s / cycles * 1e6, 1)}


def realtime(setup: Setup, seconds: float) -> dict[str, float]:
    stop = threading.Event()
    stats = LoopStats(0.001)
    pacer = threading.Thread(target=run_realtime, args=(setup.vehicle, stop),
                             kwargs={"stats": stats})
    pacer.start()
    end = time.monotonic() + seconds
    deadline = time.monotonic()
    while (now := time.monotonic()) < end:
        setup.daemon_cycle(now)
        deadline += 0.001
        if deadline > time.monotonic():
            time.sleep(deadline - time.monotonic())
    stop.set()
    pacer.join()
    return {"sim_cycles": stats.cycles,
            "sim_lateness_p50_us": stats.jitter.percentile(0.5),
            "sim_lateness_p99_us": stats.jitter.percentile(0.99),
            "sim_lateness_max_us": round(stats.jitter.max_us, 1),
            "sim_deadline_misses": stats.deadline_misses,
            "sim_step_wall_p99_us": stats.compute.percentile(0.99)}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--bus", choices=("virtual", "udp_multicast"), default="virtual")
    parser.add_argument("--seconds", type=float, default=5.0)
    args = parser.parse_args()
    setup = Setup(args.bus)
    try:
        paced = realtime(setup, args.seconds)  # first: lockstep runs ahead of the clock
        figures = {"bus": args.bus, **step_cost(setup, 3000), **paced}
    finally:
        setup.close()
    print(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
