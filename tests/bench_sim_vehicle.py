"""CPU time of the simulated vehicle per simulated millisecond: the old path beside the new.

Run: .venv/bin/python -m tests.bench_sim_vehicle [--cycles N]   (~20 s; prints JSON,
asserts nothing). `make bench` reports the same figures (tests/bench.py).

The in-process demo's vehicle (sim/commands/demo.py start_vehicle: one bus handle split
between the two drives, IMU and GNSS over MAVLink to the daemon's MavlinkSensors on
127.0.0.1) stepped in lockstep, 1 ms of simulated time per cycle, with the daemon's drive
driver (CanopenTrackDrives after a real bring-up: poll, heartbeat, send, sync, as the loop
calls them; RPDO1 ×2 + SYNC in, TPDO1 ×2 out per cycle). Thread CPU time (time.thread_time),
not wall time: the figures do not depend on what else the machine runs. Each path is
measured `repeats` times, interleaved with the other; the figure is the best (least
disturbed) mean.

- before: python-can `virtual` bus handles (a deep copy per frame and receiver), the
  drives' PDOs through canopen's LocalNode get_data/set_data (DriveEmulator od_pdos=True),
  MAVLink through pymavlink's <message>_send (MavlinkEmitter packed=False).
- after: InProcessBus handles (sim/hardware/inprocess_bus.py), the raw-frame PDO path, and
  the sensor messages packed by sim/hardware/mavlink_packer.py.

`daemon_drives_*` is the same run's CPU time of the CAN driver's calls (poll, heartbeat,
send, sync), on the daemon's side: the deep copies of the frames the daemon sends are paid
there; `daemon_mavlink_poll_*` that of MavlinkSensors.poll (the bus makes no difference to
it; the packed and the pymavlink-built datagrams are the same bytes).
"""

from __future__ import annotations

import argparse
import json
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass

import can

from daemon.config.paths import config_dir
from drivers.mavlink.source import MavlinkSensors
from drivers.ports.samples import CrawlerSetpoint
from sim.hardware.autopilot import MavlinkEmitter
from sim.hardware.drive_emulator import DriveEmulator
from sim.hardware.inprocess_bus import InProcessBus
from sim.hardware.shared_bus import split_bus
from sim.hardware.simulated import SimulatedVehicle, drive_units
from sim.plant.vehicle import TrackedVehicle
from sim.scenario.files import load_scenario
from sim.scenario.sensors import SensorSuite
from tests.bench_hardware import brought_up_drives

TURN = CrawlerSetpoint(right_mps=0.5, left_mps=0.3)


def _virtual(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel)


@dataclass(frozen=True)
class SimPath:
    """One way of building the in-process vehicle's CAN side."""

    name: str
    open_bus: Callable[[str], can.BusABC]
    od_pdos: bool
    packed_mavlink: bool


BEFORE = SimPath("before", _virtual, od_pdos=True, packed_mavlink=False)
AFTER = SimPath("after", InProcessBus, od_pdos=False, packed_mavlink=True)


class Rig:
    """The daemon's drive driver and MAVLink source, and the demo's vehicle, brought up."""

    def __init__(self, path: SimPath) -> None:
        channel = f"bench-sim-{uuid.uuid4()}"
        self.daemon_bus = path.open_bus(channel)
        self.sim_bus = path.open_bus(channel)
        self.views = views = split_bus(self.sim_bus, 2)
        self.now = time.monotonic()
        scenario = load_scenario(config_dir() / "scenarios" / "s_curve.yaml")
        sensors = scenario.sensors
        suite = SensorSuite(sensors, 0.001, self.now)
        self.sensors = MavlinkSensors("udpin:127.0.0.1:0", time.monotonic)
        self.emitter = MavlinkEmitter(f"udpout:127.0.0.1:{self.sensors.local_address[1]}",
                                      boot_time_s=self.now, packed=path.packed_mavlink)
        units = drive_units(sensors.encoders)
        self.vehicle = SimulatedVehicle(
            TrackedVehicle(scenario.vehicle, scenario.soil),
            DriveEmulator(views[0], 1, units, od_pdos=path.od_pdos),
            DriveEmulator(views[1], 2, units, od_pdos=path.od_pdos), self.now,
            emitter=self.emitter, imu=suite.imu, gnss=suite.gnss)
        self.drives = brought_up_drives(self.daemon_bus, units, self.vehicle)
        self.t = self.vehicle.t_s

    def cycles(self, n: int) -> tuple[float, float, float]:
        """n lockstep cycles on a clock advanced 1 ms each: CPU s of the vehicle, of the
        CAN driver's calls and of the MAVLink source's poll."""
        vehicle = can_driver = mavlink = 0.0
        drives, sensors, clock = self.drives, self.sensors, time.thread_time
        for _ in range(n):
            self.t += 0.001
            started = clock()
            drives.poll()
            drives.heartbeat(self.t)
            drives.send(TURN)
            drives.sync()
            polled = clock()
            sensors.poll()
            middle = clock()
            self.vehicle.step(self.t)
            vehicle += clock() - middle
            can_driver += polled - started
            mavlink += middle - polled
        return vehicle, can_driver, mavlink

    def close(self) -> None:
        for bus in (self.daemon_bus, *self.views, self.sim_bus):
            bus.shutdown()
        self.sensors.close()
        self.emitter.close()


def compare(cycles: int = 3000, repeats: int = 3) -> dict[str, float]:
    """The figures of both paths, measured in this process, interleaved."""
    rigs = {path.name: Rig(path) for path in (BEFORE, AFTER)}
    best = {name: [float("inf")] * 3 for name in rigs}
    try:
        for rig in rigs.values():
            rig.cycles(500)  # warm-up: caches, the plant's first steps
        for _ in range(repeats):
            for name, rig in rigs.items():
                best[name] = [min(b, s) for b, s in zip(best[name], rig.cycles(cycles),
                                                         strict=True)]
    finally:
        for rig in rigs.values():
            rig.close()
    figures: dict[str, float] = {}
    for name, (vehicle, can_driver, mavlink) in best.items():
        figures[f"sim_vehicle_cpu_us_per_ms_{name}"] = round(vehicle / cycles * 1e6, 1)
        figures[f"daemon_drives_cpu_us_per_ms_{name}"] = round(can_driver / cycles * 1e6, 1)
        figures[f"daemon_mavlink_poll_cpu_us_per_ms_{name}"] = round(
            mavlink / cycles * 1e6, 1)
    figures["sim_vehicle_cpu_us_per_ms"] = figures["sim_vehicle_cpu_us_per_ms_after"]
    figures["sim_vehicle_cpu_ratio"] = round(
        figures["sim_vehicle_cpu_us_per_ms_after"] / figures["sim_vehicle_cpu_us_per_ms_before"],
        3)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--cycles", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(json.dumps(compare(args.cycles, args.repeats), indent=1))


if __name__ == "__main__":
    main()
