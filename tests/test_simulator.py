"""The track–soil plant: the slip the reference predicts, and stability on every soil."""

import math
from dataclasses import replace

import numpy as np
import pytest

from daemon.config.schema import load_config
from daemon.core.limiter import SetpointLimiter
from drivers.ports.samples import CrawlerSetpoint
from sim.plant import terramechanics as tm
from sim.plant.params import VehicleParams
from sim.plant.vehicle import TrackedVehicle
from sim.scenario.files import load_soils

SOILS = load_soils()
PAPER = VehicleParams()
T = PAPER.tread_m


def steady_turn(soil, speed=0.4, omega=0.4, seconds=6.0, dt=0.001):
    plant = TrackedVehicle(PAPER, soil)
    half = T * omega / 2
    for _ in range(int(seconds / dt)):
        plant.step(dt, CrawlerSetpoint(left_mps=speed - half, right_mps=speed + half))
    return plant


@pytest.mark.parametrize(("speed", "omega"), [(0.3, 0.3), (0.4, 0.4), (0.5, 0.6)])
def test_turning_on_dry_clay_slips_as_the_reference_says(speed, omega):
    plant = steady_turn(SOILS["dry_clay"], speed, omega)
    model = plant.true_virtual_model()
    # the skid-steer literature's track ICRs (DESIGN.md §1): y_ō ± T̄/2, x_ICR = x_ō
    y_left, y_right = model.y_m + model.tread_m / 2, model.y_m - model.tread_m / 2
    # track ICRs outside the tracks: effective tread 1.5–1.6 T (reference: ±0.25…0.28 m)
    assert 0.24 < y_left < 0.29
    assert -0.29 < y_right < -0.24
    # yaw rate about 0.63 of the ideal model's
    assert 0.55 < plant.body_velocity.omega_radps / omega < 0.72
    # the centre of rotation a few cm behind the centre
    assert -0.06 < model.x_m < 0.0


def test_icr_moves_back_as_the_shear_modulus_grows():
    base = SOILS["dry_clay"]
    xs = [steady_turn(replace(base, shear_modulus_m=k)).true_virtual_model().x_m
          for k in (0.003, 0.006, 0.02)]
    assert xs[0] > xs[1] > xs[2]


def test_straight_driving_barely_slips_and_does_not_turn():
    plant = TrackedVehicle(PAPER, SOILS["dry_clay"])
    for _ in range(3000):
        plant.step(0.001, CrawlerSetpoint(left_mps=0.5, right_mps=0.5))
    body = plant.body_velocity
    assert body.vx_mps == pytest.approx(0.5, abs=0.01)
    assert abs(body.vy_mps) < 1e-9 and abs(body.omega_radps) < 1e-9


def test_at_rest_with_zero_command_nothing_moves():
    plant = TrackedVehicle(PAPER, SOILS["dry_clay"])
    for _ in range(1000):
        plant.step(0.001, CrawlerSetpoint(left_mps=0.0, right_mps=0.0))
    assert np.all(plant.state[:tm.AY + 1] == 0.0)


def test_left_and_right_turns_mirror():
    a = steady_turn(SOILS["dry_clay"], 0.4, 0.4, seconds=2)
    b = steady_turn(SOILS["dry_clay"], 0.4, -0.4, seconds=2)
    assert b.pose.x_m == pytest.approx(a.pose.x_m, abs=1e-9)
    assert b.pose.y_m == pytest.approx(-a.pose.y_m, abs=1e-9)
    assert b.body_velocity.omega_radps == pytest.approx(-a.body_velocity.omega_radps, abs=1e-9)


def manoeuvre(plant, dt):
    """Start from rest, accelerate, turn both ways, reverse, stop: 6 s."""
    phases = [(1.0, (0.6, 0.6)), (1.5, (0.6, 0.2)), (1.5, (0.1, 0.7)), (1.0, (-0.4, -0.3)),
              (1.0, (0.0, 0.0))]
    speeds = []
    for seconds, (right, left) in phases:
        for _ in range(round(seconds / dt)):
            plant.step(dt, CrawlerSetpoint(left_mps=left, right_mps=right))
            speeds.append(plant.state[tm.U:tm.VL].copy())
    return np.asarray(speeds)


