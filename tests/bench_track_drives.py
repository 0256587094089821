"""Per-cycle cost of the CAN track-drive hot path, and the bus load its frames make.

Run: .venv/bin/python -m tests.bench_track_drives   (a few seconds; prints, asserts nothing)

1. codec: what one 1 kHz cycle computes for two drives, without I/O: limit + scale + pack
   two RPDO1 payloads, unpack + range-check + scale + unwrap two TPDO1 payloads.
2. driver: CanopenTrackDrives.send()+sync() and poll() on a python-can virtual bus with one
   listener, two TPDO1 frames waiting per poll. The virtual bus deep-copies every frame, so
   this is an upper bound for the Python side; SocketCAN adds a syscall per frame instead.
3. bus load: frames per cycle × worst-case bits per frame at 1 Mbit/s.
"""

from __future__ import annotations

import time
import uuid

import can

from daemon.config.schema import DrivesSection
from drivers.canopen import cia402
from drivers.canopen.drives import CanopenTrackDrives
from drivers.canopen.protocol import COB_TPDO1, cob_id
from drivers.ports.samples import CrawlerSetpoint

UNITS = cia402.DriveUnits(4096, 20, 0.1)
MIRRORED = cia402.DriveUnits(4096, 20, 0.1, invert=True)


def _per_cycle_us(run, cycles: int, repeats: int = 7) -> float:
    """Best over `repeats` of the mean CPU time per cycle, in µs. Thread CPU time, not wall
    time: the machine is shared, and time spent descheduled is not the code's cost."""
    samples = []
    for _ in range(repeats):
        started = time.thread_time()
        run(cycles)
        samples.append((time.thread_time() - started) / cycles * 1e6)
    return min(samples)


def codec_cycle(cycles: int) -> None:
    rpdo = bytearray(cia402.RPDO1.size)
    tpdo = cia402.TPDO1.pack(52152, 1_000_000)
    positions = [0, 0]
    for i in range(cycles):
        for units, speed in ((UNITS, 0.4), (MIRRORED, -0.3)):
            limited, _ = cia402.limit_speed(speed + i * 1e-9, units.max_speed_mps)
            cia402.RPDO1.pack_into(rpdo, 0, cia402.CW_ENABLE_OPERATION,
                                   round(limited * units.counts_per_m))
        for side, units in enumerate((UNITS, MIRRORED)):
            decoded = cia402.decode_tpdo1(tpdo, units.feedback_limit_counts)
            assert decoded is not None
            velocity, raw = decoded
            positions[side] += cia402.delta_i32(raw, positions[side])
            _ = velocity / units.counts_per_m, positions[side] / units.counts_per_m


def driver_cycles(cycles: int, repeats: int = 7) -> tuple[float, float]:
    """Best-of-`repeats` mean µs per cycle of (send()+sync(), poll())."""
    runs = [_driver_run(cycles) for _ in range(repeats)]
    return min(r[0] for r in runs), min(r[1] for r in runs)


def _driver_run(cycles: int) -> tuple[float, float]:
    channel = f"bench-{uuid.uuid4()}"
    daemon_bus = can.Bus(interface="virtual", channel=channel)
    drive_bus = can.Bus(interface="virtual", channel=channel)
    d = DrivesSection()
    drives = CanopenTrackDrives(daemon_bus, 1, 2, UNITS, MIRRORED, time.monotonic,
                                heartbeat=d.heartbeat.resolve(), ramps=d.ramps.resolve(),
                                sdo_timeout_s=d.sdo_timeout_s, step_timeout_s=d.step_timeout_s)
    feedback = [can.Message(arbitration_id=cob_id(COB_TPDO1, node), is_extended_id=False,
                            data=cia402.TPDO1.pack(52152, 1_000_000)) for node in (1, 2)]
    setpoint = CrawlerSetpoint(right_mps=0.4, left_mps=-0.3)
    tx_s = rx_s = 0.0
    try:
        for _ in range(cycles):
            for msg in feedback:
                drive_bus.send(msg)
            started = time.thread_time()
            assert drives.poll() is not None
            middle = time.thread_time()
            drives.send(setpoint)
            drives.sync()
            rx_s += middle - started
            tx_s += time.thread_time() - middle
            while drive_bus.recv(0.0) is not None:
                pass
    finally:
        daemon_bus.shutdown()
        drive_bus.shutdown()
    return tx_s / cycles * 1e6, rx_s / cycles * 1e6


def frame_bits(dlc: int) -> int:
    """Worst-case bits of a standard CAN frame with `dlc` data bytes, stuffing included.

    47 + 8·dlc bits including the 3-bit intermission; the 34 + 8·dlc bits from SOF to the
    CRC are stuffed, at worst one bit per 4 after the first: 135 bits for 8 bytes.
    """
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def bus_load(loop_hz: float = 1000.0, bitrate: float = 1e6) -> None:
    heartbeat = DrivesSection().heartbeat
    # TPDO2 (statusword): on change, at most once per inhibit time (status_inhibit_s =
    # 0.01 s), which is also the worst case when "target reached" toggles with the setpoint.
    status_max_hz = 100.0
    cyclic = [("SYNC", 0, 1), ("RPDO1 ×2", 6, 2), ("TPDO1 ×2", 8, 2)]
    slow = [
        ("daemon heartbeat", 1, 1 / heartbeat.producer_period_s),
        ("drive heartbeats", 1, 2 / heartbeat.drive_period_s),
        ("TPDO2 ×2 (at most)", 2, 2 * status_max_hz),
    ]
    total = 0.0
    print(f"\nbus load at {loop_hz:.0f} Hz, {bitrate / 1e6:.0f} Mbit/s (worst-case stuffing):")
    for name, dlc, per_cycle in cyclic:
        bits = frame_bits(dlc) * per_cycle
        total += bits * loop_hz
        print(f"  {name:18s} DLC {dlc}  {per_cycle} × {frame_bits(dlc)} bits = {bits} bits/cycle")
    for name, dlc, rate_hz in slow:
        total += frame_bits(dlc) * rate_hz
        print(f"  {name:18s} DLC {dlc}  {rate_hz:.0f}/s × {frame_bits(dlc)} bits")
    cycle_bits = sum(frame_bits(d) * n for _, d, n in cyclic)
    print(f"  cyclic: 5 frames, {cycle_bits} bits/cycle = {cycle_bits * loop_hz / bitrate:.1%}")
    print(f"  with slow frames, worst case: {total / bitrate:.1%} of {bitrate / 1e6:.0f} Mbit/s")


def main() -> None:
    codec_us = _per_cycle_us(codec_cycle, 20_000)
    print(f"codec, 2 drives (limit+encode 2 RPDO1, decode+convert 2 TPDO1): "
          f"{codec_us:.2f} µs/cycle")
    tx_us, rx_us = driver_cycles(1_000)
    print(f"driver on virtual bus: send()+sync() {tx_us:.1f} µs/cycle (3 frames), "
          f"poll() {rx_us:.1f} µs/cycle (2 TPDO1 frames)")
    bus_load()


if __name__ == "__main__":
    main()
