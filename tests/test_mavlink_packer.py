"""The flight controller's packed MAVLink frames are the bytes pymavlink sends, datagram for
datagram: two emitters (sim/hardware/autopilot.py), one packing its cyclic messages itself
(sim/hardware/mavlink_packer.py), one through pymavlink, make the same calls to their own
UDP socket on 127.0.0.1."""

from __future__ import annotations

import math
import socket

import pytest

from drivers.mavlink.wire import mavlink
from sim.hardware.autopilot import MavlinkEmitter
from sim.hardware.mavlink_packer import PackedMessage


def calls(emitter: MavlinkEmitter) -> None:
    emitter.heartbeat(0.0)
    for i in range(40):
        t = 0.005 * i
        emitter.send_imu(t, 0.01 * i - 0.2, math.sin(i), -0.5 * i)
    emitter.send_imu(0.0, 0.0, 0.0, 0.0, accel_z=0.0, fields_updated=0)  # trailing zeros
    if emitter.imu_message == "highres_imu":  # floats pass through; integers refuse them
        emitter.send_imu(1.0, math.nan, math.inf, -0.0)
    emitter.send_imu(2.0, 1e9, -1e9, 3.0)  # saturated on the integer IMU messages
    for i in range(5):
        emitter.send_gnss(0.1 * i, 3.0 * i, -2.0 * i, 0.4, -0.1 * i, 0.02 + i,
                          sigma_vel_mps=0.05 * i)
    emitter.send_gnss(0.6, 1e7, 0.0, 0.0, 0.0, 1e9, fix_type=0, satellites=0)
    emitter.send_attitude(0.7, 0.1, -0.2, 3.0, yaw_rate=0.5)
    emitter.heartbeat(1.5)


def datagrams(imu_message: str, packed: bool) -> list[bytes]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.bind(("127.0.0.1", 0))
        sink.settimeout(2.0)
        emitter = MavlinkEmitter(f"udpout:127.0.0.1:{sink.getsockname()[1]}", 7,
                                 boot_time_s=0.0, imu_message=imu_message,  # type: ignore[arg-type]
                                 origin=(47.4, 8.5, 400.0), packed=packed)
        try:
            calls(emitter)
            sent = emitter.mav.total_packets_sent
            assert emitter.mav.seq == sent % 256
            got = [sink.recv(512) for _ in range(sent)]
            assert emitter.mav.total_bytes_sent == sum(map(len, got))
        finally:
            emitter.close()
    return got


@pytest.mark.parametrize("imu_message", ["highres_imu", "scaled_imu", "raw_imu"])
def test_packed_frames_are_pymavlinks_bytes(imu_message):
    packed, reference = datagrams(imu_message, True), datagrams(imu_message, False)
    assert len(reference) == (52 if imu_message == "highres_imu" else 51)
    assert packed == reference


def test_array_fields_are_refused():
    with pytest.raises(ValueError, match="array"):
        PackedMessage(None, mavlink.MAVLink_gps_status_message)
