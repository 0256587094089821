"""The EKF follows a change of soil (issue 15): a steady turn from soft sand onto a stiff
clay; the model should re-converge within 1.5 s of turning.

Not met (xfail, strict): T̄ follows within 0.5 s (the gyro's inflation), but x_ō takes
2.3 s to settle within 5 mm of its new value and settles 1.3 cm off the truth. The ICR ratio
c = −x_ō/T̄ is seen only through the lateral drift of the fixes (a 9 mm/s change of
sideways slip against the rtk preset's 3 cm/s velocity noise); a larger random walk of b, c
(0.02, 0.05 /√s) and a detector that reset their variance on a change of T̄ made x_ō
noisier, not faster (issue 15 report).

The second test says why no estimator can: it forgets b and c at the change (the filter's
covariance of the linearised model: with Gaussian noise, the Cramér–Rao bound of any
unbiased estimator on the same fixes), and 1.5 s later the fixes have placed x_ō only to
σ ≈ 3 cm, six times the 5 mm the target's band allows."""

import math
from dataclasses import replace

import numpy as np
import pytest

from daemon.config.paths import config_dir
from daemon.config.schema import load_config
from daemon.estimation.ekf import A, B, C
from drivers.ports.samples import CrawlerSetpoint
from sim.lockstep.estimated import make_estimator, record_truth, sense
from sim.lockstep.events import OFFSET_FLOOR_M, terrain_changes
from sim.lockstep.results import Trace
from sim.plant.soil import SoilRegion
from sim.scenario.files import load_scenario, load_soils
from sim.scenario.sensors import load_sensor_presets

SOILS = load_soils()
SAND = replace(SOILS["dry_sand"], shear_modulus_m=0.05, name="soft sand")  # x_ō −3.7 cm
CLAY = replace(SOILS["dry_clay"], shear_modulus_m=0.003, name="stiff clay")  # x_ō −0.6 cm
CONFIG = load_config()
SETUP = load_sensor_presets().setup("rtk")


@pytest.fixture(scope="module")
def frames():
    """0.4 m/s at 0.4 rad/s asked (about 0.25 rad/s turned, a 1.6 m radius) from rest:
    the clay lies beyond y = 1.6 m, reached about 6.6 s in."""
    base = load_scenario(config_dir() / "scenarios" / "s_curve.yaml")
    clay = SoilRegion("clay", CLAY, ((-20.0, 1.6), (20.0, 1.6), (20.0, 20.0), (-20.0, 20.0)))
    scenario = base._copy(soil=SAND, regions=(clay,), sensors=SETUP)
    half = 0.34 * 0.4 / 2

    def setpoint(t: float) -> CrawlerSetpoint:
        r = min(1.0, t)
        return CrawlerSetpoint(left_mps=r * (0.4 - half), right_mps=r * (0.4 + half))

    truth = record_truth(scenario, setpoint, 13.0)
    return scenario, sense(truth, SETUP)


def replay(frames) -> dict:
    """The change's record (sim/lockstep/events.py) from the EKF run on the sensed drive."""
    scenario, sensed = frames
    est = make_estimator("filter", scenario, CONFIG, 0.0, sensed[0].truth.pose)
    cols = Trace().columns
    rows = []
    for k, fr in enumerate(sensed):
        e = est.step(fr.t_s, fr.track, fr.imu, fr.fix)
        if k % 10 == 0:
            p, m, tm = fr.truth.pose, e.model, fr.truth.model
            row = dict.fromkeys(cols, 0.0) | {
                "t_s": fr.t_s, "x": p.x_m, "y": p.y_m, "theta": p.theta_rad,
                "model_x": m.x_m, "model_tread": m.tread_m,
                "true_x": tm.x_m if tm else np.nan, "true_tread": tm.tread_m if tm else np.nan,
                "soil": float(p.y_m > 1.6)}
            rows.append([row[c] for c in cols])
    (change,) = terrain_changes(np.asarray(rows), cols.index)
    return change


@pytest.mark.xfail(strict=True, reason="reconvergence_s 2.9 s of turning, target 1.5 s: "
                   "x_ō is slow, and the fixes of 1.5 s place it to σ 29 mm at best "
                   "(module doc, next test)")
def test_the_model_reconverges_within_1_5s_of_turning_after_sand_to_clay(frames):
    change = replay(frames)
    assert change["to_soil"] == 1
    assert change["reconvergence_s"] is not None and change["reconvergence_s"] <= 1.5


def test_the_fixes_cannot_place_x_o_within_the_target_band_in_1_5s(frames):
    """The information bound behind the xfail above (module doc): from a prior of σ 5 cm
    on x_ō at the change, the fixes of 1.5 s leave it at σ > 2 × 5 mm; the filter that
    keeps its prior (today's) claims 1.2 cm at best, in steady state."""
    scenario, sensed = frames
    est = make_estimator("filter", scenario, CONFIG, 0.0, sensed[0].truth.pose)
    t_change = None
    sigma = []
    for fr in sensed:
        est.step(fr.t_s, fr.track, fr.imu, fr.fix)
        if t_change is None and fr.truth.pose.y_m > 1.6:
            t_change = fr.t_s
            forget(est, (B, C), (0.05 / 0.5) ** 2)  # σ_c = σ(x_ō)/T̄, T̄ ≈ 0.5 m
        if t_change is not None and fr.t_s - t_change <= 1.5:
            sigma.append(math.sqrt(est.P[C, C]) / est.x[A])  # σ(x_ō) = T̄ σ_c
    assert t_change is not None
    print(f"σ(x_ō) 1.5 s after the change: {sigma[-1] * 1000:.1f} mm (from {sigma[0] * 1000:.1f})")
    assert sigma[-1] > 2 * OFFSET_FLOOR_M
    assert sigma[-1] < sigma[0]  # the fixes do inform it, only not enough


def forget(est, rows: tuple[int, ...], variance: float) -> None:
    """The state's parameters `rows` start again from `variance`, uncorrelated."""
    P = est.P.copy()
    for i in rows:
        P[i, :] = P[:, i] = 0.0
        P[i, i] = variance
    est.P = P
