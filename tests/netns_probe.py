"""The daemon's side of the cross-process test, run inside the private namespace.

Brings up CanopenTrackDrives on udp_multicast against whatever answers (`crawlerd sim` in
the same namespace), streams a constant setpoint for a while at about 1 kHz, counts what
MavlinkSensors receives, and prints one JSON line: the last TrackSample, the drives' states,
the MAVLink sample counts. `--send N` / `--receive N` instead exchange N raw frames with
another process, the plain transport check. A line "ready" comes first, once the bus is
open.

    python -m tests.netns_probe --drive 1.0 --speed-mps 0.3
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import can

from daemon.config.schema import DrivesSection, HeartbeatSection
from drivers.can.bus import open_can_bus
from drivers.canopen.cia402 import DriveUnits
from drivers.canopen.drives import CanopenTrackDrives
from drivers.mavlink.source import MavlinkSensors
from drivers.ports.samples import CrawlerSetpoint, GnssFix, ImuSample
from tests.netns import MULTICAST_GROUP

ENCODER = (4096, 20.0, 0.06)  # config/sensors.yaml's encoders, as the simulator uses them
RECEIVE_WINDOW_S = 25.0


def exchange(bus: can.BusABC, send: int, receive: int) -> dict:
    got = []
    for k in range(send):
        bus.send(can.Message(arbitration_id=0x100 + k, data=bytes([k] * 8),
                             is_extended_id=False))
    # from "ready" on: the sender is a process started after it, whose start (Python and
    # python-can imports) took over 5 s beside two busy loops and the other test worker;
    # the wait ends as soon as the frames are in, and within the test's 30 s
    deadline = time.monotonic() + RECEIVE_WINDOW_S
    while len(got) < receive and time.monotonic() < deadline:
        msg = bus.recv(0.1)
        if msg is not None and 0x100 <= msg.arbitration_id < 0x100 + receive:
            got.append([msg.arbitration_id, msg.data.hex()])
    return {"received": got}


def drive(bus: can.BusABC, seconds: float, speed_mps: float, mavlink: str) -> dict:
    units = DriveUnits(*ENCODER)
    drives = CanopenTrackDrives(
        bus, 1, 2, units, units, time.monotonic,
        heartbeat=HeartbeatSection(consumer_timeout_s=0.5).resolve(),
        ramps=DrivesSection().ramps.resolve(), sdo_timeout_s=1.0,
        step_timeout_s=DrivesSection().step_timeout_s)
    counts = {"imu": 0, "gnss": 0}
    with MavlinkSensors(mavlink, time.monotonic) as sensors:
        drives.bring_up(timeout_s=10.0)
        sample = None
        end = time.monotonic() + seconds
        while (now := time.monotonic()) < end:
            sample = drives.poll() or sample
            drives.heartbeat(now)
            drives.send(CrawlerSetpoint(left_mps=speed_mps, right_mps=speed_mps))
            drives.sync()
            for s in sensors.poll():
                kind = ("imu" if isinstance(s, ImuSample)
                        else "gnss" if isinstance(s, GnssFix) else "other")
                counts[kind] = counts.get(kind, 0) + 1
            time.sleep(0.001)
        status = drives.status()
        drives.disable()
    return {
        "sample": None if sample is None else {
            "left_speed_mps": sample.left_speed_mps, "right_speed_mps": sample.right_speed_mps,
            "left_position_m": sample.left_position_m,
            "right_position_m": sample.right_position_m},
        "states": [status.left.state, status.right.state],
        "mavlink": counts,
    }


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--drive", type=float, metavar="S", help="drive for S seconds")
    parser.add_argument("--speed-mps", type=float, default=0.3)
    parser.add_argument("--mavlink", default="udpin:127.0.0.1:14550")
    parser.add_argument("--send", type=int, default=0)
    parser.add_argument("--receive", type=int, default=0)
    args = parser.parse_args()
    bus = open_can_bus("udp_multicast", MULTICAST_GROUP, 1_000_000)
    print("ready", flush=True)  # joined the group: a peer may start sending
    try:
        if args.drive is not None:
            result = drive(bus, args.drive, args.speed_mps, args.mavlink)
        else:
            result = exchange(bus, args.send, args.receive)
    finally:
        bus.shutdown()
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
