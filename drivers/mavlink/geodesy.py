"""WGS-84 geodetic coordinates ↔ local East-North-Up, through Earth-centred Earth-fixed (ECEF).

The ENU frame is the tangent plane at a reference point: ENU = R(φ0, λ0) · (ECEF − ECEF0),
a rigid transform of ECEF, so it is exact (no flat-Earth approximation) at any distance; in
double precision the round trip is good to well under a micrometre within tens of km.
Equations: e.g. Hofmann-Wellenhof, Lichtenegger & Wasle, "GNSS" (2008), §5.6.1 and §10.2.
Pure functions, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A_M = 6378137.0
"""Semi-major axis (m)."""
WGS84_F = 1.0 / 298.257223563
"""Flattening."""
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""First eccentricity squared."""

_LAT_TOLERANCE_RAD = 1e-14


def prime_vertical_radius_m(lat_rad: float) -> float:
    """N(φ) = a / √(1 − e² sin²φ), radius of curvature in the prime vertical."""
    s = math.sin(lat_rad)
    return WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """(φ, λ, h) → (x, y, z): x = (N+h) cosφ cosλ, y = (N+h) cosφ sinλ, z = (N(1−e²)+h) sinφ."""
    lat = math.radians(lat_deg)
    lon = math.radians(lon_deg)
    n = prime_vertical_radius_m(lat)
    r = (n + alt_m) * math.cos(lat)
    return r * math.cos(lon), r * math.sin(lon), (n * (1.0 - WGS84_E2) + alt_m) * math.sin(lat)


def ecef_to_geodetic(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """(x, y, z) → (φ, λ, h) by fixed-point iteration on φ = atan2(z + e² N sinφ, p).

    The start φ0 = atan2(z, p(1−e²)) is exact at h = 0 and each step shrinks the error by
    about e² N/(N+h) ≈ 0.0067, so a few steps reach 1e-14 rad near the Earth's surface.
    h = p cosφ + z sinφ − a √(1 − e² sin²φ) stays well conditioned at the poles.
    """
    p = math.hypot(x_m, y_m)
    lon = math.atan2(y_m, x_m)
    lat = math.atan2(z_m, p * (1.0 - WGS84_E2))
    for _ in range(10):
        s = math.sin(lat)
        nxt = math.atan2(z_m + WGS84_E2 * prime_vertical_radius_m(lat) * s, p)
        done = abs(nxt - lat) < _LAT_TOLERANCE_RAD
        lat = nxt
        if done:
            break
    s, c = math.sin(lat), math.cos(lat)
    alt = p * c + z_m * s - WGS84_A_M * math.sqrt(1.0 - WGS84_E2 * s * s)
    return math.degrees(lat), math.degrees(lon), alt


@dataclass(frozen=True, slots=True)
class LocalTangentPlane:
    """ENU frame anchored at a reference point; build it with ``LocalTangentPlane.at``."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float
    x0_m: float
    y0_m: float
    z0_m: float
    sin_lat: float
    cos_lat: float
    sin_lon: float
    cos_lon: float

    @classmethod
    def at(cls, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> LocalTangentPlane:
        """The tangent plane at (lat, lon, alt), with its ECEF origin and rotation cached."""
        x0, y0, z0 = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        return cls(lat_deg, lon_deg, alt_m, x0, y0, z0,
                   math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon))

    def ecef_to_enu(self, x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
        """Rotate the ECEF offset from the reference into (east, north, up)."""
        dx, dy, dz = x_m - self.x0_m, y_m - self.y0_m, z_m - self.z0_m
        sl, cl, sp, cp = self.sin_lon, self.cos_lon, self.sin_lat, self.cos_lat
        east = -sl * dx + cl * dy
        north = -sp * cl * dx - sp * sl * dy + cp * dz
        up = cp * cl * dx + cp * sl * dy + sp * dz
        return east, north, up

    def enu_to_ecef(self, east_m: float, north_m: float, up_m: float) -> tuple[float, float, float]:
        """Inverse (transpose) rotation of ``ecef_to_enu``, plus the reference's ECEF."""
        sl, cl, sp, cp = self.sin_lon, self.cos_lon, self.sin_lat, self.cos_lat
        dx = -sl * east_m - sp * cl * north_m + cp * cl * up_m
        dy = cl * east_m - sp * sl * north_m + cp * sl * up_m
        dz = cp * north_m + sp * up_m
        return self.x0_m + dx, self.y0_m + dy, self.z0_m + dz

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Geodetic (deg, deg, m above the ellipsoid) → (east, north, up) in metres."""
        return self.ecef_to_enu(*geodetic_to_ecef(lat_deg, lon_deg, alt_m))

    def to_geodetic(self, east_m: float, north_m: float, up_m: float = 0.0
                    ) -> tuple[float, float, float]:
        """(east, north, up) in metres → geodetic (deg, deg, m above the ellipsoid)."""
        return ecef_to_geodetic(*self.enu_to_ecef(east_m, north_m, up_m))
