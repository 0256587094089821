"""The simulated vehicle's flight controller as a MAVLink GPS/IMU source.

It looks like ArduPilot (or PX4) on a ground rover: component MAV_COMP_ID_AUTOPILOT1, HEARTBEAT
at 1 Hz with MAV_TYPE_GROUND_ROVER, and sensor messages stamped on its own clock, time since
its boot (time_boot_ms, and time_usec since boot as both autopilots send it). Inputs are SI,
positions ENU relative to a configured origin, body vectors in our FLU frame; they are
converted to lat/lon (drivers.mavlink.geodesy) and to FRD / NED for the wire. Integer fields are
rounded and saturated to their wire type, as a real sensor saturates; float fields pass
through unchanged, NaN included, so a test can inject a faulty sensor.

The cyclic messages (IMU, GPS_RAW_INT, ATTITUDE) are packed by sim/hardware/mavlink_packer.py
into the bytes pymavlink would send, at a fraction of its cost; `packed=False` sends them
through pymavlink's `<message>_send` (the reference in tests/test_mavlink_packer.py, and the
"before" of tests/bench_sim_vehicle.py).
"""

from __future__ import annotations

import math
from typing import Any, Literal

from drivers.mavlink.decode import STANDARD_GRAVITY_MPS2, ImuMessage
from drivers.mavlink.geodesy import LocalTangentPlane
from drivers.mavlink.wire import mavlink, mavutil
from drivers.ports.geometry import wrap_angle
from sim.hardware.mavlink_packer import PackedMessage

Autopilot = Literal["ardupilot", "px4"]

