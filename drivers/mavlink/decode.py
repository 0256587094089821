"""MAVLink GPS/IMU messages → typed samples (functional core: bytes and arrival time in).

Frames come from outside and are untrusted. pymavlink's parser (robust mode) frames them and
checks CRCs; every message is then checked for range and finiteness, its sender timestamp is
mapped onto our clock (drivers.mavlink.sender_clock), and whatever fails is counted in ``stats``
under
the reason's name. ``feed`` never raises.

Frames and units (MAVLink common.xml):
- MAVLink IMUs report in body FRD (x forward, y right, z down); our body frame is FLU
  (x forward, y left, z up), so y and z components change sign: gyro_z and accel_y flip.
  The accelerometer gives specific force (at rest z reads −g in FRD, +g in FLU).
- ATTITUDE is FRD relative to NED; as ENU/FLU (REP-103): roll stays, pitch flips (positive
  is nose down about y-left), yaw_enu = π/2 − yaw_ned (CCW from east); rates (p, −q, −r).
- GPS_RAW_INT: lat/lon degE7, alt mm (MSL; alt_ellipsoid preferred when sent), vel cm/s,
  cog cdeg clockwise from north, so v_e = v sin(cog), v_n = v cos(cog); accuracy from h_acc
  (mm), else HDOP (eph/100) × UERE; fix_type passes through (5 RTK float, 6 RTK fixed: the
  estimator trusts a float less), below a 3D fix the message is refused.
  GLOBAL_POSITION_INT: vx north, vy east, cm/s; a fused estimate, taken as a 3D fix.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from drivers.mavlink.geodesy import LocalTangentPlane
from drivers.mavlink.sender_clock import Rejected, SenderClock
from drivers.mavlink.wire import mavlink
from drivers.ports.geometry import wrap_angle
from drivers.ports.samples import FIX_3D, SATELLITES_UNKNOWN, GnssFix, ImuSample

STANDARD_GRAVITY_MPS2 = 9.80665
UINT16_UNKNOWN = 65535
UNIX_TIME_MIN_US = 10**15
"""A time_usec at or above this (year 2001) is UNIX time; below it, time since boot."""

GnssSource = Literal["gps_raw_int", "global_position_int"]
ImuMessage = Literal["highres_imu", "scaled_imu", "raw_imu"]

_HIGHRES_XACC = mavlink.HIGHRES_IMU_UPDATED_XACC
_HIGHRES_YACC = mavlink.HIGHRES_IMU_UPDATED_YACC
_HIGHRES_ZGYRO = mavlink.HIGHRES_IMU_UPDATED_ZGYRO
_PARSER_RESET_LENGTH = mavlink.HEADER_LEN_V1 + 2
_FRAME_V2_OVERHEAD = mavlink.HEADER_LEN_V2 + 2  # header and CRC around the payload

REJECTION_KEYS = (
    # framing: bytes or messages that did not decode
    "bad_data", "unknown_msg", "truncated", "oversize", "garbage_dropped", "decode_error",
    "io_error",
    # content: a decoded message whose values cannot be true
    "nonfinite", "out_of_range", "absurd_velocity",
    # time: a sample whose time of validity cannot be trusted
    "time_missing", "time_backwards", "time_repeated", "time_jump", "stale",
)
"""The counters of what the decoder refused from the link (the daemon reports each)."""

STAT_KEYS = (
    *REJECTION_KEYS,
    # framing
    "datagrams", "bytes", "messages", "seq_lost",
    # routing
    "ignored", "other_system",
    # content: not refused, but not a sample either (or a sample with a default)
    "no_fix", "no_position", "imu_not_updated", "imu_incomplete", "sigma_defaulted",
    # time
    "clock_resync",
    # output
    "gnss", "imu", "attitude", "heartbeat",
)


@dataclass(frozen=True, slots=True)
class AttitudeSample:
    """Attitude estimate (ATTITUDE) in ENU / body FLU: yaw CCW from east, pitch + nose down."""

    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_radps: float
    pitch_rate_radps: float
    yaw_rate_radps: float


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """The last HEARTBEAT of one system, stamped with its arrival on our clock."""

    t_s: float
    component_id: int
    mav_type: int
    autopilot: int
    system_status: int


Sample = GnssFix | ImuSample | AttitudeSample


class FastHighresImu:
    """HIGHRES_IMU as the fast path of MavlinkDecoder._single_frame decodes it: the fields the
    decoder reads, and pymavlink's accessors for the header, with the values pymavlink's
    MAVLink.decode would give (the same struct, the same zero padding of a payload MAVLink 2
    trimmed). A field the decoder does not read is not here: reading it raises
    AttributeError, which _on_message counts as a decode_error."""

    __slots__ = ("fields_updated", "id", "seq", "src_component", "src_system", "time_usec",
                 "xacc", "yacc", "zgyro")

    def get_type(self) -> str:
        return "HIGHRES_IMU"

    def get_msgId(self) -> int:  # pymavlink's names
        return _HIGHRES_IMU_ID

    def get_srcSystem(self) -> int:
        return self.src_system

    def get_srcComponent(self) -> int:
        return self.src_component

    def get_seq(self) -> int:
        return self.seq


_HIGHRES_IMU_ID = mavlink.MAVLINK_MSG_ID_HIGHRES_IMU
_HIGHRES_TYPE = mavlink.mavlink_map[_HIGHRES_IMU_ID]
_HIGHRES_STRUCT = _HIGHRES_TYPE.unpacker
_HIGHRES_CRC_EXTRA = bytes([_HIGHRES_TYPE.crc_extra])
_HIGHRES_FIELDS = _HIGHRES_TYPE.fieldnames
_HIGHRES_READ = tuple(_HIGHRES_FIELDS.index(name) for name in (
    "time_usec", "xacc", "yacc", "zgyro", "fields_updated", "id"))
# The struct's fields in the message's order, no arrays: what pymavlink's reordering of the
# unpacked tuple then leaves as it is. A dialect where that is not so gets no fast path.
HIGHRES_FAST_PATH = list(_HIGHRES_TYPE.orders) == list(range(len(_HIGHRES_FIELDS))) \
    and all(n == 1 for n in _HIGHRES_TYPE.lengths)


def decode_highres_imu(data: bytes) -> FastHighresImu | None:
    """One unsigned MAVLink 2 frame of HIGHRES_IMU (the caller checked the marker, the flags
    and the length) decoded by the precompiled struct; None if its CRC (X.25 over the frame
    after the marker, with the message's CRC extra: pymavlink's x25crc, fastcrc when
    installed) does not match, for pymavlink to refuse it as it does.

    pymavlink's MAVLink.decode spends ~20 µs on this message (the header unpacked into a
    tuple, the payload copied twice, the fields reordered through a list, a message object
    of 16 attributes and a header object); this is the same arithmetic in ~3 µs."""
    if _MCRF4XX is not None and isinstance(data, bytes):  # x25crc's own call, unwrapped
        crc = _MCRF4XX(_HIGHRES_CRC_EXTRA, _MCRF4XX(data[1:-2], 0xFFFF))
    else:
        x25 = mavlink.x25crc(data[1:-2])
        x25.accumulate(_HIGHRES_CRC_EXTRA)
        crc = x25.crc
    if crc != data[-2] | data[-1] << 8:
        return None
    size = _HIGHRES_STRUCT.size
    payload = data[_HEADER_LEN_V2:-2]
    if len(payload) < size:  # MAVLink 2 trims trailing zero bytes: put them back
        payload += bytes(size - len(payload))
    values = _HIGHRES_STRUCT.unpack(payload[:size])
    msg = FastHighresImu()
    t, xa, ya, zg, fu, ident = _HIGHRES_READ
    msg.time_usec, msg.xacc, msg.yacc, msg.zgyro = values[t], values[xa], values[ya], values[zg]
    msg.fields_updated, msg.id = values[fu], values[ident]
    msg.seq, msg.src_system, msg.src_component = data[4], data[5], data[6]
    return msg


_HEADER_LEN_V2 = mavlink.HEADER_LEN_V2
_MCRF4XX = getattr(mavlink, "mcrf4xx", None)  # fastcrc's CRC-16/MCRF4XX, which x25crc calls


@dataclass(frozen=True, slots=True)
class DecoderConfig:
    """Decoder settings; every limit is in SI units."""

    imu_message: ImuMessage = "highres_imu"
    system_id: int | None = None
    """Accept sensor messages from this system only (None: any system)."""
    imu_id: int = 0
    """IMU instance (the ``id`` field of HIGHRES_IMU and RAW_IMU)."""
    origin: tuple[float, float, float] | None = None
    """ENU anchor (lat deg, lon deg, alt m); None anchors at the first good fix."""
    raw_accel_scale_mps2: float = STANDARD_GRAVITY_MPS2 * 1e-3
    """RAW_IMU counts → m/s² (ArduPilot sends mg there)."""
    raw_gyro_scale_radps: float = 1e-3
    """RAW_IMU counts → rad/s (ArduPilot sends mrad/s there)."""
    max_speed_mps: float = 30.0
    max_accel_mps2: float = 16 * STANDARD_GRAVITY_MPS2
    max_gyro_radps: float = math.radians(2000.0)
    uere_m: float = 2.0
    """User equivalent range error: σ = HDOP × UERE when the receiver sends no h_acc."""
    default_sigma_m: float = 5.0
    default_sigma_vel_mps: float = 0.1
    unknown_sigma_vel_mps: float = 100.0
    """σ of the zero velocity reported when the receiver does not know its velocity."""
    fused_sigma_m: float = 1.0
    """σ given to GLOBAL_POSITION_INT positions, which carry no accuracy."""
    fused_sigma_vel_mps: float = 0.1
    max_datagram_bytes: int = 4096
    max_rescans_per_feed: int = 128
    """False starts parsed again per ``feed``; past that the buffered bytes are dropped, which
    bounds crafted garbage (every byte a false start) to a few ms per feed instead of ~0.1 s
    per 4 KiB. Random line noise has about 2 start markers in 256 bytes."""
    clock_window_s: float = 10.0
    max_clock_jump_s: float = 0.1
    max_latency_s: float = 1.0
    clock_warmup_s: float = 1.0
    clock_resync_after: int = 20


def _finite_within(value: float, limit: float) -> float:
    if not math.isfinite(value):
        raise Rejected("nonfinite")
    if abs(value) > limit:
        raise Rejected("out_of_range")
    return value


def _lat_lon_deg(lat_e7: int, lon_e7: int) -> tuple[float, float]:
    if abs(lat_e7) > 900_000_000 or abs(lon_e7) > 1_800_000_000:
        raise Rejected("out_of_range")
    return lat_e7 * 1e-7, lon_e7 * 1e-7


class MavlinkDecoder:
    """Bytes from a MAVLink link → GnssFix / ImuSample / AttitudeSample, with counted rejects."""

    def __init__(self, source: GnssSource = "gps_raw_int",
                 config: DecoderConfig | None = None) -> None:
        self.config = cfg = config or DecoderConfig()
        gnss = {"gps_raw_int": (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, self._gps_raw_int),
                "global_position_int": (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                        self._global_position_int)}
        imus = {"highres_imu": (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU, self._highres_imu),
                "scaled_imu": (mavlink.MAVLINK_MSG_ID_SCALED_IMU, self._scaled_imu),
                "raw_imu": (mavlink.MAVLINK_MSG_ID_RAW_IMU, self._raw_imu)}
        if source not in gnss or cfg.imu_message not in imus:
            raise ValueError(f"unknown GNSS source {source!r} or IMU {cfg.imu_message!r}")
        self._handlers: dict[int, Callable[[Any, float], Sample | None]] = dict(
            [gnss[source], imus[cfg.imu_message],
             (mavlink.MAVLINK_MSG_ID_ATTITUDE, self._attitude)])
        self.stats: dict[str, int] = dict.fromkeys(STAT_KEYS, 0)
        self.heartbeats: dict[int, Heartbeat] = {}
        self.last_heartbeat_s: float | None = None  # the latest of heartbeats' arrivals
        self.frame = LocalTangentPlane.at(*cfg.origin) if cfg.origin is not None else None
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._clocks: dict[tuple[int, int, str], SenderClock] = {}
        self._last_seq: dict[tuple[int, int], int] = {}
        self._imu_held: list[float | None] = [None, None, None]  # gyro_z, accel_x, accel_y
        self._rescans_left = cfg.max_rescans_per_feed
        # Message ids _single_frame decodes without pymavlink (same values, same refusals);
        # emptied, every frame goes through pymavlink (tests compare the two).
        self.fast_ids: frozenset[int] = frozenset(
            {_HIGHRES_IMU_ID} if HIGHRES_FAST_PATH else ())

    # ---- framing -----------------------------------------------------------------------

    def feed(self, data: bytes, arrival_s: float, datagram: bool = True) -> list[Sample]:
        """Decode ``data`` that arrived at ``arrival_s`` (our clock); never raises.

        ``datagram``: the bytes are one UDP datagram, which holds whole frames only, so a
        frame left incomplete at its end is truncated (or a false start inside garbage) and
        the bytes after its first are parsed again. Otherwise (serial, TCP) the bytes are a
        piece of a stream and an incomplete frame waits for the next piece.
        """
        self.stats["bytes"] += len(data)
        self._rescans_left = self.config.max_rescans_per_feed
        out: list[Sample] = []
        if datagram:
            self.stats["datagrams"] += 1
            if len(data) > self.config.max_datagram_bytes:
                self.stats["oversize"] += 1
                return out
        try:
            if not (datagram and self._single_frame(data, arrival_s, out)):
                self._parse(data, arrival_s, out)
                if datagram:
                    self._flush_datagram(arrival_s, out)
        except Exception:  # a fault inside pymavlink's parser must not reach the loop
            self.stats["decode_error"] += 1
            self._drop_buffer()
        return out

    def _single_frame(self, data: bytes, arrival_s: float, out: list[Sample]) -> bool:
        """A datagram that is exactly one unsigned MAVLink 2 frame of a known message (what
        a flight controller sends): pymavlink's decode alone, which checks the CRC, without
        its byte-stream framing, which costs as much again. False, with nothing done, for
        anything else (a bad CRC included): the general path frames and counts it."""
        if len(data) < _FRAME_V2_OVERHEAD or data[0] != mavlink.PROTOCOL_MARKER_V2 \
                or data[2] != 0 or len(data) != data[1] + _FRAME_V2_OVERHEAD:
            return False
        msg: Any = None
        if data[7] | data[8] << 8 | data[9] << 16 in self.fast_ids \
                and self._parser.signing.secret_key is None:
            msg = decode_highres_imu(data)  # None: a bad CRC, which pymavlink refuses below
        if msg is None:
            try:
                msg = self._parser.decode(bytearray(data))
            except mavlink.MAVError:
                return False
            if msg.get_type().startswith("UNKNOWN_"):
                return False
        sample = self._on_message(msg, arrival_s)
        if sample is not None:
            out.append(sample)
        return True

    def _parse(self, data: bytes, arrival_s: float, out: list[Sample]) -> None:
        msg = self._parser.parse_char(data)
        while msg is not None:
            sample = self._on_message(msg, arrival_s)
            if sample is not None:
                out.append(sample)
            msg = self._parser.parse_char(b"")

    def _flush_datagram(self, arrival_s: float, out: list[Sample]) -> None:
        parser = self._parser
        if parser.buf_len() > 0:
            self.stats["truncated"] += 1
        while parser.buf_len() > 0:
            parser.buf_index += 1
            parser.expected_length = _PARSER_RESET_LENGTH
            self._parse(b"", arrival_s, out)
        self._drop_buffer()

    def _drop_buffer(self) -> None:
        self._parser.buf = bytearray()
        self._parser.buf_index = 0
        self._parser.expected_length = _PARSER_RESET_LENGTH

    def _rescan(self, frame: bytes | bytearray) -> None:
        """Parse a rejected frame again from its second byte.

        pymavlink skips all bytes of a frame that fails its CRC (or has an unknown id, which
        it cannot check), so a false start marker inside garbage would swallow the real frame
        that follows it. The rejected bytes are still in the parser's buffer, just before its
        read index, unless the parser emptied the buffer after them.
        """
        if len(frame) < 2:
            return
        if self._rescans_left <= 0:
            self.stats["garbage_dropped"] += 1
            self._drop_buffer()
            return
        self._rescans_left -= 1
        parser = self._parser
        if parser.buf_len() == 0:
            parser.buf = bytearray(frame[1:])
            parser.buf_index = 0
        else:
            parser.buf_index -= len(frame) - 1
        parser.expected_length = _PARSER_RESET_LENGTH

    def _on_message(self, msg: Any, arrival_s: float) -> Sample | None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.stats["bad_data"] += 1
            if msg.reason != "Bad prefix":
                self._rescan(msg.data)
            return None
        if mtype.startswith("UNKNOWN_"):
            self.stats["unknown_msg"] += 1
            self._rescan(msg.data)
            return None
        self.stats["messages"] += 1
        self._count_lost(msg)
        try:
            return self._route(msg, arrival_s)
        except Rejected as rejection:
            self.stats[rejection.reason] = self.stats.get(rejection.reason, 0) + 1
        except Exception:  # a field we did not foresee must not reach the loop
            self.stats["decode_error"] += 1
        return None

    def _count_lost(self, msg: Any) -> None:
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        last = self._last_seq.get(key)
        if last is not None:
            self.stats["seq_lost"] += (seq - last - 1) % 256
        self._last_seq[key] = seq

    def _route(self, msg: Any, arrival_s: float) -> Sample | None:
        msg_id = msg.get_msgId()
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self._heartbeat(msg, arrival_s)
            return None
        handler = self._handlers.get(msg_id)
        if handler is None:
            raise Rejected("ignored")
        system_id = self.config.system_id
        if system_id is not None and msg.get_srcSystem() != system_id:
            raise Rejected("other_system")
        return handler(msg, arrival_s)

    # ---- time --------------------------------------------------------------------------

    def _local_time(self, msg: Any, sender_us: int, arrival_s: float) -> float:
        """Time of validity on our clock of a sender timestamp in µs (0: sender has none)."""
        if sender_us <= 0:
            self.stats["time_missing"] += 1
            return arrival_s
        base = "unix" if sender_us >= UNIX_TIME_MIN_US else "boot"
        key = (msg.get_srcSystem(), msg.get_srcComponent(), base)
        clock = self._clocks.get(key)
        if clock is None:
            cfg = self.config
            clock = self._clocks[key] = SenderClock(
                cfg.clock_window_s, cfg.max_clock_jump_s, cfg.max_latency_s,
                cfg.clock_warmup_s, cfg.clock_resync_after)
        resyncs = clock.resyncs
        t_s = clock.to_local(msg.get_msgId(), sender_us * 1e-6, arrival_s)
        self.stats["clock_resync"] += clock.resyncs - resyncs
        return t_s

    # ---- messages ----------------------------------------------------------------------

    def _heartbeat(self, msg: Any, arrival_s: float) -> None:
        beats = self.heartbeats
        system_id = msg.get_srcSystem()
        replaced = beats.get(system_id)
        beats[system_id] = Heartbeat(
            arrival_s, msg.get_srcComponent(), msg.type, msg.autopilot, msg.system_status)
        last = self.last_heartbeat_s
        if last is None or arrival_s >= last:
            self.last_heartbeat_s = arrival_s
        elif replaced is not None and replaced.t_s == last:  # the latest went back in time
            self.last_heartbeat_s = max(b.t_s for b in beats.values())
        self.stats["heartbeat"] += 1

    def _gps_raw_int(self, msg: Any, arrival_s: float) -> GnssFix:
        if msg.fix_type < mavlink.GPS_FIX_TYPE_3D_FIX:
            raise Rejected("no_fix")
        lat, lon = _lat_lon_deg(msg.lat, msg.lon)
        alt_m = (msg.alt_ellipsoid or msg.alt) * 1e-3
        vel_e, vel_n, sigma_vel = self._course_velocity(msg.vel, msg.cog, msg.vel_acc)
        sigma = self._position_sigma(msg.h_acc, msg.eph)
        t_s = self._local_time(msg, msg.time_usec, arrival_s)
        return self._fix(t_s, lat, lon, alt_m, vel_e, vel_n, sigma, sigma_vel, msg.fix_type,
                         msg.satellites_visible)

    def _course_velocity(self, vel_cms: int, cog_cdeg: int, vel_acc_mms: int
                         ) -> tuple[float, float, float]:
        cfg = self.config
        if vel_cms == UINT16_UNKNOWN:
            return 0.0, 0.0, cfg.unknown_sigma_vel_mps
        speed = vel_cms * 0.01
        if speed > cfg.max_speed_mps:
            raise Rejected("absurd_velocity")
        if cog_cdeg == UINT16_UNKNOWN and vel_cms != 0:
            return 0.0, 0.0, cfg.unknown_sigma_vel_mps
        if cog_cdeg >= 36000 and cog_cdeg != UINT16_UNKNOWN:
            raise Rejected("out_of_range")
        cog = math.radians(cog_cdeg * 0.01) if vel_cms else 0.0
        sigma_vel = vel_acc_mms * 1e-3 if vel_acc_mms else cfg.default_sigma_vel_mps
        return speed * math.sin(cog), speed * math.cos(cog), sigma_vel

    def _position_sigma(self, h_acc_mm: int, eph: int) -> float:
        if h_acc_mm:
            return h_acc_mm * 1e-3
        if eph not in (0, UINT16_UNKNOWN):
            return eph * 0.01 * self.config.uere_m
        self.stats["sigma_defaulted"] += 1
        return self.config.default_sigma_m

    def _global_position_int(self, msg: Any, arrival_s: float) -> GnssFix:
        if msg.lat == 0 and msg.lon == 0:
            raise Rejected("no_position")  # ArduPilot sends zeros before it has an origin
        lat, lon = _lat_lon_deg(msg.lat, msg.lon)
        vel_e, vel_n = msg.vy * 0.01, msg.vx * 0.01
        if math.hypot(vel_e, vel_n) > self.config.max_speed_mps:
            raise Rejected("absurd_velocity")
        t_s = self._local_time(msg, msg.time_boot_ms * 1000, arrival_s)
        return self._fix(t_s, lat, lon, msg.alt * 1e-3, vel_e, vel_n,
                         self.config.fused_sigma_m, self.config.fused_sigma_vel_mps)

    def _fix(self, t_s: float, lat: float, lon: float, alt_m: float, vel_e: float,
             vel_n: float, sigma_m: float, sigma_vel_mps: float,
             fix_type: int = FIX_3D, satellites: int = SATELLITES_UNKNOWN) -> GnssFix:
        if self.frame is None:
            self.frame = LocalTangentPlane.at(lat, lon, alt_m)
        east, north, _ = self.frame.to_enu(lat, lon, alt_m)
        self.stats["gnss"] += 1
        return GnssFix(t_s=t_s, east_m=east, north_m=north, vel_east_mps=vel_e,
                       vel_north_mps=vel_n, sigma_m=sigma_m, sigma_vel_mps=sigma_vel_mps,
                       fix_type=fix_type, satellites=satellites)

    def _highres_imu(self, msg: Any, arrival_s: float) -> ImuSample:
        """HIGHRES_IMU, SI floats; fields not flagged in fields_updated keep their last value."""
        if msg.id != self.config.imu_id:
            raise Rejected("ignored")
        cfg = self.config
        held = list(self._imu_held)
        updated = False
        for i, (bit, value, limit) in enumerate((
                (_HIGHRES_ZGYRO, -msg.zgyro, cfg.max_gyro_radps),
                (_HIGHRES_XACC, msg.xacc, cfg.max_accel_mps2),
                (_HIGHRES_YACC, -msg.yacc, cfg.max_accel_mps2))):
            if msg.fields_updated & bit:
                held[i] = _finite_within(value, limit)
                updated = True
        if not updated:
            raise Rejected("imu_not_updated")
        t_s = self._local_time(msg, msg.time_usec, arrival_s)
        self._imu_held = held
        return self._imu_sample(t_s)

    def _scaled_imu(self, msg: Any, arrival_s: float) -> ImuSample:
        """SCALED_IMU: acceleration in mg, rates in mrad/s."""
        g_per_mg = STANDARD_GRAVITY_MPS2 * 1e-3
        return self._imu_fields(msg, msg.time_boot_ms * 1000, arrival_s, g_per_mg, 1e-3)

    def _raw_imu(self, msg: Any, arrival_s: float) -> ImuSample:
        """RAW_IMU: sensor counts, scaled by the configured factors."""
        if msg.id != self.config.imu_id:
            raise Rejected("ignored")
        cfg = self.config
        return self._imu_fields(msg, msg.time_usec, arrival_s,
                                cfg.raw_accel_scale_mps2, cfg.raw_gyro_scale_radps)

    def _imu_fields(self, msg: Any, sender_us: int, arrival_s: float, accel_scale: float,
                    gyro_scale: float) -> ImuSample:
        cfg = self.config
        held = [_finite_within(-msg.zgyro * gyro_scale, cfg.max_gyro_radps),
                _finite_within(msg.xacc * accel_scale, cfg.max_accel_mps2),
                _finite_within(-msg.yacc * accel_scale, cfg.max_accel_mps2)]
        t_s = self._local_time(msg, sender_us, arrival_s)
        self._imu_held = held
        return self._imu_sample(t_s)

    def _imu_sample(self, t_s: float) -> ImuSample:
        gyro_z, accel_x, accel_y = self._imu_held
        if gyro_z is None or accel_x is None or accel_y is None:
            raise Rejected("imu_incomplete")
        self.stats["imu"] += 1
        return ImuSample(t_s=t_s, gyro_z_radps=gyro_z, accel_x_mps2=accel_x, accel_y_mps2=accel_y)

    def _attitude(self, msg: Any, arrival_s: float) -> AttitudeSample:
        cfg = self.config
        angle_limit = math.pi + 1e-6
        roll = _finite_within(msg.roll, angle_limit)
        pitch = _finite_within(msg.pitch, angle_limit)
        yaw = _finite_within(msg.yaw, angle_limit)
        rates = [_finite_within(r, cfg.max_gyro_radps)
                 for r in (msg.rollspeed, msg.pitchspeed, msg.yawspeed)]
        t_s = self._local_time(msg, msg.time_boot_ms * 1000, arrival_s)
        self.stats["attitude"] += 1
        return AttitudeSample(t_s, roll, -pitch, wrap_angle(math.pi / 2 - yaw),
                              rates[0], -rates[1], -rates[2])
