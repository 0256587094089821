"""Pre-arm checks: why the vehicle may not arm now, one reason per failed check (pure).

Texts start with "PreArm:" as ArduPilot's do, so ground stations that highlight them
(QGroundControl, MAVProxy) show them as such.
"""

from __future__ import annotations

from daemon.gcs.snapshot import VehicleSnapshot
from drivers.mavlink.wire import mavlink


def prearm_failures(snap: VehicleSnapshot) -> list[str]:
    out = []
    if not snap.drives_enabled or snap.drives_fault:
        out.append("PreArm: drives not enabled")
    if snap.gnss is None or snap.gnss.fix_type < mavlink.GPS_FIX_TYPE_3D_FIX:
        out.append("PreArm: no GNSS 3D fix")
    if not snap.imu_ok:
        out.append("PreArm: no IMU")
    if not snap.estimator_converged:
        out.append("PreArm: estimator not converged")
    if snap.supervisor_fault:
        out.append(f"PreArm: safety supervisor in {snap.supervisor_state}")
    return out
