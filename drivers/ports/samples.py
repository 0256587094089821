"""Typed samples that cross the boundary between drivers and the core.

Drivers turn frames and messages into these, in SI units, with the time of validity on the
process's one monotonic clock (seconds). The core never sees a frame or a message.
Keyword-only, and left before right wherever a pair of tracks appears: two floats of the
same unit in a row are too easy to swap unseen.
"""

from __future__ import annotations

from dataclasses import dataclass

# MAVLink GPS_FIX_TYPE (common.xml), as GPS_RAW_INT.fix_type carries it.
FIX_3D = 3
FIX_RTK_FLOAT = 5
FIX_RTK_FIXED = 6
SATELLITES_UNKNOWN = 255  # GPS_RAW_INT.satellites_visible's "unknown" (UINT8_MAX)


@dataclass(frozen=True, slots=True, kw_only=True)
class Pose:
    """Planar pose of the vehicle centre in the ground frame Σ_U (x east, y north, θ CCW)."""

    x_m: float
    y_m: float
    theta_rad: float


@dataclass(frozen=True, slots=True, kw_only=True)
class BodyVelocity:
    """Body-frame velocity of the vehicle centre O: (v_ox, v_oy, ω) in Σ_R."""

    vx_mps: float
    vy_mps: float
    omega_radps: float


@dataclass(frozen=True, slots=True, kw_only=True)
class TrackSample:
    """Belt (peripheral) speeds and travelled belt distance of both tracks, from the encoders."""

    t_s: float
    left_speed_mps: float
    right_speed_mps: float
    left_position_m: float = 0.0
    right_position_m: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class ImuSample:
    """Body-frame IMU reading: yaw rate and planar specific force."""

    t_s: float
    gyro_z_radps: float
    accel_x_mps2: float
    accel_y_mps2: float


@dataclass(frozen=True, slots=True, kw_only=True)
class GnssFix:
    """A GNSS fix in the local ENU frame, stamped with its time of validity (not arrival).

    `fix_type`: the receiver's solution, a MAVLink GPS_FIX_TYPE value (3 a 3D fix, 5 RTK
    float, 6 RTK fixed): the σ a receiver reports for a float solution is often wrong by a
    factor, so the estimator needs to know which it is. `satellites`: as the receiver says
    (GPS_RAW_INT.satellites_visible, 255 unknown), for the ground station only."""

    t_s: float
    east_m: float
    north_m: float
    vel_east_mps: float
    vel_north_mps: float
    sigma_m: float
    sigma_vel_mps: float = 0.1
    fix_type: int = FIX_3D
    satellites: int = SATELLITES_UNKNOWN


@dataclass(frozen=True, slots=True, kw_only=True)
class CrawlerSetpoint:
    """Belt speed setpoints for the left and right tracks."""

    left_mps: float
    right_mps: float
