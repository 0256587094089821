"""Sensors that are not the filter's own model (sim/scenario/sensors.py): what each error
does to the samples, measured on long runs of the pure models; and the shipped setups."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.plant.vehicle import TrackPair
from sim.scenario.sensors import (
    EncoderSpec,
    Gnss,
    Imu,
    SensorSuite,
    TrackEncoders,
    load_sensor_presets,
)

PRESETS = load_sensor_presets()
RTK = PRESETS.gnss["rtk"]
MEMS = PRESETS.imu["consumer_mems"]


def fixes(spec, seconds: float, seed: int = 0) -> list:
    """Fixes of a receiver standing at the origin, in arrival order."""
    gnss = Gnss(spec, np.random.default_rng(seed), 0.0)
    out = []
    for k in range(1, round(seconds * 1000) + 1):
        fix = gnss.sample(k * 0.001, 0.0, 0.0, 0.0, 0.0, 0.0)
        if fix is not None:
            out.append(fix)
    return out


def test_a_preset_without_the_new_errors_draws_what_it_drew_before():
    """Zero-rate errors draw nothing: the rtk fixes are white with their reported σ."""
    east = np.array([f.east_m for f in fixes(RTK, 200.0)])
    assert np.std(east) == pytest.approx(RTK.sigma_m, rel=0.05)
    assert abs(np.corrcoef(east[:-1], east[1:])[0, 1]) < 0.1  # 1000 fixes: σ 0.03
    plain = RTK.model_copy(update={"correlated_sigma_m": 0.0, "float_rate_per_s": 0.0})
    assert [f.east_m for f in fixes(plain, 20.0)] == [f.east_m for f in fixes(RTK, 20.0)]


def test_the_correlated_gnss_error_is_gauss_markov():
    spec = RTK.model_copy(update={"sigma_m": 1e-4, "dropout_probability": 0.0,
                                  "correlated_sigma_m": 0.05, "correlated_time_s": 4.0})
    east = np.array([f.east_m for f in fixes(spec, 800.0)])
    assert np.std(east) == pytest.approx(0.05, rel=0.2)
    lag = round(4.0 * spec.rate_hz)  # one time constant: correlation e⁻¹
    assert np.corrcoef(east[:-lag], east[lag:])[0, 1] == pytest.approx(math.exp(-1), abs=0.12)
    assert all(f.sigma_m == spec.sigma_m for f in fixes(spec, 5.0))  # not in what it reports


def test_rtk_float_spells_offset_the_fix_and_report_a_wrong_sigma():
    spec = RTK.model_copy(update={"dropout_probability": 0.0, "float_rate_per_s": 0.1,
                                  "float_duration_s": 2.5, "float_sigma_m": 0.2,
                                  "float_reported_sigma_ratio": 0.3})
    got = fixes(spec, 500.0)
    floating = [f for f in got if f.sigma_m != spec.sigma_m]
    fixed = [f for f in got if f.sigma_m == spec.sigma_m]
    share = 0.1 * 2.5 / (1 + 0.1 * 2.5)  # time in float: rate × mean spell, renewed
    assert len(floating) / len(got) == pytest.approx(share, abs=0.07)
    assert all(f.sigma_m == pytest.approx(0.06) for f in floating)
    error = np.std([f.east_m for f in floating])
    assert error == pytest.approx(0.2, rel=0.35)  # the true error: 3 × what it reports
    assert np.std([f.east_m for f in fixed]) == pytest.approx(spec.sigma_m, rel=0.1)
    assert {f.fix_type for f in floating} == {5} and {f.fix_type for f in fixed} == {6}


def test_a_receiver_without_rtk_reports_a_3d_fix_and_has_no_float_spells():
    plain = PRESETS.gnss["standard"]
    assert not plain.rtk and {f.fix_type for f in fixes(plain, 20.0)} == {3}
    with pytest.raises(ValueError, match="rtk: true"):
        type(plain).model_validate(plain.model_dump() | {"float_rate_per_s": 0.1})


def test_multipath_excursions_shift_the_fix_by_their_size():
    spec = RTK.model_copy(update={"sigma_m": 1e-4, "dropout_probability": 0.0,
                                  "multipath_rate_per_s": 0.05, "multipath_m": 0.3,
                                  "multipath_duration_s": 2.0})
    got = fixes(spec, 300.0)
    off = [math.hypot(f.east_m, f.north_m) for f in got]
    shifted = [d for d in off if d > 0.01]
    assert shifted and all(d == pytest.approx(0.3, abs=0.001) for d in shifted)
    share = len(shifted) / len(off)  # excursions of 2 s at 1 per 20 s, plus the gaps
    assert 0.04 < share < 0.15


def test_gyro_scale_factor_error_and_bias_steps():
    spec = MEMS.model_copy(update={"gyro_scale_factor_error": 0.02,
                                   "gyro_bias_step_rate_per_s": 0.5,
                                   "gyro_bias_step_sigma_radps": 0.01,
                                   "gyro_bias_sigma_radps": 0.0,
                                   "gyro_bias_walk_radps_per_rts": 0.0})
    imu = Imu(spec, np.random.default_rng(3), 0.0)
    rates, t = [], 0.0
    for k in range(1, 20_001):  # 20 s at 1 kHz, turning at 1 rad/s
        t = k * 0.001
        sample = imu.sample(t, 1.0, 0.0, 0.0)
        if sample is not None:
            rates.append(sample.gyro_z_radps)
    assert imu.bias_steps == pytest.approx(10, abs=7)
    first = np.mean(rates[:20])  # before any step, most likely: the scale factor shows
    assert np.median(rates[:200]) == pytest.approx(1.02, abs=0.02)
    assert first == pytest.approx(1.02, abs=0.01)
    plain = Imu(MEMS, np.random.default_rng(3), 0.0)
    assert plain.scale == 1.0 and plain.step_probability == 0.0


def test_an_encoder_on_a_stone_counts_travel_the_ground_did_not_see():
    spec = EncoderSpec(stone_rate_per_m=1.0, stone_slip_m=0.02, stone_duration_s=0.2)
    encoders = TrackEncoders(spec, 0.001, np.random.default_rng(4))
    last = None
    for k in range(30_000):  # 30 s at 0.5 m/s on both tracks: 15 m each
        last = encoders.sample(k * 0.001, TrackPair(left=0.0005 * k, right=0.0005 * k))
    true_m = 0.0005 * 29_999
    extra = last.right_position_m - true_m + last.left_position_m - true_m
    assert encoders.stones == pytest.approx(2 * 1.0 * 15, abs=12)
    assert extra == pytest.approx(encoders.stones * 0.02, abs=0.02 + 2 * spec.resolution_m)
    plain = TrackEncoders(EncoderSpec(), 0.001, np.random.default_rng(4))
    assert plain.rng is None  # no stones: no draws


def test_the_shipped_setups_fit_what_they_name():
    rtk, realistic, cheap = (PRESETS.setup(n) for n in ("rtk", "realistic_rtk", "cheap_gnss"))
    assert rtk.gnss == RTK and rtk.imu == MEMS
    assert realistic.gnss.float_reported_sigma_ratio < 1 and realistic.gnss.correlated_sigma_m
    assert realistic.imu.gyro_scale_factor_error and realistic.encoders.stone_rate_per_m
    assert cheap.gnss.correlated_sigma_m > cheap.gnss.sigma_m  # its σ leaves the bias out
    suite = SensorSuite(realistic, 0.001, 0.0)
    assert suite.encoders.rng is not None
    with pytest.raises(KeyError, match="known"):
        PRESETS.setup("perfect")