@pytest.mark.parametrize("name", sorted(SOILS))
def test_one_millisecond_step_is_stable_and_accurate_on_every_soil(name):
    """The contact is stiff: the 1 ms step must neither blow up nor chatter, and must agree
    with a 4× finer step."""
    coarse = TrackedVehicle(PAPER, SOILS[name])
    fine = TrackedVehicle(PAPER, SOILS[name])
    v = manoeuvre(coarse, 0.001)
    v_fine = manoeuvre(fine, 0.00025)[3::4]
    assert coarse.is_finite()
    assert np.max(np.abs(v[:, 0])) < 0.7  # never faster than the fastest belt
    # no chatter: the body velocities follow the fine solution at every millisecond
    assert np.max(np.abs(v - v_fine)) < 0.03
    drift = math.hypot(coarse.pose.x_m - fine.pose.x_m, coarse.pose.y_m - fine.pose.y_m)
    assert drift < 0.01
    assert abs(coarse.pose.theta_rad - fine.pose.theta_rad) < 0.01


def test_at_rest_a_step_costs_no_contact_evaluation():
    plant = TrackedVehicle(PAPER, SOILS["dry_clay"])
    for _ in range(1000):
        plant.step(0.001, CrawlerSetpoint(right_mps=0.0, left_mps=0.0))
    assert plant.contact_evaluations == 1  # the first step's forces, then none
    assert plant.unconverged_steps == 0 and plant.worst_residual == 0.0


def spin_reversal(plant, dt, speed_mps=1.0, seconds=0.5):
    """Spin one way, then the other at once."""
    for sign in (1.0, -1.0):
        for _ in range(round(seconds / dt)):
            plant.step(dt, CrawlerSetpoint(right_mps=sign * speed_mps, left_mps=-sign * speed_mps))


def test_a_step_that_cannot_converge_is_reported_not_hidden():
    """At 20 ms a spin reversed at once on heavy clay is beyond Newton even in 16 substeps:
    the plant says so, with the residual it accepted. At 1 ms it converges (split)."""
    plant = TrackedVehicle(PAPER, SOILS["heavy_clay_25"])
    spin_reversal(plant, 0.02)
    assert plant.unconverged_steps > 0
    assert plant.worst_residual > 100 * tm.NEWTON_TOL
    fine = TrackedVehicle(PAPER, SOILS["heavy_clay_25"])
    spin_reversal(fine, 0.001)
    assert fine.unconverged_steps == 0 and fine.worst_residual < tm.NEWTON_TOL


def test_a_belt_whose_drive_is_off_coasts():
    """Power stage off: no drive force, the vehicle rolls on against the compaction
    resistance instead of being braked to rest by its belts."""
    driven, coasting = (TrackedVehicle(PAPER, SOILS["dry_clay"]) for _ in range(2))
    for plant in (driven, coasting):
        for _ in range(2000):
            plant.step(0.001, CrawlerSetpoint(right_mps=0.5, left_mps=0.5))
    coasting.set_power_stages(False, False)
    for plant in (driven, coasting):
        for _ in range(200):
            plant.step(0.001, CrawlerSetpoint(right_mps=0.0, left_mps=0.0))
    assert abs(driven.body_velocity.vx_mps) < 0.05  # braked at up to 300 N a track
    speeds = coasting.track_speeds
    assert coasting.body_velocity.vx_mps > 0.3
    assert speeds.right == pytest.approx(coasting.body_velocity.vx_mps, abs=0.02)
    assert speeds.left == pytest.approx(speeds.right, abs=1e-9)
    assert coasting.unconverged_steps == 0


@pytest.mark.parametrize("name", sorted(SOILS))
def test_reversals_at_the_daemons_acceleration_limit_converge_on_every_soil(name):
    """The daemon's limiter (limits.max_accel_mps2) between the command and the drives:
    spin and straight-line reversals at full speed, every step converged."""
    limits = load_config().limits.resolve()
    plant = TrackedVehicle(PAPER, SOILS[name])
    limiter = SetpointLimiter(limits, 0.001)
    v = limits.max_speed_mps
    for right, left in ((v, -v), (-v, v), (v, v), (-v, -v)):  # 1 s: a reversal at the limit
        for _ in range(1000):
            plant.step(0.001, limiter.apply(CrawlerSetpoint(right_mps=right, left_mps=left)))
    assert plant.unconverged_steps == 0
    assert plant.worst_residual < tm.NEWTON_TOL
