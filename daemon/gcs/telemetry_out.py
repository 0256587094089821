"""The telemetry messages a ground station reads, built from a `VehicleSnapshot` (pure).

Conventions: crawlerd's local frame is ENU with heading CCW from east and body FLU; MAVLink's
is NED with yaw clockwise from north and body FRD: x_ned = north = y_enu, y_ned = east =
x_enu, yaw_ned = π/2 − θ, yaw rate −ω. Body velocity (vx, vy) rotates into the world by θ.
"""

from __future__ import annotations

import math
from typing import Any

from daemon.gcs.snapshot import VehicleSnapshot
from drivers.mavlink.wire import mavlink
from drivers.ports.geometry import to_ground

CRAWLERD_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0, FIRMWARE_VERSION_TYPE_OFFICIAL
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
"""What AUTOPILOT_VERSION announces: without MISSION_INT MAVSDK's uploads fail."""

SENSOR_GYRO = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
SENSOR_GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS
SENSOR_MOTORS = mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
SENSOR_AHRS = mavlink.MAV_SYS_STATUS_AHRS
SENSOR_PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
PRESENT = SENSOR_GYRO | SENSOR_GPS | SENSOR_MOTORS | SENSOR_AHRS | SENSOR_PREARM
"""What crawlerd has, all enabled: no fence, no battery monitor, no RC, so none claimed."""

NO_FENCE_BREACH = mavlink.MAV_SYS_STATUS_GEOFENCE
"""Health bits mean "not failing": no fence, no breach. ArduPilot sets it so; without it
MAVProxy's fence module announces "fence breach" on the first SYS_STATUS."""

UINT16_UNKNOWN = 65535


def wrap_2pi(angle: float) -> float:
    return angle % (2.0 * math.pi)


def yaw_ned(theta_rad: float) -> float:
    """ENU heading (CCW from east) → NED yaw (CW from north), in [−π, π)."""
    return (math.pi / 2.0 - theta_rad + math.pi) % (2.0 * math.pi) - math.pi


def world_velocity(snap: VehicleSnapshot) -> tuple[float, float]:
    """(east, north) m/s from the body velocity."""
    p = snap.pose
    if p is None:
        return 0.0, 0.0
    return to_ground(p.vx_mps, p.vy_mps, p.theta_rad)


def _clamp_i16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


def global_position_int(snap: VehicleSnapshot) -> Any | None:
    p, frame = snap.pose, snap.frame
    if p is None or frame is None:
        return None
    lat, lon, alt = frame.to_geodetic(p.x_m, p.y_m, 0.0)
    ve, vn = world_velocity(snap)
    hdg = round(math.degrees(wrap_2pi(yaw_ned(p.theta_rad))) * 100) % 36000
    return mavlink.MAVLink_global_position_int_message(
        snap.time_boot_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), 0,
        _clamp_i16(vn * 100), _clamp_i16(ve * 100), 0, hdg)


def local_position_ned(snap: VehicleSnapshot) -> Any | None:
    p = snap.pose
    if p is None:
        return None
    ve, vn = world_velocity(snap)
    return mavlink.MAVLink_local_position_ned_message(snap.time_boot_ms, p.y_m, p.x_m, 0.0,
                                                      vn, ve, 0.0)


def attitude(snap: VehicleSnapshot) -> Any | None:
    p = snap.pose
    if p is None:
        return None
    return mavlink.MAVLink_attitude_message(snap.time_boot_ms, 0.0, 0.0, yaw_ned(p.theta_rad),
                                            0.0, 0.0, -p.omega_radps)


def gps_raw_int(snap: VehicleSnapshot) -> Any:
    g = snap.gnss
    time_usec = round(snap.t_s * 1e6)
    if g is None:
        return mavlink.MAVLink_gps_raw_int_message(time_usec, mavlink.GPS_FIX_TYPE_NO_FIX, 0, 0,
                                                   0, UINT16_UNKNOWN, UINT16_UNKNOWN,
                                                   UINT16_UNKNOWN, UINT16_UNKNOWN, 0)
    ve, vn = world_velocity(snap)
    speed = math.hypot(ve, vn)
    cog = round(math.degrees(math.atan2(ve, vn) % (2 * math.pi)) * 100) % 36000
    return mavlink.MAVLink_gps_raw_int_message(
        time_usec, g.fix_type, round(g.lat_deg * 1e7), round(g.lon_deg * 1e7),
        round(g.alt_m * 1000), UINT16_UNKNOWN, UINT16_UNKNOWN, min(round(speed * 100), 65534),
        cog, g.satellites, 0, min(round(g.h_acc_m * 1000), 2**32 - 1))


def sys_status(snap: VehicleSnapshot, prearm_ok: bool, drop_rate: int = 0,
               comm_errors: int = 0) -> Any:
    """Every bit present is enabled; healthy only what the snapshot says works."""
    healthy = NO_FENCE_BREACH
    if snap.imu_ok:
        healthy |= SENSOR_GYRO
    if snap.gnss is not None and snap.gnss.fix_type >= mavlink.GPS_FIX_TYPE_2D_FIX:
        healthy |= SENSOR_GPS
    if snap.drives_enabled and not snap.drives_fault:
        healthy |= SENSOR_MOTORS
    if snap.estimator_converged:
        healthy |= SENSOR_AHRS
    if prearm_ok:
        healthy |= SENSOR_PREARM
    return mavlink.MAVLink_sys_status_message(
        PRESENT, PRESENT, healthy, 0, UINT16_UNKNOWN, -1, -1, min(drop_rate, 10000),
        min(comm_errors, 65535), 0, 0, 0, 0)


def named_model(snap: VehicleSnapshot) -> list[Any]:
    """The virtual model T̄, x_ō, y_ō (eq. 6) as NAMED_VALUE_FLOAT (names ≤ 10 chars)."""
    m = snap.model
    if m is None:
        return []
    return [mavlink.MAVLink_named_value_float_message(snap.time_boot_ms, name, value)
            for name, value in ((b"VM_TREAD", m.tread_m), (b"VM_X", m.x_m), (b"VM_Y", m.y_m))]


def autopilot_version(system_id: int) -> Any:
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, CRAWLERD_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, system_id)


def statustexts(text: str, severity: int, text_id: int) -> list[Any]:
    """A STATUSTEXT, in 50-character chunks (MAVLink 2 `id`/`chunk_seq`) when longer."""
    data = text.encode("utf-8", "replace")
    if len(data) <= 50:
        return [mavlink.MAVLink_statustext_message(severity, data, 0, 0)]
    chunks = [data[i:i + 50] for i in range(0, len(data), 50)]
    return [mavlink.MAVLink_statustext_message(severity, c, text_id & 0xFFFF, n)
            for n, c in enumerate(chunks[:256])]
