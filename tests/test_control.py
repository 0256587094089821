"""Kanayama law on the virtual robot: convergence, gains, posture alteration, limits."""

import math

import pytest

from daemon.core.controllers import VirtualRobotController
from daemon.core.kinematics import VirtualModel, virtual_centre
from daemon.core.law import Gains, VirtualRobotLaw, posture_alteration, virtual_desired
from daemon.core.limiter import SetpointLimiter, SetpointLimits
from daemon.core.trajectory import DesiredState, SplineTrajectory
from drivers.ports.samples import CrawlerSetpoint, Pose

T = 0.34
PAPER = Gains(1.0, 1.0, 0.81)


def unicycle_run(model: VirtualModel, start: Pose, duration_s: float, dt: float = 0.01):
    """Ideal kinematic vehicle that moves exactly as `model` says (no slip beyond it)."""
    ts = [i * 0.5 for i in range(int(duration_s / 0.5) + 6)]
    traj = SplineTrajectory([[t, 0.4 * t, 0.5 * math.sin(0.3 * t)] for t in ts])
    ctl = VirtualRobotController(PAPER)
    x, y, th = start.x_m, start.y_m, start.theta_rad
    errors = []
    for k in range(int(duration_s / dt)):
        t = k * dt
        d = traj.at(t)
        sp = ctl.command(t, d, Pose(x_m=x, y_m=y, theta_rad=th), model)
        v_virtual = (sp.right_mps + sp.left_mps) / 2
        w = (sp.right_mps - sp.left_mps) / model.tread_m
        # velocity of O from the virtual centre's: v_ox = V_ō + ω y_ō, v_oy = −ω x_ō
        vx, vy = v_virtual + w * model.y_m, -w * model.x_m
        x += (vx * math.cos(th) - vy * math.sin(th)) * dt
        y += (vx * math.sin(th) + vy * math.cos(th)) * dt
        th += w * dt
        errors.append(math.hypot(d.x_m - x, d.y_m - y))
    return errors


@pytest.mark.parametrize("model", [VirtualModel.ideal(T), VirtualModel(-0.04, 0.01, 0.52)])
def test_kanayama_converges_from_an_offset_start(model):
    errors = unicycle_run(model, Pose(x_m=-0.3, y_m=0.4, theta_rad=0.5), 40.0)
    assert errors[0] > 0.4
    # the residual is the law's neglect of dα/dt in the feed-forward (eqs. 10, 15)
    assert max(errors[-500:]) < 0.015


def test_gains_from_dynamics_round_trip():
    g = Gains.from_dynamics(time_constant_s=1.0, damping=0.9, natural_frequency_radps=0.5,
                            nominal_speed_mps=0.5)
    assert (g.kx, g.ky, g.ktheta) == pytest.approx((1.0, 1.0, 1.8))
    assert g.dynamics(0.5) == pytest.approx((1.0, 0.9, 0.5))


def test_paper_gains_are_damping_0405_not_09():
    _, damping, wn = PAPER.dynamics(1.0)
    assert damping == pytest.approx(0.405)
    assert wn == pytest.approx(1.0)


def desired(theta=0.3, v=0.5, w=0.4) -> DesiredState:
    return DesiredState(0.0, 1.0, 2.0, theta, v, w, 0.0, 0.0)


def test_posture_alteration_eq10_clamped():
    assert posture_alteration(VirtualModel(-0.05, 0, T), desired()) == pytest.approx(
        math.asin(-0.05 * 0.4 / 0.5))
    assert posture_alteration(VirtualModel(0.25, 0, T), desired(v=0.01, w=2.0)) == \
        pytest.approx(math.pi / 2)


def test_zero_error_on_the_virtual_desired_posture():
    """A vehicle whose virtual centre sits on p_ōd with heading θ_od + α has zero error, and
    then the law commands exactly the feed-forward V_ōd and ω_d."""
    model = VirtualModel(-0.04, 0.01, 0.52)
    d = desired()
    xd, yd, theta, v_d = virtual_desired(model, d)
    assert v_d == pytest.approx(0.5 - 0.01 * 0.4)
    # place O so that p_ō = p_ōd at heading θ_od + α
    cx, cy = virtual_centre(0.0, 0.0, theta, model)
    pose = Pose(x_m=xd - cx, y_m=yd - cy, theta_rad=theta)
    sp, e = VirtualRobotLaw(PAPER).command(pose, model, d)
    assert (e.x_e, e.y_e, e.theta_e) == pytest.approx((0, 0, 0), abs=1e-12)
    assert e.v_ref == pytest.approx(v_d)
    assert (sp.right_mps - sp.left_mps) / model.tread_m == pytest.approx(d.omega_radps)


def test_limiter_keeps_curvature_and_rate():
    lim = SetpointLimiter(SetpointLimits(max_speed_mps=1.0, max_accel_mps2=2.0), 0.001)
    lim.reset(CrawlerSetpoint(left_mps=0.5, right_mps=1.0))
    out = lim.apply(CrawlerSetpoint(left_mps=2.0, right_mps=4.0))
    assert out.right_mps == pytest.approx(1.0)
    assert out.left_mps == pytest.approx(0.5)
    out = lim.apply(CrawlerSetpoint(left_mps=-1.0, right_mps=-1.0))
    assert out.right_mps == pytest.approx(1.0 - 0.002)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_limiter_replaces_non_finite_commands_and_counts_them(bad):
    lim = SetpointLimiter(SetpointLimits(1.0, 2.0), 0.001)
    lim.reset(CrawlerSetpoint(left_mps=0.5, right_mps=0.5))
    out = lim.apply(CrawlerSetpoint(left_mps=0.3, right_mps=bad))
    assert math.isfinite(out.right_mps) and math.isfinite(out.left_mps)
    assert out.right_mps == pytest.approx(0.498)  # ramping towards a stop
    assert lim.rejected == 1
