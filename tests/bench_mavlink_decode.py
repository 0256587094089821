"""Per-message cost of the MAVLink decoder, of a UDP poll, and of worst-case garbage.

Run: .venv/bin/python -m tests.bench_mavlink_decode   (about 2 s; prints µs per message)
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable

from drivers.mavlink.decode import STANDARD_GRAVITY_MPS2 as G
from drivers.mavlink.decode import DecoderConfig, MavlinkDecoder
from drivers.mavlink.geodesy import LocalTangentPlane
from drivers.mavlink.source import MavlinkSensors
from drivers.mavlink.wire import mavlink
from sim.hardware.autopilot import MavlinkEmitter

N = 3000
LAT, LON = 481370000, 115750000


def frames(encode: Callable[[mavlink.MAVLink, int], object]) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return [bytes(encode(mav, i).pack(mav)) for i in range(N)]


MESSAGES: dict[str, tuple[str, Callable[[mavlink.MAVLink, int], object]]] = {
    "HIGHRES_IMU": ("highres_imu", lambda m, i: m.highres_imu_encode(
        1000 + i * 1000, 0.1, 0.2, -G, 0, 0, 0.3, 0, 0, 0, 0, 0, 0, 0, 0x3F)),
    "SCALED_IMU": ("scaled_imu", lambda m, i: m.scaled_imu_encode(
        1 + i, 10, 20, -1000, 0, 0, 300, 0, 0, 0)),
    "RAW_IMU": ("raw_imu", lambda m, i: m.raw_imu_encode(
        1000 + i * 1000, 10, 20, -1000, 0, 0, 300, 0, 0, 0)),
    "GPS_RAW_INT": ("highres_imu", lambda m, i: m.gps_raw_int_encode(
        1000 + i * 1000, 3, LAT + i, LON + i, 520000, 100, 150, 120, 4500, 12, h_acc=800)),
    "ATTITUDE": ("highres_imu", lambda m, i: m.attitude_encode(
        1 + i, 0.01, 0.02, 0.3, 0.0, 0.0, 0.1)),
    "HEARTBEAT": ("highres_imu", lambda m, i: m.heartbeat_encode(10, 3, 129, 0, 4)),
}


def per_message_us(decoder: MavlinkDecoder, data: list[bytes]) -> float:
    start = time.perf_counter()
    for i, frame in enumerate(data):
        decoder.feed(frame, 5.0 + i * 0.001)
    return (time.perf_counter() - start) / len(data) * 1e6


def bench_decode() -> None:
    print(f"decoder.feed, one frame per datagram, {N} frames, best of 3:")
    for name, (imu_message, encode) in MESSAGES.items():
        data = frames(encode)
        best = min(per_message_us(MavlinkDecoder(config=DecoderConfig(imu_message=imu_message)),
                                  data) for _ in range(3))
        print(f"  {name:<20} {best:6.1f} µs/message")


def bench_udp_poll() -> None:
    sensors = MavlinkSensors("udpin:127.0.0.1:0", lambda: 5.0, max_reads_per_poll=10_000)
    emitter = MavlinkEmitter(f"udpout:127.0.0.1:{sensors.local_address[1]}")
    count = 200  # the default receive buffer holds only about 256 such small datagrams
    for i in range(count):
        emitter.send_imu(1.0 + i * 1e-3, 0.1, 0.2, 0.3)
    select.select([sensors.fileno()], [], [], 1.0)
    time.sleep(0.05)  # let loopback deliver the whole burst before timing the drain
    start = time.perf_counter()
    samples = sensors.poll()
    elapsed = time.perf_counter() - start
    print(f"MavlinkSensors.poll over UDP loopback: {len(samples)} HIGHRES_IMU datagrams in "
          f"{elapsed * 1e3:.2f} ms = {elapsed / max(len(samples), 1) * 1e6:.1f} µs/message "
          f"(recvfrom + decode)")
    sensors.close()
    emitter.close()


def bench_worst_garbage() -> None:
    size = DecoderConfig().max_datagram_bytes
    # false starts with a known id (HEARTBEAT) and a bad CRC, back to back: each is CRC-checked
    crc_fails = (b"\xfd\x00\x00\x00\x00\x01\x01\x00\x00\x00\x00\x00" * (size // 12))[:size]
    markers = b"\xfd" * size  # every byte a false start of an unknown id claiming 253 bytes
    for name, data in (("false starts, bad CRC", crc_fails), ("all 0xFD", markers)):
        decoder = MavlinkDecoder()
        start = time.perf_counter()
        decoder.feed(data, 5.0)
        elapsed = time.perf_counter() - start
        print(f"worst-case garbage datagram ({name}, {size} B): {elapsed * 1e3:.1f} ms")


def bench_geodesy() -> None:
    ltp = LocalTangentPlane.at(48.137, 11.575, 520.0)
    start = time.perf_counter()
    for i in range(N):
        ltp.to_enu(48.137 + i * 1e-7, 11.575, 520.0)
    print(f"LocalTangentPlane.to_enu: {(time.perf_counter() - start) / N * 1e6:.1f} µs/call")


if __name__ == "__main__":
    bench_decode()
    bench_udp_poll()
    bench_worst_garbage()
    bench_geodesy()
