"""Sensor models: what a driver would hand the core, with the configured imperfections."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.plant.vehicle import TrackPair
from sim.scenario.sensors import (
    EncoderSpec,
    Gnss,
    GnssSpec,
    Imu,
    ImuSpec,
    SensorSetup,
    SensorSuite,
    TrackEncoders,
    load_sensor_presets,
)

QUIET_IMU = dict(rate_hz=200.0, gyro_noise_density_radps_per_rthz=0.0, gyro_bias_sigma_radps=0.0,
                 gyro_bias_walk_radps_per_rts=0.0, accel_noise_density_mps2_per_rthz=0.0,
                 accel_bias_sigma_mps2=0.0, accel_bias_walk_mps2_per_rts=0.0)


def test_shipped_presets_are_the_issue_s() -> None:
    presets = load_sensor_presets()
    rtk, standard = presets.gnss["rtk"], presets.gnss["standard"]
    assert (rtk.sigma_m, rtk.rate_hz, rtk.latency_s) == (0.02, 5.0, 0.1)
    assert (standard.sigma_m, standard.rate_hz) == (1.5, 1.0)
    assert "consumer_mems" in presets.imu
    assert presets.default_setup().gnss == rtk


def test_encoders_count_whole_steps_and_derive_speed_from_counts() -> None:
    spec = EncoderSpec(counts_per_rev=1000, gear_ratio=10.0, sprocket_radius_m=0.05)
    res = spec.resolution_m
    enc = TrackEncoders(spec, 0.001)
    enc.sample(0.0, TrackPair(left=0.0, right=0.0))
    s = enc.sample(0.001, TrackPair(left=0.3e-3, right=0.4e-3))
    for pos, true in ((s.right_position_m, 0.4e-3), (s.left_position_m, 0.3e-3)):
        assert abs(pos / res - round(pos / res)) < 1e-6
        assert true - res < pos <= true
    assert s.right_speed_mps == pytest.approx(s.right_position_m / 0.001)


def test_encoder_travel_does_not_drift_with_quantisation() -> None:
    enc = TrackEncoders(EncoderSpec(), 0.001)
    true = 0.0
    for k in range(5000):
        true += 0.4e-3 + 1e-6 * math.sin(k)
        s = enc.sample(k * 0.001, TrackPair(left=true, right=true))
    assert abs(s.right_position_m - true) < EncoderSpec().resolution_m


def test_imu_reports_the_interval_average_plus_noise_of_density_times_root_rate() -> None:
    spec = ImuSpec(**(QUIET_IMU | {"gyro_noise_density_radps_per_rthz": 2e-4}))
    imu = Imu(spec, np.random.default_rng(1), 0.0)
    readings = []
    for k in range(1, 200_001):
        omega = 0.1 + 0.05 * (k % 5)  # 0.1 … 0.3 within each 5 ms interval: mean 0.2
        s = imu.sample(k * 0.001, omega, 0.0, 0.0)
        if s is not None:
            readings.append(s.gyro_z_radps)
    r = np.asarray(readings)
    assert len(r) == 40_000
    assert r.mean() == pytest.approx(0.2, abs=1e-4)
    assert r.std() == pytest.approx(2e-4 * math.sqrt(200.0), rel=0.03)


def test_imu_bias_walks_with_root_time() -> None:
    spec = ImuSpec(**(QUIET_IMU | {"gyro_bias_walk_radps_per_rts": 1e-3}))
    ends = []
    for seed in range(300):
        imu = Imu(spec, np.random.default_rng(seed), 0.0)
        for k in range(1, 4001):
            s = imu.sample(k * 0.001, 0.0, 0.0, 0.0)
        ends.append(s.gyro_z_radps)
    assert np.std(ends) == pytest.approx(1e-3 * math.sqrt(4.0), rel=0.15)


def _fixes(spec: GnssSpec, outages=(), seconds: float = 20.0, seed: int = 3):
    gnss = Gnss(spec, np.random.default_rng(seed), 0.0, outages)
    out = []
    for k in range(round(seconds / 0.001)):
        t = k * 0.001
        fix = gnss.sample(t, 0.4 * t, 1.0, 0.0, 0.4, 0.0)
        if fix is not None:
            out.append((t, fix))
    return gnss, out


def test_gnss_fix_is_stamped_with_its_validity_and_arrives_latency_later() -> None:
    spec = GnssSpec(rate_hz=5, sigma_m=0.02, sigma_vel_mps=0.03, latency_s=0.1)
    _, fixes = _fixes(spec)
    assert len(fixes) == pytest.approx(100, abs=1)
    for arrival, fix in fixes:
        assert arrival - fix.t_s == pytest.approx(0.1, abs=1e-6)
    err = np.array([fix.east_m - 0.4 * fix.t_s for _, fix in fixes])
    assert abs(err.mean()) < 0.01
    assert err.std() == pytest.approx(0.02, rel=0.25)
    assert np.diff([f.t_s for _, f in fixes]) == pytest.approx(0.2, abs=1e-6)


def test_gnss_outages_and_dropouts_lose_fixes() -> None:
    spec = GnssSpec(rate_hz=10, sigma_m=0.02, sigma_vel_mps=0.03, latency_s=0.0,
                    dropout_probability=0.2)
    gnss, fixes = _fixes(spec, outages=((5.0, 8.0),), seconds=30.0)
    assert not [f for _, f in fixes if 5.0 <= f.t_s <= 8.0]
    assert gnss.dropped == pytest.approx(0.2 * 270, abs=25)
    assert len(fixes) + gnss.dropped == pytest.approx(300 - 30, abs=2)


def test_one_sensor_s_rate_does_not_change_another_s_noise() -> None:
    setup = load_sensor_presets().default_setup()

    def gyro(setup: SensorSetup) -> list[float]:
        suite = SensorSuite(setup, 0.001, 0.0)
        out = []
        for k in range(1, 1001):
            s = suite.imu.sample(k * 0.001, 0.0, 0.0, 0.0)
            suite.gnss.sample(k * 0.001, 0.0, 0.0, 0.0, 0.0, 0.0)
            if s is not None:
                out.append(s.gyro_z_radps)
        return out

    faster = setup.model_copy(update={"gnss": setup.gnss.model_copy(update={"rate_hz": 10})})
    assert gyro(setup) == gyro(faster)
    assert gyro(setup) != gyro(setup.model_copy(update={"seed": 1}))
