"""MAVLink GPS/IMU source against the simulated flight controller, over real UDP on 127.0.0.1.

The source binds ``udpin:127.0.0.1:0`` (the kernel picks a free port); the emitter sends to it
with ``udpout:127.0.0.1:<port>``. Our clock is a manual clock, so arrival times are exact:
a message "arrives" at whatever the clock reads when it is polled.
"""

from __future__ import annotations

import math
import os
import random
import select
import socket
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.mavlink.decode import STANDARD_GRAVITY_MPS2 as G
from drivers.mavlink.decode import DecoderConfig, MavlinkDecoder
from drivers.mavlink.source import AttitudeSample, MavlinkSensors
from drivers.mavlink.wire import mavlink
from drivers.ports.samples import GnssFix, ImuSample
from sim.hardware.autopilot import MavlinkEmitter

ORIGIN = (48.137, 11.575, 520.0)
BOOT_S = -1000.0  # the flight controller booted 1000 s before our clock's zero
T0 = 100.0
LATENCY_S = 0.001
F32 = 1e-6  # float32 round trip, relative
CM = 0.01


class ManualClock:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class Link:
    """A source and an emitter joined over UDP loopback."""

    def __init__(self, source: str = "gps_raw_int", config: DecoderConfig | None = None,
                 **emitter_options) -> None:
        self.clock = ManualClock(T0)
        self.sensors = MavlinkSensors("udpin:127.0.0.1:0", self.clock, source, config)
        self.port = self.sensors.local_address[1]
        self.emitter = self.add_emitter(**emitter_options)

    def add_emitter(self, **options) -> MavlinkEmitter:
        options = {"origin": ORIGIN, "boot_time_s": BOOT_S} | options
        return MavlinkEmitter(f"udpout:127.0.0.1:{self.port}", **options)

    def send_raw(self, data: bytes) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.sendto(data, ("127.0.0.1", self.port))

    def receive(self, datagrams: int, arrival_s: float | None = None) -> list:
        """Poll until ``datagrams`` more datagrams were read; the clock reads ``arrival_s``."""
        if arrival_s is not None:
            self.clock.t = arrival_s
        stats = self.sensors.stats
        target = stats["datagrams"] + datagrams
        out = []
        deadline = time.monotonic() + 2.0
        while stats["datagrams"] < target and time.monotonic() < deadline:
            select.select([self.sensors.fileno()], [], [], 0.05)
            out += self.sensors.poll()
        assert stats["datagrams"] == target
        return out


@pytest.fixture
def link():
    links: list[Link] = []

    def make(*args, **kwargs) -> Link:
        links.append(Link(*args, **kwargs))
        return links[-1]

    yield make
    for made in links:
        made.sensors.close()
        made.emitter.close()


def packer(system_id: int = 1) -> mavlink.MAVLink:
    """A bare pymavlink encoder, for frames built byte by byte."""
    return mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)


def highres_frame(mav: mavlink.MAVLink, time_usec: int, zgyro: float = 0.1) -> bytes:
    msg = mav.highres_imu_encode(time_usec, 0.5, 0.25, -G, 0.0, 0.0, zgyro,
                                 0, 0, 0, 0, 0, 0, 0, 0x3F)
    return bytes(msg.pack(mav))


def sender_us(t_s: float) -> int:
    return round((t_s - BOOT_S) * 1e6)


def sender_ms(t_s: float) -> int:
    return round((t_s - BOOT_S) * 1e3)


# ---- GNSS -------------------------------------------------------------------------------


def test_gps_raw_int_fix_round_trips_and_enu_is_anchored_at_the_first_good_fix(link):
    lk = link()
    lk.emitter.send_gnss(T0, 5.0, -3.0, 0.0, 0.0, 0.8)
    lk.emitter.send_gnss(T0 + 0.2, 105.0, 47.0, 1.2, -0.7, 0.8, sigma_vel_mps=0.15)
    first, second = lk.receive(2, arrival_s=T0 + 0.3)
    assert isinstance(second, GnssFix)
    assert (first.east_m, first.north_m) == (0.0, 0.0)
    assert second.east_m == pytest.approx(100.0, abs=CM)
    assert second.north_m == pytest.approx(50.0, abs=CM)
    assert second.vel_east_mps == pytest.approx(1.2, abs=CM)
    assert second.vel_north_mps == pytest.approx(-0.7, abs=CM)
    assert second.sigma_m == pytest.approx(0.8)
    assert second.sigma_vel_mps == pytest.approx(0.15)
    anchor = lk.emitter.frame.to_geodetic(5.0, -3.0, 0.0)
    assert lk.sensors.frame.lat0_deg == pytest.approx(anchor[0], abs=1e-7)
    assert lk.sensors.frame.lon0_deg == pytest.approx(anchor[1], abs=1e-7)


