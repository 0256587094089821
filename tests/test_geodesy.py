"""WGS-84 ↔ ECEF ↔ local ENU: known points, known distances, round trips."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.mavlink.geodesy import (
    WGS84_A_M,
    WGS84_E2,
    LocalTangentPlane,
    ecef_to_geodetic,
    geodetic_to_ecef,
)

MM = 1e-3


def test_ecef_of_equator_and_pole_are_the_ellipsoid_axes():
    assert geodetic_to_ecef(0.0, 0.0, 0.0) == pytest.approx((WGS84_A_M, 0.0, 0.0), abs=1e-9)
    x, y, z = geodetic_to_ecef(90.0, 0.0, 0.0)
    assert math.hypot(x, y) < 1e-6
    assert z == pytest.approx(6356752.314245, abs=1e-6)  # published WGS-84 b


def test_ecef_of_equator_at_90_east_with_altitude():
    assert geodetic_to_ecef(0.0, 90.0, 1000.0) == pytest.approx(
        (0.0, WGS84_A_M + 1000.0, 0.0), abs=1e-6)


@given(lat=st.floats(-90.0, 90.0), lon=st.floats(-180.0, 180.0),
       alt=st.floats(-500.0, 10_000.0))
def test_geodetic_ecef_round_trip_is_sub_millimetre(lat, lon, alt):
    lat2, lon2, alt2 = ecef_to_geodetic(*geodetic_to_ecef(lat, lon, alt))
    assert alt2 == pytest.approx(alt, abs=MM / 10)
    assert lat2 == pytest.approx(lat, abs=1e-10)  # 1e-10 deg ≈ 11 µm
    if abs(lat) < 89.9:  # longitude is meaningless at the pole
        assert math.cos(math.radians(lat)) * abs(
            (lon2 - lon + 180.0) % 360.0 - 180.0) < 1e-10


def test_reference_point_is_the_enu_origin():
    ltp = LocalTangentPlane.at(48.1351, 11.5820, 519.0)
    assert ltp.to_enu(48.1351, 11.5820, 519.0) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)


def test_meridian_step_matches_meridian_radius_of_curvature():
    """0.01° north at 45°: north = M Δφ, M = a(1−e²)/(1−e² sin²φ)^1.5 (independent formula)."""
    lat = 45.0
    ltp = LocalTangentPlane.at(lat, 7.0, 0.0)
    east, north, _ = ltp.to_enu(lat + 0.01, 7.0, 0.0)
    s2 = math.sin(math.radians(lat + 0.005)) ** 2  # mid-latitude of the arc
    meridian_radius = WGS84_A_M * (1 - WGS84_E2) / (1 - WGS84_E2 * s2) ** 1.5
    assert north == pytest.approx(meridian_radius * math.radians(0.01), abs=MM)
    assert north == pytest.approx(1111.32, abs=0.01)
    assert abs(east) < 1e-9


def test_parallel_step_matches_prime_vertical_radius():
    """0.01° east at 45°: the parallel is a circle of radius r = N cosφ, so in the tangent plane
    east = r sin Δλ and the point lies r(1 − cos Δλ) towards the axis: north = that · sinφ."""
    lat = 45.0
    ltp = LocalTangentPlane.at(lat, 7.0, 0.0)
    east, north, _ = ltp.to_enu(lat, 7.01, 0.0)
    n = WGS84_A_M / math.sqrt(1 - WGS84_E2 * math.sin(math.radians(lat)) ** 2)
    r = n * math.cos(math.radians(lat))
    dlon = math.radians(0.01)
    assert east == pytest.approx(r * math.sin(dlon), abs=MM)
    assert east == pytest.approx(788.5, abs=0.1)
    assert north == pytest.approx(r * (1 - math.cos(dlon)) * math.sin(math.radians(lat)), abs=MM)


def test_enu_is_a_rigid_transform_of_ecef():
    ltp = LocalTangentPlane.at(-33.9, 151.2, 40.0)
    p = (-33.92, 151.23, 75.0)
    e, n, u = ltp.to_enu(*p)
    chord = math.dist(geodetic_to_ecef(*p), geodetic_to_ecef(-33.9, 151.2, 40.0))
    assert math.sqrt(e * e + n * n + u * u) == pytest.approx(chord, abs=1e-6)


@given(lat0=st.floats(-85.0, 85.0), lon0=st.floats(-180.0, 180.0),
       east=st.floats(-5000.0, 5000.0), north=st.floats(-5000.0, 5000.0),
       up=st.floats(-100.0, 100.0))
def test_enu_geodetic_round_trip_is_sub_millimetre_over_km(lat0, lon0, east, north, up):
    ltp = LocalTangentPlane.at(lat0, lon0, 100.0)
    back = ltp.to_enu(*ltp.to_geodetic(east, north, up))
    assert back == pytest.approx((east, north, up), abs=MM / 10)