_AUTOPILOT_IDS = {"ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                  "px4": mavlink.MAV_AUTOPILOT_PX4}
_INT16 = (-32768, 32767)
_INT32 = (-(2**31), 2**31 - 1)
_UINT32_NONZERO = (1, 2**32 - 1)  # h_acc, v_acc, vel_acc: 0 means "not sent"
_UINT16_KNOWN = (0, 65534)  # 65535 means "unknown" in GPS_RAW_INT
_HIGHRES_ACCEL_GYRO = 0x3F  # fields_updated: xacc yacc zacc xgyro ygyro zgyro
_CYCLIC = ("highres_imu", "scaled_imu", "raw_imu", "gps_raw_int", "attitude")


def _wire_int(value: float, bounds: tuple[int, int]) -> int:
    """Round to the wire's integer and saturate; a non-finite input is a simulator bug."""
    if not math.isfinite(value):
        raise ValueError(f"non-finite value {value!r} for an integer MAVLink field")
    return max(bounds[0], min(bounds[1], round(value)))


class MavlinkEmitter:
    """Sends the flight controller's messages over a pymavlink connection string."""

    def __init__(self, connection: str, system_id: int = 1,
                 component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1, *,
                 origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 boot_time_s: float = 0.0, autopilot: Autopilot = "ardupilot",
                 mav_type: int = mavlink.MAV_TYPE_GROUND_ROVER,
                 imu_message: ImuMessage = "highres_imu",
                 raw_accel_scale_mps2: float = STANDARD_GRAVITY_MPS2 * 1e-3,
                 raw_gyro_scale_radps: float = 1e-3, uere_m: float = 2.0,
                 heartbeat_period_s: float = 1.0, armed: bool = True,
                 packed: bool = True) -> None:
        """``boot_time_s``: the time on the simulator's clock at which this controller booted;
        its timestamps count from there. ``origin``: (lat deg, lon deg, alt m) of ENU (0, 0, 0).
        ``uere_m`` turns σ into the HDOP sent in eph (σ = HDOP × UERE)."""
        if imu_message not in ("highres_imu", "scaled_imu", "raw_imu"):
            raise ValueError(f"unknown IMU message {imu_message!r}")
        self.frame = LocalTangentPlane.at(*origin)
        self.boot_time_s = boot_time_s
        self.autopilot_id = _AUTOPILOT_IDS[autopilot]
        self.mav_type = mav_type
        self.imu_message = imu_message
        self.raw_accel_scale_mps2 = raw_accel_scale_mps2
        self.raw_gyro_scale_radps = raw_gyro_scale_radps
        self.uere_m = uere_m
        self.heartbeat_period_s = heartbeat_period_s
        self.armed = armed
        self._next_heartbeat_s: float | None = None
        self._conn = mavutil.mavlink_connection(connection, source_system=system_id,
                                                source_component=component_id)
        mav = self._conn.mav
        self._send = {name: PackedMessage(mav, getattr(mavlink, f"MAVLink_{name}_message")).send
                      if packed else getattr(mav, f"{name}_send") for name in _CYCLIC}

    @property
    def mav(self) -> Any:
        """pymavlink's MAVLink object: ``emitter.mav.<message>_send(...)`` sends any message."""
        return self._conn.mav

    def close(self) -> None:
        self._conn.close()

    # ---- clock -------------------------------------------------------------------------

    def _since_boot_s(self, t_s: float) -> float:
        since = t_s - self.boot_time_s
        if not since >= 0.0:
            raise ValueError(f"time {t_s!r} before the controller booted at {self.boot_time_s}")
        return since

    def _time_usec(self, t_s: float) -> int:
        return round(self._since_boot_s(t_s) * 1e6)

    def _time_boot_ms(self, t_s: float) -> int:
        return round(self._since_boot_s(t_s) * 1e3) & 0xFFFFFFFF  # uint32 wraps after 49.7 d

    # ---- messages ----------------------------------------------------------------------

    def heartbeat(self, now_s: float) -> bool:
        """Send HEARTBEAT if one is due (every ``heartbeat_period_s``); True if it was sent."""
        if self._next_heartbeat_s is not None and now_s < self._next_heartbeat_s:
            return False
        self.send_heartbeat()
        self._next_heartbeat_s = now_s + self.heartbeat_period_s
        return True

    def send_heartbeat(self) -> None:
        base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self.mav.heartbeat_send(self.mav_type, self.autopilot_id, base_mode, 0, status)

    def send_gnss(self, t_valid_s: float, east_m: float, north_m: float, vel_e: float,
                  vel_n: float, sigma_m: float, *, up_m: float = 0.0,
                  sigma_vel_mps: float = 0.1, fix_type: int = mavlink.GPS_FIX_TYPE_3D_FIX,
                  satellites: int = 12) -> None:
        """GPS_RAW_INT for a fix valid at ``t_valid_s``, with h_acc = σ and eph = σ / UERE;
        ``fix_type`` a GPS_FIX_TYPE (the simulated receiver's: 6 RTK fixed, 5 float, 3 3D)."""
        lat, lon, alt = self.frame.to_geodetic(east_m, north_m, up_m)
        speed = math.hypot(vel_e, vel_n)
        cog_cdeg = math.degrees(math.atan2(vel_e, vel_n)) * 100.0 % 36000.0
        alt_mm = _wire_int(alt * 1e3, _INT32)
        self._send["gps_raw_int"](
            self._time_usec(t_valid_s), fix_type, round(lat * 1e7), round(lon * 1e7), alt_mm,
            _wire_int(sigma_m / self.uere_m * 100.0, _UINT16_KNOWN), 65535,
            _wire_int(speed * 100.0, _UINT16_KNOWN), _wire_int(cog_cdeg, (0, 35999)),
            satellites, alt_mm, _wire_int(sigma_m * 1e3, _UINT32_NONZERO),  # alt_ellipsoid, h_acc
            _wire_int(sigma_m * 1.5e3, _UINT32_NONZERO),  # v_acc
            _wire_int(sigma_vel_mps * 1e3, _UINT32_NONZERO))  # vel_acc

    def send_global_position(self, t_s: float, east_m: float, north_m: float, vel_e: float,
                             vel_n: float, *, up_m: float = 0.0, vel_up: float = 0.0,
                             yaw_rad: float | None = None) -> None:
        """GLOBAL_POSITION_INT (the fused estimate); ``yaw_rad`` ENU, CCW from east."""
        lat, lon, alt = self.frame.to_geodetic(east_m, north_m, up_m)
        hdg = 65535 if yaw_rad is None else _wire_int(
            math.degrees(math.pi / 2 - yaw_rad) * 100.0 % 36000.0, (0, 35999))
        self.mav.global_position_int_send(
            self._time_boot_ms(t_s), round(lat * 1e7), round(lon * 1e7),
            _wire_int(alt * 1e3, _INT32), _wire_int(up_m * 1e3, _INT32),
            _wire_int(vel_n * 100.0, _INT16), _wire_int(vel_e * 100.0, _INT16),
            _wire_int(-vel_up * 100.0, _INT16), hdg)

    def send_imu(self, t_s: float, gyro_z: float, accel_x: float, accel_y: float, *,
                 gyro_x: float = 0.0, gyro_y: float = 0.0,
                 accel_z: float = STANDARD_GRAVITY_MPS2,
                 fields_updated: int = _HIGHRES_ACCEL_GYRO) -> None:
        """The configured IMU message for body-FLU rates (rad/s) and specific force (m/s²).

        On the wire (FRD) y and z change sign; at rest accel_z = +g here is −g there.
        ``fields_updated`` is used by HIGHRES_IMU only.
        """
        gyro = (gyro_x, -gyro_y, -gyro_z)
        accel = (accel_x, -accel_y, -accel_z)
        if self.imu_message == "highres_imu":
            self._send["highres_imu"](self._time_usec(t_s), *accel, *gyro, 0.0, 0.0, 0.0,
                                      0.0, 0.0, 0.0, 0.0, fields_updated)
        elif self.imu_message == "scaled_imu":
            self._send["scaled_imu"](
                self._time_boot_ms(t_s),
                *(_wire_int(a / STANDARD_GRAVITY_MPS2 * 1e3, _INT16) for a in accel),
                *(_wire_int(w * 1e3, _INT16) for w in gyro), 0, 0, 0)
        else:
            self._send["raw_imu"](
                self._time_usec(t_s),
                *(_wire_int(a / self.raw_accel_scale_mps2, _INT16) for a in accel),
                *(_wire_int(w / self.raw_gyro_scale_radps, _INT16) for w in gyro), 0, 0, 0)

    def send_attitude(self, t_s: float, roll_rad: float, pitch_rad: float, yaw_rad: float,
                      roll_rate: float = 0.0, pitch_rate: float = 0.0,
                      yaw_rate: float = 0.0) -> None:
        """ATTITUDE from ENU / FLU angles (yaw CCW from east, pitch + nose down) and rates."""
        yaw_ned = wrap_angle(math.pi / 2 - yaw_rad)
        self._send["attitude"](self._time_boot_ms(t_s), roll_rad, -pitch_rad, yaw_ned,
                               roll_rate, -pitch_rate, -yaw_rate)