def test_a_fix_without_3d_fix_is_rejected_and_does_not_anchor(link):
    lk = link()
    lk.emitter.send_gnss(T0, 50.0, 50.0, 0.0, 0.0, 3.0, fix_type=2)
    assert lk.receive(1) == []
    assert lk.sensors.stats["no_fix"] == 1
    assert lk.sensors.frame is None
    lk.emitter.send_gnss(T0 + 0.2, 10.0, 0.0, 0.0, 0.0, 0.02, fix_type=6)  # RTK fixed
    (fix,) = lk.receive(1)
    assert (fix.east_m, fix.north_m) == (0.0, 0.0)


def test_the_fix_type_reaches_the_estimator_rtk_float_as_float(link):
    """GPS_RAW_INT's fix_type passes through: the EKF trusts an RTK float less than a fixed."""
    lk = link()
    for i, fix_type in enumerate((3, 6, 5, 6)):
        lk.emitter.send_gnss(T0 + 0.2 * i, 1.0, 2.0, 0.0, 0.0, 0.02, fix_type=fix_type,
                             satellites=(9, 17, 14, 255)[i])
    fixes = lk.receive(4)
    assert [f.fix_type for f in fixes] == [3, 6, 5, 6]
    assert [f.satellites for f in fixes] == [9, 17, 14, 255]  # 255: the receiver's unknown


def test_a_configured_origin_anchors_enu_at_that_point(link):
    lk = link(config=DecoderConfig(origin=ORIGIN))
    lk.emitter.send_gnss(T0, 30.0, 40.0, 0.0, 0.0, 1.0, up_m=12.0)
    (fix,) = lk.receive(1)
    assert (fix.east_m, fix.north_m) == pytest.approx((30.0, 40.0), abs=CM)


def test_global_position_int_source_decodes_ned_velocity_and_ignores_gps_raw_int(link):
    lk = link("global_position_int", DecoderConfig(origin=ORIGIN, fused_sigma_m=0.3))
    lk.emitter.send_gnss(T0, 1.0, 1.0, 0.0, 0.0, 1.0)
    lk.emitter.send_global_position(T0, 20.0, -10.0, 0.5, 1.5, yaw_rad=0.3)
    (fix,) = lk.receive(2)
    assert (fix.east_m, fix.north_m) == pytest.approx((20.0, -10.0), abs=CM)
    assert (fix.vel_east_mps, fix.vel_north_mps) == pytest.approx((0.5, 1.5), abs=CM)
    assert fix.sigma_m == 0.3
    assert lk.sensors.stats["ignored"] == 1


def test_global_position_int_of_zeros_means_no_position(link):
    lk = link("global_position_int")
    lk.emitter.mav.global_position_int_send(sender_ms(T0), 0, 0, 0, 0, 0, 0, 0, 65535)
    assert lk.receive(1) == []
    assert lk.sensors.stats["no_position"] == 1


def test_sigma_falls_back_to_hdop_times_uere_then_to_the_default(link):
    lk = link(config=DecoderConfig(uere_m=2.0, default_sigma_m=7.0))
    lat, lon = round(ORIGIN[0] * 1e7), round(ORIGIN[1] * 1e7)
    lk.emitter.mav.gps_raw_int_send(sender_us(T0), 3, lat, lon, 0, 150, 65535, 0, 0, 9)
    lk.emitter.mav.gps_raw_int_send(sender_us(T0 + 0.2), 3, lat, lon, 0, 65535, 65535,
                                    65535, 65535, 9)
    by_hdop, by_default = lk.receive(2)
    assert by_hdop.sigma_m == pytest.approx(3.0)
    assert by_default.sigma_m == 7.0
    assert by_default.sigma_vel_mps == DecoderConfig().unknown_sigma_vel_mps  # vel unknown
    assert lk.sensors.stats["sigma_defaulted"] == 1


