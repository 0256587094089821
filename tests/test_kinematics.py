"""Eq. 5/6 identities, the §4.3 limits and the hold through straight motion."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from daemon.core.kinematics import (
    ModelLimits,
    VirtualModel,
    VirtualModelObserver,
    crawler_speeds,
    virtual_model_from_motion,
)
from drivers.ports.samples import BodyVelocity, CrawlerSetpoint, TrackSample

T, L = 0.34, 0.55


def rigid_motion(model: VirtualModel, v_virtual: float, omega: float
                 ) -> tuple[BodyVelocity, CrawlerSetpoint]:
    """Body velocity of O and track speeds of a vehicle that moves as this virtual robot:
    the point (x_ō, y_ō) has velocity (V_ō, 0), so v_ox = V_ō + ω y_ō, v_oy = −ω x_ō."""
    body = BodyVelocity(vx_mps=v_virtual + omega * model.y_m, vy_mps=-omega * model.x_m,
                        omega_radps=omega)
    return body, crawler_speeds(v_virtual, omega, model)


@given(x=st.floats(-0.3, 0.3), y=st.floats(-0.2, 0.2), tread=st.floats(0.17, 1.36),
       v=st.floats(-1.0, 1.0), w=st.one_of(st.floats(0.05, 2.0), st.floats(-2.0, -0.05)))
def test_eq6_recovers_the_model_of_any_rigid_motion(x, y, tread, v, w):
    truth = VirtualModel(x, y, tread)
    body, tracks = rigid_motion(truth, v, w)
    got = virtual_model_from_motion(body, left_mps=tracks.left_mps, right_mps=tracks.right_mps)
    assert got.x_m == pytest.approx(x, abs=1e-9)
    assert got.y_m == pytest.approx(y, abs=1e-9)
    assert got.tread_m == pytest.approx(tread, rel=1e-9)


def test_virtual_centre_moves_purely_forward():
    model = VirtualModel(-0.04, 0.02, 0.52)
    body, _ = rigid_motion(model, 0.4, 0.5)
    # velocity of body point p: (v_ox − ω p_y, v_oy + ω p_x)
    vx = body.vx_mps - body.omega_radps * model.y_m
    vy = body.vy_mps + body.omega_radps * model.x_m
    assert vx == pytest.approx(0.4)
    assert vy == pytest.approx(0.0, abs=1e-12)


def test_ideal_model_uses_one_over_tread():
    """Eq. 5 for the ideal robot: V = (v_r + v_l)/2, ω = (v_r − v_l)/T (not the source's
    1/(2T)); the setpoints invert it."""
    right, left = 0.6, 0.4
    v, omega = (right + left) / 2.0, (right - left) / T
    sp = crawler_speeds(v, omega, VirtualModel.ideal(T))
    assert (sp.right_mps, sp.left_mps) == pytest.approx((0.6, 0.4))


def test_limits_scale_onto_the_ellipse_keeping_direction():
    lim = ModelLimits(T, L)
    m = lim.apply(VirtualModel(0.5, 0.3, T))
    assert (2 * m.x_m / L) ** 2 + (2 * m.y_m / T) ** 2 == pytest.approx(1.0)
    assert math.atan2(m.y_m, m.x_m) == pytest.approx(math.atan2(0.3, 0.5))
    inside = VirtualModel(0.05, 0.02, T)
    assert lim.apply(inside) == inside


@pytest.mark.parametrize(("tread", "expected"), [(0.05, T / 2), (5.0, 4 * T), (0.5, 0.5)])
def test_limits_clamp_tread(tread, expected):
    assert ModelLimits(T, L).apply(VirtualModel(0, 0, tread)).tread_m == pytest.approx(expected)


def test_observer_holds_the_model_when_driving_straight():
    obs = VirtualModelObserver(ModelLimits(T, L), VirtualModel.ideal(T), 0.01, 0.02)
    turning = VirtualModel(-0.03, 0.005, 0.52)
    body, tracks = rigid_motion(turning, 0.4, 0.4)
    got = obs.update(body, left_mps=tracks.left_mps, right_mps=tracks.right_mps)
    assert got.tread_m == pytest.approx(0.52)
    # straight with longitudinal slip: eq. 6 would divide by zero; the model is held
    for w in (0.0, 1e-9, -0.002):
        got = obs.update(BodyVelocity(vx_mps=0.38, vy_mps=0.0, omega_radps=w), left_mps=0.4,
                         right_mps=0.4)
        assert got.tread_m == pytest.approx(0.52)
        assert got.x_m == pytest.approx(-0.03)


def test_observer_never_returns_a_model_outside_the_limits():
    lim = ModelLimits(T, L)
    obs = VirtualModelObserver(lim, VirtualModel.ideal(T), 0.01, 0.02)
    got = obs.update(BodyVelocity(vx_mps=0.1, vy_mps=0.4, omega_radps=0.02), left_mps=0.45,
                     right_mps=0.5)
    assert (2 * got.x_m / L) ** 2 + (2 * got.y_m / T) ** 2 <= 1.0 + 1e-9
    assert T / 2 <= got.tread_m <= 4 * T


def test_setpoints_and_track_samples_name_left_and_right():
    """Two belt speeds in a row are too easy to swap: the ports take them only by name."""
    with pytest.raises(TypeError):
        CrawlerSetpoint(0.6, 0.4)
    with pytest.raises(TypeError):
        TrackSample(0.0, 0.4, 0.6)
    sp = crawler_speeds(0.5, 0.2 / T, VirtualModel.ideal(T))
    assert (sp.left_mps, sp.right_mps) == pytest.approx((0.4, 0.6))
