"""What the vehicle side of the GCS link is told about the vehicle, once per poll.

The loop (or a test) builds a `VehicleSnapshot`; the GCS core reads it for pre-arm checks,
HEARTBEAT's system_status, SYS_STATUS health bits and the telemetry messages. Local frame
ENU (x east, y north), heading CCW from east, as everywhere in crawlerd.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.mavlink.geodesy import LocalTangentPlane


@dataclass(frozen=True, slots=True)
class Pose:
    x_m: float
    y_m: float
    theta_rad: float
    vx_mps: float = 0.0
    vy_mps: float = 0.0
    omega_radps: float = 0.0


@dataclass(frozen=True, slots=True)
class VirtualModelView:
    """x_ō, y_ō, T̄ (eq. 6) as the controller uses them."""

    x_m: float
    y_m: float
    tread_m: float


@dataclass(frozen=True, slots=True)
class GnssView:
    """The last fix as received: for GPS_RAW_INT and the pre-arm check."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    fix_type: int
    satellites: int
    h_acc_m: float


@dataclass(frozen=True, slots=True)
class VehicleSnapshot:
    """The vehicle at `t_s` (the daemon's monotonic clock)."""

    t_s: float
    drives_enabled: bool = False
    drives_fault: bool = False
    gnss: GnssView | None = None
    imu_ok: bool = False
    estimator_converged: bool = False
    supervisor_state: str = "init"
    supervisor_fault: bool = False
    pose: Pose | None = None
    frame: LocalTangentPlane | None = None
    model: VirtualModelView | None = None
    cross_track_m: float = 0.0
    boot_s: float = 0.0
    transitions: tuple[tuple[int, str, int], ...] = ()
    """Recent supervisor transitions as (serial from 1, text, MAV_SEVERITY): each is sent
    once as a STATUSTEXT."""

    @property
    def time_boot_ms(self) -> int:
        return max(int((self.t_s - self.boot_s) * 1000), 0) & 0xFFFFFFFF