def test_time_of_validity_of_a_fix_is_kept_earlier_than_its_arrival(link):
    """IMU messages (1 ms latency) fix the sender clock; a fix valid 150 ms before it was
    sent keeps its time of validity instead of taking its arrival time."""
    lk = link()
    for i in range(50):
        t = T0 + 0.02 * i
        lk.emitter.send_imu(t, 0.0, 0.0, 0.0)
        lk.receive(1, arrival_s=t + LATENCY_S)
    t_valid, arrival = T0 + 0.85, T0 + 1.0 + LATENCY_S
    lk.emitter.send_gnss(t_valid, 1.0, 2.0, 0.0, 0.0, 0.5)
    (fix,) = lk.receive(1, arrival_s=arrival)
    assert fix.t_s == pytest.approx(t_valid + LATENCY_S, abs=1e-6)
    assert fix.t_s < arrival - 0.14


# ---- IMU and attitude -------------------------------------------------------------------


def test_highres_imu_frd_is_turned_into_flu(link):
    """FRD zgyro +0.5 is a turn to the right (clockwise from above): FLU gyro_z −0.5;
    FRD yacc +2 points right: FLU accel_y −2."""
    lk = link()
    lk.emitter.mav.highres_imu_send(sender_us(T0), 1.0, 2.0, -G, 0.01, 0.02, 0.5,
                                    0, 0, 0, 0, 0, 0, 0, 0x3F)
    (imu,) = lk.receive(1)
    assert isinstance(imu, ImuSample)
    assert imu.gyro_z_radps == pytest.approx(-0.5, rel=F32)
    assert imu.accel_x_mps2 == pytest.approx(1.0, rel=F32)
    assert imu.accel_y_mps2 == pytest.approx(-2.0, rel=F32)


def test_emitter_puts_flu_values_on_the_wire_as_frd():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        emitter = MavlinkEmitter(f"udpout:127.0.0.1:{sock.getsockname()[1]}")
        emitter.send_imu(1.0, gyro_z=0.4, accel_x=0.2, accel_y=1.5)
        sock.settimeout(2.0)
        data = sock.recv(1024)
        emitter.close()
    assert data[0] == 0xFD  # MAVLink 2
    (msg,) = packer().parse_buffer(data)
    assert msg.get_type() == "HIGHRES_IMU"
    assert (msg.xacc, msg.yacc, msg.zacc) == pytest.approx((0.2, -1.5, -G), rel=F32)
    assert msg.zgyro == pytest.approx(-0.4, rel=F32)
    assert msg.time_usec == 1_000_000
    assert msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1


def mavlink1_frame(msg, mav: mavlink.MAVLink, v1_payload_len: int) -> bytes:
    """A MAVLink 1 frame without the v2 extension fields, which pymavlink's
    ``force_mavlink1`` packing would keep in the payload."""
    packed = msg.pack(mav, force_mavlink1=True)
    header = bytes([0xFE, v1_payload_len]) + packed[2:6]
    payload = packed[6:6 + v1_payload_len]
    crc = mavlink.x25crc(header[1:] + payload + bytes([msg.crc_extra])).crc
    return header + payload + crc.to_bytes(2, "little")


def test_a_mavlink_1_frame_decodes_and_its_missing_extensions_read_as_absent(link):
    lk = link()
    mav = packer()
    lat, lon = round(ORIGIN[0] * 1e7), round(ORIGIN[1] * 1e7)
    msg = mav.gps_raw_int_encode(sender_us(T0), 3, lat, lon, 0, 80, 65535, 0, 0, 9, h_acc=300)
    lk.send_raw(mavlink1_frame(msg, mav, 30))  # common.xml: 30 bytes before the extensions
    (fix,) = lk.receive(1)
    assert fix.sigma_m == pytest.approx(0.8 * DecoderConfig().uere_m)  # h_acc is not in v1


RAW_ACCEL_SCALE = G / 2048  # MPU-6000 at ±16 g
RAW_GYRO_SCALE = math.radians(1 / 16.4)  # MPU-6000 at ±2000 °/s


@pytest.mark.parametrize(("imu_message", "tolerance"), [
    ("highres_imu", 1e-6), ("scaled_imu", 0.005), ("raw_imu", 0.003)])
def test_each_imu_message_round_trips_within_its_quantisation(link, imu_message, tolerance):
    scales = {"raw_accel_scale_mps2": RAW_ACCEL_SCALE, "raw_gyro_scale_radps": RAW_GYRO_SCALE}
    lk = link(config=DecoderConfig(imu_message=imu_message, **scales),
              imu_message=imu_message, **scales)
    lk.emitter.send_imu(T0, gyro_z=0.25, accel_x=0.8, accel_y=-0.3)
    (imu,) = lk.receive(1)
    assert imu.gyro_z_radps == pytest.approx(0.25, abs=tolerance)
    assert imu.accel_x_mps2 == pytest.approx(0.8, abs=tolerance)
    assert imu.accel_y_mps2 == pytest.approx(-0.3, abs=tolerance)


def test_other_imu_messages_are_ignored(link):
    lk = link(imu_message="scaled_imu")
    lk.emitter.send_imu(T0, 0.1, 0.1, 0.1)
    assert lk.receive(1) == []
    assert lk.sensors.stats["ignored"] == 1


def test_highres_imu_honours_fields_updated(link):
    lk = link()
    send = lk.emitter.send_imu
    send(T0, 0.1, 1.0, 0.5, fields_updated=0x20)  # only zgyro: no accel yet
    send(T0 + 0.01, 0.2, 1.0, 0.5)  # all
    send(T0 + 0.02, 0.3, 9.0, 9.0, fields_updated=0x20)  # accel fields hold stale junk
    send(T0 + 0.03, 0.4, 9.0, 9.0, fields_updated=0x1C0)  # magnetometer only
    complete, gyro_only = lk.receive(4)
    assert lk.sensors.stats["imu_incomplete"] == 1
    assert lk.sensors.stats["imu_not_updated"] == 1
    assert (complete.gyro_z_radps, complete.accel_x_mps2) == pytest.approx((0.2, 1.0))
    assert gyro_only.gyro_z_radps == pytest.approx(0.3)
    assert (gyro_only.accel_x_mps2, gyro_only.accel_y_mps2) == pytest.approx((1.0, 0.5))


def test_attitude_ned_frd_is_turned_into_enu_flu(link):
    lk = link()
    # facing north, nose up 0.1, right wing down 0.2, turning right (clockwise) at 0.3 rad/s
    lk.emitter.mav.attitude_send(sender_ms(T0), 0.2, 0.1, 0.0, 0.0, 0.0, 0.3)
    (att,) = lk.receive(1)
    assert isinstance(att, AttitudeSample)
    assert att.yaw_rad == pytest.approx(math.pi / 2)
    assert att.pitch_rad == pytest.approx(-0.1, rel=F32)
    assert att.roll_rad == pytest.approx(0.2, rel=F32)
    assert att.yaw_rate_radps == pytest.approx(-0.3, rel=F32)


def test_attitude_round_trips_through_the_emitter(link):
    lk = link()
    lk.emitter.send_attitude(T0, 0.05, -0.1, 2.5, 0.01, 0.02, -0.4)
    (att,) = lk.receive(1)
    got = (att.roll_rad, att.pitch_rad, att.yaw_rad,
           att.roll_rate_radps, att.pitch_rate_radps, att.yaw_rate_radps)
    assert got == pytest.approx((0.05, -0.1, 2.5, 0.01, 0.02, -0.4), abs=1e-6)


# ---- heartbeat and routing --------------------------------------------------------------


def test_heartbeat_is_sent_at_1hz_and_gives_liveness_per_system(link):
    lk = link()
    px4 = lk.add_emitter(system_id=2, autopilot="px4")
    sent = [lk.emitter.heartbeat(t) for t in (T0, T0 + 0.5, T0 + 1.0)]
    assert sent == [True, False, True]
    px4.heartbeat(T0)
    lk.receive(3, arrival_s=T0 + 1.0)
    px4.close()
    ardupilot, other = lk.sensors.heartbeats[1], lk.sensors.heartbeats[2]
    assert (ardupilot.mav_type, ardupilot.autopilot) == (
        mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert other.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert ardupilot.t_s == T0 + 1.0
    assert lk.sensors.link_alive(T0 + 3.9, system_id=1)
    assert not lk.sensors.link_alive(T0 + 4.1)
    assert not lk.sensors.link_alive(T0, system_id=3)


def test_sensor_messages_from_another_system_are_counted_and_dropped(link):
    lk = link(config=DecoderConfig(system_id=1), system_id=7)
    lk.emitter.send_imu(T0, 0.1, 0.1, 0.1)
    assert lk.receive(1) == []
    assert lk.sensors.stats["other_system"] == 1


def test_one_poll_reads_no_more_than_its_byte_budget():
    clock = ManualClock(T0)
    with MavlinkSensors("udpin:127.0.0.1:0", clock, max_bytes_per_poll=100) as sensors:
        mav = packer()
        frames = [highres_frame(mav, sender_us(T0 + 0.01 * i)) for i in range(5)]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            for frame in frames:
                sock.sendto(frame, sensors.local_address)
        per_poll = []
        deadline = time.monotonic() + 2.0
        while sum(per_poll) < len(frames) and time.monotonic() < deadline:
            select.select([sensors.fileno()], [], [], 0.05)
            per_poll.append(len(sensors.poll()))
    assert 50 < len(frames[0]) < 100  # so two frames, not one or three, reach the budget
    assert sum(per_poll) == 5
    assert max(per_poll) == 2


# ---- untrusted input --------------------------------------------------------------------


def test_garbage_truncated_and_corrupt_datagrams_are_counted_and_later_frames_decode(link):
    lk = link()
    mav = packer()
    frame = highres_frame(mav, sender_us(T0))
    bad_crc = frame[:-1] + bytes([frame[-1] ^ 0xFF])
    bad_payload = frame[:15] + bytes([frame[15] ^ 0x01]) + frame[16:]
    garbage = random.Random(7).randbytes(300)
    for data in (garbage, frame[:20], bad_crc, bad_payload, b"\xfd", b""):
        lk.send_raw(data)
    assert lk.receive(6) == []
    stats = lk.sensors.stats
    assert stats["bad_data"] >= 3
    assert stats["truncated"] >= 2
    assert stats["messages"] == 0
    lk.send_raw(highres_frame(mav, sender_us(T0 + 0.01), zgyro=0.7))
    (imu,) = lk.receive(1)
    assert imu.gyro_z_radps == pytest.approx(-0.7, rel=F32)


@pytest.mark.parametrize("false_start", [
    b"\xfd\xff\x00",  # claims 255 payload bytes: longer than what follows
    b"\xfd\x10\x00\x00\x00\x01\x01\xaa\xbb\xcc",  # unknown id 0xccbbaa: pymavlink skips CRC
    b"\xfe\x05\x00\x01\x01\x00",  # MAVLink 1 HEARTBEAT header, too short, bad CRC
])
def test_a_false_start_in_garbage_does_not_swallow_the_frame_after_it(link, false_start):
    lk = link()
    lk.send_raw(b"\x00\x13" + false_start + highres_frame(packer(), sender_us(T0), zgyro=0.3))
    (imu,) = lk.receive(1)
    assert imu.gyro_z_radps == pytest.approx(-0.3, rel=F32)


def test_nan_and_inf_fields_are_rejected(link):
    lk = link()
    mav = lk.emitter.mav
    mav.highres_imu_send(sender_us(T0), math.nan, 0, 0, 0, 0, 0.1, 0, 0, 0, 0, 0, 0, 0, 0x3F)
    mav.highres_imu_send(sender_us(T0 + 0.01), 0, 0, 0, 0, 0, math.inf,
                         0, 0, 0, 0, 0, 0, 0, 0x3F)
    mav.attitude_send(sender_ms(T0), 0.0, 0.0, math.nan, 0, 0, 0)
    mav.attitude_send(sender_ms(T0 + 0.01), 0.0, 0.0, 0.0, 0, 0, -math.inf)
    assert lk.receive(4) == []
    assert lk.sensors.stats["nonfinite"] == 4


def test_out_of_range_positions_and_absurd_velocities_are_rejected(link):
    lk = link()
    mav = lk.emitter.mav
    lat, lon = round(ORIGIN[0] * 1e7), round(ORIGIN[1] * 1e7)
    for i, (la, lo, vel, cog) in enumerate([
            (910_000_000, lon, 0, 0), (lat, -1_810_000_000, 0, 0),  # |lat| > 90, |lon| > 180
            (lat, lon, 6000, 0),  # 60 m/s
            (lat, lon, 100, 36000)]):  # course ≥ 360°
        mav.gps_raw_int_send(sender_us(T0 + 0.1 * i), 3, la, lo, 0, 100, 100, vel, cog, 9,
                             h_acc=500)
    assert lk.receive(4) == []
    assert lk.sensors.stats["out_of_range"] == 3
    assert lk.sensors.stats["absurd_velocity"] == 1
    assert lk.sensors.frame is None


def test_time_going_backwards_repeating_or_jumping_is_rejected(link):
    lk = link()
    for i in range(120):  # 1.2 s of 100 Hz IMU: past the clock model's warm-up
        t = T0 + 0.01 * i
        lk.emitter.send_imu(t, 0.0, 0.0, 0.0)
        lk.receive(1, arrival_s=t + LATENCY_S)
    now = T0 + 1.2
    for t_sender in (now - 0.5, now - 0.01, now + 5.0, now):  # back, repeat, jump, good
        lk.emitter.send_imu(t_sender, 0.0, 0.0, 0.0)
    samples = lk.receive(4, arrival_s=now + LATENCY_S)
    stats = lk.sensors.stats
    assert (stats["time_backwards"], stats["time_repeated"], stats["time_jump"]) == (1, 1, 1)
    assert [s.t_s for s in samples] == [pytest.approx(now + LATENCY_S)]


def test_serial_stream_split_and_corrupted_still_decodes():
    """A pty stands in for /dev/ttyACM0: a frame arrives split across reads, after garbage
    whose false start marker claims the bytes of the real frame."""
    master, slave = os.openpty()
    with MavlinkSensors(f"{os.ttyname(slave)},921600", ManualClock(T0)) as sensors:
        frame = highres_frame(packer(), sender_us(T0), zgyro=0.2)
        samples = []
        for chunk in (b"\x55\xfd\x30\x00" + frame[:9], frame[9:] + bytes(60)):
            target = sensors.stats["bytes"] + len(chunk)
            os.write(master, chunk)
            deadline = time.monotonic() + 2.0
            while sensors.stats["bytes"] < target and time.monotonic() < deadline:
                select.select([sensors.fileno()], [], [], 0.05)
                samples += sensors.poll()
        assert [s.gyro_z_radps for s in samples] == [pytest.approx(-0.2, rel=F32)]
        assert sensors.stats["datagrams"] == 0
    os.close(master)
    os.close(slave)


# ---- property: random bytes into the decoder --------------------------------------------

VALID = highres_frame(packer(), sender_us(T0), zgyro=0.6)
UNBOUNDED = DecoderConfig(max_rescans_per_feed=10**6)


@settings(max_examples=300, deadline=None)
@given(garbage=st.binary(max_size=400))
def test_random_bytes_never_break_the_decoder(garbage):
    """Whatever precedes it, a valid frame decodes: in the next datagram, in the same one,
    or later in a stream (with the rescan bound lifted: hypothesis likes runs of 0xFD)."""
    datagrams = MavlinkDecoder()
    assert datagrams.feed(garbage, T0) == []
    assert [s.t_s for s in datagrams.feed(VALID, T0 + 0.01)] == [pytest.approx(T0 + 0.01)]
    joined = MavlinkDecoder(config=UNBOUNDED).feed(garbage + VALID, T0)
    assert [type(s) for s in joined] == [ImuSample]
    stream = MavlinkDecoder(config=UNBOUNDED)
    stream.feed(garbage, T0, datagram=False)
    decoded = stream.feed(VALID + bytes(300), T0, datagram=False)
    assert [s.gyro_z_radps for s in decoded] == [pytest.approx(-0.6, rel=F32)]
    for decoder in (datagrams, stream):
        assert decoder.stats["decode_error"] == 0
        assert decoder.stats["bytes"] == len(garbage) + len(VALID) + (
            300 if decoder is stream else 0)


def test_crafted_false_starts_are_dropped_after_the_rescan_bound_and_the_next_datagram_decodes():
    decoder = MavlinkDecoder(config=DecoderConfig(max_rescans_per_feed=16))
    assert decoder.feed(b"\xfd" * 2000 + VALID, T0) == []
    assert decoder.stats["garbage_dropped"] == 1
    assert decoder.stats["bad_data"] == 17  # 16 parsed again, then the rest dropped
    assert [type(s) for s in decoder.feed(VALID, T0)] == [ImuSample]
